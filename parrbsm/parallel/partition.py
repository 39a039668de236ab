"""Regions for MPI ranks: recursive coordinate bisection of the block centroids."""

import math

import numpy as np
from numba import njit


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


def box_distance(box, boxes):
    """Distance from region box [x0, y0, x1, y1] to each of boxes (0 where they touch or overlap;
    the outer regions are unbounded)."""
    with np.errstate(invalid="ignore"):
        dx = np.maximum(0.0, np.maximum(boxes[:, 0] - box[2], box[0] - boxes[:, 2]))
        dy = np.maximum(0.0, np.maximum(boxes[:, 1] - box[3], box[1] - boxes[:, 3]))
    return np.hypot(np.nan_to_num(dx), np.nan_to_num(dy))


@njit(cache=True)
def near_box(points, reach, box):
    """Indices (ascending) of the points p_i (n, 2) within reach_i of the region box [x0, y0, x1, y1]
    (its sides may be infinite): hypot(max(0, x0 - x, x - x1), max(0, y0 - y, y - y1)) <= reach_i,
    in one pass (a rebuild's neighbourhood: the blocks each neighbour needs as ghosts)."""
    out = np.empty(points.shape[0], np.int64)
    n = 0
    for i in range(points.shape[0]):
        x, y = points[i, 0], points[i, 1]
        dx = max(0.0, max(box[0] - x, x - box[2]))
        dy = max(0.0, max(box[1] - y, y - box[3]))
        if math.hypot(dx, dy) <= reach[i]:
            out[n] = i
            n += 1
    return out[:n]


