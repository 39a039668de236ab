"""Per-phase timers (like LAMMPS's breakdown): wall time per stage and per run phase, and the
table `--timing` prints (min / mean / max over the ranks, share of the time loop)."""

from collections import defaultdict


class PhaseTimer:
    def __init__(self):
        self.seconds = defaultdict(float)

    def add(self, phase, seconds):
        self.seconds[phase] += seconds


def timing_table(comm, timer, loop_wall):
    """Collective: the lines of the breakdown on rank 0 (None elsewhere); phases in the order
    rank 0 first met them, the rest of the loop as "other"."""
    mine = dict(timer.seconds)
    every = comm.gather(mine, root=0)
    walls = comm.gather(loop_wall, root=0)
    if comm.rank != 0:
        return None
    phases = list(mine) + sorted({p for d in every for p in d} - set(mine))
    wall = max(walls)
    mean_wall = sum(walls) / len(walls)  # the shares of the mean phase times add up to it
    rows = [(p, [d.get(p, 0.0) for d in every]) for p in phases]
    rows.append(("other", [w - sum(d.values()) for w, d in zip(walls, every)]))
    lines = [f"timing over {len(every)} rank{'s' if len(every) > 1 else ''}, time loop {wall:.3f} s "
             "(seconds: min / mean / max over ranks, mean's share of the mean loop):"]
    for p, xs in rows:
        mean = sum(xs) / len(xs)
        share = 100 * mean / mean_wall if mean_wall else 0.0
        lines.append(f"  {p:28s} {min(xs):9.4f} {mean:9.4f} {max(xs):9.4f}  {share:5.1f}%")
    return lines
