"""Output stage: frames and energies of the run into the results writer (io/output.py)."""

import numpy as np

from ..io.frames import FramePlan, sorted_contacts
from ..io.schedule import passes_multiple
from ..physics.stage import Stage


class OutputStage(Stage):
    name = "output"

    def __init__(self, writer, comm, dom, model, check, schedule, energy_every, energies, contacts=None,
                 fracture=None, plan=None):
        """schedule: (every, interval), frames every N steps or (N = 0) every T seconds;
        contacts: the stage whose contacts go into frames; fracture: the bond stage whose intact
        Gauss points do (None where the scene has none); plan: the last domain's FramePlan where
        every rank's own blocks are those of dom (a rebuild that moved none), else a new one."""
        self.writer, self.dom, self.check = writer, dom, check
        self.plan = plan.bound_to(dom) if plan is not None else FramePlan(comm, dom, model)
        (self.frame_every, self.frame_interval), self.energy_every = schedule, energy_every
        self.energies = energies
        self.contacts, self.fracture = contacts, fracture

    def describe(self):
        parts = [f"frames every {self.frame_every} steps" if self.frame_every else
                 f"frames every {self.frame_interval:g} s"]
        if self.energies:
            parts.append(f"energies every {self.energy_every} steps")
        return "output: " + ", ".join(parts) + f" -> {self.writer.path.name}"

    def frame(self, step, time):
        """Collective: every rank writes its output range (FramePlan) and its own contacts."""
        d, plan = self.dom, self.plan
        q, v = plan.kinematics(d.q), plan.kinematics(d.v)
        tr = plan.bond_rows(d.traction)
        intact = damage = None
        if self.fracture is not None:
            intact = plan.bond_rows(self.fracture.intact.astype(float)).astype(np.int8)
            damage = plan.bond_rows(self.fracture.bond_damage)
        contacts = sorted_contacts(self.contacts.snapshot()) if self.contacts is not None else None
        self.writer.write_frame(step, time, q, v, tr, intact, contacts, rank=plan.owners(), damage=damage)

    def __call__(self, ctx):
        if self.energies and ctx.step % self.energy_every == 0 and self.writer.is_master:
            self.writer.write_energy(ctx.time, self.check.values, self.check.reactions)
        if self.due(ctx.step, ctx.time, ctx.time + ctx.dt):
            self.frame(ctx.step + 1, ctx.time + ctx.dt)

    def due(self, step, t0, t1):
        """Whether the frame after step `step` (from t0 to t1) is on the schedule: every N steps,
        or where t passes a multiple of T (the frame k of an interval lies at t in [kT, kT + dt))."""
        if self.frame_every:
            return (step + 1) % self.frame_every == 0
        return passes_multiple(t0, t1, self.frame_interval)
