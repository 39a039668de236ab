"""Checks stage: the energy balance and blow-up detection, every step, collectively.

Balance (leapfrog, exact for a linear system with constant loads):
    E_k^n + E_s^n - (E_k^0 + E_s^0) - (W_ext^n + W_damp^n + W_bc^n + W_contact^n + W_fracture^n + W_step^n) = error^n
(W_contact: friction, dashpots and the booked jumps of the contacts' springs, contact/stage.py;
W_fracture: the energy of the broken springs and the friction on broken Gauss points; W_step:
what the changes of an automatic dt moved, physics/integrate.py).
The run is stopped as unstable (exit 3) when any state is non-finite, when |error| exceeds
`energy_tolerance` of the largest energy seen, or when 1/2 v^{n-1/2} M v^{n-1/2} + E_s exceeds
`growth_factor` times the energy put in (E^0 + work of loads and supports): a diverging leapfrog
mode keeps the modified energy balanced but not the plain one.
"""

import math

import numpy as np
from mpi4py import MPI

from ..errors import InstabilityError
from ..physics.stage import Stage, State


class StabilityCheck(Stage):
    name = "checks"

    def __init__(self, comm, dom, tolerance, growth, floor=0.0, stop_requested=None, reporters=(),
                 good=None, snapshot_every=20, supports=0):
        """floor: an energy below which balance errors are round-off, not instability (a
        billionth of the scene's characteristic energy, see characteristic_energy);
        stop_requested: a callable, true once a stop signal arrived on this rank; reporters: the
        stages that can name their most loaded interfaces (bonds, contacts); good: the last good
        state so far, (step, time, q, v) of own blocks; supports: the number of support groups,
        whose reactions ride on the same reduction (`reactions`, (supports, 3), every step)."""
        self.floor = floor
        self.comm = comm
        self.dom = dom
        self.tolerance = tolerance
        self.growth = growth
        self.snapshot_every = snapshot_every
        # the nine energy terms, 1 where a stop signal arrived, then the support groups' reactions
        self.local = np.zeros(10 + 3 * supports)
        self.total = np.zeros(10 + 3 * supports)
        self.supports = supports
        self.reactions = np.zeros((supports, 3))
        self.stop_requested = stop_requested or (lambda: False)
        self.e0 = None
        self.scale = 0.0
        self.supplied = 0.0
        self.max_error = 0.0      # largest running ratio |error^n| / largest energy so far (the stop test)
        self.max_abs_error = 0.0  # largest |error^n|
        self.values = None
        self.good = good  # (step, time, q, v) of the last checked state
        self.reporters = list(reporters)

    def pack(self):  # the running figures of the balance: the same on every rank
        return State(values={"balance": (np.array([np.nan if self.e0 is None else self.e0, self.scale,
                                                   self.supplied, self.max_error, self.max_abs_error]), "same")})

    def unpack(self, state):
        e0, self.scale, self.supplied, self.max_error, self.max_abs_error = (float(x) for x in
                                                                            state.values["balance"])
        self.e0 = None if math.isnan(e0) else e0

    @property
    def balance_error(self):
        """THE energy balance error of a run (summary line, output attribute, Results):
        max_n |error^n| / max_n (largest energy term at n), over the run so far."""
        s = max(self.scale, self.floor)
        return self.max_abs_error / s if s > 0 else 0.0

    def describe(self):
        return (f"checks: energy balance (tolerance {self.tolerance:g}), growth x{self.growth:g}, "
                "non-finite state")

    def __call__(self, ctx):
        loc = self.local
        loc[0], loc[1], loc[2] = ctx.ledger[0], ctx.ledger[1], ctx.ledger[2]
        loc[3:9] = ctx.work
        loc[9] = 1.0 if self.stop_requested() else 0.0
        if self.supports:
            loc[10:] = ctx.reactions.ravel()
        if self.comm.size > 1:
            self.comm.Allreduce(loc, self.total, op=MPI.SUM)
            tot = self.total
        else:
            tot = loc
        if self.supports:
            self.reactions[:] = tot[10:].reshape(self.supports, 3)
        ek, es, ekp, wext, wd, wbc, wc, wf, wdt = tot[:9]
        if tot[9] > 0.0:
            ctx.stop = True
        if self.e0 is None:
            self.e0 = ek + es
        err = ek + es - self.e0 - (wext + wd + wbc + wc + wf + wdt)
        self.values = (ek, es, wext, wd, wbc, wc, wf, wdt, err)
        self.scale = max(self.scale, abs(ek + es), abs(wext), abs(wd), abs(wbc), abs(wc), abs(wf), abs(wdt),
                         abs(self.e0))
        self.supplied = max(self.supplied, abs(self.e0) + abs(wext) + abs(wbc))
        rel = abs(err) / max(self.scale, self.floor) if max(self.scale, self.floor) > 0 else 0.0
        if not math.isfinite(err) or not math.isfinite(ekp):
            return self._fail(ctx, "the state became non-finite (NaN or Inf)")
        if rel > self.tolerance:
            return self._fail(ctx, f"energy balance error {rel:.3g} of the largest energy exceeds the "
                                   f"tolerance {self.tolerance:g}")
        if ekp + es > self.growth * max(self.supplied, self.floor) + 1e-300:  # round-off is not put in
            put = (f"put in ({self.supplied:.4g} J)" if self.supplied >= self.floor else
                   f"put in or the round-off floor of a scene nothing loads ({self.floor:.4g} J)")
            return self._fail(ctx, f"energy grew to {ekp + es:.4g} J, {self.growth:g} times more than was {put}")
        self.max_error = max(self.max_error, rel)
        self.max_abs_error = max(self.max_abs_error, abs(err))
        if ctx.step % self.snapshot_every == 0:
            d = self.dom
            # q, v now hold step n+1; they passed the checks on this step's energies
            self.good = (ctx.step + 1, ctx.time + ctx.dt, d.q[:, :d.n_own].copy(), d.v[:, :d.n_own].copy())

    def _fail(self, ctx, why):
        d = self.dom
        v = d.v[:, :d.n_own]
        e = 0.5 * (d.mass * v[:3] * v[:3]).sum(axis=0)  # the rigid part (linear elements: strain rates left out)
        e[~np.isfinite(e)] = np.inf
        top = np.argsort(-e)[:3]
        cand = [(float(e[i]), int(d.gid[i])) for i in top]
        everyone = self.comm.allgather(cand) if self.comm.size > 1 else [cand]
        flat = sorted((c for part in everyone for c in part), key=lambda c: -c[0])[:3]
        gids = [g for _, g in flat]
        mine = [x for r in self.reporters for x in r.strongest(gids)]
        # the run ends here: a pickled gather of a few labels costs nothing in the time loop
        found = [x for part in (self.comm.allgather(mine) if self.comm.size > 1 else [mine]) for x in part]
        loaded = [lab for _, lab in sorted(found, key=lambda x: -x[0])[:3]]
        at = f"; most loaded interface(s) there: {', '.join(loaded)}" if loaded else ""
        ctx.failure = (f"instability at step {ctx.step} (t = {ctx.time:.6g} s): {why}; it starts at "
                       f"block(s) {', '.join(str(g) for g in gids)} (largest kinetic energy){at}", gids)


