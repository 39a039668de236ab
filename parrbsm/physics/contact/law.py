"""The contact law (YADE's Law2): linear springs with Coulomb friction and a shear history.

This is the one place the force of a vertex contact is computed from its geometry; replace
`coulomb_law` (and `max_stiffness`, which the time-step bound asks) to change the law.

For a vertex contact of normal and shear stiffness K_n = k_n t L_c, K_s = k_s t L_c:
    F_n = K_n delta_n - c K_n v_n >= 0           (no tension; c = 2 xi sqrt(m_eff / K_pair), the
                                                  pair's dashpots sharing 2 xi sqrt(m_eff K_pair))
    F_s = K_s delta_s,  |F_s| <= tan(phi) F_n + c_0 t L_c       (Coulomb, with cohesion c_0)
When the cap is reached the contact slips: its anchor moves so that K_s delta_s equals the cap,
and the friction work |F_s| x slip is dissipated. A contact that does not overlap carries no
normal force (the dashpot cannot pull either).
"""

import numpy as np
from numba import njit


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def coulomb_law(dn, ds, vn, Kn, Ks, c, tan_phi, cohesion, dt):
    """Forces of one vertex contact: dn, ds its gap (penetration > 0), vn the relative normal
    velocity (separating > 0), Kn, Ks its springs, c the dashpot's time constant, cohesion the
    force c_0 t L_c. Returns (F_n, F_s, elastic delta_s after slip, slip of the anchor, friction
    work, viscous work) for this step."""
    fel = Kn * dn if dn > 0.0 else 0.0
    fn = fel - c * Kn * vn
    if dn <= 0.0 or fn < 0.0:
        fn = max(fn, 0.0) if dn > 0.0 else 0.0
    fs = Ks * ds
    cap = tan_phi * fn + cohesion
    slip = 0.0
    friction = 0.0
    if abs(fs) > cap:
        fs_new = cap if fs > 0.0 else -cap
        ds_new = fs_new / Ks if Ks > 0.0 else 0.0
        friction = abs(fs_new * (ds - ds_new))  # friction work over the slip
        slip = ds - ds_new
        fs, ds = fs_new, ds_new
    viscous = (fn - fel) * vn * dt  # the dashpot's work -c_n v_n^2 dt < 0
    return fn, fs, ds, slip, friction, viscous


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def stored_energy(dn, ds, Kn, Ks):
    """Elastic energy of the two springs: K_n delta_n^2 / 2 (overlapping only) + K_s delta_s^2 / 2."""
    return (0.5 * Kn * dn * dn if dn > 0.0 else 0.0), 0.5 * Ks * ds * ds


def max_stiffness(kn, ks):
    """The stiffest the law's springs act on a vertex, per unit area (Pa/m): the largest
    eigenvalue of k_n n n^T + k_s t t^T, n and t orthogonal (the time-step bound and the impact
    check use it)."""
    return np.maximum(kn, ks)
