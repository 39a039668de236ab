"""The stage list of a scene, built from only what the scene needs (like YADE's engine list).

    halo-forward -> external -> bonds -> contacts -> halo-reverse -> assembly -> contact bound -> elements
    -> damping -> integrate -> checks -> output

A stage that the scene does not need is not in the list and allocates nothing: no gravity and no
loads, no external stage; no damping, no damping stage; one rank, no halo stages; no loose blocks,
no joints and no fracture, no contact stage (and no contact arrays). The physics stages come from
build_pipeline; the run adds its checks and output (run/simulation.py).
"""

import time

from ..parallel.halo import REVERSE_TAG, HaloForward, HaloReverse
from ..physics.assembly import AssemblyStage
from ..physics.bonds import BondStage
from ..physics.contact.bound import ContactBoundStage
from ..physics.contact.stage import ContactStage, bound_due
from ..physics.damping import DampingStage
from ..physics.element import ElementStage
from ..physics.fracture import FractureBondStage
from ..physics.softening import SofteningBondStage
from ..physics.integrate import IntegrationStage
from ..physics.loads import ExternalForceStage


class Pipeline:
    def __init__(self, stages):
        self.stages = list(stages)

    @property
    def names(self):
        return [s.name for s in self.stages]

    def __iter__(self):
        return iter(self.stages)

    def stage(self, name):
        """The stage called name, or None."""
        return next((s for s in self.stages if s.name == name), None)

    def run(self, ctx, timer=None):
        """One step: every stage in order (timed per stage when a timer is given)."""
        if timer is None:
            for s in self.stages:
                s(ctx)
            return
        for s in self.stages:
            t0 = time.perf_counter()
            s(ctx)
            timer.add(s.name, time.perf_counter() - t0)

    def close(self):
        for s in self.stages:
            s.close()

    def __str__(self):
        return "\n".join(f"{i + 1:2d}. {s.describe()}" for i, s in enumerate(self.stages))


def build_pipeline(model, dom, comm):
    """The physics stages of the scene on this rank's domain, in order."""
    stages = []
    if dom.forward_recv or dom.forward_send:
        stages.append(HaloForward(comm, dom, with_velocity=model.contacts is not None))
    has_external = model.gravity is not None or model.any_loads
    if has_external:
        stages.append(ExternalForceStage(dom, model.gravity, model.functions, model.gravity_function))
    sources = []
    if model.nbonds_global:
        if model.strength is not None and model.strength[3] is not None:
            stages.append(SofteningBondStage(dom, model.strength, model.bonds.length))
        elif model.strength is not None:
            stages.append(FractureBondStage(dom, model.strength, model.bonds.length))
        else:
            stages.append(BondStage(dom))
        sources.append(dom)
    if model.contacts is not None:
        contact = ContactStage(model, dom)
        stages.append(contact)
        sources.append(contact)
    if dom.reverse_send or dom.reverse_recv:
        stages.append(HaloReverse(comm, dom.reverse_send, dom.reverse_recv, dom.contrib, "bond forces of"))
    if dom.pairs.send or dom.pairs.recv:
        stages.append(HaloReverse(comm, dom.pairs.send, dom.pairs.recv, dom.pairs.contrib, "contact forces of",
                                  tag=REVERSE_TAG + 1))
        stages.append(HaloReverse(comm, dom.pairs.send, dom.pairs.recv, dom.pairs.bound,
                                  "contact time-step bound terms of", tag=REVERSE_TAG + 2, when=bound_due))
    if sources:
        stages.append(AssemblyStage(dom, sources, reset=not has_external))
    if model.contacts is not None:
        stages.append(ContactBoundStage(contact))
    wrote = has_external or bool(sources)
    if model.element is not None:
        stages.append(ElementStage(dom, reset=not wrote))
        wrote = True
    damp = model.case["damping"]
    if damp["mass"] > 0 or damp["local"] > 0:
        stages.append(DampingStage(dom, damp["mass"], damp["local"], reset=not wrote))
    stages.append(IntegrationStage(dom, model.functions, constrained=model.any_constrained,
                                   moving=model.any_moving))
    return stages
