"""Regions for MPI ranks: recursive coordinate bisection of the block centroids."""

import numpy as np


def recursive_bisection(centroid, weight, parts, boxes=False):
    """Rank of each block. The point set is cut across its longer extent at the weighted
    quantile that gives each side work in proportion to its number of ranks; ties are broken by
    block id, so the result depends only on the input, never on the rank that computes it.
    With boxes=True also returns each rank's region [xmin, ymin, xmax, ymax] (the cuts lie halfway
    between the blocks on either side; the outer regions are unbounded)."""
    owner = np.zeros(len(centroid), dtype=np.int64)
    regions = np.tile(np.array([-np.inf, -np.inf, np.inf, np.inf]), (parts, 1))

    def split(ids, first, count, box):
        if count == 1 or len(ids) == 0:
            owner[ids] = first
            regions[first:first + count] = box
            return
        left = count // 2
        pts = centroid[ids]
        axis = int(np.argmax(np.ptp(pts, axis=0)))
        order = ids[np.lexsort((ids, pts[:, axis]))]
        cum = np.cumsum(weight[order])
        cut = int(np.searchsorted(cum, cum[-1] * left / count, side="right"))
        cut = min(max(cut, 1), len(order) - 1) if len(order) > 1 else len(order)
        at = 0.5 * (centroid[order[cut - 1], axis] + centroid[order[cut], axis]) if 0 < cut < len(order) \
            else centroid[order[-1], axis]
        lo, hi = box.copy(), box.copy()
        lo[2 + axis] = at
        hi[axis] = at
        split(order[:cut], first, left, lo)
        split(order[cut:], first + left, count - left, hi)

    split(np.arange(len(centroid)), 0, parts, regions[0].copy())
    return (owner, regions) if boxes else owner


def region_of(centroid, regions):
    """Rank whose region holds each centroid (regions half-open: [min, max))."""
    owner = np.full(len(centroid), -1, dtype=np.int64)
    x, y = centroid[:, 0], centroid[:, 1]
    for r in range(len(regions) - 1, -1, -1):
        x0, y0, x1, y1 = regions[r]
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        owner[inside] = r
    return owner
