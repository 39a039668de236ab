"""Interfaces between bonded blocks: which edges are shared, their Gauss points and Kawai springs.

On the shared edge s between blocks a and b the hybrid virtual-work term
    - delta int_{Gamma<s>} lambda . (u~(a) - u~(b)) dS,   lambda = k delta
is integrated with two Gauss points (s = +-L/(2 sqrt 3), weight L/2 each), exact for the linear
relative displacement along a straight edge, so the relative-rotation stiffness k_n L^3/12 is kept.
"""

from dataclasses import dataclass

import numpy as np

from .errors import CaseError

GAUSS = 1.0 / (2.0 * np.sqrt(3.0))


@dataclass
class Edges:
    block: np.ndarray   # (ne,) owning block
    p: np.ndarray       # (ne, 2) start vertex (CCW order of the owning block)
    q: np.ndarray       # (ne, 2) end vertex


def block_edges(vertices, offsets):
    """(owner block, first vertex, next vertex) of every edge: edge k runs from vertex k to the
    next one of its polygon, wrapping at the polygon's end."""
    counts = np.diff(offsets)
    owner = np.repeat(np.arange(len(counts)), counts)
    nxt = np.arange(len(vertices)) + 1
    nxt[offsets[1:] - 1] = offsets[:-1]
    return owner, np.arange(len(vertices)), nxt


def find_shared_edges(vertices, offsets, source="", key="geometry"):
    """Edges shared by two blocks (same two vertices, opposite directions) and boundary edges.

    Returns (a, b, p, q, boundary): for each shared edge, blocks a < b and the edge p -> q in a's
    counter-clockwise order; `boundary` are the Edges belonging to one block only."""
    owner, e0, e1 = block_edges(vertices, offsets)
    _, vid = np.unique(vertices, axis=0, return_inverse=True)
    vid = vid.ravel()
    i, j = vid[e0], vid[e1]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    order = np.lexsort((owner, hi, lo))
    lo_s, hi_s = lo[order], hi[order]
    same = (lo_s[1:] == lo_s[:-1]) & (hi_s[1:] == hi_s[:-1])
    if (same[1:] & same[:-1]).any():
        k = order[np.flatnonzero(same[1:] & same[:-1])[0]]
        raise CaseError(source, key, f"edge {vertices[e0[k]].tolist()} -> {vertices[e1[k]].tolist()} "
                        "is shared by more than two blocks (overlapping blocks)")
    first = order[:-1][same]
    second = order[1:][same]
    if (i[first] == i[second]).any():
        m = np.flatnonzero(i[first] == i[second])[0]
        raise CaseError(source, key, f"blocks {owner[first[m]]} and {owner[second[m]]} share an edge in the "
                        "same direction: they overlap (or one is clockwise)")
    # a is the lower block id: its CCW direction defines p -> q and the normal out of a
    swap = owner[first] > owner[second]
    ea = np.where(swap, second, first)
    eb = np.where(swap, first, second)
    a, b = owner[ea], owner[eb]
    srt = np.lexsort((b, a))
    ea, a, b = ea[srt], a[srt], b[srt]
    p, q = vertices[e0[ea]], vertices[e1[ea]]
    shared = np.zeros(len(owner), dtype=bool)
    shared[first] = True
    shared[second] = True
    bnd = np.flatnonzero(~shared)
    boundary = Edges(owner[bnd], vertices[e0[bnd]], vertices[e1[bnd]])
    return a, b, p, q, boundary


def kawai_constants(E, nu, h, formulation, penalty=1.0):
    """Normal and tangential spring constants per unit area (Pa/m) of Kawai's RBSM.

    plane strain: k_n = (1 - nu) E / ((1 + nu)(1 - 2 nu) h),  k_s = E / ((1 + nu) h)
    plane stress: k_n = E / ((1 - nu^2) h),                    k_s = E / ((1 + nu) h)
    h = h_a + h_b, the distances from the two reference points to the edge line; p scales both."""
    if formulation == "plane_strain":
        kn = (1.0 - nu) * E / ((1.0 + nu) * (1.0 - 2.0 * nu) * h)
    else:
        kn = E / ((1.0 - nu * nu) * h)
    ks = E / ((1.0 + nu) * h)
    return penalty * kn, penalty * ks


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
    E_ab = (E[a] * ha + E[b] * hb) / h
    nu_ab = (nu[a] * ha + nu[b] * hb) / h
    kn, ks = kawai_constants(E_ab, nu_ab, h, formulation, penalty)
    gp = mid[:, None, :] + np.array([-1.0, 1.0])[None, :, None] * (GAUSS * length)[:, None, None] * t[:, None, :]
    arm_a = gp - centroid[a][:, None, :]
    arm_b = gp - centroid[b][:, None, :]
    return Bonds(a=a.astype(np.int64), b=b.astype(np.int64), normal=n, length=length,
                 arm_a=arm_a, arm_b=arm_b, weight=thickness * 0.5 * length, kn=kn, ks=ks)
