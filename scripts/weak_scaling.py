#!/usr/bin/env python
"""Weak scaling of a contact scene that moves, measured on 1, 2 and 4 ranks, and projected to 1024.

The scene is scripts/bench_flow.py's slumping column with a fixed number of blocks per rank
(default 5000): on P ranks the column holds 5000 P blocks. Each run is its own `mpirun -n P` job
and runs the same span of simulated time (the column's first 0.05 s, with rebuilds and migrations),
everything inside the timed window. Per rank count it prints, per step and per rank (max and mean
over the ranks): the time of each phase, the halo's bytes and messages sent, the collectives; per
rebuild the bytes a rank received. Four ranks on this 2-core machine are oversubscribed: their
bytes and counts are right, their times are not.

The projection (docs/performance.md, "Toward thousands of ranks") reads these figures:

    T(P) = t_work * imbalance + h sides(P) + m(P) alpha + b(P) / beta + c log2(P) alpha_c
           + (rebuild collectives: 2 P alpha) / steps per rebuild

with t_work the 1-rank time per step at the same blocks per rank, the imbalance the 2-rank run's
(slowest rank's compute over the mean), h the 2-rank run's halo stages' time per step (packing
and unpacking, one side), m and b the messages and bytes
of the busiest rank's halo (an interior rank of a 2-D decomposition has at most 8 neighbours and
4 sides: its bytes are the 2-rank cut's per side, its messages the 2-rank run's per neighbour;
the 4-rank run checks these counts), c the collectives per step
(each a tree of log2 P stages), and the O(P) collectives of a rebuild (the load tally and the
frame plan's counts; the migration's counts go to the neighbours alone since 2026-12-14, unless
the regions were cut again). alpha, beta and alpha_c are an interconnect's
(defaults: 2 us, 10 GB/s, 3 us per tree stage: an InfiniBand cluster).

    python scripts/weak_scaling.py                  # 5000 blocks per rank, 1 2 4 ranks
    python scripts/weak_scaling.py --per-rank 20000 --ranks 1 2
"""

import argparse
import json
import math
import tempfile
from pathlib import Path

from bench_flow import slump_case, warm_up
from mpi_launch import run_worker

SPAN = 0.05  # simulated seconds
# the busiest rank of a 2-D recursive bisection into P regions: sides of its region shared with
# others (each carries a halo like the 2-rank cut's) and neighbours (a message each way per
# exchange; diagonal ones share a corner's few blocks)
SIDES = {1: 0, 2: 1, 4: 2, 8: 3}
NEIGHBOURS = {1: 0, 2: 1, 4: 3, 8: 5}


def worker(n, out):
    import numpy as np
    from mpi4py import MPI

    from parrbsm.model.case import parse_case
    from parrbsm.parallel import halo
    from parrbsm.run.simulation import run_case, world

    comm = world()
    warm_up(comm, n)
    halo.SENT[:] = 0.0
    s = run_case(parse_case(slump_case(n, end_time=SPAN), str(Path(out) / "slump.toml")), comm,
                 out=Path(out) / "slump.h5", overwrite=True, timing=True)
    phases = sorted({p for d in comm.allgather(sorted(s.phases)) for p in d})
    mine = np.array([s.phases.get(p, 0.0) for p in phases] + [s.wall])
    every = np.array(comm.allgather(mine))  # (ranks, phases + 1): end of run, a few numbers per rank
    sent = np.array(comm.allgather(halo.SENT.copy()))
    received = np.array(comm.allgather(s.rebuild_bytes))
    if comm.rank == 0:
        steps = s.steps
        print(json.dumps({
            "blocks": s.blocks, "requested": n, "ranks": comm.size, "steps": steps, "rebuilds": s.rebuilds,
            "migrations": s.migrations, "wall": float(every[:, -1].max()),
            "phases": {p: [float(every[:, i].max() / steps), float(every[:, i].mean() / steps)]
                       for i, p in enumerate(phases)},
            "halo_bytes": [float(sent[:, 0].max() / steps), float(sent[:, 0].mean() / steps)],
            "halo_messages": [float(sent[:, 1].max() / steps), float(sent[:, 1].mean() / steps)],
            "rebuild_bytes": [float(received.max() / max(s.rebuilds, 1)), float(received.mean() / max(s.rebuilds, 1))],
        }))


def column_width(n):
    """Blocks across the slumping column of bench_flow.slump_case(n)."""
    return max(2, int(round((n / 4) ** 0.5)))


