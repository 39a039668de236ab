"""A Voronoi tessellation in fixed spatial tiles, so that any set of tiles is produced without
producing the others, bit for bit as in the whole tessellation, whatever the rank count.

The domain's bounding box is cut into nx x ny tiles of about `PER_TILE` generators each. Tile t
(tiles numbered along a Z-order curve) holds N_t generators, N split over the tiles in proportion
to the area each shares with the domain (largest remainders), drawn from its own counter-based
stream, Philox keyed by SeedSequence([seed, t]). Block ids run tile after tile, Z-order inside a
tile, so an id range is a compact region.

A cell is the Voronoi region of its generator: the polygon of the circumcentres
    c = a + (|b'|^2 perp(c') - |c'|^2 perp(b')) / (2 b' x c'),  b' = b - a, c' = c - a
of the Delaunay triangles around it, in angular order. The triangles come from Qhull over the
wanted tiles, a ring of neighbour tiles and the generators' mirror images across the domain's
sides (which clip the cells exactly to them, see generators._voronoi_cells). Each circumcentre is
computed from its three generators sorted by global key, so a vertex that two cells (or two
ranks) share has the same bits wherever it is computed. A wanted cell is certified: its fan of
triangles is closed and each of their circumcircles lies inside the ring, so no generator beyond
the ring could change it. Lloyd's relaxation moves each generator to its cell's centroid; after k
sweeps a tile's generators depend on k + 1 rings, which are computed for that.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from .polygons import polygon_properties

PER_TILE = 16384  # generators per tile: a ring of tiles is 128 cell spacings wide


@dataclass
class TileLayout:
    lo: np.ndarray       # (2,) the domain's bounding box, lower corner
    xs: np.ndarray       # (nx + 1,) tile edges along x
    ys: np.ndarray       # (ny + 1,) tile edges along y
    ij: np.ndarray       # (T, 2) tile t's column and row
    counts: np.ndarray   # (T,) generators per tile
    offsets: np.ndarray  # (T + 1,) first block id of each tile

    @property
    def count(self):
        return len(self.counts)

    def box(self, t):
        i, j = self.ij[t]
        return self.xs[i], self.ys[j], self.xs[i + 1], self.ys[j + 1]

    def tiles_of_ids(self, lo, hi):
        """Tiles holding block ids lo .. hi - 1."""
        if hi <= lo:
            return np.zeros(0, np.int64)
        first = np.searchsorted(self.offsets, lo, side="right") - 1
        last = np.searchsorted(self.offsets, hi - 1, side="right") - 1
        return np.arange(first, last + 1, dtype=np.int64)

    def ring(self, tiles, width=1):
        """Tiles within `width` tiles (Chebyshev) of the given ones, the given ones included."""
        nx, ny = len(self.xs) - 1, len(self.ys) - 1
        grid = np.full((nx, ny), -1, np.int64)
        grid[self.ij[:, 0], self.ij[:, 1]] = np.arange(self.count)
        mark = np.zeros((nx, ny), dtype=bool)
        mark[self.ij[tiles, 0], self.ij[tiles, 1]] = True
        for _ in range(width):
            grown = mark.copy()
            grown[1:] |= mark[:-1]
            grown[:-1] |= mark[1:]
            grown[:, 1:] |= grown[:, :-1].copy()
            grown[:, :-1] |= grown[:, 1:].copy()
            mark = grown
        found = grid[mark]
        return np.sort(found[found >= 0])  # a box corner outside a disc has no tile


def _z_keys(i, j, bits=16):
    """Z-order (Morton) keys of integer coordinates: their bits interleaved."""
    key = np.zeros(len(i), dtype=np.uint64)
    i, j = i.astype(np.uint64), j.astype(np.uint64)
    for b in range(bits):
        key |= ((i >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b)
        key |= ((j >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b + 1)
    return key


def morton_order(points, bits=16):
    """Permutation sorting points along a Z-order curve, so that neighbouring blocks get nearby
    ids and the bond loop reads memory almost sequentially."""
    lo = points.min(axis=0)
    span = np.maximum(np.ptp(points, axis=0), 1e-300)
    ij = np.minimum(((points - lo) / span * (2 ** bits)).astype(np.uint64), 2 ** bits - 1)
    return np.argsort(_z_keys(ij[:, 0], ij[:, 1], bits), kind="stable")


def _area(poly):
    """Area of a CCW polygon (shoelace)."""
    return 0.5 * float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))


def clipped_area(domain, box):
    """Area of the convex CCW polygon `domain` inside the box (x0, y0, x1, y1) (Sutherland-Hodgman)."""
    x0, y0, x1, y1 = box
    poly = [tuple(p) for p in domain]
    for axis, bound, keep_below in ((0, x0, False), (0, x1, True), (1, y0, False), (1, y1, True)):
        out = []
        for k in range(len(poly)):
            p, q = poly[k], poly[(k + 1) % len(poly)]
            pin = p[axis] <= bound if keep_below else p[axis] >= bound
            qin = q[axis] <= bound if keep_below else q[axis] >= bound
            if pin:
                out.append(p)
            if pin != qin:
                s = (bound - p[axis]) / (q[axis] - p[axis])
                out.append(tuple(p[c] + s * (q[c] - p[c]) for c in range(2)))
        poly = out
        if not poly:
            return 0.0
    return _area(np.asarray(poly))


def tile_layout(domain, blocks, per_tile=PER_TILE):
    """The tiles of a tessellation of `blocks` cells of the convex CCW polygon `domain`."""
    lo, hi = domain.min(axis=0), domain.max(axis=0)
    W, H = hi - lo
    area = _area(domain)
    side = np.sqrt(area / blocks * per_tile)
    nx, ny = max(1, int(round(W / side))), max(1, int(round(H / side)))
    xs = lo[0] + W * np.arange(nx + 1) / nx
    ys = lo[1] + H * np.arange(ny + 1) / ny
    xs[-1], ys[-1] = hi
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    i, j = i.ravel(), j.ravel()
    order = np.argsort(_z_keys(i, j), kind="stable")
    ij = np.stack([i[order], j[order]], axis=1)
    share = np.array([clipped_area(domain, (xs[a], ys[b], xs[a + 1], ys[b + 1])) for a, b in ij])
    share = np.maximum(share, 0.0) / share.sum()
    exact = blocks * share
    counts = np.floor(exact).astype(np.int64)
    rest = blocks - int(counts.sum())
    if rest > 0:  # largest remainders, ties to the lower tile
        counts[np.argsort(-(exact - counts), kind="stable")[:rest]] += 1
    keep = counts > 0
    ij, counts = ij[keep], counts[keep]
    return TileLayout(lo=lo, xs=xs, ys=ys, ij=ij, counts=counts,
                      offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))


def beyond_side(points, domain):
    """Signed distance of each point beyond the side of the convex CCW polygon whose sector (seen
    from the mean of its corners) holds it: > 0 exactly where the point lies outside (in the
    sector's triangle otherwise). O(log sides) a point: a disc has hundreds of sides."""
    c = domain.mean(axis=0)
    ang = np.arctan2(domain[:, 1] - c[1], domain[:, 0] - c[0])
    first = int(np.argmin(ang))
    order = np.roll(np.arange(len(domain)), -first)  # corners by increasing angle from -pi
    a = ang[order]
    pa = np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0])
    k = order[(np.searchsorted(a, pa, side="right") - 1) % len(domain)]  # the sector's first corner
    p0, p1 = domain[k], domain[(k + 1) % len(domain)]
    e = p1 - p0
    L = np.hypot(e[:, 0], e[:, 1])
    return ((points[:, 0] - p0[:, 0]) * e[:, 1] - (points[:, 1] - p0[:, 1]) * e[:, 0]) / L


