"""MPI worker of tests/test_region.py: under mpirun, every rank builds its region of three
bonded scenes (model/region.py: a grid, a twice-relaxed tiled Voronoi tessellation of a
rectangle, a Voronoi disc) and the whole scene (model/build.py), and checks that each of its rows
(blocks, bonds, supports, initial velocities, loads) is the whole model's row bit for bit and that
it holds its region, not the scene; and the exact distributed median against numpy's. Rank 0
prints one JSON line: per scene, per rank, the fields that differ and the blocks it holds."""

import json

import numpy as np
from mpi4py import MPI

from parrbsm.model.build import build_model
from parrbsm.model.case import parse_case
from parrbsm.model.region import build_region_model, global_median, regional

GEOMETRY = {
    "grid": '[geometry]\nkind = "grid"\nsize = [2.0, 1.0]\ncells = [80, 150]\nmaterial = "rock"\n',
    "voronoi": '[geometry]\nkind = "voronoi"\nsize = [2.0, 1.0]\nblocks = 20000\nseed = 1\nrelax = 2\nmaterial = "rock"\n',
    "disc": '[geometry]\nkind = "voronoi_disc"\ncenter = [1.0, 0.5]\nradius = 1.0\nblocks = 30000\nseed = 2\n'
            'material = "rock"\n',
}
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
    # every bond with an own block, and no other
    touch = np.isin(g.bonds.a, ids[own]) | np.isin(g.bonds.b, ids[own])
    pairs["bond_set"] = (np.sort(bg), np.flatnonzero(touch))
    bad = [k for k, (x, y) in pairs.items() if not np.array_equal(np.asarray(x), np.asarray(y))]
    return {"differ": bad, "known": int(r.nblocks), "own": int(own.sum()), "scene": int(g.nblocks)}


def main():
    comm = MPI.COMM_WORLD
    out = {"size": comm.size, "scenes": {}}
    for name, geo in GEOMETRY.items():
        res = compare(parse_case(geo + REST, f"<{name}>"), comm)
        out["scenes"][name] = comm.gather(res, root=0)
    rng = np.random.default_rng(comm.rank)
    medians = []
    for n, ties in ((1001, False), (5000, False), (7, False), (6000, True)):  # odd and even totals, ties
        x = rng.random(n + comm.rank) if not ties else rng.integers(0, 5, n).astype(float)
        medians.append(bool(global_median(comm, x) == np.median(np.concatenate(comm.allgather(x)))))
    out["median"] = comm.gather(medians, root=0)
    if comm.rank == 0:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
