"""Edges of polygonal blocks: each block's edges, and which edges two blocks share.

Blocks are stored as one vertex array plus offsets (CSR, see polygons.py); two blocks share an
edge when it joins the same two vertices in opposite directions (CCW polygons).
"""

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError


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


WELD = 1e-6  # vertices closer than this fraction of the shortest edge are one node


def weld_tolerance(vertices, e0, e1):
    """WELD times the shortest edge of positive length (0 where there is none)."""
    length = np.hypot(*(vertices[e1] - vertices[e0]).T)
    return WELD * length[length > 0].min() if (length > 0).any() else 0.0


def welded_vertices(vertices, e0, e1, tol=None):
    """A node id per vertex: equal coordinates, or coordinates closer than WELD times the
    shortest edge (a mesh written with rounding: neighbouring cells whose shared nodes differ by
    1e-13 m must still share their edge; tol: that distance, where the blocks are part of a
    scene whose shortest edge is elsewhere). Only vertices that are not already equal are
    searched (scipy's cKDTree over the distinct ones)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    # rows as complex numbers: a 1-D sort, lexicographic in (x, y) as np.unique(axis=0) is, 5x faster
    z = np.ascontiguousarray(vertices, dtype=np.float64).view(np.complex128).ravel()
    uz, vid = np.unique(z, return_inverse=True)
    uniq = np.stack([uz.real, uz.imag], axis=1)
    vid = vid.ravel()
    tol = weld_tolerance(vertices, e0, e1) if tol is None else tol
    if tol == 0.0 or len(uniq) < 2:
        return vid
    pairs = cKDTree(uniq).query_pairs(tol, output_type="ndarray")
    if not len(pairs):
        return vid
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(uniq), len(uniq)))
    _, node = connected_components(graph, directed=False)
    return node[vid]


def find_shared_edges(vertices, offsets, source="", key="geometry", tol=None, vid=None):
    """Edges shared by two blocks (same two vertices, opposite directions) and boundary edges
    (vertices welded within tol: welded_vertices; vid: their welded node ids, known already).

    Returns (a, b, p, q, boundary): for each shared edge, blocks a < b and the edge p -> q in a's
    counter-clockwise order; `boundary` are the Edges belonging to one block only."""
    owner, e0, e1 = block_edges(vertices, offsets)
    vid = welded_vertices(vertices, e0, e1, tol) if vid is None else vid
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
