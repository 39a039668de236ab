"""Regions for MPI ranks: recursive coordinate bisection of the block centroids."""

import numpy as np


def recursive_bisection(centroid, weight, parts):
    """Rank of each block. The point set is cut across its longer extent at the weighted
    quantile that gives each side work in proportion to its number of ranks; ties are broken by
    block id, so the result depends only on the input, never on the rank that computes it."""
    owner = np.zeros(len(centroid), dtype=np.int64)

    def split(ids, first, count):
        if count == 1 or len(ids) == 0:
            owner[ids] = first
            return
        left = count // 2
        pts = centroid[ids]
        axis = int(np.argmax(np.ptp(pts, axis=0)))
        order = ids[np.lexsort((ids, pts[:, axis]))]
        cum = np.cumsum(weight[order])
        cut = int(np.searchsorted(cum, cum[-1] * left / count, side="right"))
        cut = min(max(cut, 1), len(order) - 1) if len(order) > 1 else len(order)
        split(order[:cut], first, left)
        split(order[cut:], first + left, count - left)

    split(np.arange(len(centroid)), 0, parts)
    return owner
