"""A rank's region of the model, built without building the rest of the scene.

Rank r of P owns the blocks with ids in [N r / P, N (r + 1) / P) (the output's ranges, io/frames;
ids run along a Z-order curve, so a range is a compact region). It generates those blocks, and
the ones around them, from the generator alone: a tiled Voronoi tessellation's nearby tiles
(geometry/voronoi_tiles.voronoi_region), a grid's neighbouring rows, a brick wall's neighbouring
courses; a mesh file's cells come from rank 0, which reads it (_mesh_regions). It keeps its own blocks and
their bond partners (the ghosts), and the bonds with an own block. Every value it computes for
them is computed from the same inputs, in the same order, as the global build (model/build.py)
computes it, so each row equals the global model's row bit for bit, for any rank count:
  - block ids are the generator's;
  - bonds are ordered by (a, b) as find_shared_edges orders them, so a bond's global id is the
    count of bonds before it: an exclusive scan of each rank's count of bonds with an own block
    a, sent to the rank of b where b is a ghost there;
  - a selection's emptiness, a point load's block (the lowest id containing the point) and an
    initial velocity's mean centre are decided collectively, so every rank raises the same error
    or takes the same value;
  - linear elements' sites (model/bonds.linear_sites) are decided in the same rounds as the
    whole scene's, each rank for its own blocks, which are ghosts elsewhere (_region_sites);
  - [[delete]] removes cells of the region one by one (_region_deletes); a rank owns the blocks
    kept of its share of the generated ids, renumbered by a scan of the kept counts, and its
    ghosts' new ids come from their owners (_partner_ids); a mesh's rank 0 removes them from the
    whole mesh before it sends the regions.
Used for bonded scenes of generated or meshed blocks without contacts (regional), of rigid blocks
or linear elements, with holes or without, and for contact scenes of the same generators: loose
blocks, rigid or linear (point and edge loads included), and bonded blocks whose bonds break
(strengths) or that joints cut. In a contact scene the contact rebuilds move each block of a
rank's share to the rank of its region with its static rows, loads and the bonds of which it is
block a (parallel/store.py), so that no rank ever holds the scene; a restart reads its share's
states, its bonds' and the pairs they own from the checkpoint's parts and moves them the same
way. A bonded contact scene also needs, per own block, the joints' cuts (model/build.joint_cut
on the cells around it, a joint that cuts no bond refused over all ranks) and its corner pairs
(blocks that share a vertex and no bond), found on the cells generated around it. Explicit
[[block]] lists are built whole on every rank (build_model).
"""

import numpy as np
from mpi4py import MPI

from ..errors import CaseError, raised_together
from ..geometry.edges import Edges, find_shared_edges
from ..geometry.generators import brick_blocks, disc_polygon, first_brick, grid_blocks, rectangle
from ..geometry.polygons import check_blocks, polygon_properties
from ..geometry.voronoi_tiles import tile_layout, voronoi_region
from ..physics.contact.broadphase import corner_pairs
from ..physics.contact.parameters import contact_table
from ..physics.stage import slot_ranges
from .bonds import build_bonds, build_linear_bonds, first_sites, sites_fall_back
from .build import (Model, _point_in_block, bond_strength, gravity_of, has_strength, in_box, interface_modulus,
                    joint_cut, linear_element, supports_and_loads)


def _domain_of(g):
    if g["kind"] == "bricks":
        L, H = g["brick"]
        return rectangle(g["origin"], (L * g["bricks_per_course"], H * g["courses"])), True
    if g["kind"] == "voronoi":
        return rectangle(g["origin"], g["size"]), True
    sides = g["sides"] or 4 * max(4, int(round(1.5 * np.sqrt(np.pi * g["blocks"]))))
    return disc_polygon(g["center"], g["radius"], sides), False


