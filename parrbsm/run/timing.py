"""Per-phase timers (like LAMMPS's breakdown): wall time per stage and per run phase, and the
table `--timing` prints (min / mean / max over the ranks, share of the time loop)."""

from collections import defaultdict


class PhaseTimer:
    def __init__(self):
        self.seconds = defaultdict(float)

    def add(self, phase, seconds):
        self.seconds[phase] += seconds


# phases timed after the time loop (its wall does not hold them): listed below the loop's, no share
AFTER_LOOP = "after the loop: "


def timing_table(comm, timer, loop_wall):
    """Collective: the lines of the breakdown on rank 0 (None elsewhere); phases in the order
    rank 0 first met them, the rest of the loop as "other", then the phases after the loop."""
    mine = dict(timer.seconds)
    every = comm.gather(mine, root=0)
    walls = comm.gather(loop_wall, root=0)
    if comm.rank != 0:
        return None
    phases = list(mine) + sorted({p for d in every for p in d} - set(mine))
    after = [p for p in phases if p.startswith(AFTER_LOOP)]
    phases = [p for p in phases if p not in after]
    wall = max(walls)
    mean_wall = sum(walls) / len(walls)  # the shares of the mean phase times add up to it
    rows = [(p, [d.get(p, 0.0) for d in every]) for p in phases]
    rows.append(("other", [w - sum(d.get(p, 0.0) for p in phases) for w, d in zip(walls, every)]))
    lines = [f"timing over {len(every)} rank{'s' if len(every) > 1 else ''}, time loop {wall:.3f} s "
             "(seconds: min / mean / max over ranks, mean's share of the mean loop):"]
    for p, xs in rows:
        mean = sum(xs) / len(xs)
        share = 100 * mean / mean_wall if mean_wall else 0.0
        lines.append(f"  {p:28s} {min(xs):9.4f} {mean:9.4f} {max(xs):9.4f}  {share:5.1f}%")
    for p in after:
        xs = [d.get(p, 0.0) for d in every]
        lines.append(f"  {p:28s} {min(xs):9.4f} {sum(xs) / len(xs):9.4f} {max(xs):9.4f}")
    return lines