def _inside(points, domain):
    """Whether each point lies strictly inside the convex CCW polygon."""
    return beyond_side(points, domain) < 0.0


def tile_generators(layout, t, seed, domain, rectangle):
    """Tile t's generators, in Z-order inside the tile: uniform in the tile's share of the
    domain, from the tile's own Philox stream."""
    rng = np.random.Generator(np.random.Philox(np.random.SeedSequence([int(seed), int(t)])))
    x0, y0, x1, y1 = layout.box(t)
    lo, span = np.array([x0, y0]), np.array([x1 - x0, y1 - y0])
    n = int(layout.counts[t])
    if rectangle:
        pts = lo + rng.random((n, 2)) * span
    else:
        pts = np.zeros((0, 2))
        while len(pts) < n:
            cand = lo + rng.random((max(64, 2 * n), 2)) * span
            pts = np.concatenate([pts, cand[_inside(cand, domain)]])
        pts = pts[:n]
    return pts[morton_order(pts)]


def _mirrors(points, keys, domain, band):
    """Mirror images across each side of the generators within `band` of it, with their keys
    (key * (sides + 1) + 1 + side; a generator's own key is key * (sides + 1))."""
    ns = len(domain)
    nxt = np.roll(domain, -1, axis=0)
    edge = nxt - domain
    length = np.hypot(edge[:, 0], edge[:, 1])
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / length[:, None]
    mp, mk = [], []
    tree = None
    for k in range(ns):
        if normal[k, 0] == 0.0 or normal[k, 1] == 0.0:  # axis-aligned: the mirror exactly
            ax = 0 if normal[k, 1] == 0.0 else 1
            dist = np.abs(points[:, ax] - domain[k, ax])
            near = np.flatnonzero(dist < band)
            m = points[near].copy()
            m[:, ax] = 2.0 * domain[k, ax] - m[:, ax]
        else:  # the points within reach of the side (a k-d tree: a disc has hundreds of sides)
            if tree is None:
                from scipy.spatial import cKDTree
                tree = cKDTree(points)
            cand = np.sort(np.asarray(tree.query_ball_point(domain[k] + 0.5 * edge[k], band + 0.5 * length[k] * 1.000001),
                                      dtype=np.int64))
            pc = points[cand]
            dist = (domain[k] - pc) @ normal[k]
            s = np.clip(((pc - domain[k]) @ edge[k]) / length[k] ** 2, 0.0, 1.0)
            sel = np.hypot(*(domain[k] + s[:, None] * edge[k] - pc).T) < band
            near = cand[sel]
            m = pc[sel] + 2.0 * dist[sel, None] * normal[k][None, :]
        mp.append(m)
        mk.append(keys[near] * (ns + 1) + 1 + k)
    return np.concatenate(mp), np.concatenate(mk)


