"""Built-in block layouts: rectangular grid, seeded Voronoi tessellation (of a rectangle or a
disc), running-bond brick wall.

Each returns (vertices, offsets): CCW convex polygons in CSR form whose neighbours share vertices
exactly, so shared edges can be found by vertex identity (see edges.find_shared_edges).
"""

import numpy as np
from scipy.spatial import Voronoi

from .voronoi_tiles import morton_order, tile_layout, tiled_voronoi


def grid_blocks(origin, size, cells, rows=None):
    """nx x ny rectangles filling [x0, x0 + W] x [y0, y0 + H]; block id = j * nx + i. rows: only
    the rows j0 .. j1 - 1 (blocks j0 nx .. j1 nx - 1), the same bits as in the whole grid."""
    nx, ny = cells
    j0, j1 = (0, ny) if rows is None else rows
    xs = origin[0] + np.linspace(0.0, size[0], nx + 1)
    ys = origin[1] + np.linspace(0.0, size[1], ny + 1)
    X, Y = np.meshgrid(xs, ys)  # (ny+1, nx+1)
    i, j = np.meshgrid(np.arange(nx), np.arange(j0, j1))
    i, j = i.ravel(), j.ravel()
    corners = [(j, i), (j, i + 1), (j + 1, i + 1), (j + 1, i)]
    vx = np.stack([X[a, b] for a, b in corners], axis=1)
    vy = np.stack([Y[a, b] for a, b in corners], axis=1)
    vertices = np.stack([vx.ravel(), vy.ravel()], axis=1)
    offsets = np.arange(0, 4 * nx * (j1 - j0) + 1, 4, dtype=np.int64)
    return vertices, offsets


def rectangle(origin, size):
    """The CCW corners of [x0, x0 + W] x [y0, y0 + H]."""
    x0, y0 = origin
    x1, y1 = x0 + size[0], y0 + size[1]
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def disc_polygon(center, radius, sides):
    """The regular polygon of `sides` sides inscribed in the circle (CCW, a vertex at angle 0)."""
    a = 2.0 * np.pi * np.arange(sides) / sides
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


def _voronoi_cells(points, domain):
    """Voronoi cells of points inside the convex polygon `domain` (CCW corners), clipped to it by
    mirroring the points near each side across that side's line: for x inside, |x - p| <= |x - p'|
    for a mirror p' of p, so no mirror takes any of the domain, and the bisector of p and p' is
    the side, which bounds p's cell exactly."""
    n = len(points)
    nxt = np.roll(domain, -1, axis=0)
    edge = nxt - domain
    length = np.hypot(edge[:, 0], edge[:, 1])
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / length[:, None]  # outward (CCW)
    lo, hi = domain.min(axis=0), domain.max(axis=0)
    area = 0.5 * np.sum(domain[:, 0] * nxt[:, 1] - nxt[:, 0] * domain[:, 1])
    spacing = np.sqrt(area / n)
    band = min(6.0 * spacing, float(max(hi - lo)))
    mirrors = []
    if len(domain) == 4 and (normal == [[0, -1], [1, 0], [0, 1], [-1, 0]]).all():
        # a rectangle: its sides' mirrors exactly, x -> 2 x0 - x (left, right, bottom, top)
        (x0, y0), (x1, y1) = lo, hi
        px, py = points[:, 0], points[:, 1]
        for sel, mx, my in ((px - x0 < band, 2 * x0 - px, py), (x1 - px < band, 2 * x1 - px, py),
                            (py - y0 < band, px, 2 * y0 - py), (y1 - py < band, px, 2 * y1 - py)):
            mirrors.append(np.stack([mx[sel], my[sel]], axis=1))
    else:
        for k in range(len(domain)):
            dist = (domain[k] - points) @ normal[k]  # >= 0 inside
            # only the points near the side's segment can have cells that reach it
            s = np.clip(((points - domain[k]) @ edge[k]) / length[k] ** 2, 0.0, 1.0)
            near = np.hypot(*(domain[k] + s[:, None] * edge[k] - points).T) < band
            mirrors.append(points[near] + 2.0 * dist[near, None] * normal[k][None, :])
    vor = Voronoi(np.concatenate([points] + mirrors))
    regions = [vor.regions[r] for r in vor.point_region[:n]]
    counts = np.fromiter((len(r) for r in regions), dtype=np.int64, count=n)
    flat = np.fromiter((v for r in regions for v in r), dtype=np.int64, count=counts.sum())
    if (flat < 0).any():
        raise RuntimeError("unbounded Voronoi cell inside the domain")
    cell = np.repeat(np.arange(n), counts)
    xy = vor.vertices[flat].copy()
    tol = 1e-9 * float(max(hi - lo))
    # snap round-off on the domain's sides so boundary edges are exactly straight (axis-aligned
    # sides exactly; others to within round-off)
    for k in range(len(domain)):
        off = (xy - domain[k]) @ normal[k]
        on = np.abs(off) < tol
        if normal[k][1] == 0.0:
            xy[on, 0] = domain[k][0]
        elif normal[k][0] == 0.0:
            xy[on, 1] = domain[k][1]
        if (off > tol).any():
            raise RuntimeError("Voronoi cell reaches outside the domain")
    ang = np.arctan2(xy[:, 1] - points[cell, 1], xy[:, 0] - points[cell, 0])
    order = np.lexsort((ang, cell))
    offsets = np.concatenate([[0], np.cumsum(counts)])
    return xy[order], offsets, flat[order]


