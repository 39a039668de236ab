"""The summary of a run: what the command line prints at the end, and what tests read."""

import math
from dataclasses import dataclass


@dataclass
class RunSummary:
    name: str
    steps: int
    dt: float
    dt_bound: float
    wall: float
    blocks: int
    bonds: int
    ranks: int
    balance_error: float
    output: object
    status: str
    energies: tuple = ()
    pipeline: object = None
    migrations: int = 0
    rebalances: int = 0
    decomposition_time: float = 0.0
    dt_source: str = ""          # what set dt: "bonds", "contacts", "velocity", "user" or "checkpoint"
    max_penetration: float = 0.0  # deepest contact overlap / the smaller block's size, over the run
    setup_time: float = 0.0
    timing: list = None           # lines of the per-phase breakdown (--timing), rank 0
    phases: dict = None           # this rank's seconds per phase (--timing)
    rebuilds: int = 0             # contact rebuilds (broad phases)
    rebuild_bytes: float = 0.0    # bytes this rank received from the others in the rebuilds
    free_edges: int = 0           # block edges no bond carries (the scene's free surface and joints)
    max_unresisted: float = 0.0   # largest polygon overlap no contact resisted / the smaller block's size
    contacts: bool = False        # whether the scene has the contact stage
    dt_range: tuple = None        # smallest and largest dt of the run (dt from the contacts changes at rebuilds)
    dt_changes: int = 0

    @property
    def block_steps_per_s(self):
        return self.blocks * self.steps / self.wall if self.wall > 0 else float("nan")

    def line(self):
        out = f" -> {self.output}" if self.output else ""
        moved = f", {self.migrations} block migrations" if self.migrations else ""
        if self.contacts:  # both as fractions of the smaller block's size, over the run
            moved += (f", deepest contact {self.max_penetration:.3g}, unresisted overlap "
                      f"{self.max_unresisted:.2g}")
        # the last step's bound; none where no bond or contact acts then (a block in flight)
        bound = f"bound {self.dt_bound:.4g} s" if math.isfinite(self.dt_bound) else "no bond or contact bounds it at the end"
        if self.dt_changes:
            lo, hi = self.dt_range
            dt = f"dt = {lo:.4g}..{hi:.4g} s ({self.dt_changes} changes, last {self.dt:.4g} s, {bound})"
        else:
            dt = f"dt = {self.dt:.4g} s ({bound})"
        return (f"parrbsm {self.name}: {self.status}, {self.steps} steps, {dt}, wall {self.wall:.2f} s, "
                f"{self.block_steps_per_s:.3g} block-steps/s, {self.blocks} blocks, {self.bonds} bonds, "
                f"{self.free_edges} free edges, "
                f"{self.ranks} rank{'s' if self.ranks > 1 else ''}, energy balance error "
                f"{self.balance_error:.2e}{moved}{out}")