def circumcentres(P, tri):
    """Circumcentre of each triangle, its corners taken in the order given (sorted by key)."""
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    bx, by = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    cx, cy = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    d = 2.0 * (bx * cy - by * cx)
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    return np.stack([a[:, 0] + (cy * b2 - by * c2) / d, a[:, 1] + (bx * c2 - cx * b2) / d], axis=1)


def _side_point(domain, k, a, b):
    """Where the bisector of points a and b (rows) meets the line of side k: x = d0 + s e with
    (x - (a + b)/2) . (b - a) = 0."""
    d0 = domain[k]
    e = domain[(k + 1) % len(domain)] - d0
    e = e / np.hypot(*e)
    ab = b - a
    s = (((a + b) * 0.5 - d0) * ab).sum(axis=1) / (ab @ e)
    return d0[None, :] + s[:, None] * e[None, :]


def _vertices(P, K, tri, points, keys, domain):
    """The Voronoi vertex of each Delaunay triangle (corners sorted by key). A generator and its
    own mirror in one triangle put the vertex on that side: it is computed there, as the side's
    meeting with the bisector of the two generators, so that the two triangulations Qhull may
    pick of a generator pair and its mirror pair (co-circular by symmetry) give the same bits;
    a generator with its mirrors across two adjacent sides gives the domain's corner."""
    ns = len(domain)
    centre = circumcentres(P, tri)
    o, sd = K[tri] // (ns + 1), K[tri] % (ns + 1) - 1
    index = np.searchsorted(keys, o)  # a corner's own generator in `points`
    three = (o[:, 0] == o[:, 1]) & (o[:, 1] == o[:, 2])
    # one generator with its mirrors across two adjacent sides: the corner between them
    t = np.flatnonzero(three & ((sd == -1).sum(axis=1) == 1))
    if t.size:
        s2 = np.sort(sd[t], axis=1)[:, 1:]
        j, k = s2[:, 0], s2[:, 1]
        adj = (k == j + 1) | ((j == 0) & (k == ns - 1))
        corner = np.where(k == j + 1, k, 0)
        centre[t[adj]] = domain[corner[adj]]
    for i, j, x in ((0, 1, 2), (0, 2, 1), (1, 2, 0)):
        pair = (o[:, i] == o[:, j]) & ~three & ((sd[:, i] == -1) | (sd[:, j] == -1))
        t = np.flatnonzero(pair)
        if not t.size:
            continue
        side = np.maximum(sd[t, i], sd[t, j])
        # the third corner: its own generator where it is one, or its mirror across this same side
        xo = (sd[t, x] == -1) | (sd[t, x] == side)
        third = np.where(xo[:, None], points[index[t, x]], P[tri[t, x]])
        third_key = np.where(xo, o[t, x] * (ns + 1), K[tri[t, x]])
        gen = points[index[t, i]]
        first = o[t, i] * (ns + 1) < third_key
        a = np.where(first[:, None], gen, third)
        b = np.where(first[:, None], third, gen)
        for k in np.unique(side):
            on = side == k
            centre[t[on]] = _side_point(domain, int(k), a[on], b[on])
    return centre


