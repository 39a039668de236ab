"""Kawai's spring constants of the RBSM: the one place they are computed (bonds and contacts).

    plane strain: k_n = (1 - nu) E / ((1 + nu)(1 - 2 nu) h),  k_s = E / ((1 + nu) h)
    plane stress: k_n = E / ((1 - nu^2) h),                    k_s = E / ((1 + nu) h)

per unit area (Pa/m), h = h_a + h_b the distances from the two blocks' reference points to the
interface; between two materials E and nu are the averages weighted by h_a and h_b. A penalty
factor p scales both.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def kawai_springs(E, nu, h, plane_strain):
    """(k_n, k_s) of one interface of modulus E, Poisson ratio nu and height h = h_a + h_b."""
    if plane_strain:
        kn = (1.0 - nu) * E / ((1.0 + nu) * (1.0 - 2.0 * nu) * h)
    else:
        kn = E / ((1.0 - nu * nu) * h)
    ks = E / ((1.0 + nu) * h)
    return kn, ks


@njit(cache=True)
def interface_material(Ea, nua, ha, Eb, nub, hb):
    """(E, nu, h) of the interface between two blocks: moduli weighted by the heights h_a, h_b."""
    h = ha + hb
    return (Ea * ha + Eb * hb) / h, (nua * ha + nub * hb) / h, h


@njit(cache=True)
def interface_springs(Ea, nua, ha, Eb, nub, hb, plane_strain):
    """(k_n, k_s) of the interface between blocks a and b (Kawai, moduli weighted by h_a, h_b)."""
    E, nu, h = interface_material(Ea, nua, ha, Eb, nub, hb)
    return kawai_springs(E, nu, h, plane_strain)


@njit(cache=True)
def _kawai_arrays(E, nu, h, plane_strain, kn, ks):
    for i in range(h.size):
        kn[i], ks[i] = kawai_springs(E[i], nu[i], h[i], plane_strain)


@njit(cache=True)
def _interface_arrays(Ea, nua, ha, Eb, nub, hb, plane_strain, kn, ks):
    for i in range(ha.size):
        kn[i], ks[i] = interface_springs(Ea[i], nua[i], ha[i], Eb[i], nub[i], hb[i], plane_strain)


def interface_constants(Ea, nua, ha, Eb, nub, hb, formulation, penalty=1.0):
    """p k_n, p k_s of interfaces between blocks a and b, for arrays of their E, nu and heights."""
    args = [np.ascontiguousarray(x, dtype=float) for x in (Ea, nua, ha, Eb, nub, hb)]
    kn, ks = np.empty(args[2].size), np.empty(args[2].size)
    _interface_arrays(*args, formulation == "plane_strain", kn, ks)
    with np.errstate(over="ignore"):  # an absurd penalty overflows: the model refuses it by name
        return penalty * kn, penalty * ks


def kawai_constants(E, nu, h, formulation, penalty=1.0):
    """p k_n, p k_s for arrays (or scalars, broadcast) of E, nu, h; formulation "plane_strain" or
    "plane_stress"."""
    E, nu, h = (np.array(x, dtype=float).ravel() for x in np.broadcast_arrays(E, nu, h))
    kn, ks = np.empty(h.size), np.empty(h.size)
    _kawai_arrays(E, nu, h, formulation == "plane_strain", kn, ks)
    with np.errstate(over="ignore"):
        return penalty * kn, penalty * ks
