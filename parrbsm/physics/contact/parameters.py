"""Contact parameters (YADE's Ip2): the springs, friction, cohesion and damping of a pair.

Per material pair a [contact] or [[contact_pair]] gives either a joint's own stiffness k_n, k_s
(Pa/m: traction per unit overlap) or "blocks": Kawai's constants from the two blocks' E, nu and
h = h_a + h_b, h = half the square root of a block's area (physics/springs.py); a penalty factor
scales both. Restitution e sets the damping ratio xi of the pair's normal dashpots, calibrated for
a contact that cannot pull (restitution_of, damping_ratio).
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..springs import interface_springs


@njit(cache=True)
def pair_springs(pa, pb, mat, E, nu, hsize, mcon, joint, kn_t, ks_t, pen, plane_strain):
    """Spring constants per unit area (Pa/m) and effective mass of each candidate pair: the joint's
    k_n, k_s, or Kawai's constants from the two blocks' E, nu and h = h_a + h_b (h = half the
    square root of the block's area), times the penalty factor; a fixed block has infinite mass."""
    n = pa.size
    kn_out, ks_out, meff = np.empty(n), np.empty(n), np.empty(n)
    for p in range(n):
        a, b = pa[p], pb[p]
        ma, mb = mat[a], mat[b]
        if joint[ma, mb]:
            kn = kn_t[ma, mb]
            ks = ks_t[ma, mb]
        else:
            kn, ks = interface_springs(E[a], nu[a], hsize[a], E[b], nu[b], hsize[b], plane_strain)
        kn_out[p] = kn * pen[ma, mb]
        ks_out[p] = ks * pen[ma, mb]
        meff[p] = 1.0 / (1.0 / mcon[a] + 1.0 / mcon[b])
    return kn_out, ks_out, meff


@dataclass
class ContactTable:
    """Contact properties per material pair (nmat x nmat arrays)."""
    joint: np.ndarray        # bool: stiffness given (kn, ks) rather than from the blocks
    kn: np.ndarray           # Pa/m
    ks: np.ndarray
    penalty: np.ndarray
    tan_phi: np.ndarray
    cohesion: np.ndarray     # Pa
    xi: np.ndarray           # normal damping ratio from the restitution coefficient
    margin: object


def restitution_of(xi):
    """Restitution of a linear spring-dashpot contact that cannot pull (it ends when the force
    k x + c x' reaches zero, before the overlap closes): with omega_d = sqrt(1 - xi^2) and the end
    time t* = (pi - atan2(2 xi omega_d, 1 - 2 xi^2)) / omega_d (unit omega_0),
        e = -x'(t*) = -exp(-xi t*) (cos(omega_d t*) - xi / omega_d sin(omega_d t*))."""
    if xi <= 0.0:
        return 1.0
    wd = np.sqrt(1.0 - xi * xi)
    ts = (np.pi - np.arctan2(2.0 * xi * wd, 1.0 - 2.0 * xi * xi)) / wd
    return float(-np.exp(-xi * ts) * (np.cos(wd * ts) - xi / wd * np.sin(wd * ts)))


def damping_ratio(e):
    """Damping ratio xi that gives restitution e for the no-tension contact (inverts
    restitution_of; the textbook -ln e / sqrt(pi^2 + ln^2 e) assumes the contact may pull)."""
    if e >= 1.0:
        return 0.0
    from scipy.optimize import brentq
    return brentq(lambda x: restitution_of(x) - e, 0.0, 0.999999, xtol=1e-14)


def contact_table(names, default, pairs, margin):
    """The ContactTable of materials `names` from the parsed [contact] properties (default) and
    the [[contact_pair]] entries (pairs, each naming its two materials)."""
    n = len(names)
    tab = {k: np.zeros((n, n)) for k in ("kn", "ks", "penalty", "tan_phi", "cohesion", "xi")}
    joint = np.zeros((n, n), dtype=bool)

    def fill(i, j, d):
        for a, b in ((i, j), (j, i)):
            joint[a, b] = d["stiffness"] == "joint"
            tab["kn"][a, b] = d["kn"] or 0.0
            tab["ks"][a, b] = d["ks"] if d["ks"] is not None else (d["kn"] or 0.0)
            tab["penalty"][a, b] = d["penalty"]
            tab["tan_phi"][a, b] = np.tan(np.radians(d["friction"]))
            tab["cohesion"][a, b] = d["cohesion"]
            tab["xi"][a, b] = damping_ratio(d["restitution"])  # xi < 1 reaches e down to 0

    for i in range(n):
        for j in range(n):
            fill(i, j, default)
    for cp in pairs:
        fill(names.index(cp["materials"][0]), names.index(cp["materials"][1]), cp)
    return ContactTable(joint=joint, margin=margin, **tab)