def _inside(points, domain):
    """Whether each point lies strictly inside the convex CCW polygon."""
    nxt = np.roll(domain, -1, axis=0)
    cross = ((nxt[:, 0] - domain[:, 0])[None, :] * (points[:, 1, None] - domain[None, :, 1])
             - (nxt[:, 1] - domain[:, 1])[None, :] * (points[:, 0, None] - domain[None, :, 0]))
    return (cross > 0.0).all(axis=1)


def voronoi_blocks(origin, size, blocks, seed=0, relax=0, domain=None, sites=False):
    """A random Voronoi tessellation with `blocks` cells, reproducible from `seed`, of the
    rectangle (origin, size) or of the convex polygon `domain` (CCW corners; generators drawn
    uniformly in its bounding box and kept inside). `relax` Lloyd iterations move each generator
    to its cell's centroid (more uniform cells). sites: also return the generators (n, 2), one per
    cell, whose offsets are normal to the shared edges. A tessellation of more than one tile of
    voronoi_tiles.PER_TILE cells is made in tiles (voronoi_tiles.py): any region of it can be
    made alone, bit for bit as here."""
    from .polygons import polygon_properties

    rect = domain is None
    layout = tile_layout(rectangle(origin, size) if rect else domain, blocks)
    if layout.count > 1:  # a large tessellation: in tiles, any of which can be made alone
        vertices, offsets, pts, _ = tiled_voronoi(rectangle(origin, size) if rect else domain, blocks, seed, relax,
                                                  rectangle=rect, layout=layout)
        return (vertices, offsets, pts) if sites else (vertices, offsets)
    rng = np.random.default_rng(seed)
    if domain is None:
        domain = rectangle(origin, size)
        pts = np.asarray(origin) + rng.random((blocks, 2)) * np.asarray(size)
    else:
        lo, span = domain.min(axis=0), np.ptp(domain, axis=0)
        pts = np.zeros((0, 2))
        while len(pts) < blocks:  # draws in batches until enough fall inside (reproducible from seed)
            cand = lo + rng.random((max(64, 2 * blocks), 2)) * span
            pts = np.concatenate([pts, cand[_inside(cand, domain)]])
        pts = pts[:blocks]
    for _ in range(relax):
        v, o, _ = _voronoi_cells(pts, domain)
        _, pts, _ = polygon_properties(v, o)
    pts = pts[morton_order(pts)]
    # neighbours index the same Voronoi vertex, so their copies agree bit for bit
    vertices, offsets, _ = _voronoi_cells(pts, domain)
    if sites:
        return vertices, offsets, pts
    return vertices, offsets


def brick_blocks(origin, brick, courses, bricks_per_course, rows=None):
    """Running-bond wall: even courses hold whole bricks, odd courses start and end with a half
    brick so the wall ends are straight. Each brick carries the joint positions of the courses
    above and below as extra (collinear) vertices, so its edges conform to its neighbours'.
    Bricks are numbered course by course (first_brick). rows: only the courses j0 .. j1 - 1,
    the same bits as in the whole wall."""
    L, H = brick
    W = L * bricks_per_course

    def joints(course):
        if course % 2 == 0:
            return np.arange(bricks_per_course + 1) * L
        inner = L / 2 + np.arange(bricks_per_course) * L
        return np.concatenate([[0.0], inner, [W]])

    xs_all, ys_all, counts = [], [], []
    j0, j1 = (0, courses) if rows is None else rows
    for j in range(j0, j1):  # a course at a time, its bricks at once
        xs = joints(j)
        below = joints(j - 1) if j > 0 else np.empty(0)
        above = joints(j + 1) if j + 1 < courses else np.empty(0)
        yb, yt = j * H, (j + 1) * H
        a, b = xs[:-1], xs[1:]
        # the joints of the courses below and above strictly inside each brick
        b0, b1 = np.searchsorted(below, a, side="right"), np.searchsorted(below, b, side="left")
        t0, t1 = np.searchsorted(above, a, side="right"), np.searchsorted(above, b, side="left")
        nb, nt = b1 - b0, t1 - t0
        cnt = 4 + nb + nt
        start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        X, Y = np.empty(int(cnt.sum())), np.empty(int(cnt.sum()))
        X[start], Y[start] = a, yb  # counter-clockwise from the lower left corner
        rb = np.arange(nb.sum()) - np.repeat(np.cumsum(nb) - nb, nb)
        at = np.repeat(start + 1, nb) + rb
        X[at], Y[at] = below[np.repeat(b0, nb) + rb], yb
        X[start + 1 + nb], Y[start + 1 + nb] = b, yb
        X[start + 2 + nb], Y[start + 2 + nb] = b, yt
        rt = np.arange(nt.sum()) - np.repeat(np.cumsum(nt) - nt, nt)
        at = np.repeat(start + 3 + nb, nt) + rt
        X[at], Y[at] = above[np.repeat(t1 - 1, nt) - rt], yt
        X[start + 3 + nb + nt], Y[start + 3 + nb + nt] = a, yt
        xs_all.append(X)
        ys_all.append(Y)
        counts.append(cnt)
    verts = np.stack([np.concatenate(xs_all), np.concatenate(ys_all)], axis=1) if xs_all else np.zeros((0, 2))
    counts = np.concatenate(counts) if counts else np.zeros(0, np.int64)
    vertices = np.asarray(verts, dtype=float).reshape(-1, 2) + np.asarray(origin)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return vertices, offsets


def first_brick(course, bricks_per_course):
    """Id of the first brick of a course (odd courses hold one brick more: two halves)."""
    return course * bricks_per_course + course // 2