def _cells(points, keys, wanted, domain, band, reach):
    """Voronoi cells (vertices, offsets) of points[wanted] (their order), clipped to the domain;
    reach: how far from a wanted generator its known neighbourhood is complete."""
    mp, mk = _mirrors(points, keys, domain, band)
    ns = len(domain)
    P = np.concatenate([points, mp])
    K = np.concatenate([keys * (ns + 1), mk])
    dt = Delaunay(P)
    tri = dt.simplices.astype(np.int64)
    # a generator on the hull (an edge of a triangle without neighbour) has an open fan
    t_open, c_open = np.nonzero(dt.neighbors < 0)
    on_hull = np.unique(np.concatenate([tri[t_open, (c_open + 1) % 3], tri[t_open, (c_open + 2) % 3]]))
    tri = np.take_along_axis(tri, np.argsort(K[tri], axis=1), axis=1)
    centre = _vertices(P, K, tri, points, keys, domain)
    # each wanted generator's triangles, in angular order around it
    pos = np.full(len(P), -1, np.int64)
    pos[wanted] = np.arange(len(wanted))
    corner = pos[tri.ravel()]
    hit = np.flatnonzero(corner >= 0)
    cell, t = corner[hit], hit // 3
    g = points[wanted][cell]
    ang = np.arctan2(centre[t, 1] - g[:, 1], centre[t, 0] - g[:, 0])
    order = np.lexsort((ang, cell))
    cell, t = cell[order], t[order]
    counts = np.bincount(cell, minlength=len(wanted))
    # certificate: every fan closed (no wanted generator on the hull) and every circumcircle
    # inside the complete neighbourhood
    if (pos[on_hull] >= 0).any() or (counts < 3).any():
        raise RuntimeError("unbounded Voronoi cell inside the domain")
    if np.isfinite(reach) and len(t) and np.hypot(*(centre[t] - points[wanted][cell]).T).max() >= reach:
        raise RuntimeError("a Voronoi cell reaches beyond its ring of tiles (generators too sparse for the tiles)")
    xy = centre[t].copy()
    lo, hi = domain.min(axis=0), domain.max(axis=0)
    tol = 1e-9 * float(max(hi - lo))
    nxt = np.roll(domain, -1, axis=0)
    edge = nxt - domain
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.hypot(edge[:, 0], edge[:, 1])[:, None]
    for k in np.flatnonzero((normal[:, 0] == 0.0) | (normal[:, 1] == 0.0)):  # axis-aligned sides: exactly on them
        on = np.abs((xy - domain[k]) @ normal[k]) < tol
        if normal[k][1] == 0.0:
            xy[on, 0] = domain[k][0]
        else:
            xy[on, 1] = domain[k][1]
    box = len(domain) == 4 and ((normal[:, 0] == 0.0) | (normal[:, 1] == 0.0)).all()
    if len(xy) and ((((xy < lo - tol) | (xy > hi + tol)).any()) if box else beyond_side(xy, domain).max() > tol):
        raise RuntimeError("Voronoi cell reaches outside the domain")
    # co-circular generators give a vertex twice: keep one
    same = np.zeros(len(xy), dtype=bool)
    same[1:] = (cell[1:] == cell[:-1]) & (xy[1:] == xy[:-1]).all(axis=1)
    if same.any():
        xy, cell = xy[~same], cell[~same]
        counts = np.bincount(cell, minlength=len(wanted))
    return xy, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def tiled_voronoi(domain, blocks, seed=0, relax=0, tiles=None, rectangle=False, layout=None):
    """Cells of the given tiles (default: all) of the tiled tessellation of `blocks` cells of the
    convex CCW polygon `domain` (rectangle: it is an axis-aligned rectangle, whose tiles it fills).
    Returns (vertices, offsets, generators, ids): the cells in ascending block id."""
    layout = layout if layout is not None else tile_layout(domain, blocks)
    tiles = np.arange(layout.count) if tiles is None else np.unique(np.asarray(tiles, np.int64))
    known = layout.ring(tiles, relax + 1)
    pts = np.concatenate([tile_generators(layout, t, seed, domain, rectangle) for t in known])
    keys = np.concatenate([layout.offsets[t] + np.arange(layout.counts[t]) for t in known]).astype(np.int64)
    area = _area(domain)
    spacing = np.sqrt(area / blocks)
    tw = min(float(np.diff(layout.xs).min()), float(np.diff(layout.ys).min()))
    band = min(6.0 * spacing, tw)
    everything = len(known) == layout.count
    reach = np.inf if everything else 0.5 * tw  # a circle that wide still lies inside the ring
    for sweep in range(relax):
        # the cells of all but the outermost ring still to be spent; a cell whose ring is
        # incomplete moves its generator wrongly, but only generators no wanted cell depends on
        inner = layout.ring(tiles, relax - sweep) if not everything else known
        sel = np.flatnonzero(np.isin(np.repeat(known, layout.counts[known]), inner))
        v, o = _cells(pts, keys, sel, domain, band, reach)
        _, cen, _ = polygon_properties(v, o)
        pts = pts.copy()
        pts[sel] = cen
    want = np.flatnonzero(np.isin(np.repeat(known, layout.counts[known]), tiles))
    v, o = _cells(pts, keys, want, domain, band, reach)
    return v, o, pts[want], keys[want]


