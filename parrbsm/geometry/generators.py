"""Built-in block layouts: rectangular grid, seeded Voronoi tessellation, running-bond brick wall.

Each returns (vertices, offsets): CCW convex polygons in CSR form whose neighbours share vertices
exactly, so shared edges can be found by vertex identity (see edges.find_shared_edges).
"""

import numpy as np
from scipy.spatial import Voronoi


def grid_blocks(origin, size, cells):
    """nx x ny rectangles filling [x0, x0 + W] x [y0, y0 + H]; block id = j * nx + i."""
    nx, ny = cells
    xs = origin[0] + np.linspace(0.0, size[0], nx + 1)
    ys = origin[1] + np.linspace(0.0, size[1], ny + 1)
    X, Y = np.meshgrid(xs, ys)  # (ny+1, nx+1)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    i, j = i.ravel(), j.ravel()
    corners = [(j, i), (j, i + 1), (j + 1, i + 1), (j + 1, i)]
    vx = np.stack([X[a, b] for a, b in corners], axis=1)
    vy = np.stack([Y[a, b] for a, b in corners], axis=1)
    vertices = np.stack([vx.ravel(), vy.ravel()], axis=1)
    offsets = np.arange(0, 4 * nx * ny + 1, 4, dtype=np.int64)
    return vertices, offsets


def _voronoi_cells(points, origin, size):
    """Voronoi cells of points inside the rectangle, clipped to it by mirroring the points near
    each side across it (a point's mirror bounds its cell by that side exactly)."""
    x0, y0 = origin
    x1, y1 = origin[0] + size[0], origin[1] + size[1]
    n = len(points)
    spacing = np.sqrt(size[0] * size[1] / n)
    band = min(6.0 * spacing, max(size))
    px, py = points[:, 0], points[:, 1]
    mirrors = []
    for sel, mx, my in (
        (px - x0 < band, 2 * x0 - px, py), (x1 - px < band, 2 * x1 - px, py),
        (py - y0 < band, px, 2 * y0 - py), (y1 - py < band, px, 2 * y1 - py),
    ):
        mirrors.append(np.stack([mx[sel], my[sel]], axis=1))
    vor = Voronoi(np.concatenate([points] + mirrors))
    regions = [vor.regions[r] for r in vor.point_region[:n]]
    counts = np.fromiter((len(r) for r in regions), dtype=np.int64, count=n)
    flat = np.fromiter((v for r in regions for v in r), dtype=np.int64, count=counts.sum())
    if (flat < 0).any():
        raise RuntimeError("unbounded Voronoi cell inside the rectangle")
    cell = np.repeat(np.arange(n), counts)
    xy = vor.vertices[flat]
    # snap round-off on the rectangle's sides so boundary edges are exactly straight
    tol = 1e-9 * max(size)
    xy[:, 0] = np.where(np.abs(xy[:, 0] - x0) < tol, x0, np.where(np.abs(xy[:, 0] - x1) < tol, x1, xy[:, 0]))
    xy[:, 1] = np.where(np.abs(xy[:, 1] - y0) < tol, y0, np.where(np.abs(xy[:, 1] - y1) < tol, y1, xy[:, 1]))
    if (xy[:, 0] < x0 - tol).any() or (xy[:, 0] > x1 + tol).any() or \
            (xy[:, 1] < y0 - tol).any() or (xy[:, 1] > y1 + tol).any():
        raise RuntimeError("Voronoi cell reaches outside the rectangle")
    ang = np.arctan2(xy[:, 1] - points[cell, 1], xy[:, 0] - points[cell, 0])
    order = np.lexsort((ang, cell))
    offsets = np.concatenate([[0], np.cumsum(counts)])
    return xy[order], offsets, flat[order]


def morton_order(points, bits=16):
    """Permutation sorting points along a Z-order curve, so that neighbouring blocks get nearby
    ids and the bond loop reads memory almost sequentially."""
    lo = points.min(axis=0)
    span = np.maximum(np.ptp(points, axis=0), 1e-300)
    ij = np.minimum(((points - lo) / span * (2 ** bits)).astype(np.uint64), 2 ** bits - 1)
    key = np.zeros(len(points), dtype=np.uint64)
    for b in range(bits):
        key |= ((ij[:, 0] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b)
        key |= ((ij[:, 1] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b + 1)
    return np.argsort(key, kind="stable")


def voronoi_blocks(origin, size, blocks, seed=0, relax=0):
    """A random Voronoi tessellation of the rectangle with `blocks` cells, reproducible from `seed`.
    `relax` Lloyd iterations move each generator to its cell's centroid (more uniform cells)."""
    from .polygons import polygon_properties

    rng = np.random.default_rng(seed)
    pts = np.asarray(origin) + rng.random((blocks, 2)) * np.asarray(size)
    for _ in range(relax):
        v, o, _ = _voronoi_cells(pts, origin, size)
        _, pts, _ = polygon_properties(v, o)
    pts = pts[morton_order(pts)]
    # neighbours index the same Voronoi vertex, so their copies agree bit for bit
    vertices, offsets, _ = _voronoi_cells(pts, origin, size)
    return vertices, offsets


def brick_blocks(origin, brick, courses, bricks_per_course):
    """Running-bond wall: even courses hold whole bricks, odd courses start and end with a half
    brick so the wall ends are straight. Each brick carries the joint positions of the courses
    above and below as extra (collinear) vertices, so its edges conform to its neighbours'."""
    L, H = brick
    W = L * bricks_per_course

    def joints(course):
        if course % 2 == 0:
            return np.arange(bricks_per_course + 1) * L
        inner = L / 2 + np.arange(bricks_per_course) * L
        return np.concatenate([[0.0], inner, [W]])

    verts, counts = [], []
    for j in range(courses):
        xs = joints(j)
        below = joints(j - 1) if j > 0 else np.empty(0)
        above = joints(j + 1) if j + 1 < courses else np.empty(0)
        yb, yt = j * H, (j + 1) * H
        for a, b in zip(xs[:-1], xs[1:]):
            bot = [x for x in below if a < x < b]
            top = [x for x in above if a < x < b]
            poly = [(a, yb)] + [(x, yb) for x in bot] + [(b, yb), (b, yt)]
            poly += [(x, yt) for x in reversed(top)] + [(a, yt)]
            verts.extend(poly)
            counts.append(len(poly))
    vertices = np.asarray(verts, dtype=float) + np.asarray(origin)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return vertices, offsets
