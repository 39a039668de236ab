"""The bonds of a scene: one per edge two blocks share, with its Gauss points and springs.

On the shared edge s between blocks a and b the hybrid virtual-work term
    - delta int_{Gamma<s>} lambda . (u~(a) - u~(b)) dS,   lambda = k delta
is integrated with two Gauss points (s = +-L/(2 sqrt 3), weight L/2 each), exact for the linear
relative displacement along a straight edge, so the relative-rotation stiffness k_n L^3/12 is kept.
The springs are Kawai's (physics/springs.py) with h_a, h_b the distances of the two centroids to
the edge's line.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError
from ..physics.springs import interface_constants

GAUSS = 1.0 / (2.0 * np.sqrt(3.0))


@dataclass
class Bonds:
    """Structure-of-arrays description of the bonded interfaces (global numbering)."""
    a: np.ndarray        # (nb,) block a (lower id)
    b: np.ndarray        # (nb,) block b
    normal: np.ndarray   # (nb, 2) unit normal out of a, reference configuration
    length: np.ndarray   # (nb,)
    arm_a: np.ndarray    # (nb, 2, 2) Gauss point g relative to a's centroid, reference config
    arm_b: np.ndarray    # (nb, 2, 2)
    weight: np.ndarray   # (nb,) thickness * L / 2: force per unit traction at each Gauss point
    kn: np.ndarray       # (nb,) Pa/m
    ks: np.ndarray       # (nb,)

    @property
    def count(self):
        return len(self.a)


def build_bonds(a, b, p, q, centroid, E, nu, formulation, penalty, thickness, source=""):
    """Gauss points, arms and Kawai springs for each shared edge (E, nu per block)."""
    e = q - p
    length = np.hypot(e[:, 0], e[:, 1])
    t = e / length[:, None]
    n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    mid = 0.5 * (p + q)
    ha = np.abs(np.einsum("ij,ij->i", mid - centroid[a], n))
    hb = np.abs(np.einsum("ij,ij->i", mid - centroid[b], n))
    h = ha + hb
    if (h <= 1e-12 * length).any():
        k = int(np.flatnonzero(h <= 1e-12 * length)[0])
        raise CaseError(source, "geometry", f"blocks {a[k]} and {b[k]}: both centroids lie on their "
                        "shared edge (degenerate interface)")
    kn, ks = interface_constants(E[a], nu[a], ha, E[b], nu[b], hb, formulation, penalty)
    gp = mid[:, None, :] + np.array([-1.0, 1.0])[None, :, None] * (GAUSS * length)[:, None, None] * t[:, None, :]
    arm_a = gp - centroid[a][:, None, :]
    arm_b = gp - centroid[b][:, None, :]
    return Bonds(a=a.astype(np.int64), b=b.astype(np.int64), normal=n, length=length,
                 arm_a=arm_a, arm_b=arm_b, weight=thickness * 0.5 * length, kn=kn, ks=ks)


def build_linear_bonds(a, b, p, q, centroid, sites, kappa, thickness, source=""):
    """Bonds of linear elements (physics/element.py): the same Gauss points and arms, with the
    hybrid method's isotropic penalty k_n = k_s = 1 / (h_a / kappa_a + h_b / kappa_b), h_a the
    distance from a's site to the edge's line along the normal (the two halves in series)."""
    bonds = build_bonds(a, b, p, q, centroid, np.ones(len(centroid)), np.zeros(len(centroid)), "plane_stress",
                        1.0, thickness, source)
    mid = 0.5 * (p + q)
    n = bonds.normal
    ha = np.abs(np.einsum("ij,ij->i", mid - sites[a], n))
    hb = np.abs(np.einsum("ij,ij->i", mid - sites[b], n))
    if (ha + hb <= 1e-12 * bonds.length).any():
        k = int(np.flatnonzero(ha + hb <= 1e-12 * bonds.length)[0])
        raise CaseError(source, "geometry", f"blocks {a[k]} and {b[k]}: both sites lie on their shared edge "
                        "(degenerate interface)")
    with np.errstate(over="ignore"):
        k = 1.0 / (ha / kappa[a] + hb / kappa[b])
    bonds.kn, bonds.ks = k, k.copy()
    return bonds
