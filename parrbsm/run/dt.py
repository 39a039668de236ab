"""The run's time step: automatic (safety x the stability bound of the bonds and of the contacts,
with their dashpots) or the user's (checked against the same bound).

The contacts' bound comes, at every step, from the contacts that acted at the last one, each at
its own stiffness, normal and arm, and, for a candidate pair that did not touch, from every
contact it can form before the next rebuild (physics/contact/bound.py). The set-up's first dt
counts every candidate pair that way (contact_bounds).

What it covers: a rebuild comes before any force is computed with a vertex moved more than
margin/2 since the last broad phase (rebuild.Watch.due), so the vertices that can touch another
block before the next rebuild are those within `margin` of it at the rebuild; a pair that is not
touching is counted with all of them, each at the stiffest it can be (physics/timestep.py). What
it does not: a pair that already touches and touches at one more vertex (a block rocking onto its
other corner) adds that contact to the bound one step late; dt is lowered at once, at the next
step. Bonds only retire, and a retired bond asks for a rebuild before its pair's contacts act.
"""

import math
from functools import cached_property

import numpy as np
from mpi4py import MPI

from ..errors import CaseError, InstabilityError
from ..physics.timestep import critical_dt, impact_penetration, omega_max_bound, scene_extremes, speed_bound

# An automatic dt changes only when it must: each change moves leapfrog's discrete energy by
# (dt^n - dt^{n-1}) / 4 F . (v^{n-1/2} - v^{n+1/2}) (booked, physics/integrate.py), which in a
# stressed body is not negligible (the beam_impact test scene, tests/data, broke 6 bonds outside its zones when dt followed
# every 2% fall of the bound during the impact, none at either dt held constant).
LOWER_AT = 1.05  # lowered when dt exceeds the target by 5% (at safety 0.9: 0.95 of the bound)
RAISE_AT = 1.2   # raised when the target allows 20% more
RISE_EVERY = 50  # and only at steps that are multiples of this, or right after the set-up or a rebuild: a
                 # contact that flickers between touching and not would otherwise move dt every few steps
RISE_MAX = 2.0   # by at most this factor at once: the vertices about to touch are those within
                 # 4 RISE_MAX times the last step's largest move (physics/contact/stage.py)


def ringing_dt(omega, steps):
    """An undamped penalty contact rings at its own frequency for ever, and leapfrog stretches a
    ringing's amplitude by 1 / sqrt(1 - (omega dt / 2)^2): near the stability bound a block that
    rests on its contacts lifts off and strikes again (a block on a slope slid 18% too far at
    0.9 of the bound). So where no dashpot damps the contacts, the automatic dt also gives the
    stiffest contact mode `steps` steps per period: dt = 2 pi / (steps omega) ([time]
    contact_steps, default 10: omega dt = 0.63, the amplitude stretched 5%)."""
    return 2.0 * math.pi / (steps * omega) if omega > 0 else math.inf


