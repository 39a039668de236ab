"""A mesh file for the regional build's tests (tests/test_region.py, tests/data/region_worker.py):
a 2 x 1 m rectangle of 80 x 40 cells, triangles in the lower half and quads in the upper (some
clockwise), interior nodes jittered by up to 0.15 of the spacing, cells numbered row by row in
each half; two integer cell arrays give groups: "zone" (1, or 2 for x < 0.75) and "hole" (1 on
three triangles and six quads)."""

import meshio
import numpy as np


def write_mesh(path, unshared=False, defect=None):
    """unshared: every cell with nodes of its own (a mesh written cell by cell, whose cells touch
    by coordinates only); defect: "bowtie" (quad 900's corners crossed), "degenerate" (triangle
    1000's corners on a line), "overlap" (an extra triangle over quad 10, with nodes of its own)
    or "sliver" (an extra triangle under a top edge, which check_blocks passes and the shared
    edges refuse)."""
    nx, ny = 80, 40
    x, y = np.meshgrid(np.linspace(0.0, 2.0, nx + 1), np.linspace(0.0, 1.0, ny + 1))
    rng = np.random.default_rng(7)
    jitter = 0.15 * 0.025 * (rng.random((ny + 1, nx + 1, 2)) - 0.5) * 2
    jitter[[0, -1]] = 0.0
    jitter[:, [0, -1]] = 0.0
    pts = np.stack([x + jitter[..., 0], y + jitter[..., 1], np.zeros_like(x)], axis=-1).reshape(-1, 3)
    node = lambda j, i: j * (nx + 1) + i  # noqa: E731
    tris, quads, ztri, zquad = [], [], [], []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = node(j, i), node(j, i + 1), node(j + 1, i + 1), node(j + 1, i)
            if j < ny // 2:
                tris += [[a, b, c], [a, c, d]] if (i + j) % 2 else [[a, b, d], [b, c, d]]
                ztri += [1 + (i < 30)] * 2
            else:
                quads.append([a, b, c, d] if (i + j) % 3 else [d, c, b, a])  # some clockwise
                zquad.append(1 + (i < 30))
    zt, zq = np.array(ztri), np.array(zquad)
    ht = np.zeros(len(tris), int)
    ht[[100, 101, 1500]] = 1
    hq = np.zeros(len(quads), int)
    hq[800:806] = 1
    tris, quads = np.array(tris), np.array(quads)
    if defect == "bowtie":
        quads[900] = quads[900][[0, 2, 1, 3]]
    elif defect == "degenerate":
        tris[1000, 2] = tris[1000, 1]
    elif defect == "sliver":  # a triangle 1e-8 m thin under quad 1530's top edge, in its direction
        q = quads[1530]
        xy = pts[q, :2]
        if np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]) < 0:
            q = q[::-1]
        k = next(i for i in range(4) if pts[q[i], 1] == 1.0 and pts[q[(i + 1) % 4], 1] == 1.0)
        c, d = q[k], q[(k + 1) % 4]
        pts = np.concatenate([pts, [0.5 * (pts[c] + pts[d]) - np.array([0.0, 1e-8, 0.0])]])
        tris = np.concatenate([tris, [[c, d, len(pts) - 1]]])
        zt, ht = np.append(zt, 1), np.append(ht, 0)
    elif defect == "overlap":
        c = pts[quads[10]].mean(axis=0)
        pts = np.concatenate([pts, c + np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]])])
        tris = np.concatenate([tris, [[len(pts) - 3, len(pts) - 2, len(pts) - 1]]])
        zt, ht = np.append(zt, 1), np.append(ht, 0)
    if unshared:
        pts = np.concatenate([pts[tris.ravel()], pts[quads.ravel()]])
        tris = np.arange(tris.size).reshape(-1, 3)
        quads = tris.size + np.arange(quads.size).reshape(-1, 4)
    meshio.write_points_cells(str(path), pts, [("triangle", tris), ("quad", quads)],
                              cell_data={"zone": [zt, zq], "hole": [ht, hq]})
