#!/usr/bin/env python
"""Contact benchmark that moves: a column of loose blocks slumping on a floor, every phase timed.

A column of 1 cm squares, four times as tall as wide, stands on a floor of fixed squares and
slumps under gravity (friction 5 degrees, restitution 0.5, joint stiffness k_n = rho g H / 1e-4
so that the column's weight presses its contacts about 1% of a block together). The timed window
is a fixed span of simulated time in which the blocks travel more than their own size (printed:
the median and largest travel) and the contacts are rebuilt many times as they move. Inside it is
everything a user's run does: the rebuilds (broad phase, migration of blocks between ranks, the
new domain and stages), the contacts, the output (10 frames), the checks.

Prints per size and rank count: steps, wall time per step, rebuilds and migrations, the share of
the loop in the rebuilds' broad phase and in their exchange and set-up (retirement, destinations,
migration, the neighbourhood, the new domain and stages), both together to a hundredth of a point,
in the contacts and in the output, the bytes a rank received per rebuild, and the parallel
efficiency t_1 / (P t_P), and the share of the machine's CPU time its hypervisor took while the
job ran ("stolen": on a virtual machine whose host is busy, every rank runs that much slower, and
more so when the job keeps every core busy). Each run is its own `mpirun -n P` job; set-up and
compilation are outside the timed loop.

    python scripts/bench_flow.py                      # 1e4 and 1e5 blocks on 1 and 2 ranks
    python scripts/bench_flow.py --sizes 10000 --ranks 1 2 4
    python scripts/bench_flow.py --rebuild-bytes --sizes 1e4 1e5 1e6 --ranks 2
    python scripts/bench_flow.py --rebuild-time --sizes 1e5 --ranks 1 2   # a rebuild against a step
"""

import argparse
import json
import tempfile
from pathlib import Path

from mpi_launch import run_worker

SPAN = 0.12  # simulated seconds: the column's top falls about 7 cm, the median block moves > 1 cm


def slump_case(n, steps=None, end_time=SPAN):
    """The case text of a slumping column of about n loose blocks."""
    nx = max(2, int(round((n / 4) ** 0.5)))
    ny = 4 * nx
    w, h = 0.01 * nx, 0.01 * ny
    side = int(round(1.5 * ny))  # floor blocks beside the column on each side
    W, x0 = 0.01 * (nx + 2 * side), -0.01 * side
    when = f"steps = {steps}" if steps else f"end_time = {end_time!r}"
    return f"""
[case]
name = "slump"
[geometry]
kind = "grid"
origin = [{x0!r}, -0.01]
size = [{W!r}, {h + 0.01!r}]
cells = [{nx + 2 * side}, {ny + 1}]
bonded = false
[[delete]]
select = {{ box = [{x0 - 1!r}, 0.0, -0.001, {h + 1!r}] }}
[[delete]]
select = {{ box = [{w + 0.001!r}, 0.0, {x0 + W + 1!r}, {h + 1!r}] }}
[materials.rock]
E = 10.0e9
nu = 0.25
rho = 2600.0
[contact]
kn = {2600 * 9.81 * h / 1e-4:.6g}
friction = 5.0
restitution = 0.5
[gravity]
g = [0.0, -9.81]
[[fixed]]
select = {{ box = [{x0 - 1!r}, -0.02, {x0 + W + 1!r}, 0.0] }}
[time]
{when}
[output]
interval = {end_time / 10!r}
"""


def warm_up(comm, n):
    """Compile every kernel of the timed run, the rebuild's included, outside the timed window:
    three steps whose first rebuilds the contacts."""
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import RunOptions, Simulation
    sim = Simulation(parse_case(slump_case(n, steps=3)), comm, RunOptions(out=False))
    sim.ctx.rebuild_requested = True
    sim.run()


