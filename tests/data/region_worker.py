"""MPI worker of tests/test_region.py: under mpirun, every rank builds its region of bonded
scenes (model/region.py: a grid, a twice-relaxed tiled Voronoi tessellation of a rectangle, a
Voronoi disc, a brick wall, and some of them of linear elements and with holes) and the whole
scene (model/build.py), and checks that each of its rows (blocks, bonds, supports, initial
velocities, loads, the linear elements' sites, masses and stiffnesses) is the whole model's row
bit for bit and that
it holds its region, not the scene; and the exact distributed median against numpy's. Rank 0
prints one JSON line: per scene, per rank, the fields that differ and the blocks it holds."""

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parrbsm.geometry.generators import voronoi_blocks
from parrbsm.model import bonds, region
from parrbsm.geometry.polygons import polygon_properties
from parrbsm.model.bonds import GAUSS, first_sites, sites_fall_back
from parrbsm.model.build import build_model
from parrbsm.model.case import parse_case
from parrbsm.model.region import build_region_model, global_median, regional
from region_mesh import write_mesh

GEOMETRY = {
    "grid": '[geometry]\nkind = "grid"\nsize = [2.0, 1.0]\ncells = [80, 150]\nmaterial = "rock"\n',
    "voronoi": '[geometry]\nkind = "voronoi"\nsize = [2.0, 1.0]\nblocks = 20000\nseed = 1\nrelax = 2\nmaterial = "rock"\n',
    "disc": '[geometry]\nkind = "voronoi_disc"\ncenter = [1.0, 0.5]\nradius = 1.0\nblocks = 30000\nseed = 2\n'
            'material = "rock"\n',
}
GEOMETRY["bricks"] = ('[geometry]\nkind = "bricks"\norigin = [0.0, 0.0]\nbrick = [0.02, 0.01]\ncourses = 100\n'
                      'bricks_per_course = 100\nmaterial = "rock"\n')
LINEAR = '[model]\nelement = "linear"\n'
GEOMETRY["grid_linear"] = GEOMETRY["grid"] + LINEAR
GEOMETRY["voronoi_linear"] = GEOMETRY["voronoi"] + LINEAR
# holes (model/build._deleted): by centroid, by id (before the removal) and by point, across the
# regions' borders; ids and selections after it are the renumbered ones
HOLES = """
[[delete]]
select = { box = [0.8, 0.2, 1.3, 0.55] }
[[delete]]
select = { ids = [5, 6, 7, 3000, 9999, 10000, 10001] }
[[delete]]
select = { points = [[1.6, 0.8], [0.25, 0.75]] }
"""
GEOMETRY["grid_holes"] = GEOMETRY["grid"] + HOLES
GEOMETRY["bricks_linear_holes"] = GEOMETRY["bricks"] + LINEAR + HOLES
GEOMETRY["voronoi_linear_holes"] = GEOMETRY["voronoi"] + LINEAR + HOLES
# a mesh file (read by rank 0, its cells sent by region: model/region._mesh_regions): triangles in
# the lower half, quads in the upper, nodes jittered; groups from two cell arrays
MESH = Path(tempfile.gettempdir()) / f"parrbsm-region-mesh-{os.getppid()}.vtu"
MESH_GROUPS = """
[[material_region]]
select = { group = "zone=2" }
material = "soft"
[[delete]]
select = { group = "hole=1" }
"""


GEOMETRY["mesh"] = f'[geometry]\nkind = "mesh"\nfile = "{MESH}"\nmaterial = "rock"\n'
GEOMETRY["mesh_linear_holes"] = GEOMETRY["mesh"] + LINEAR + MESH_GROUPS
UNSHARED = MESH.with_name(MESH.stem + "-unshared.vtu")
GEOMETRY["mesh_unshared"] = f'[geometry]\nkind = "mesh"\nfile = "{UNSHARED}"\nmaterial = "rock"\n' + MESH_GROUPS
# the upper part, which holds rank 1's whole range on 2 or 3 ranks, removed: built whole
EMPTIED = '[[delete]]\nselect = { box = [-1.0, 0.3334, 3.0, 2.0] }\n'