def _own_rows(model, comm):
    """The rows of the blocks this rank sums for the scene: all of a whole model's, and of a
    region's model (which holds partners and ghosts too) those of its own id range."""
    if model.gid is None:
        return slice(None)
    b = model.scene["block_bounds"]
    return (model.gid >= b[comm.rank]) & (model.gid < b[comm.rank + 1])


def characteristic_energy(model, comm=None):
    """Energy scale of a scene known before it runs: initial kinetic energy, plus gravity and
    loads acting over the scene's size, plus prescribed motion (a billionth of it is the
    round-off floor of the balance check). A region's model (model/region.py) sums its own
    blocks and the ranks' sums are added (equal to the whole scene's to round-off)."""
    own = _own_rows(model, comm)
    m = model.mass[:, own]
    sums = np.array([0.5 * float((m * model.velocity0[:, own] ** 2).sum()), float(m[0].sum()),
                     float(np.abs(model.loads.force).sum()) if model.loads.count else 0.0,
                     float((m * model.prescribed_velocity[:, own] ** 2).sum())])
    v = model.vertices
    lo, hi = (v.min(axis=0), v.max(axis=0)) if len(v) else (np.zeros(2), np.zeros(2))
    if model.gid is not None:
        from mpi4py import MPI
        sums = comm.allreduce(sums)
        lo, hi = np.ascontiguousarray(lo, dtype=float), np.ascontiguousarray(hi, dtype=float)
        comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
    span = float((hi - lo).max())
    g = float(np.linalg.norm(model.gravity)) if model.gravity is not None else 0.0
    return sums[0] + sums[1] * g * span + sums[2] * span + sums[3]


# a strain no load is meant to give: the round-off floor of a scene that nothing loads
ROUND_OFF_STRAIN = 1e-8


def round_off_energy(model, comm=None):
    """The elastic energy of the whole scene at ROUND_OFF_STRAIN, 1/2 E eps^2 V (the stiffest
    material's E, the blocks' volume A t): the balance check's floor where nothing loads the
    scene (characteristic_energy = 0). There the springs hold only round-off (a Voronoi plate at
    rest: tractions of 5e-8 Pa, energies of 1e-22 J), whose ratio to the largest energy is
    meaningless; any instability outgrows this floor within a few steps."""
    own = _own_rows(model, comm)
    vol = float(model.area[own].sum()) * model.case["model"]["thickness"]
    stiff = float(model.E.max()) if model.nblocks else 0.0
    if model.gid is not None:
        from mpi4py import MPI
        vol, stiff = comm.allreduce(vol), comm.allreduce(stiff, op=MPI.MAX)
    return 0.5 * stiff * ROUND_OFF_STRAIN ** 2 * vol


def too_fast(step, margin, ctx):
    return InstabilityError(f"a block moves {step:.3g} m in one step at t = {ctx.time:.6g} s, more than "
                            f"half the contact margin {margin:.3g} m: dt is too large for the "
                            "velocity (lower dt or raise [contact] margin)", step=ctx.step)


def too_deep(depth, pair, limit, ctx):
    where = f"blocks {pair[0]} and {pair[1]}" if pair else "a contact"
    return InstabilityError(
        f"instability at step {ctx.step} (t = {ctx.time:.6g} s): a contact between {where} penetrates "
        f"{depth:.3g} of the smaller block's size, beyond the limit {limit:g} ([checks] penetration): the "
        "contact is too soft for this impact or load (raise [contact] kn or penalty, or the blocks' E)",
        step=ctx.step, blocks=pair or ())


MISSED = 0.2  # an overlap no contact resists may reach this fraction of [checks] penetration


def missed_overlap(depth, pair, limit, ctx):
    where = f"blocks {pair[0]} and {pair[1]}" if pair else "two blocks"
    return InstabilityError(
        f"instability at step {ctx.step} (t = {ctx.time:.6g} s): {where} overlap by {depth:.3g} of the smaller "
        f"block's size more than their contacts resist (limit {limit:g}, a fifth of [checks] penetration): the "
        "contact detection missed them (the polygons' overlap is checked from their vertices)",
        step=ctx.step, blocks=pair or ())
