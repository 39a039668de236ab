"""Contact detection's broad phase: which pairs of blocks may touch before the next rebuild.

Bounding circles (radius R about the centroid) within the margin of each other on a cell grid
(O(N)), then axis-aligned boxes of the current vertices within the margin. Pairs held by intact
bonds never touch, nor two blocks that only share a corner while a third block is bonded to both
(diagonal neighbours in a lattice). The pairs are rebuilt when a vertex may have moved half the
margin since the last rebuild (|dx_c| + R |d theta| > margin / 2), or when a bond retired.
"""

import math

import numpy as np
from numba import njit

from ..element import stretched_arm


@njit(cache=True)
def candidate_pairs(q, radius, margin, active, n):
    """Pairs (i < j) of the first n blocks whose bounding circles come within margin (cell grid,
    O(n)); `active[i]` false excludes pairs of two inactive (fixed) blocks."""
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    rmax = 0.0
    xmin, ymin, xmax, ymax = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        rmax = max(rmax, radius[i])
        xmin, xmax = min(xmin, q[0, i]), max(xmax, q[0, i])
        ymin, ymax = min(ymin, q[1, i]), max(ymax, q[1, i])
    cell = 2.0 * rmax + margin
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    while nx * ny > 4 * n + 16:  # sparse scenes: fewer, larger cells
        cell *= 2.0
        nx = int((xmax - xmin) / cell) + 1
        ny = int((ymax - ymin) / cell) + 1
    cid = np.empty(n, dtype=np.int64)
    count = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        cx = int((q[0, i] - xmin) / cell)
        cy = int((q[1, i] - ymin) / cell)
        cid[i] = cy * nx + cx
        count[cid[i] + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    order = np.empty(n, dtype=np.int64)
    fill = count[:-1].copy()
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    out = np.empty((16 * n, 2), dtype=np.int64)
    k = 0
    for i in range(n):
        cx, cy = cid[i] % nx, cid[i] // nx
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                x, y = cx + dx, cy + dy
                if x < 0 or y < 0 or x >= nx or y >= ny:
                    continue
                c = y * nx + x
                for kk in range(count[c], count[c + 1]):
                    j = order[kk]
                    if j <= i or not (active[i] or active[j]):
                        continue
                    d = math.hypot(q[0, j] - q[0, i], q[1, j] - q[1, i])
                    if d < radius[i] + radius[j] + margin:
                        if k == out.shape[0]:
                            grown = np.empty((2 * out.shape[0], 2), dtype=np.int64)
                            grown[:k] = out[:k]
                            out = grown
                        out[k, 0] = i
                        out[k, 1] = j
                        k += 1
    return out[:k]


@njit(cache=True)
def max_drift(q, qref, radius, n):
    """Largest vertex displacement since the last rebuild, bounded by |dx_c| + R |d theta| (+ R
    |dE|_F for linear elements, whose strains move their vertices by dE s)."""
    best = 0.0
    linear = q.shape[0] == 6
    for i in range(n):
        d = math.hypot(q[0, i] - qref[0, i], q[1, i] - qref[1, i]) + radius[i] * abs(q[2, i] - qref[2, i])
        if linear:
            d += radius[i] * math.sqrt((q[3, i] - qref[3, i]) ** 2 + (q[4, i] - qref[4, i]) ** 2
                                       + 0.5 * (q[5, i] - qref[5, i]) ** 2)
        best = max(best, d)
    return best


@njit(cache=True)
def boxes_overlap(q, vrel, voff, pairs, margin):
    """Keep the circle pairs whose axis-aligned boxes (current vertices) come within margin."""
    n = voff.size - 1
    box = np.empty((n, 4))
    for b in range(n):
        c, s = math.cos(q[2, b]), math.sin(q[2, b])
        x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
        for k in range(voff[b], voff[b + 1]):
            ax, ay = vrel[k, 0], vrel[k, 1]
            if q.shape[0] == 6:
                ax, ay = stretched_arm(q, b, ax, ay)
            x = q[0, b] + c * ax - s * ay
            y = q[1, b] + s * ax + c * ay
            x0, x1 = min(x0, x), max(x1, x)
            y0, y1 = min(y0, y), max(y1, y)
        box[b, 0], box[b, 1], box[b, 2], box[b, 3] = x0, y0, x1, y1
    keep = np.zeros(pairs.shape[0], dtype=np.bool_)
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        keep[p] = (box[i, 0] <= box[j, 2] + margin and box[j, 0] <= box[i, 2] + margin
                   and box[i, 1] <= box[j, 3] + margin and box[j, 1] <= box[i, 3] + margin)
    return keep


@njit(cache=True)
def max_step(v, radius, n, dt):
    """Largest distance a vertex moves in one step: (|v| + |omega| R) dt."""
    best = 0.0
    for i in range(n):
        best = max(best, (math.hypot(v[0, i], v[1, i]) + abs(v[2, i]) * radius[i]) * dt)
    return best


def bond_graph(a, b, n):
    """Sparse adjacency of the intact bonds (symmetric, n x n)."""
    from scipy.sparse import csr_matrix
    ones = np.ones(2 * len(a))
    return csr_matrix((ones, (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))


def held_by_a_common_neighbour(graph, lo, hi):
    """Corner-sharing pairs that a third block holds together by bonds to both (diagonal
    neighbours inside a bonded lattice): they stay out of contact. Across a joint no block is
    bonded to both sides, so corner contacts there count."""
    if len(lo) == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(graph[lo].multiply(graph[hi]).sum(axis=1)).ravel() > 0


def corner_pairs(vertices, offsets, bonded_keys):
    """Keys (lo * N + hi, sorted) of the pairs of blocks that share a reference vertex but no bond."""
    n = len(offsets) - 1
    _, vid = np.unique(vertices, axis=0, return_inverse=True)
    vid = vid.ravel()
    owner = np.repeat(np.arange(n), np.diff(offsets))
    order = np.lexsort((owner, vid))
    v, o = vid[order], owner[order]
    starts = np.flatnonzero(np.r_[True, v[1:] != v[:-1]])
    sizes = np.diff(np.r_[starts, len(v)])
    keys = []
    for size in range(2, int(sizes.max(initial=1)) + 1):
        sel = starts[sizes == size]
        for i in range(size):
            for j in range(i + 1, size):
                x, y = o[sel + i], o[sel + j]
                keys.append(np.minimum(x, y) * n + np.maximum(x, y))
    keys = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    return keys[np.isin(keys, bonded_keys, invert=True)]


def contact_pairs(q, radius, vrel, voff, active, margin, bonded_keys, bonded_graph, corner_keys, ids=None,
                  own=None, nglobal=None):
    """Candidate pairs (lo, hi) of the blocks given, sorted by key lo * N + hi, without bonded
    pairs nor corner-sharing pairs a common neighbour holds together. The blocks are all of the
    model's, or the blocks `ids` (global, sorted) of one rank's neighbourhood, with `own` (bool
    per block) marking those it owns: then only pairs with an own block are kept. Each pair's
    test reads its two blocks alone, so every rank finds a pair it shares with another."""
    n = len(radius)
    q = np.ascontiguousarray(q)
    pairs = candidate_pairs(q, radius, margin, active, n)
    pairs = pairs[boxes_overlap(q, vrel, voff, pairs, margin)]
    if own is not None:
        pairs = pairs[own[pairs[:, 0]] | own[pairs[:, 1]]]
    if ids is not None:
        pairs = ids[pairs]
        n = nglobal
    lo, hi = pairs.min(axis=1), pairs.max(axis=1)
    keys = lo * n + hi
    keep = np.ones(len(keys), dtype=bool)
    if bonded_keys.size:
        pos = np.minimum(np.searchsorted(bonded_keys, keys), bonded_keys.size - 1)
        keep &= bonded_keys[pos] != keys
    if corner_keys.size:
        pos = np.minimum(np.searchsorted(corner_keys, keys), corner_keys.size - 1)
        corner = np.flatnonzero(corner_keys[pos] == keys)
        keep[corner[held_by_a_common_neighbour(bonded_graph, lo[corner], hi[corner])]] = False
    order = np.argsort(keys[keep], kind="stable")
    return lo[keep][order], hi[keep][order]