REST = """
[materials.rock]
E = 30.0e9
nu = 0.2
rho = 2600.0
[materials.soft]
E = 3.0e9
nu = 0.3
rho = 2000.0
[[material_region]]
select = { box = [0.0, 0.0, 0.6, 0.6] }
material = "soft"
[gravity]
g = [0.0, -9.81]
[[fixed]]
select = { box = [-5.0, -5.0, 5.0, 0.03] }
dofs = ["x", "y"]
[[initial_velocity]]
select = { box = [0.5, 0.4, 1.5, 0.8] }
velocity = [1.0, 0.0]
angular = 2.0
[[point_load]]
at = [0.7, 0.3]
force = [10.0, 5.0]
[[edge_load]]
select = { box = [-5.0, 0.97, 5.0, 5.0] }
traction = [0.0, -1.0e3]
[time]
steps = 10
"""


SKEWED = [False]


def rows_of(offsets, ids):
    counts = np.diff(offsets)[ids]
    return np.repeat(offsets[ids], counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))


def compare(case, comm):
    assert regional(case, comm.size)
    r = build_region_model(case, comm)
    g = build_model(case)
    ids, bg = r.gid, r.bonds.gid
    lo, hi = r.scene["block_bounds"][comm.rank], r.scene["block_bounds"][comm.rank + 1]
    own = (ids >= lo) & (ids < hi)
    loads = np.isin(g.loads.block, ids[own])
    pairs = {
        "vertices": (r.vertices, g.vertices[rows_of(g.offsets, ids)]), "area": (r.area, g.area[ids]),
        "centroid": (r.centroid, g.centroid[ids]), "mass": (r.mass, g.mass[:, ids]),
        "material": (r.material, g.material[ids]), "free": (r.free, g.free[:, ids]),
        "support": (r.support, g.support[:, ids]), "velocity0": (r.velocity0, g.velocity0[:, ids]),
        "bond_a": (ids[r.bonds.a], g.bonds.a[bg]), "bond_b": (ids[r.bonds.b], g.bonds.b[bg]),
        "load_block": (ids[r.loads.block], g.loads.block[loads]), "load_force": (r.loads.force, g.loads.force[loads]),
        "load_arm": (r.loads.arm, g.loads.arm[loads]), "size": (r.size, g.size),
        "counts": ((r.scene["bonds"], r.scene["vertices"], r.scene["loads"], r.scene["constrained"]),
                   (g.bonds.count, len(g.vertices), g.loads.count, not g.free.all())),
    }
    for f in ("normal", "length", "arm_a", "arm_b", "weight", "kn", "ks"):
        pairs["bond_" + f] = (getattr(r.bonds, f), getattr(g.bonds, f)[bg])
    pairs["groups"] = (list(r.groups), list(g.groups))
    for k in g.groups:
        pairs["group " + k] = (r.groups[k], np.intersect1d(g.groups[k], ids[own]))
    if g.element is not None:
        for f in ("sites", "kappa", "stiffness", "m4", "minv4", "minv_ee", "contact_inv_inertia"):
            pairs["element_" + f] = (getattr(r.element, f), getattr(g.element, f)[ids])
    else:
        pairs["element"] = (r.element is None, True)
    # every bond with an own block, and no other
    touch = np.isin(g.bonds.a, ids[own]) | np.isin(g.bonds.b, ids[own])
    pairs["bond_set"] = (np.sort(bg), np.flatnonzero(touch))
    bad = [k for k, (x, y) in pairs.items() if not np.array_equal(np.asarray(x), np.asarray(y))]
    res = {"differ": bad, "known": int(r.nblocks), "own": int(own.sum()), "scene": int(g.nblocks)}
    if SKEWED[0]:
        res["rounds"], res["fell_back"], res["ghosts_fell_back"] = fallbacks(case, ids, own)
    return res