def regional(case, size):
    """Whether this scene is built by region on `size` ranks: generated or meshed blocks (a grid,
    a brick wall, a Voronoi tessellation of more than one tile or a mesh file, with or without
    [[delete]]), rigid or linear elements, without explicit blocks; bonded without strength or
    joints (nothing moves between ranks), or loose, or bonded with strength or joints (bonds
    break, joints open, blocks move), whose static rows (loads, elements and bonds included)
    then travel with them (parallel/store.py). A restart is built the same way."""
    g = case["geometry"]
    if size < 2 or g["kind"] not in ("grid", "voronoi", "voronoi_disc", "bricks", "mesh"):
        return False
    if g["kind"] != "mesh" and _generated(g) < 64 * size:
        return False  # a region per rank, each with blocks of its own (a mesh's count: build_region_model)
    if case["blocks"]:
        return False
    if g["kind"] in ("voronoi", "voronoi_disc"):
        domain, _ = _domain_of(g)
        return tile_layout(domain, g["blocks"]).count > 1
    return True


def _generated(g):
    """The count of the generator's blocks."""
    if g["kind"] == "grid":
        return g["cells"][0] * g["cells"][1]
    if g["kind"] == "bricks":
        return first_brick(g["courses"], g["bricks_per_course"])
    return g["blocks"]


