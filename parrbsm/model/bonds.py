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
    gid: np.ndarray = None  # a region's bonds (model/region.py): each row's global bond id; None: row = id

    @property
    def count(self):
        return len(self.a)


def interface_geometry(a, b, p, q, centroid, thickness):
    """Bonds (springs not yet set: kn = ks = 0) of the shared edges p-q between blocks a and b: the
    normal out of a, the length, the two Gauss points' arms from both centroids, the weights."""
    e = q - p
    length = np.hypot(e[:, 0], e[:, 1])
    t = e / length[:, None]
    n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    mid = 0.5 * (p + q)
    gp = mid[:, None, :] + np.array([-1.0, 1.0])[None, :, None] * (GAUSS * length)[:, None, None] * t[:, None, :]
    zero = np.zeros(len(a))
    return Bonds(a=a.astype(np.int64), b=b.astype(np.int64), normal=n, length=length,
                 arm_a=gp - centroid[a][:, None, :], arm_b=gp - centroid[b][:, None, :],
                 weight=thickness * 0.5 * length, kn=zero, ks=zero.copy())


def build_bonds(a, b, p, q, centroid, E, nu, formulation, penalty, thickness, source=""):
    """Gauss points, arms and Kawai springs for each shared edge (E, nu per block)."""
    bonds = interface_geometry(a, b, p, q, centroid, thickness)
    ha, hb = centroid_heights(bonds, p, q, centroid, source)
    bonds.kn, bonds.ks = interface_constants(E[a], nu[a], ha, E[b], nu[b], hb, formulation, penalty)
    return bonds


def centroid_heights(bonds, p, q, centroid, source=""):
    """Distances (h_a, h_b) of the two centroids to each bond's edge line; a bond whose centroids
    both lie on its edge is refused (a degenerate interface)."""
    mid, n, a, b = 0.5 * (p + q), bonds.normal, bonds.a, bonds.b
    ha = np.abs(np.einsum("ij,ij->i", mid - centroid[a], n))
    hb = np.abs(np.einsum("ij,ij->i", mid - centroid[b], n))
    if (ha + hb <= 1e-12 * bonds.length).any():
        k = int(np.flatnonzero(ha + hb <= 1e-12 * bonds.length)[0])
        raise CaseError(source, "geometry", f"blocks {a[k]} and {b[k]}: both centroids lie on their "
                        "shared edge (degenerate interface)")
    return ha, hb


def site_heights(normal, p, q, sites, a, b):
    """Signed heights (h_a, h_b) of the sites of a and b over their shared edge p-q, along the
    normal out of a: h_a = n . (mid - site_a), h_b = n . (site_b - mid)."""
    mid = 0.5 * (p + q)
    return np.einsum("ij,ij->i", mid - sites[a], normal), np.einsum("ij,ij->i", sites[b] - mid, normal)


def linear_sites(vertices, offsets, centroid, part, generators, a, b, p, q, kappa):
    """The points the interfaces' heights are measured from: the Voronoi generators of a
    tessellation, the circumcentres of triangles (whose offsets are normal to the shared edges
    too), the centroids of other polygons (first_sites). A pair whose sites would give it no
    positive height (sites_fall_back) takes its two blocks' centroids instead, all such pairs at
    once, and so on until none is left."""
    site = first_sites(vertices, offsets, centroid, part, generators)
    while True:
        bad = sites_fall_back(site, centroid, a, b, p, q, kappa)
        if not bad.any():
            return site
        site[a[bad]] = centroid[a[bad]]
        site[b[bad]] = centroid[b[bad]]


def first_sites(vertices, offsets, centroid, part, generators):
    """Each block's site before any pair falls back: its Voronoi generator (blocks of the
    generated part of a tessellation), its circumcentre (triangles), else its centroid."""
    site = centroid.copy()
    if generators is not None:
        site[part == 0] = generators
    else:
        counts = np.diff(offsets)
        tri = np.flatnonzero(counts == 3)
        if tri.size:
            A, B, C = (vertices[offsets[tri] + k] for k in range(3))
            b_, c_ = B - A, C - A
            d = 2.0 * (b_[:, 0] * c_[:, 1] - b_[:, 1] * c_[:, 0])
            bb, cc = (b_ ** 2).sum(1), (c_ ** 2).sum(1)
            ux = (c_[:, 1] * bb - b_[:, 1] * cc) / d
            uy = (b_[:, 0] * cc - c_[:, 0] * bb) / d
            site[tri] = A + np.stack([ux, uy], axis=1)
    return site


def sites_fall_back(site, centroid, a, b, p, q, kappa):
    """Pairs a-b (shared edge p-q) whose sites give no positive height, h_a / kappa_a +
    h_b / kappa_b <= 1e-3 L / min(kappa_a, kappa_b) (a badly obtuse pair of triangles), and whose
    sites are not both their centroids already."""
    e = q - p
    length = np.hypot(e[:, 0], e[:, 1])
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / length[:, None]
    ha, hb = site_heights(n, p, q, site, a, b)
    bad = ha / kappa[a] + hb / kappa[b] <= 1e-3 * length / np.minimum(kappa[a], kappa[b])
    return bad & ((site[a] != centroid[a]).any(axis=1) | (site[b] != centroid[b]).any(axis=1))


def build_linear_bonds(a, b, p, q, centroid, sites, kappa, thickness, source=""):
    """Bonds of linear elements (physics/element.py): the same Gauss points and arms, with the
    hybrid method's isotropic penalty k_n = k_s = 1 / (h_a / kappa_a + h_b / kappa_b), h_a the
    signed distance from a's site to the edge's line along the normal out of a (the two halves
    in series; a triangle's circumcentre can lie beyond its edge, h_a < 0, where its neighbour's
    makes up for it). `sites` must give every bond h_a / kappa_a + h_b / kappa_b > 0
    (linear_sites)."""
    bonds = interface_geometry(a, b, p, q, centroid, thickness)
    centroid_heights(bonds, p, q, centroid, source)
    ha, hb = site_heights(bonds.normal, p, q, sites, a, b)
    with np.errstate(over="ignore"):
        k = 1.0 / (ha / kappa[a] + hb / kappa[b])
    bonds.kn, bonds.ks = k, k.copy()
    return bonds
