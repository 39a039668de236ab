#!/usr/bin/env python
"""Set-up time and peak memory per rank of a bonded Voronoi scene (the cluster-scale issue's
figure; the lattice of scripts/bench_bonds.py): for each size and rank count, one `mpirun -n N` job builds the scene, runs 10 steps and
writes its output (two frames) into a temporary folder. Printed per rank: the set-up (model,
domain, pipeline, output files: Simulation's setup_time), the time loop and the close (the
master file), and the peak resident memory (getrusage, the whole process: Python, numpy, numba
and MPI take about 150 MB of it before any block exists).

    python scripts/setup_scale.py                     # 1e5 and 1e6 blocks on 1 and 2 ranks
    python scripts/setup_scale.py --sizes 1e6 --ranks 1 2 4
    python scripts/setup_scale.py --element linear    # the same scene of linear elements
    python scripts/setup_scale.py --geometry bricks   # a bonded brick wall
    python scripts/setup_scale.py --geometry mesh     # a mesh file of triangles, read by rank 0
    python scripts/setup_scale.py --loose             # the same blocks loose: a contact scene
    python scripts/setup_scale.py --bonds softening   # bonds that break (a contact scene too)
    PYTHONPATH=/path/to/older/checkout python scripts/setup_scale.py   # the same for another revision
"""

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

from bench_bonds import CASE as LATTICE
from bench_bonds import STRENGTH
from mpi_launch import run_worker

OUTPUT = "\n[output]\nevery = 10\n"  # a frame at the start and one at the end
WALL = LATTICE.replace("""kind = "voronoi"
size = [{w}, {w}]
blocks = {n}
seed = 1
""", """kind = "bricks"
origin = [0.0, 0.0]
brick = [0.02, 0.01]
courses = {courses}
bricks_per_course = {per_course}
""")  # a bonded running-bond wall of bricks 2 x 1 cm, about square


MESH = LATTICE.replace("""kind = "voronoi"
size = [{w}, {w}]
blocks = {n}
seed = 1
""", """kind = "mesh"
file = "{file}"
""")  # a bonded mesh of triangles


def write_triangles(path, n):
    """A square of about n triangles of about 1 cm (two per cell of a grid, cells numbered row by
    row), as a VTU file."""
    import meshio
    import numpy as np
    k = max(1, int(round((n / 2) ** 0.5)))
    x, y = np.meshgrid(np.linspace(0.0, 0.01 * k, k + 1), np.linspace(0.0, 0.01 * k, k + 1))
    pts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    j, i = (a.ravel() for a in np.meshgrid(np.arange(k), np.arange(k), indexing="ij"))
    a, b, c, d = j * (k + 1) + i, j * (k + 1) + i + 1, (j + 1) * (k + 1) + i + 1, (j + 1) * (k + 1) + i
    tris = np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], axis=1).reshape(-1, 3)
    meshio.write_points_cells(str(path), pts, [("triangle", tris)])
    return 0.01 * k


def worker(n, folder, element="rigid", geometry="voronoi", loose=False, bonds="elastic"):
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import RunOptions, Simulation, world

    comm = world()
    w = (n / 1e4) ** 0.5  # blocks of about 1 cm
    if geometry == "bricks":
        per_course = max(1, int(round((n / 2) ** 0.5)))
        text = WALL.format(courses=int(round(n / per_course)), per_course=per_course, w=0.02 * per_course,
                           fix=0.005, strength=STRENGTH[bonds], element=element, steps=10)
    elif geometry == "mesh":
        k = max(1, int(round((n / 2) ** 0.5)))
        text = MESH.format(file=Path(folder) / "m.vtu", w=0.01 * k, fix=0.005, strength=STRENGTH[bonds],
                           element=element, steps=10)
    else:
        text = LATTICE.format(n=n, w=w, fix=0.02 * w, strength=STRENGTH[bonds], element=element, steps=10)
    if loose:  # the same blocks, not bonded: contacts (their rebuilds set up the first domain)
        text = text.replace("[materials.rock]", "bonded = false\n\n[materials.rock]", 1)
    case = parse_case(text + OUTPUT, "<setup_scale>")
    t0 = time.perf_counter()
    sim = Simulation(case, comm, RunOptions(out=str(Path(folder) / "r.h5"), overwrite=True))
    setup = time.perf_counter() - t0
    t1 = time.perf_counter()
    summary = sim.run()
    run = time.perf_counter() - t1
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MB (Linux: KB)
    built = getattr(sim.model, "gid", None) is not None  # (older revisions have no regional build)
    rows = comm.gather({"setup": setup, "run": run, "rss_mb": rss, "regional": built,
                        "known_blocks": int(getattr(getattr(sim, "rebuild", None), "store", sim.model).nblocks)},
                       root=0)  # a contact scene's: the blocks its rank holds now, own and ghosts
    if comm.rank == 0:
        print(json.dumps({"blocks": summary.blocks, "bonds": summary.bonds, "ranks": comm.size, "per_rank": rows}))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=float, nargs="+", default=[1e5, 1e6])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--element", choices=["rigid", "linear"], default="rigid", help="the blocks' element")
    p.add_argument("--geometry", choices=["voronoi", "bricks", "mesh"], default="voronoi",
                   help="a Voronoi lattice, a bonded brick wall, or a mesh file of triangles")
    p.add_argument("--loose", action="store_true", help="the blocks loose (a contact scene), not bonded")
    p.add_argument("--bonds", choices=sorted(STRENGTH), default="elastic",
                   help="bonds that never break, or that break (brittle, softening: a contact scene)")
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    p.add_argument("--folder", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        return worker(a.worker, a.folder, a.element, a.geometry, a.loose, a.bonds)
    print(f"{'blocks':>9} {'ranks':>5} {'rank':>4} {'built':>8} {'known':>9} {'set-up s':>9} {'run s':>7} "
          f"{'peak MB':>8} {'set-up / 1 rank':>15} {'peak / 1 rank':>13}")
    out = []
    for size in a.sizes:
        n = int(size)
        base = None
        for r in a.ranks:
            with tempfile.TemporaryDirectory() as d:
                if a.geometry == "mesh":
                    write_triangles(Path(d) / "m.vtu", n)
                row = run_worker(__file__, r, n, "--folder", d, "--element", a.element, "--geometry", a.geometry,
                                 "--bonds", a.bonds, *(["--loose"] if a.loose else []))
            per = row["per_rank"]
            if r == 1:
                base = per[0]
            for k, x in enumerate(per):
                rs = f"{x['setup'] / base['setup']:.2f}" if base else ""
                rm = f"{x['rss_mb'] / base['rss_mb']:.2f}" if base else ""
                print(f"{row['blocks']:>9} {r:>5} {k:>4} {'region' if x['regional'] else 'whole':>8} "
                      f"{x['known_blocks']:>9} {x['setup']:>9.2f} {x['run']:>7.2f} {x['rss_mb']:>8.0f} {rs:>15} "
                      f"{rm:>13}", flush=True)
            out.append(row)
    return out


if __name__ == "__main__":
    main()