def skewed_sites(vertices, offsets, centroid, part, generators):
    """The first sites with about every 5th block's pushed 1.2 of its size along a direction of
    its own, both picked from its centroid (the same bits in a region as in the whole scene):
    many pairs fall back to their centroids, in chains over several rounds and across the
    regions' borders."""
    site = first_sites(vertices, offsets, centroid, part, generators)
    key = np.floor(centroid[:, 0] * 1e4).astype(np.int64) * 7 + np.floor(centroid[:, 1] * 1e4).astype(np.int64)
    pick = key % 5 == 0
    ang = 2.399963 * (key[pick] % 1000)
    area, _, _ = polygon_properties(vertices, offsets)
    site[pick] += 1.2 * np.sqrt(area[pick])[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return site


def fallbacks(case, ids, own):
    """The whole scene's rounds of falling back (model/bonds.linear_sites), its blocks that fell
    back, and of those the ghosts of this rank (ids: its rows, own: which are its own)."""
    g = build_model(case)
    geo = case["geometry"]
    gen = None if geo["kind"] == "grid" else voronoi_blocks(geo["origin"], geo["size"], geo["blocks"], geo["seed"],
                                                           geo["relax"], sites=True)[2]
    site = skewed_sites(g.vertices, g.offsets, g.centroid, g.part, gen)
    first = site.copy()
    bd = g.bonds
    p = g.centroid[bd.a] + bd.arm_a[:, 0] - (bd.arm_a[:, 1] - bd.arm_a[:, 0]) * (0.5 / (2 * GAUSS) - 0.5)
    q = g.centroid[bd.a] + bd.arm_a[:, 1] + (bd.arm_a[:, 1] - bd.arm_a[:, 0]) * (0.5 / (2 * GAUSS) - 0.5)
    rounds = 0
    while True:  # the rounds, counted (the edge's ends rebuilt from its Gauss points: to round-off)
        bad = sites_fall_back(site, g.centroid, bd.a, bd.b, p, q, g.element.kappa)
        if not bad.any():
            break
        rounds += 1
        site[bd.a[bad]] = g.centroid[bd.a[bad]]
        site[bd.b[bad]] = g.centroid[bd.b[bad]]
    fell = (g.element.sites != first).any(axis=1)
    return rounds, int(fell.sum()), int(fell[ids[~own]].sum())


def main():
    comm = MPI.COMM_WORLD
    out = {"size": comm.size, "scenes": {}}
    if comm.rank == 0:
        write_mesh(MESH)
        write_mesh(UNSHARED, unshared=True)
    comm.Barrier()
    for name, geo in GEOMETRY.items():
        res = compare(parse_case(geo + REST, f"<{name}>"), comm)
        out["scenes"][name] = comm.gather(res, root=0)
    case = parse_case(GEOMETRY["grid"] + EMPTIED + REST.replace("0.97, 5.0, 5.0", "0.3, 5.0, 0.3334"), "<emptied>")
    out["emptied_range_built_whole"] = comm.gather(build_region_model(case, comm) is None, root=0)
    # pairs that fall back (model/bonds.linear_sites), made common by skewing the first sites
    bonds.first_sites = region.first_sites = skewed_sites
    SKEWED[0] = True
    for name in ("grid_linear", "voronoi_linear"):
        case = parse_case(GEOMETRY[name] + REST, f"<{name}, skewed sites>")
        res = compare(case, comm)
        out["scenes"][name + "_skewed"] = comm.gather(res, root=0)
    bonds.first_sites = region.first_sites = first_sites
    rng = np.random.default_rng(comm.rank)
    medians = []
    for n, ties in ((1001, False), (5000, False), (7, False), (6000, True)):  # odd and even totals, ties
        x = rng.random(n + comm.rank) if not ties else rng.integers(0, 5, n).astype(float)
        medians.append(bool(global_median(comm, x) == np.median(np.concatenate(comm.allgather(x)))))
    out["median"] = comm.gather(medians, root=0)
    comm.Barrier()
    if comm.rank == 0:
        MESH.unlink()
        UNSHARED.unlink()
        print(json.dumps(out))


if __name__ == "__main__":
    main()