def worker(n, out):
    import numpy as np
    from mpi4py import MPI
    from parrbsm import open_results
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import run_case, world

    comm = world()
    warm_up(comm, n)
    s = run_case(parse_case(slump_case(n), str(Path(out) / "slump.toml")), comm, out=Path(out) / "slump.h5",
                 overwrite=True, timing=True)
    ph = {k: comm.allreduce(v, op=MPI.MAX) for k, v in sorted(s.phases.items())}
    received = comm.allreduce(s.rebuild_bytes, op=MPI.MAX)
    if comm.rank == 0:
        r = open_results(s.output)
        moving = r.mass[0] > 0  # every block: the floor's travel is 0
        d = np.hypot(*(r.position[-1] - r.centroid0).T)[moving & (r.support[1] < 0)]
        print(json.dumps({"blocks": s.blocks, "steps": s.steps, "wall": s.wall, "ranks": comm.size,
                          "rebuilds": s.rebuilds, "migrations": s.migrations, "phases": ph,
                          "received": received, "travel_median": float(np.median(d)),
                          "travel_max": float(d.max())}))


def bytes_worker(n, every=20, rebuilds=4):
    """The bytes this rank receives per rebuild at n blocks: the column's first steps with a
    rebuild forced every `every` steps (rebuilds' messages do not depend on why they happen)."""
    import numpy as np
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import RunOptions, Simulation, world

    comm = world()
    sim = Simulation(parse_case(slump_case(n, steps=every * rebuilds + 1)), comm, RunOptions(out=False))
    reb = sim.rebuild
    got0, count0 = reb.received, reb.count  # the set-up's first broad phase is not a rebuild's exchange
    for k in range(sim.nsteps):
        if k % every == every - 1:
            sim.ctx.rebuild_requested = True
        sim.step(k)
    got = np.array(comm.allgather(reb.received - got0))
    if comm.rank == 0:
        print(json.dumps({"blocks": int(sim.model.n_global), "ranks": comm.size, "rebuilds": reb.count - count0,
                          "received": [float(got.max()), float(got.mean())]}))


def rebuild_worker(n, out, every=5, rebuilds=16):
    """Per rank: the wall time of `rebuilds` rebuilds forced every `every` steps in the column's
    first steps (the whole rebuild: retirement, destinations, migration, neighbourhood, broad
    phase, new domain, stages and their state) and of the steps between them. At rest no block
    changes rank, so migration's messages and a new frame plan are not in it: a rebuild without
    migration, as most of the slump's are. It compares that across rank counts in a minute,
    where the slump itself takes half an hour."""
    import time

    import numpy as np
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import RunOptions, Simulation, world

    comm = world()
    sim = Simulation(parse_case(slump_case(n, steps=every * (rebuilds + 1) + 1)), comm,
                     RunOptions(out=Path(out) / "slump.h5", overwrite=True))
    sim.ctx.rebuild_requested = True
    sim.step(0)  # compiles the rebuild's kernels
    reb, broad, count = sim.rebuild.time, sim.rebuild.time_broad, sim.rebuild.count
    t0 = time.perf_counter()
    for k in range(1, every * rebuilds + 1):
        if k % every == 0:
            sim.ctx.rebuild_requested = True
        sim.step(k)
    wall = time.perf_counter() - t0
    got = np.array(comm.allgather([sim.rebuild.time - reb, sim.rebuild.time_broad - broad, wall]))
    done = sim.rebuild.count - count
    sim.pipeline.close()
    sim.lock.release()
    if comm.rank == 0:
        print(json.dumps({"blocks": int(sim.model.n_global), "ranks": comm.size, "rebuilds": done,
                          "steps": every * rebuilds, "rebuild": got[:, 0].tolist(), "broad": got[:, 1].tolist(),
                          "wall": float(got[0, 2])}))


