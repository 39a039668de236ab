"""The stage list of a scene, built from only what the scene needs (like YADE's engine list).

    halo-forward -> external -> bonds -> contacts -> halo-reverse -> assembly -> damping -> integrate
    -> checks -> output

A stage that the scene does not need is not in the list and allocates nothing: no gravity and no
loads, no external stage; no damping, no damping stage; one rank, no halo stages; no loose blocks
and no fracture, no contact stage (and no contact arrays).
"""

from .bonds import AssemblyStage, BondStage
from .damping import DampingStage
from .halo import REVERSE_TAG, HaloForward, HaloReverse
from .integrate import IntegrationStage
from .loads import ExternalForceStage


class Pipeline:
    def __init__(self, stages):
        self.stages = list(stages)

    @property
    def names(self):
        return [s.name for s in self.stages]

    def __iter__(self):
        return iter(self.stages)

    def close(self):
        """Release what stages hold outside Python (persistent MPI requests)."""
        for s in self.stages:
            if hasattr(s, "close"):
                s.close()

    def __str__(self):
        return "\n".join(f"{i + 1:2d}. {s.describe()}" for i, s in enumerate(self.stages))


def build_pipeline(model, dom, comm, extra=(), dt=None):
    case = model.case
    stages = []
    if dom.forward_recv or dom.forward_send:
        stages.append(HaloForward(comm, dom, with_velocity=model.contacts is not None))
    has_external = model.gravity is not None or model.loads.count > 0
    if has_external:
        stages.append(ExternalForceStage(dom, model.gravity, model.functions))
    sources = []
    contact = None
    if model.contacts is not None:
        from .contacts import ContactStage
        contact = ContactStage(model, dom, dt)
        contact.set_bonded(model.bonds.a, model.bonds.b)
        if model.bonds.count and dom.pairs is None:  # under MPI the decomposition carries them
            contact.set_corner_pairs(model)
    if model.bonds.count:
        if model.strength is not None:
            from .bonds import FractureBondStage
            stages.append(FractureBondStage(dom, model.strength, contact, model.bonds.length))
        else:
            stages.append(BondStage(dom))
        sources.append(dom)
    if contact is not None:
        stages.append(contact)
        sources.append(contact)
    if dom.reverse_send or dom.reverse_recv:
        stages.append(HaloReverse(comm, dom.reverse_send, dom.reverse_recv, dom.contrib, "bond forces of"))
    if dom.pairs is not None and (dom.pairs.send or dom.pairs.recv):
        stages.append(HaloReverse(comm, dom.pairs.send, dom.pairs.recv, dom.pairs.contrib, "contact forces of",
                                  tag=REVERSE_TAG + 1))
    if sources:
        stages.append(AssemblyStage(dom, sources, reset=not has_external))
    damp = case["damping"]
    if damp["mass"] > 0 or damp["local"] > 0:
        stage = DampingStage(dom, damp["mass"], damp["local"])
        stage.reset = not has_external and not sources
        stages.append(stage)
    stages.append(IntegrationStage(dom, model.functions, constrained=not model.free.all(),
                                   moving=bool((model.prescribed_group >= 0).any())))
    stages.extend(extra)
    return Pipeline(stages)
