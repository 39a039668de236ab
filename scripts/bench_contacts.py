#!/usr/bin/env python
"""Contact benchmark: a collapsing heap of loose Voronoi blocks (10^4 and 10^5) on a fixed base.

Prints active contacts (vertex-to-edge contacts that overlap and carry force; the heap starts as
a tessellation, so about 11 vertices per block touch without overlap and are tracked at a lower
cost), wall time per step, contact-updates per second (active contacts evaluated per second), block-steps per second, the share of time in detection (broad
phase at rebuilds) and in the narrow phase and forces, for each rank count. Each measurement is
its own `mpirun -n N` job; set-up and compilation are outside the timed loop.

    python scripts/bench_contacts.py                  # 1e4 1e5 blocks, 1 and 2 ranks
    python scripts/bench_contacts.py --sizes 10000 --ranks 1
"""

import argparse
import json

from mpi_launch import run_worker

CASE = """
[geometry]
kind = "voronoi"
size = [{w}, {h}]
blocks = {n}
seed = 2
bonded = false

[materials.rock]
E = 10.0e9
nu = 0.25
rho = 2600.0

[contact]
friction = 30.0
restitution = 0.3

[gravity]
g = [0.0, -9.81]

[[fixed]]
select = {{ box = [0.0, 0.0, {w}, {fix}] }}

[time]
steps = {steps}
"""


def worker(n, steps):
    from mpi4py import MPI
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import run_case, world

    comm = world()
    h = (n / 1e4) ** 0.5  # blocks of about 1 cm, a heap twice as wide as high
    case = parse_case(CASE.format(n=n, w=2 * h, h=h, fix=0.03 * h, steps=steps))
    run_case(case, comm, out=False, steps=3)  # compile and warm caches
    s = run_case(case, comm, out=False, steps=steps, timing=True)
    c = s.pipeline.stage("contacts")
    contacts = comm.allreduce(c.count)
    forces = comm.allreduce(s.phases.get("contacts", 0.0), op=MPI.MAX)
    # the rebuilds: broad phase, and the gather and set-up of the new decomposition
    detect = comm.allreduce(sum(v for k, v in s.phases.items() if k.startswith("rebuild")), op=MPI.MAX)
    if comm.rank == 0:
        print(json.dumps({"blocks": s.blocks, "steps": s.steps, "wall": s.wall, "ranks": comm.size,
                          "contacts": contacts, "detect": detect, "forces": forces, "rebuilds": s.rebuilds}))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--steps", type=int, default=500, help="steps per run, the same for every size so that each "
                   "heap is timed at the same stage of its collapse (default 500)")
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        return worker(a.worker, a.steps)
    print(f"{'blocks':>8} {'ranks':>5} {'steps':>6} {'contacts':>9} {'ms/step':>9} {'contact-upd/s':>13} "
          f"{'block-st/s':>11} {'detect':>7} {'forces':>7} {'efficiency':>10} {'rebuilds':>8}")
    for size in a.sizes:
        n = int(size)
        steps = a.steps
        base = None
        for r in a.ranks:
            try:
                row = run_worker(__file__, r, n, "--steps", steps)
            except RuntimeError as exc:
                print(f"{n:>8} {r:>5}  not run: {exc}")
                continue
            per = row["wall"] / row["steps"]
            base = per if r == 1 else base
            eff = f"{base / (r * per):.1%}" if base else "n/a"
            print(f"{row['blocks']:>8} {r:>5} {row['steps']:>6} {row['contacts']:>9} {1e3 * per:>9.2f} "
                  f"{row['contacts'] / per:>13.3g} {row['blocks'] / per:>11.3g} "
                  f"{row['detect'] / row['wall']:>7.1%} {row['forces'] / row['wall']:>7.1%} {eff:>10} {row['rebuilds']:>8}", flush=True)


if __name__ == "__main__":
    main()
