"""Blocks from a mesh file (meshio: Gmsh .msh, VTK, VTU, ...): every 2D cell becomes a block.

Selections by group: Gmsh physical names (field_data), or an integer cell-data array as
"ARRAY=VALUE" for any format (e.g. "gmsh:physical=3", "material=2").
"""

import contextlib
import io

import numpy as np

from ..errors import CaseError
from .edges import block_edges

_2D = ("triangle", "quad", "polygon")


def read_mesh_blocks(path, scale=1.0, source=None, key="geometry.file"):
    """(vertices, offsets, groups) of the mesh's 2D cells, each counter-clockwise."""
    import meshio

    source = source or path
    said = io.StringIO()
    try:  # meshio prints some of its refusals and then calls sys.exit: both become the one line
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            mesh = meshio.read(path)
    except FileNotFoundError:
        raise CaseError(source, key, f"mesh file {path} does not exist") from None
    except (Exception, SystemExit) as exc:  # meshio raises many types for unreadable files
        why = " ".join(said.getvalue().split()) or str(exc) or type(exc).__name__
        raise CaseError(source, key, f"mesh file {path} cannot be read by meshio: {why}") from None
    pts = np.asarray(mesh.points, dtype=float)
    if not np.isfinite(pts).all():
        raise CaseError(source, key, f"mesh file {path} has non-finite node coordinates (nan or inf)")
    if pts.shape[1] > 2 and np.ptp(pts[:, 2]) > 1e-12 * max(np.ptp(pts[:, :2]), 1.0):
        raise CaseError(source, key, f"mesh file {path} is not planar: blocks are 2D, z must be constant")
    pts = pts[:, :2] * scale

    polys, block_of_cell = [], []
    cell_arrays = {}
    first = 0
    for bi, cb in enumerate(mesh.cells):
        if not cb.type.startswith(_2D):
            continue
        data = cb.data
        if isinstance(data, list):  # variable-size polygons
            conn = [np.asarray(c) for c in data]
        else:
            conn = list(np.asarray(data))
        polys.extend(conn)
        for name, arrays in mesh.cell_data.items():
            arr = np.asarray(arrays[bi])
            if np.issubdtype(arr.dtype, np.integer) and arr.ndim == 1:
                cell_arrays.setdefault(name, []).append(arr)
        block_of_cell.append((bi, first, first + len(conn)))
        first += len(conn)
    if not polys:
        raise CaseError(source, key, f"mesh file {path} has no 2D cells (triangles, quads or polygons)")

    counts = np.array([len(c) for c in polys], dtype=np.int64)
    flat = np.concatenate(polys).astype(np.int64)
    vertices = pts[flat]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    # orient every cell counter-clockwise (meshes often come with mixed orientation)
    owner, _, nxt = block_edges(vertices, offsets)
    cross = vertices[:, 0] * vertices[nxt, 1] - vertices[nxt, 0] * vertices[:, 1]
    signed = np.bincount(owner, weights=cross, minlength=len(polys))
    for b in np.flatnonzero(signed < 0):
        s, e = offsets[b], offsets[b + 1]
        vertices[s:e] = vertices[s:e][::-1]

    groups = {}
    ncell = len(polys)
    for name, parts in cell_arrays.items():
        if sum(len(p) for p in parts) != ncell:
            continue
        arr = np.concatenate(parts)
        for v in np.unique(arr):
            groups[f"{name}={int(v)}"] = np.flatnonzero(arr == v)
    tags = cell_arrays.get("gmsh:physical")
    if tags is not None and sum(len(p) for p in tags) == ncell:
        arr = np.concatenate(tags)
        for gname, (tag, dim) in getattr(mesh, "field_data", {}).items():
            if int(dim) == 2:
                groups[gname] = np.flatnonzero(arr == int(tag))
    return vertices, offsets, groups