def voronoi_region(domain, blocks, lo, hi, seed=0, relax=0, rectangle=False, layout=None, depth=6.0):
    """Cells of blocks lo .. hi - 1 of the tiled tessellation and of every generator within
    `depth` cell spacings of theirs (their neighbours and more), bit for bit as tiled_voronoi
    makes them, from the generators of the nearby tiles only. Every cell is certified against the
    generators known: its circumcircles are under REACH spacings (a Poisson tessellation of 10^6
    cells has its largest about 2.1), so the generators that decide it lie within 2 REACH of its
    own. Each Lloyd sweep therefore needs those within SWEEP spacings more, less what the sweeps
    have moved the generators (checked: a region stops where they moved too far). Returns
    (vertices, offsets, generators, ids), ids ascending."""
    from scipy.spatial import cKDTree
    layout = layout if layout is not None else tile_layout(domain, blocks)
    area = _area(domain)
    s = np.sqrt(area / blocks)
    REACH, SWEEP = 4.0, 12.0
    tw = min(float(np.diff(layout.xs).min()), float(np.diff(layout.ys).min()))
    reach_all = (depth + (relax + 1) * SWEEP) * s
    own_tiles = layout.tiles_of_ids(lo, hi)
    tiles = layout.ring(own_tiles, int(np.ceil(reach_all / tw)))
    pts = np.concatenate([tile_generators(layout, t, seed, domain, rectangle) for t in tiles])
    keys = np.concatenate([layout.offsets[t] + np.arange(layout.counts[t]) for t in tiles]).astype(np.int64)
    own = (keys >= lo) & (keys < hi)
    dist, _ = cKDTree(pts[own]).query(pts, distance_upper_bound=reach_all * (1 + 1e-9))
    keep = dist <= reach_all
    pts, keys, dist = pts[keep], keys[keep], dist[keep]
    band = min(6.0 * s, tw)
    start = pts.copy()
    for sweep in range(relax):
        sel = np.flatnonzero(dist <= (depth + (relax - sweep) * SWEEP) * s)
        v, o = _cells(pts, keys, sel, domain, band, REACH * s)
        _, cen, _ = polygon_properties(v, o)
        pts = pts.copy()
        pts[sel] = cen
        # zones are spaced by the drawn positions, circumcircles measured at the moved ones
        drift = float(np.hypot(*(pts - start).T).max()) if len(pts) else 0.0
        if 2.0 * REACH * s + 2.0 * drift >= SWEEP * s:
            raise RuntimeError(f"Lloyd's relaxation moved a generator {drift / s:.2g} cell spacings, more than a "
                               "region's zones allow: use fewer relax sweeps")
    want = np.flatnonzero(dist <= depth * s)
    v, o = _cells(pts, keys, want, domain, band, REACH * s)
    return v, o, pts[want], keys[want]