def stolen(row):
    """The share of the machine's CPU time its hypervisor took during the run (mpi_launch)."""
    return f"{row['steal']:>6.1%}" if "steal" in row else f"{'n/a':>6}"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--rebuild-bytes", action="store_true",
                   help="only the bytes a rank receives per rebuild (a few forced rebuilds; any size, e.g. 1e6)")
    p.add_argument("--rebuild-time", action="store_true",
                   help="only the time of a rebuild and of a step (16 rebuilds forced every 5 steps at rest)")
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    p.add_argument("--mode", default="flow", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        if a.mode == "rebuild":
            return rebuild_worker(a.worker, a.out)
        return bytes_worker(a.worker) if a.mode == "bytes" else worker(a.worker, a.out)
    if a.rebuild_time:
        print(f"{'blocks':>8} {'ranks':>5} {'ms/rebuild':>10} {'of which broad':>14} {'ms/step':>8} "
              f"{'rebuild/step':>12} {'rebuild speed-up':>16} {'step speed-up':>13} {'stolen':>6}")
        for size in a.sizes:
            base = None
            for r in a.ranks:
                with tempfile.TemporaryDirectory() as tmp:
                    row = run_worker(__file__, r, int(size), "--mode", "rebuild", "--out", tmp)
                slow = max(range(r), key=lambda i: row["rebuild"][i])  # the slowest rank's rebuilds
                reb = 1e3 * row["rebuild"][slow] / row["rebuilds"]
                step = 1e3 * (row["wall"] - row["rebuild"][slow]) / row["steps"]
                base = (reb, step) if r == 1 else base
                up = (f"{base[0] / reb:>16.2f} {base[1] / step:>13.2f}" if base and r > 1 else f"{'':>16} {'':>13}")
                print(f"{row['blocks']:>8} {r:>5} {reb:>10.1f} {1e3 * row['broad'][slow] / row['rebuilds']:>14.1f} "
                      f"{step:>8.2f} {reb / step:>12.2f} {up} {stolen(row)}", flush=True)
        return None
    if a.rebuild_bytes:
        print(f"{'blocks':>8} {'ranks':>5} {'rebuilds':>8} {'received per rebuild, max / mean over ranks':>45}")
        for size in a.sizes:
            for r in a.ranks:
                row = run_worker(__file__, r, int(size), "--mode", "bytes")
                per = [x / max(row["rebuilds"], 1) / 1e3 for x in row["received"]]
                print(f"{row['blocks']:>8} {r:>5} {row['rebuilds']:>8} {per[0]:>32.1f} / {per[1]:.1f} kB", flush=True)
        return None
    print(f"{'blocks':>7} {'ranks':>5} {'steps':>6} {'ms/step':>8} {'rebuilds':>8} {'migrated':>8} "
          f"{'broad':>6} {'exchange':>8} {'in all':>8} {'contacts':>8} {'output':>6} {'kB/rebuild':>10} {'travel':>13} "
          f"{'efficiency':>10} {'stolen':>6}")
    rows = []
    for size in a.sizes:
        base = None
        for r in a.ranks:
            with tempfile.TemporaryDirectory() as tmp:
                row = run_worker(__file__, r, int(size), "--out", tmp)
            per = row["wall"] / row["steps"]
            base = per if r == 1 else base
            eff = f"{base / (r * per):.1%}" if base else "n/a"
            ph, wall = row["phases"], row["wall"]
            share = lambda k: ph.get(k, 0.0) / wall  # noqa: E731
            travel = f"{100 * row['travel_median']:.1f}/{100 * row['travel_max']:.1f} cm"
            print(f"{row['blocks']:>7} {r:>5} {row['steps']:>6} {1e3 * per:>8.2f} {row['rebuilds']:>8} "
                  f"{row['migrations']:>8} {share('rebuild: broad phase'):>6.1%} "
                  f"{share('rebuild: exchange and set-up'):>8.1%} "
                  f"{share('rebuild: broad phase') + share('rebuild: exchange and set-up'):>8.2%} "
                  f"{share('contacts'):>8.1%} {share('output'):>6.1%} "
                  f"{row['received'] / max(row['rebuilds'], 1) / 1e3:>10.1f} {travel:>13} {eff:>10} {stolen(row)}",
                  flush=True)
            rows.append(row)
    return rows


if __name__ == "__main__":
    main()
