"""Choosing the time step: the automatic dt, or a user's dt checked against the stability bound."""

import math

import numpy as np
from mpi4py import MPI

from ..errors import CaseError
from ..physics.timestep import critical_dt, impact_penetration, omega_max_bound, speed_bound


def choose_dt(case, model, dom, comm, dt_override=None, unsafe=False):
    """(dt, bound, source): the automatic dt is safety * bound, the stiffness bound from the bonds
    or the contacts, or less where the a priori speed bound would move a vertex more than a
    quarter of the contact margin per step (source "velocity"); a user dt above the stiffness
    bound is refused."""
    own = dom.gid[:dom.n_own]
    local = np.array(omega_max_bound(model, own, parts=True))
    if comm.size > 1:
        glob = np.empty(3)
        comm.Allreduce(local, glob, op=MPI.MAX)
        local = glob
    w, w_bonds, w_contacts = local
    src = case["source"]
    alpha = case["damping"]["mass"]
    if not (math.isfinite(w) and w >= 0.0):
        raise CaseError(src, "time.dt", f"the stability bound is not a number (omega_max = {w:g}): a stiffness, "
                        "mass, penalty or damping of the case is out of range")
    if w > 0 and alpha / (2.0 * w) > 1e8:  # overdamped beyond any use: the bound would underflow
        raise CaseError(src, "damping.mass", f"alpha = {alpha:g} 1/s is {alpha / (2.0 * w):.3g} times critical "
                        "damping of the stiffest mode: lower it (a static solution needs about the lowest "
                        "frequency, not this)")
    xi_c = float(model.contacts.xi.max()) if model.contacts is not None else 0.0
    bound = critical_dt(w, alpha, case["damping"]["local"], xi_c)
    source = "contacts" if w_contacts > w_bonds else "bonds"
    dt = dt_override if dt_override is not None else case["time"]["dt"]
    if dt == "auto":
        if not math.isfinite(bound):
            raise CaseError(src, "time.dt", "nothing in the scene bounds the time step (no bonds, no contacts): "
                            "give dt in seconds")
        dt = case["time"]["safety"] * bound
        if model.contacts is not None:
            frac, blk, v, delta = impact_penetration(model)
            limit = case["checks"]["penetration"]
            if frac > limit:
                raise CaseError(src, "initial_velocity", (
                    f"block {blk} reaches {v:.4g} m/s (its initial speed and fall): even its stiffest contact "
                    f"would let it overlap what it hits by about {delta:.3g} m, {frac:.2g} of its size, beyond "
                    f"[checks] penetration = {limit:g}; make the contact {(frac / limit) ** 2:.3g} times stiffer "
                    "([contact] kn or penalty, or the blocks' E), or lower the speed"))
            vmax = speed_bound(model)
            margin = model.contact_margin
            if vmax > 0 and 0.25 * margin / vmax < dt:
                dt, source = 0.25 * margin / vmax, "velocity"
        return dt, bound, source
    if dt > bound and not unsafe:
        why = (f"contact stiffness ([contact] kn/ks or the blocks' E) alone limits it to "
               f"{critical_dt(w_contacts):.6g} s" if w_contacts >= w_bonds and w_contacts > 0
               else f"the bonds alone limit it to {critical_dt(w_bonds):.6g} s")
        raise CaseError(src, "time.dt", f"dt = {dt:.6g} s exceeds the stability bound {bound:.6g} s "
                        f"(2/omega_max, omega_max <= {w:.6g} rad/s; {why}); use dt <= {bound:.6g} "
                        "or \"auto\", or soften the contacts")
    return float(dt), bound, "user"