def projection(rows, alpha, beta, alpha_c, collectives=2):
    """Weak-scaling efficiency T(1)/T(P) at P = 2^k up to 1024 from the measured rows."""
    one = next(r for r in rows if r["ranks"] == 1)
    two = next((r for r in rows if r["ranks"] == 2), None)
    t_work = one["wall"] / one["steps"]
    imbalance = 1.0
    if two is not None:  # measured: the slowest rank's compute over the mean
        work = [k for k in two["phases"] if k not in ("output", "checkpoint") and not k.startswith("halo")]
        mx = sum(two["phases"][k][0] for k in work)
        mean = sum(two["phases"][k][1] for k in work)
        imbalance = max(1.0, mx / mean) if mean else 1.0
    # the 2-rank cut runs across the column: bytes per block of the cut (the column is nx blocks wide)
    side_bytes = two["halo_bytes"][0] / column_width(two["requested"]) if two else 0.0
    side_msgs = two["halo_messages"][0] if two else 0.0
    # the halo stages' own time on 2 ranks (packing, unpacking, shared-memory transfer), per side
    halo_time = sum(v[1] for k, v in two["phases"].items() if k.startswith("halo")) if two else 0.0
    steps_per_rebuild = one["steps"] / max(one["rebuilds"], 1)
    side = math.sqrt(one["requested"])  # blocks along a side of a square region of the blocks per rank
    out = []
    for k in range(0, 11):
        P = 2 ** k
        b = side_bytes * side * SIDES.get(P, 4)
        m = side_msgs * NEIGHBOURS.get(P, 8)
        t = t_work * (imbalance if P > 1 else 1.0) + halo_time * SIDES.get(P, 4) + m * alpha + b / beta \
            + collectives * math.log2(P) * alpha_c + (2 * P * alpha / steps_per_rebuild if P > 1 else 0.0)
        out.append((P, t, t_work / t, b, m))
    strips = None
    four = next((r for r in rows if r["ranks"] == 4), None)
    if four is not None and two is not None:  # the column cut in 4 strips: the inner ones have 2 sides
        strips = (2 * side_bytes * column_width(four["requested"]), 2 * side_msgs, four["halo_bytes"][0],
                  four["halo_messages"][0])
    return out, imbalance, t_work, steps_per_rebuild, strips


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--per-rank", type=int, default=5000)
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--alpha", type=float, default=2e-6, help="message latency [s]")
    p.add_argument("--beta", type=float, default=10e9, help="bandwidth [bytes/s]")
    p.add_argument("--alpha-c", type=float, default=3e-6, help="latency of one stage of a collective's tree [s]")
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        return worker(a.worker, a.out)
    rows = []
    print(f"{'ranks':>5} {'blocks':>7} {'steps':>6} {'ms/step':>8} {'rebuilds':>8} {'migrated':>8} "
          f"{'halo B/step':>12} {'halo msg/step':>13} {'kB/rebuild':>10}   phases, ms per step (max / mean over ranks)")
    for r in a.ranks:
        with tempfile.TemporaryDirectory() as tmp:
            row = run_worker(__file__, r, a.per_rank * r, "--out", tmp)
        rows.append(row)
        ph = ", ".join(f"{k} {1e3 * v[0]:.3f}/{1e3 * v[1]:.3f}" for k, v in row["phases"].items())
        print(f"{r:>5} {row['blocks']:>7} {row['steps']:>6} {1e3 * row['wall'] / row['steps']:>8.3f} "
              f"{row['rebuilds']:>8} {row['migrations']:>8} {row['halo_bytes'][0]:>12.0f} "
              f"{row['halo_messages'][0]:>13.1f} {row['rebuild_bytes'][0] / 1e3:>10.1f}   {ph}", flush=True)
    proj, imbalance, t_work, spr, strips = projection(rows, a.alpha, a.beta, a.alpha_c)
    two = next((r for r in rows if r["ranks"] == 2), None)
    if strips:
        print(f"\nthe counts' model on the 4-rank run (strips, 2 sides): halo {strips[0]:.0f} B/step and "
              f"{strips[1]:.1f} messages/step, measured {strips[2]:.0f} and {strips[3]:.1f}")
    if two is not None:
        print(f"\nthe model on the 2-rank run: {1e3 * proj[1][1]:.3f} ms/step, measured "
              f"{1e3 * two['wall'] / two['steps']:.3f} (efficiency {t_work / (two['wall'] / two['steps']):.1%})")
    print(f"\nprojection: t_work {1e3 * t_work:.3f} ms/step at {a.per_rank} blocks per rank, load imbalance "
          f"{imbalance:.3f}, {spr:.0f} steps per rebuild, alpha {a.alpha:g} s, beta {a.beta:g} B/s, "
          f"alpha_c {a.alpha_c:g} s")
    print("  ranks  ms/step  efficiency  halo B/step  halo msg/step (model)")
    for P, t, e, b, m in proj:
        print(f"  {P:>5} {1e3 * t:>8.3f}  {e:>9.1%}  {b:>11.0f}  {m:>13.1f}")
    return rows


if __name__ == "__main__":
    main()