def global_median(comm, x):
    """The median of the values x of all ranks (np.median's: the mean of the two middle ones for
    an even count), exactly, from reductions: the bracket of each middle rank is narrowed until
    few values remain in it, and those are gathered."""
    n = comm.allreduce(len(x))
    ks = sorted({(n - 1) // 2, n // 2})
    out = []
    for k in ks:
        lo = comm.allreduce(float(x.min()) if len(x) else np.inf, op=MPI.MIN)
        hi = comm.allreduce(float(x.max()) if len(x) else -np.inf, op=MPI.MAX)
        below = 0  # values < lo; the k-th smallest lies in [lo, hi]
        while True:
            if lo == hi:
                out.append(lo)
                break
            inside = x[(x >= lo) & (x <= hi)]
            if comm.allreduce(len(inside)) <= 4096:
                vals = np.sort(np.concatenate(comm.allgather(inside)))
                out.append(vals[k - below])
                break
            mid = 0.5 * (lo + hi)
            mid = lo if mid >= hi else mid  # adjacent floats
            left = comm.allreduce(int(((x >= lo) & (x <= mid)).sum()))
            if k - below < left:
                hi = mid
            else:
                below += left
                lo = float(np.nextafter(mid, np.inf))
    return float(np.mean(out)) if len(out) == 2 else float(out[0])


def _region_cells(case, lo, hi):
    """(vertices, offsets, generators or None, ids) of blocks lo..hi-1 and enough around them for
    their neighbours (a mesh's: _mesh_regions)."""
    g = case["geometry"]
    if g["kind"] == "grid":
        nx, ny = g["cells"]
        r0, r1 = max(0, lo // nx - 1), min(ny, (hi - 1) // nx + 2)
        v, o = grid_blocks(g["origin"], g["size"], g["cells"], rows=(r0, r1))
        return v, o, None, np.arange(r0 * nx, r1 * nx, dtype=np.int64)
    if g["kind"] == "bricks":  # its courses and one more on either side
        bpc, courses = g["bricks_per_course"], g["courses"]
        starts = first_brick(np.arange(courses + 1), bpc)
        c0 = max(0, int(np.searchsorted(starts, lo, side="right")) - 2)
        c1 = min(courses, int(np.searchsorted(starts, hi - 1, side="right")) + 1)
        v, o = brick_blocks(g["origin"], g["brick"], courses, bpc, rows=(c0, c1))
        return v, o, None, np.arange(starts[c0], starts[c1], dtype=np.int64)
    domain, rect = _domain_of(g)
    return voronoi_region(domain, g["blocks"], lo, hi, g["seed"], g["relax"], rectangle=rect)


MESH_TAG = 41


def _mesh_regions(case, comm):
    """Rank 0 reads the mesh file, removes the [[delete]]d cells, checks the ones kept and finds
    their shared edges (model/build: _deleted, check_blocks, find_shared_edges, so with the whole
    build's errors; the last one's is returned, to be raised where the whole build raises it).
    It then sends each rank the cells of its share of the ids and every cell that shares a
    welded node with one of them (the whole build's nodes), which holds every partner an edge can
    have, with their groups. Returns (vertices, offsets, ids, {group: rows of the cells sent}, the
    count of cells, the shared edges' error or None), or None on every rank where the mesh has
    fewer than 64 cells a rank (built whole). Rank 0 holds the whole mesh while it reads and
    sends (its cells' vertices, their nodes and the node-to-cell lists, one rank's message at a
    time); the others only their cells. Set-up only."""
    from ..geometry.edges import block_edges, welded_vertices
    from ..geometry.meshes import read_mesh_blocks
    from ..geometry.polygons import check_blocks
    from .build import _deleted
    g, src = case["geometry"], case["source"]
    rank, size = comm.rank, comm.size
    got = None
    if rank == 0:
        try:
            v, o, groups = read_mesh_blocks(g["file"], g["scale"], source=src)
            if case["deletes"]:
                v, o, groups, _ = _deleted(case, v, o, groups, None)
            check_blocks(v, o, src, "geometry")
            _, e0, e1 = block_edges(v, o)
            nodes = welded_vertices(v, e0, e1)
            del e0, e1
            try:
                find_shared_edges(v, o, src, vid=nodes)
                later = None
            except CaseError as exc:
                later = (exc.source, exc.key, exc.message)
            got = (len(o) - 1, list(groups), later)
        except CaseError as exc:
            got = (exc.source, exc.key, exc.message)
    got = comm.bcast(got, root=0)
    if isinstance(got[0], str):
        raise CaseError(*got)
    n, names, later = got
    if n < 64 * size:
        return None  # no region per rank with blocks of its own
    if rank != 0:
        return comm.recv(source=0, tag=MESH_TAG) + (n, later)
    bounds = (np.arange(size + 1, dtype=np.int64) * n) // size
    cell = np.repeat(np.arange(n, dtype=np.int64), np.diff(o))
    by_node = np.argsort(nodes, kind="stable")  # node -> its cells (CSR over the sorted vertices)
    node_ptr = np.concatenate([[0], np.cumsum(np.bincount(nodes, minlength=int(nodes.max()) + 1))])
    mine = None
    for r in range(size):
        lo, hi = int(bounds[r]), int(bounds[r + 1])
        touched = np.unique(nodes[o[lo]:o[hi]])
        span = node_ptr[touched + 1] - node_ptr[touched]
        near = np.unique(np.concatenate([np.arange(lo, hi), cell[by_node[np.repeat(node_ptr[touched], span)
                                                                          + slot_ranges(span)]]]))
        msg = (*_subset(v, o, near), near, {k: _rows_in(near, groups[k]) for k in names})
        if r == 0:
            mine = msg
        else:
            comm.send(msg, dest=r, tag=MESH_TAG)
    return mine + (n, later)


def _rows_in(ids, members):
    """Rows of the sorted `ids` that are among the sorted `members`."""
    at = np.searchsorted(ids, members)
    hit = at < len(ids)
    hit[hit] = ids[at[hit]] == members[hit]
    return at[hit].astype(np.int64)


def _kept_rows(rows, keep, n):
    """The rows (ascending) among n that `keep` (ascending rows) keeps, renumbered as keep's."""
    new = np.full(n, -1, np.int64)
    new[keep] = np.arange(len(keep))
    out = new[rows]
    return out[out >= 0]


def _weld_tolerance(comm, v, o):
    """The whole scene's weld tolerance (geometry/edges.weld_tolerance) from the regions': the
    smallest over all ranks' cells, which together hold every cell."""
    from ..geometry.edges import block_edges, weld_tolerance
    _, e0, e1 = block_edges(v, o)
    tol = comm.allreduce(weld_tolerance(v, e0, e1) or np.inf, op=MPI.MIN)  # 0: no edge of positive length
    return tol if np.isfinite(tol) else 0.0


def _subset(v, o, rows):
    """The polygons `rows` of (vertices, offsets)."""
    counts = np.diff(o)[rows]
    return v[np.repeat(o[rows], counts) + slot_ranges(counts)], np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def _all_ok(comm, ok, what):
    """A check of the regional build that every rank passes, or all stop together."""
    bad = [r for r, o in enumerate(comm.allgather(bool(ok))) if not o]
    if bad:
        raise RuntimeError(f"regional build on rank {bad[0]}: {what}")


def _region_sites(comm, v, o, centroid, gen, a, b, p, q, kappa, ids, own, owner):
    """The linear elements' sites of a region's rows, those of the whole scene (bonds.linear_sites)
    bit for bit: the same rounds, each finding every pair that falls back with the sites of the
    round before. A rank holds every pair of its own blocks, so it decides their sites; after each
    round it sends the ranks that hold them as ghosts (the owners of their partners) the ones
    that fell back (collective; set-up only)."""
    site = first_sites(v, o, centroid, np.zeros(len(ids), np.int64), gen)
    cross_a, cross_b = own[a] & ~own[b], own[b] & ~own[a]
    blk = np.concatenate([a[cross_a], b[cross_b]])  # own blocks that are ghosts on the partner's rank
    to = owner[np.concatenate([b[cross_a], a[cross_b]])]
    while True:
        bad = sites_fall_back(site, centroid, a, b, p, q, kappa)
        if not comm.allreduce(int(bad.any())):
            return site
        hit = np.zeros(len(ids), bool)
        hit[a[bad]] = hit[b[bad]] = True
        site[hit] = centroid[hit]
        sent = hit[blk]
        got = np.concatenate(comm.alltoall([ids[blk[sent & (to == r)]] for r in range(comm.size)]))
        rows = np.minimum(np.searchsorted(ids, got), len(ids) - 1).astype(np.int64)
        _all_ok(comm, np.array_equal(ids[rows], got), "a ghost whose site fell back is not in the region")
        site[rows] = centroid[rows]


def _reaches_far_enough(comm, g, boundary, own):
    """Collective: an own block's (own: per block) edge without a partner must lie on the scene's
    boundary, else the region's generation missed a neighbour."""
    sel = own[boundary.block]
    mid = 0.5 * (boundary.p[sel] + boundary.q[sel])
    domain = _domain_of(g)[0] if g["kind"] != "grid" else rectangle(g["origin"], g["size"])
    e = np.roll(domain, -1, axis=0) - domain
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    off = np.abs(((mid[:, None, :] - domain[None, :, :]) * nrm[None, :, :]).sum(axis=2)).min(axis=1) \
        if len(mid) else np.zeros(0)
    span = float(np.ptp(domain, axis=0).max())
    _all_ok(comm, not (off > 1e-9 * span).any(), "an own block's edge has no neighbour inside the scene (the "
            "region's generation reached too short)")


def _group_rows(groups, name, src, key):
    """A mesh group's rows (model/build.select_blocks' error where it has none of that name)."""
    if name not in groups:
        known = ", ".join(sorted(groups)) or "none (only mesh files define groups)"
        raise CaseError(src, f"{key}.group", f"unknown group {name!r}; groups: {known}")
    return groups[name]


def _region_deletes(case, comm, v, o, ids, lo, hi, n):
    """Which of the region's generated cells the [[delete]] entries remove (model/build._deleted:
    by centroid, id before the removal or point; a generator makes no groups), each cell decided
    alone; the checks that an entry
    selects something and that something is left are decided over the ranks' own cells (ids lo..hi-1
    of the n generated), so every rank raises the same error."""
    src = case["source"]
    _, centroid, _ = polygon_properties(v, o)
    own = (ids >= lo) & (ids < hi)
    gone = np.zeros(len(ids), bool)
    for i, d in enumerate(case["deletes"]):
        sel, key = d["select"], f"delete[{i}].select"
        if "ids" in sel:
            want = np.unique(np.asarray(sel["ids"], dtype=np.int64))
            if want.max() >= n:
                raise CaseError(src, f"{key}.ids", f"block id {int(want.max())} does not exist "
                                f"(the scene has blocks 0..{n - 1})")
            hit = np.isin(ids, want)
        elif "all" in sel:
            hit = np.ones(len(ids), bool)
        elif "box" in sel:
            hit = np.zeros(len(ids), bool)
            hit[in_box(sel["box"], centroid)] = True
        elif "points" in sel:
            hit = np.zeros(len(ids), bool)
            for pt in sel["points"]:
                inside = _point_in_block(v, o, pt)
                if comm.allreduce(int(own[inside].sum())) == 0:
                    raise CaseError(src, f"{key}.points", f"point {pt} lies in no block")
                hit[inside] = True
        else:  # a generator makes no groups
            _group_rows({}, sel["group"], src, key)
        if comm.allreduce(int((hit & own).sum())) == 0:
            raise CaseError(src, key, f"selects no block ({sel})")
        gone |= hit
    if comm.allreduce(int((~gone & own).sum())) == 0:
        raise CaseError(src, "delete", "removes every block of the geometry")
    return gone


def _partner_ids(comm, ids, old_ids, own, a, b, owner):
    """The ids after the removal of the region's cells: own ones given (ids), the others (-1)
    from the ranks that own them, which send each of their own blocks to the ranks of its bond
    partners (where it is a ghost: the bonds are the same pairs on both sides). Set-up only."""
    size = comm.size
    cross = own[a] != own[b]
    mine = np.where(own[a], a, b)[cross]
    theirs = np.where(own[a], b, a)[cross]
    to = owner[theirs]
    send = [np.stack([old_ids[mine[to == r]], ids[mine[to == r]]], axis=1) for r in range(size)]
    got = np.concatenate(comm.alltoall(send), axis=0)
    out = ids.copy()
    at = np.minimum(np.searchsorted(old_ids, got[:, 0]), len(old_ids) - 1)
    _all_ok(comm, np.array_equal(old_ids[at], got[:, 0]), "a block sent as a ghost is not in the region")
    out[at] = got[:, 1]
    partners = np.unique(theirs)
    _all_ok(comm, (out[partners] >= 0).all(), "a ghost's id after the [[delete]] removal has not arrived")
    return out


def build_region_model(case, comm):
    """This rank's region of the model (see the module's docstring); None on every rank where
    [[delete]] leaves some rank's range with fewer than 16 blocks, or a mesh has fewer than 64
    cells a rank (the scene is then built whole)."""
    src, g = case["source"], case["geometry"]
    rank, size = comm.rank, comm.size
    mesh = g["kind"] == "mesh"
    groups = {}  # a mesh's groups: the rows of their cells
    later = None  # a mesh's shared edges' error, raised where the whole build raises it
    if mesh:  # its [[delete]]s done and its cells checked by rank 0 (_mesh_regions)
        cells = _mesh_regions(case, comm)
        if cells is None:
            return None
        v, o, ids, groups, n, later = cells
        gen = None
    else:
        n = _generated(g)
    bounds = (np.arange(size + 1, dtype=np.int64) * n) // size
    lo, hi = int(bounds[rank]), int(bounds[rank + 1])
    err = None
    if not mesh:
        try:
            v, o, gen, ids = _region_cells(case, lo, hi)
        except RuntimeError as exc:
            v = o = gen = ids = None
            err = str(exc)
    errs = [e for e in comm.allgather(err) if e is not None]
    if errs:
        raise CaseError(src, "geometry", errs[0])

    deletes = bool(case["deletes"]) and not mesh
    if deletes:
        # a tessellation's generation reached far enough (checked on the cells as generated: a
        # deleted block leaves its neighbours' edges unshared; a grid's or a wall's takes the rows
        # or courses around its own by construction, and most of a grid may be deleted: 6.5 million
        # cells a rank for the 10^6 slump, 20 s), then the [[delete]] entries, ids renumbered
        if g["kind"] in ("voronoi", "voronoi_disc"):
            tol = _weld_tolerance(comm, v, o)
            *_, boundary = raised_together(comm, lambda: find_shared_edges(v, o, src, tol=tol))
            _reaches_far_enough(comm, g, boundary, (ids >= lo) & (ids < hi))
        gone = _region_deletes(case, comm, v, o, ids, lo, hi, n)
        v, o = _subset(v, o, np.flatnonzero(~gone))
        gen = gen[~gone] if gen is not None else None
        kept = int((~gone[(ids >= lo) & (ids < hi)]).sum())
        if comm.allreduce(int(kept < 16), op=MPI.MAX):
            return None  # a rank's range is (almost) all deleted: no region of its own
        counts = np.array(comm.allgather(kept), np.int64)
        old_ids, old_bounds = ids[~gone], bounds
        bounds = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        n = int(bounds[-1])
        own_old = (old_ids >= lo) & (old_ids < hi)
        ids = np.full(len(old_ids), -1, np.int64)
        ids[own_old] = bounds[rank] + np.arange(kept)
        lo, hi = int(bounds[rank]), int(bounds[rank + 1])

    # the own blocks and their bond partners, and the bonds with an own block (in (a, b) order,
    # which keeping rows in id order keeps); vertices welded as the whole scene welds them
    tol = _weld_tolerance(comm, v, o)
    if later is None:
        a, b, p, q, boundary = raised_together(comm, lambda: find_shared_edges(v, o, src, tol=tol))
        if not deletes and not mesh:  # (a [[delete]] scene checked it on its cells as generated)
            _reaches_far_enough(comm, g, boundary, (ids >= lo) & (ids < hi))
    else:  # no bonds: only what the whole build checks before its shared edges is left to do
        a = b = np.zeros(0, np.int64)
        p = q = np.zeros((0, 2))
        boundary = Edges(np.zeros(0, np.int64), p, q)
    own = (ids >= lo) & (ids < hi)
    block_size = None  # the median block size (model.size), where the joints need it before the model
    if case["joints"]:  # no bond across a joint (model/build.joint_cut, on the cells around the own ones)
        area0, centroid0, _ = polygon_properties(v, o)
        block_size = float(np.sqrt(global_median(comm, area0[own])))
        cut = raised_together(comm, lambda: joint_cut(case, groups, a, b, p, q, block_size, centroid0,
                                                      count=lambda sel: comm.allreduce(int((sel & own[a]).sum()))))
        a, b, p, q = a[~cut], b[~cut], p[~cut], q[~cut]
    if not g["bonded"]:  # loose blocks: no bonds, no ghosts (the contact rebuilds bring theirs)
        a = b = np.zeros(0, np.int64)
        p = q = np.zeros((0, 2))
    breaks = g["bonded"] and (has_strength(case) or bool(case["joints"]))  # bonds, and contacts
    ca = cb = np.zeros(0, np.int64)
    if breaks:  # the corner pairs of own blocks (a shared vertex, no bond), from the cells around them
        ck = corner_pairs(v, o, np.sort(a * len(ids) + b))
        ca, cb = ck // len(ids), ck % len(ids)
        near_own = own[ca] | own[cb]
        ca, cb = ca[near_own], cb[near_own]
    if deletes:  # the partners' new ids from their ranks (rows stay in id order: it is monotone)
        ids = _partner_ids(comm, ids, old_ids, own, np.concatenate([a, ca]), np.concatenate([b, cb]),
                           np.searchsorted(old_bounds, old_ids, side="right") - 1)
    corner_keys = np.sort(ids[ca[own[ca]]] * n + ids[cb[own[ca]]])  # those this rank's blocks carry (lo own)
    keep = own[a] | own[b]
    a, b, p, q = a[keep], b[keep], p[keep], q[keep]
    near = own.copy()
    near[a] = near[b] = True
    rows = np.flatnonzero(near)
    new = np.full(len(ids), -1, np.int64)
    new[rows] = np.arange(len(rows))
    a, b = new[a], new[b]
    mine = own[boundary.block]
    boundary = type(boundary)(new[boundary.block[mine]], boundary.p[mine], boundary.q[mine])
    groups = {k: _kept_rows(r, rows, len(ids)) for k, r in groups.items()}
    v, o = _subset(v, o, rows)
    ids = ids[rows]
    gen = gen[rows] if gen is not None else None
    own = (ids >= lo) & (ids < hi)
    if not mesh:  # (rank 0 checked a mesh's cells, all of them)
        raised_together(comm, lambda: check_blocks(v, o, src, "geometry"))
    area, centroid, polar = polygon_properties(v, o)
    nb = len(area)
    own_rows = np.flatnonzero(own)

    names = list(case["materials"])
    material = np.full(nb, names.index(g["material"]), dtype=np.int64)

    def select(sel, key):
        if "ids" in sel:
            want = np.unique(np.asarray(sel["ids"], dtype=np.int64))
            if want.max() >= n:
                raise CaseError(src, f"{key}.ids", f"block id {int(want.max())} does not exist "
                                f"(the scene has blocks 0..{n - 1})")
            found = np.flatnonzero(np.isin(ids, want))
        elif "all" in sel:
            found = np.arange(nb)
        elif "box" in sel:
            found = in_box(sel["box"], centroid)
        elif "points" in sel:
            hits = [_point_in_block(v, o, pt) for pt in sel["points"]]
            for pt, h in zip(sel["points"], hits):
                if comm.allreduce(int(np.isin(h, own_rows).sum())) == 0:
                    raise CaseError(src, f"{key}.points", f"point {pt} lies in no block")
            found = np.unique(np.concatenate(hits))
        else:
            found = _group_rows(groups, sel["group"], src, key)
        if comm.allreduce(int(own[found].sum())) == 0:
            raise CaseError(src, key, f"selects no block ({sel})")
        return found

    def locate(point, key):
        inside = _point_in_block(v, o, point)
        inside = inside[own[inside]]
        best = comm.allreduce(int(ids[inside].min()) if inside.size else n, op=MPI.MIN)
        if best == n:
            raise CaseError(src, key, f"point {point} lies in no block")
        return int(np.searchsorted(ids, best)) if lo <= best < hi else None

    def mean_of(c, rows_sel):
        mine_sel = rows_sel[own[rows_sel]]
        return np.concatenate(comm.allgather(c[mine_sel]), axis=0).mean(axis=0)

    def name_of(rows_sel):
        return np.concatenate(comm.allgather(ids[rows_sel[own[rows_sel]]])).astype(np.int64)

    for i, reg in enumerate(case["material_regions"]):
        material[raised_together(comm, lambda: select(reg["select"], f"material_region[{i}].select"))] = names.index(reg["material"])
    E = np.array([case["materials"][m]["E"] for m in names])[material]
    nu = np.array([case["materials"][m]["nu"] for m in names])[material]
    rho = np.array([case["materials"][m]["rho"] for m in names])[material]
    t = case["model"]["thickness"]
    mass = np.stack([rho * t * area, rho * t * area, rho * t * polar])
    bad = not (np.isfinite(mass).all() and (mass > 1e-150).all() and (mass < 1e150).all())
    if comm.allreduce(int(bad)):
        lo_rho = comm.allreduce(float(rho[own].min()) if own.any() else np.inf, op=MPI.MIN)
        hi_rho = comm.allreduce(float(rho[own].max()) if own.any() else -np.inf, op=MPI.MAX)
        raise CaseError(src, "materials.rho", f"with [model] thickness = {t:g} m the block masses and inertias "
                        f"rho t A, rho t J fall outside 1e-150 .. 1e150 (rho from {lo_rho:g} to {hi_rho:g} "
                        "kg/m^3): use physical values")
    if later is not None:
        raise CaseError(*later)
    element = None
    if case["model"]["element"] == "linear":
        part = np.zeros(nb, np.int64)
        site = _region_sites(comm, v, o, centroid, gen, a, b, p, q, interface_modulus(case, E, nu), ids, own,
                             np.searchsorted(bounds, ids, side="right") - 1)
        element = raised_together(comm, lambda: linear_element(case, v, o, centroid, E, nu, rho, area, part, gen,
                                                               (a, b, p, q), site=site))
        mass[2] = element.m4[:, 0, 0]
        bonds = raised_together(comm, lambda: build_linear_bonds(a, b, p, q, centroid, element.sites,
                                                                 element.kappa, t, src))
    else:
        bonds = raised_together(comm, lambda: build_bonds(a, b, p, q, centroid, E, nu, case["model"]["formulation"],
                                                          case["model"]["penalty"], t, src))
    springs = np.concatenate([bonds.kn, bonds.ks, bonds.weight * bonds.kn])
    if comm.allreduce(int(not np.isfinite(springs).all())):
        top = comm.allreduce(float(E[own].max()) if own.any() else 0.0, op=MPI.MAX)
        raise CaseError(src, "model.penalty", f"the bond springs overflow (penalty = {case['model']['penalty']:g}, "
                        f"thickness = {t:g}, E up to {top:g} Pa): use physical values")
    def worst_bond(local):  # the largest ratio over the ranks, then the lowest (a, b), as the whole build's argmax
        found = [w for w in comm.allgather(local) if w is not None]
        return min(found, key=lambda w: (-w[0], w[1], w[2])) if found else None

    strength = bond_strength(case, names, material, bonds, ids, mine=own[a], reduce=worst_bond) \
        if g["bonded"] and has_strength(case) else None

    # global bond ids: the bonds of own blocks a, counted before; those of ghost a from a's rank
    owner = np.searchsorted(bounds, ids, side="right") - 1
    mine_b = own[a]
    first = comm.exscan(int(mine_b.sum())) or 0
    gid = np.full(len(a), -1, np.int64)
    gid[mine_b] = first + np.arange(int(mine_b.sum()))
    send = [np.zeros((0, 3), np.int64) for _ in range(size)]
    out_b = mine_b & (owner[b] != rank)
    for s in np.unique(owner[b[out_b]]):
        k = out_b & (owner[b] == s)
        send[int(s)] = np.stack([ids[a[k]], ids[b[k]], gid[k]], axis=1)
    got = np.concatenate(comm.alltoall(send), axis=0)
    need = np.flatnonzero(~mine_b)
    if need.size:
        key_got = got[:, 0] * n + got[:, 1]
        order = np.argsort(key_got)
        key = ids[a[need]] * n + ids[b[need]]
        at = np.searchsorted(key_got[order], key)
        ok = not ((at >= len(order)).any() or (key_got[order][np.minimum(at, len(order) - 1)] != key).any())
    else:
        ok = True
    _all_ok(comm, ok, "a ghost's bond has no id from its owner")
    if need.size:
        gid[need] = got[order[at], 2]
    bonds.gid = gid
    nbonds = comm.allreduce(int(mine_b.sum()))
    bond_bounds = np.concatenate([[0], np.cumsum(comm.allgather(int(mine_b.sum())))]).astype(np.int64)
    vertex_bounds = np.concatenate([[0], np.cumsum(comm.allgather(int(np.diff(o)[own].sum())))]).astype(np.int64)

    free, support, pgroup, pvel, functions, loads, v0 = supports_and_loads(
        case, centroid, boundary, lambda sel, key: raised_together(comm, lambda: select(sel, key)),
        lambda point, key: locate(point, key), count=lambda k: comm.allreduce(int(k)), mean_of=mean_of,
        name_of=name_of)
    gravity, gravity_function = gravity_of(case, functions)
    model = Model(case=case, vertices=v, offsets=o, area=area, centroid=centroid, mass=mass, material=material,
                  material_names=names, E=E, nu=nu, groups={k: ids[r[own[r]]] for k, r in groups.items()},
                  bonds=bonds, boundary=boundary, free=free,
                  prescribed_group=pgroup, prescribed_velocity=pvel, support=support,
                  support_names=[e["name"] for e in case["fixed"] + case["prescribed_velocity"]], gravity=gravity,
                  gravity_function=gravity_function, loads=loads, functions=functions, velocity0=v0,
                  part=np.zeros(nb, np.int64), strength=strength, element=element, gid=ids,
                  contacts=None if g["bonded"] and not breaks else contact_table(
                      names, case["contact"], case["contact_pairs"], case["contact"]["margin"]),
                  scene={"blocks": n, "bonds": nbonds, "vertices": int(vertex_bounds[-1]), "block_bounds": bounds,
                         "bond_bounds": bond_bounds, "vertex_bounds": vertex_bounds,
                         "loads": comm.allreduce(int(loads.count)),
                         "constrained": bool(comm.allreduce(int(not free[:, own].all()))),
                         "moving": bool(comm.allreduce(int((pgroup[own] >= 0).any()))),
                         "corner_keys": corner_keys})
    model.__dict__["size"] = block_size if block_size is not None else float(np.sqrt(global_median(comm, area[own])))
    return model