def bisection_regions(comm, centroid, weight, parts, bins=256, home=None, square=1.1):
    """Regions [x0, y0, x1, y1] of `parts` ranks by weighted recursive coordinate bisection of
    blocks spread over the ranks (each passes its own centroids and integer weights), from global
    reductions of small arrays only: per level, the extents of each group's points (one MIN), then
    a weight histogram along the longer extent (one SUM) and a second, finer one inside the bin
    where the running weight passes the group's share (one SUM). A cut is a histogram edge, so it
    is placed to 1 / bins^2 of the group's extent; ties cannot be split (without home, the
    regions do not depend on how the points are spread over the ranks, only the balance does).
    The same on every rank: integer sums and exact extrema.
    home: the rank each point is on now (the blocks a re-cut would move). Where a group's two
    extents are within `square` of each other, either cut costs about the same interface, so it
    is cut across the axis that sends fewer points away from the half of the group's ranks their
    home is in (both cuts made, and the points each would send away counted, of those whose home
    is one of the group's ranks: three SUMs more a level); a longer group is always cut across
    its longer extent. A scene built by region starts on ranks that hold id ranges, strips of its
    generator's rows: across a square scene the other axis would move half of every rank's
    blocks."""
    from mpi4py import MPI
    regions = np.tile(np.array([-np.inf, -np.inf, np.inf, np.inf]), (parts, 1))
    centroid = np.asarray(centroid, float).reshape(-1, 2)
    weight = np.asarray(weight, np.int64)
    home = None if home is None else np.asarray(home, np.int64)
    group = np.zeros(len(centroid), np.int64)   # the group (first rank of its range) of each point
    todo = [(0, parts)] if parts > 1 else []  # one part: the whole plane
    while todo:
        G = len(todo)
        slot = np.full(parts, -1, np.int64)
        slot[[f for f, _ in todo]] = np.arange(G)
        at = slot[group]
        pts = at >= 0
        ext = np.full((G, 4), np.inf)
        np.minimum.at(ext, (at[pts], 0), centroid[pts, 0])
        np.minimum.at(ext, (at[pts], 1), centroid[pts, 1])
        np.minimum.at(ext, (at[pts], 2), -centroid[pts, 0])
        np.minimum.at(ext, (at[pts], 3), -centroid[pts, 1])
        if comm.size > 1:
            ext = _allreduce(comm, ext, MPI.MIN)
        lo = ext[:, :2]
        hi = -ext[:, 2:]
        sides = np.where(np.isfinite(hi - lo), hi - lo, 0.0)
        longer = np.argmax(sides, axis=1)
        g = np.arange(G)
        share = np.array([(c // 2) / c for _, c in todo])   # the left part's share of the weight

        def cut_along(axis):
            """(cuts, a0, extent, t) of each group cut across `axis` (per group), t each point's
            coordinate along its group's axis."""
            a0, a1 = lo[g, axis], hi[g, axis]
            a0 = np.where(np.isfinite(a0), a0, 0.0)
            a1 = np.where(np.isfinite(a1), a1, 0.0)
            t = np.where(pts, centroid[np.arange(len(centroid)), axis[np.maximum(at, 0)]], 0.0)
            span0, span1 = a0.copy(), a1.copy()
            for _ in range(2):   # a coarse histogram, then a fine one inside the bin that holds the cut
                h = np.zeros((G, bins + 2), np.int64)  # below, bins, at or above the window's end
                width = np.where(span1 > span0, span1 - span0, 1.0)
                b = np.floor((t - span0[np.maximum(at, 0)]) / width[np.maximum(at, 0)] * bins)
                b = np.clip(b, -1, bins).astype(np.int64) + 1
                np.add.at(h, (at[pts], b[pts]), weight[pts])
                h = _allreduce(comm, h, MPI.SUM) if comm.size > 1 else h
                target = h.sum(axis=1) * share
                cum = np.cumsum(h, axis=1)
                k = np.array([int(np.searchsorted(cum[i], target[i], side="left")) for i in range(G)])
                k = np.clip(k, 1, bins)  # the bin (1..bins) where the running weight reaches the target
                edge0 = span0 + (k - 1) * width / bins
                span0, span1 = edge0, edge0 + width / bins
            return span1, a0, a1 - a0, t   # the cut: the end of the fine bin where the running weight reached the share

        cuts, a0, extent, t = cut_along(longer)
        axis = longer
        if home is not None:
            other = 1 - longer
            squarish = (sides.min(axis=1) > 0) & (sides.max(axis=1) <= square * sides.min(axis=1))
            if squarish.any():
                alt = cut_along(other)
                ranges = np.array([(first, first + count // 2, first + count) for first, count in todo])
                first_, rightward, end = ranges[np.maximum(at, 0)].T
                ours = pts & (home >= first_) & (home < end)  # a point homed elsewhere moves either way
                away = np.zeros((G, 2), np.int64)  # points each cut sends to the other half than their home's
                for j, (c, tt) in enumerate(((cuts, t), (alt[0], alt[3]))):
                    moved = ours & ((tt >= c[np.maximum(at, 0)]) != (home >= rightward))
                    np.add.at(away[:, j], at[moved], 1)
                away = _allreduce(comm, away, MPI.SUM) if comm.size > 1 else away
                take = squarish & (away[:, 1] < away[:, 0])
                axis = np.where(take, other, longer)
                cuts = np.where(take, alt[0], cuts)
                a0 = np.where(take, alt[1], a0)
                extent = np.where(take, alt[2], extent)
                t = np.where(take[np.maximum(at, 0)], alt[3], t)
        # a group with no points, or all on one line across the axis, cannot be split: cut at its
        # points (or its box), never outside the parent box, so the regions still tile the plane
        flat = ~(extent > 0) | ~np.isfinite(extent) | ~np.isfinite(cuts)
        cuts = np.where(flat, a0, cuts)
        parent = regions[[f for f, _ in todo]]
        cuts = np.clip(cuts, parent[g, axis], parent[g, 2 + axis])
        nxt = []
        for i, (first, count) in enumerate(todo):
            left = count // 2
            box = regions[first].copy()
            ax = int(axis[i])
            lbox, rbox = box.copy(), box.copy()
            lbox[2 + ax] = cuts[i]
            rbox[ax] = cuts[i]
            regions[first:first + left] = lbox
            regions[first + left:first + count] = rbox
            mine = pts & (at == i) & (t >= cuts[i])
            group[mine] = first + left
            for f, c in ((first, left), (first + left, count - left)):
                if c > 1:
                    nxt.append((f, c))
        todo = nxt
    return regions


def _allreduce(comm, arr, op):
    out = np.empty_like(arr)
    comm.Allreduce(np.ascontiguousarray(arr), out, op=op)
    return out