class TimeStep:
    """dt now, its bound and what sets it ("bonds", "contacts", "velocity", "user",
    "checkpoint"); `first` on the set-up's pairs, `after_step` at every step from the contacts
    that acted."""

    def __init__(self, case, model, dom, comm, dt_override=None, unsafe=False, resuming=False):
        """resuming: a restart, whose first run passed the set-up checks (its checkpoint says
        whether dt is automatic, see resume)."""
        self.case, self.model, self.unsafe = case, model, unsafe
        self.comm = comm
        # the set-up model's own rows (a region's: its share of the ids; with contacts dom's rows are the store's)
        own = model.share_rows(comm.rank) if model.gid is not None else dom.rows[:dom.n_own]
        wb = omega_max_bound(model, own)
        self.w_bonds = comm.allreduce(wb, op=MPI.MAX) if comm.size > 1 else wb
        self.alpha = case["damping"]["mass"]
        self.alpha_local = case["damping"]["local"]
        self.xi = float(model.contacts.xi.max()) if model.contacts is not None else 0.0  # 0: undamped contacts
        dt = dt_override if dt_override is not None else case["time"]["dt"]
        self.auto = dt == "auto"
        self.user = None if self.auto else float(dt)
        self.cap = math.inf  # the a priori speed bound's limit: no vertex moves margin/4 per step
        if self.auto and not resuming:
            if model.contacts is not None:
                self._check_impact()
            self._speed_cap()
        self.dt = self.bound = None
        self.source = None
        self.changes = 0
        self.low = self.high = None  # smallest and largest dt of the run

    @cached_property
    def _scene(self):
        """Collective, once: scene_extremes of the whole scene, where the model is a region's
        (None: it is the whole)."""
        model, comm = self.model, self.comm
        if model.gid is None or comm.size == 1:
            return None
        loc = scene_extremes(model)
        return {"materials": np.unique(np.concatenate(comm.allgather(loc["materials"]))),
                "E": comm.allreduce(loc["E"], op=MPI.MAX), "nu": comm.allreduce(loc["nu"], op=MPI.MAX),
                "h": comm.allreduce(loc["h"], op=MPI.MIN), "lowest": comm.allreduce(loc["lowest"], op=MPI.MAX)}

    def _speed_cap(self):
        if self.model.contacts is not None:
            vmax = speed_bound(self.model, self._scene)
            if self.model.gid is not None and self.comm.size > 1:
                vmax = self.comm.allreduce(vmax, op=MPI.MAX)
            if vmax > 0:
                self.cap = 0.25 * self.model.contact_margin / vmax

    def _bound(self, contacts):
        """contacts: (omega_c^2, lambda_C) of the pairs (physics/timestep.contact_bounds)."""
        src = self.case["source"]
        w_contacts2, damping = contacts
        w2 = self.w_bonds ** 2 + w_contacts2
        w = math.sqrt(w2) if w2 >= 0 else math.nan
        if not (math.isfinite(w) and w >= 0.0):
            raise CaseError(src, "time.dt", f"the stability bound is not a number (omega_max = {w:g}): a stiffness, "
                            "mass, penalty or damping of the case is out of range")
        if w > 0 and self.alpha / (2.0 * w) > 1e8:  # overdamped beyond any use: the bound would underflow
            raise CaseError(src, "damping.mass", f"alpha = {self.alpha:g} 1/s is {self.alpha / (2.0 * w):.3g} "
                            "times critical damping of the stiffest mode: lower it (a static solution needs about "
                            "the lowest frequency, not this)")
        bound = critical_dt(w, self.alpha, self.alpha_local, damping)
        return bound, ("contacts" if w_contacts2 > self.w_bonds ** 2 else "bonds")

    def _check_impact(self):
        model = self.model
        frac, blk, v, delta = impact_penetration(model, self._scene)
        if model.gid is not None and self.comm.size > 1:  # the worst over the ranks, the lowest id of equals
            blk = int(model.gid[blk]) if blk >= 0 else model.n_global
            frac, blk, v, delta = min(self.comm.allgather((-frac, blk, v, delta)))
            frac = -frac
        limit = self.case["checks"]["penetration"]
        if frac > limit:
            raise CaseError(self.case["source"], "initial_velocity", (
                f"block {blk} reaches {v:.4g} m/s (its initial speed and fall): even its stiffest contact "
                f"would let it overlap what it hits by about {delta:.3g} m, {frac:.2g} of its size, beyond "
                f"[checks] penetration = {limit:g}; make the contact {(frac / limit) ** 2:.3g} times stiffer "
                "([contact] kn or penalty, or the blocks' E), or lower the speed"))

    def _auto(self, bound, source, contacts):
        """The automatic target: safety x bound, the ringing limit, the speed cap (which alone
        bounds loose blocks not yet near each other: an infinite bound)."""
        dt = self.case["time"]["safety"] * bound
        w_contacts2 = contacts[0]
        if self.xi == 0.0 and w_contacts2 > 0.0:  # the contacts' modes ring, not the bonds'
            ring = ringing_dt(math.sqrt(w_contacts2), self.case["time"]["contact_steps"])
            if ring < dt:
                dt, source = ring, "contacts (ringing)"
        return (self.cap, "velocity") if self.cap < dt else (dt, source)

    def first(self, contacts):
        """The first dt, from the bonds and the contacts the set-up's pairs can form; a user dt
        above the bound is refused (CaseError)."""
        bound, source = self._bound(contacts)
        self.bound = bound
        if self.auto:
            self.dt, self.source = self._auto(bound, source, contacts)
            if not math.isfinite(self.dt):
                raise CaseError(self.case["source"], "time.dt", "nothing in the scene bounds the time step (no bonds, "
                                "no contacts): give dt in seconds")
        else:
            if self.user > bound and not self.unsafe:
                raise CaseError(self.case["source"], "time.dt", self._too_large(self.user, bound, contacts))
            self.dt, self.source = self.user, "user"
        self.low = self.high = self.dt
        return self.dt

    def resume(self, scalars, contacts):
        """At a restart: the checkpoint's dt goes on, automatic or the user's (and --unsafe-dt)
        as it was, with the run's dt range so far; the bound is that of its pairs."""
        self.bound, _ = self._bound(contacts)
        dt = float(scalars["dt"])
        self.auto = bool(scalars["dt_auto"])
        self.unsafe = bool(scalars["dt_unsafe"])
        self.user = None if self.auto else dt
        self.cap = math.inf
        if self.auto:
            self._speed_cap()
        self.dt, self.source = dt, "checkpoint"
        self.low, self.high = float(scalars["dt_min"]), float(scalars["dt_max"])
        self.changes = int(scalars["dt_changes"])
        return dt

    def describe(self):
        """One line for the printed pipeline: dt, its bound and what sets it."""
        how = ("automatic, recomputed at every contact rebuild" if self.model.contacts is not None else "automatic") \
            if self.auto else "the user's, constant"
        return f"time step: {how}; dt = {self.dt:.4g} s ({self.source}), stability bound {self.bound:.4g} s"

    def state(self):
        """What a checkpoint carries of the time step (resume reads it back)."""
        return {"dt_auto": int(self.auto), "dt_unsafe": int(self.unsafe), "dt_min": self.low, "dt_max": self.high,
                "dt_changes": self.changes}

    def after_step(self, contacts, step, time, may_rise):
        """dt for step `step`, from the bound of the contacts that acted at the last one (and what
        the pairs not touching can form, physics/contact/bound.py): lowered at once when dt is
        above LOWER_AT times the target; raised, where may_rise (the first step after the set-up
        and after each rebuild) or every RISE_EVERY-th step, when the target allows RAISE_AT times
        more. A user dt the
        contacts no longer allow stops the run (unless --unsafe-dt)."""
        try:
            bound, source = self._bound(contacts)
        except CaseError as exc:  # a stiffness the contacts now meet is out of range: the run stops
            raise InstabilityError(f"at step {step} (t = {time:.6g} s) {exc.message}", step=step) from None
        self.bound = bound
        if not self.auto:
            if self.user > bound and not self.unsafe:
                raise InstabilityError(f"at step {step} (t = {time:.6g} s) "
                                       f"{self._too_large(self.user, bound, contacts, running=True)}",
                                       step=step)
            return self.dt
        want, why = self._auto(bound, source, contacts)
        if not math.isfinite(want):  # nothing bounds dt any more (the pairs left, no speed bound): keep it
            return self.dt
        may_rise = may_rise or step % RISE_EVERY == 0
        if may_rise and want > RAISE_AT * self.dt:
            want = min(want, RISE_MAX * self.dt)
        if self.dt > min(LOWER_AT * want, bound) or (may_rise and want > RAISE_AT * self.dt):
            self.dt, self.source = want, why
            self.changes += 1
            self.low, self.high = min(self.low, want), max(self.high, want)
        return self.dt

    def _too_large(self, dt, bound, contacts, running=False):
        w_contacts2 = contacts[0]
        wc = math.sqrt(w_contacts2)
        why = (f"contact stiffness ([contact] kn/ks or the blocks' E) alone limits it to {critical_dt(wc):.6g} s"
               if wc >= self.w_bonds
               else f"the bonds alone limit it to {critical_dt(self.w_bonds):.6g} s")
        undamped = critical_dt(math.sqrt(self.w_bonds ** 2 + w_contacts2))
        if bound < 0.999 * undamped:
            why += f"; damping ([contact] restitution, [damping]) lowers {undamped:.6g} s to the bound"
        if running:  # the contacts of a state the large steps led to: deeper than a smaller dt lets them go
            return (f"dt = {dt:.6g} s exceeds the stability bound of the contacts acting now, {bound:.6g} s ({why}); "
                    "a fixed dt must stay below the bound of every contact state the run reaches, and contacts "
                    "that large steps let overlap deeply lower it: use dt = \"auto\", which follows the bound as "
                    "contacts come and go, or a smaller fixed dt, or soften the contacts ([contact] kn/ks, penalty "
                    "or the blocks' E)")
        return (f"dt = {dt:.6g} s exceeds the stability bound {bound:.6g} s ({why}); use dt <= {bound:.6g} "
                "or \"auto\", or soften the contacts ([contact] kn/ks, penalty or the blocks' E)")
