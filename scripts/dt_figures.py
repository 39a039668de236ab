#!/usr/bin/env python
"""The automatic time step of contact scenes and the error it reaches: one markdown row per case
(dt, its range where it changed, what set it, steps, wall time, energy balance error, the
reference's error where the case has one). Run it on two revisions to compare them (see
docs/stability.md for the figures it gave).

    python scripts/dt_figures.py cases/block_on_slope.toml cases/block_stack.toml ...
    python scripts/dt_figures.py CASE --steps 2000      # a fixed number of steps (large scenes)
"""

import argparse
import tempfile
from pathlib import Path

from parrbsm.io.results import Results
from parrbsm.model.case import load_case
from parrbsm.run.reference import check_reference
from parrbsm.run.simulation import run_case


def row(path, steps=None):
    case = load_case(path)
    with tempfile.TemporaryDirectory() as tmp:
        s = run_case(case, out=str(Path(tmp) / "out.h5"), steps=steps)
        checks = check_reference(case, Results(s.output)) if case.get("reference") and steps is None else []
    rng = getattr(s, "dt_range", None)
    changes = getattr(s, "dt_changes", 0)
    dt = f"{s.dt:.4g}" if not changes else f"{rng[0]:.4g}..{rng[1]:.4g} ({changes} changes)"
    ref = "; ".join(f"{r['observable']} {r['error']:+.2%}" for r in checks) or "-"
    return (f"| {Path(path).stem} | {dt} | {s.dt_bound:.4g} | {s.dt_source} | {s.steps} | {s.wall:.2f} | "
            f"{s.balance_error:.2g} | {ref} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="+")
    ap.add_argument("--steps", type=int, default=None)
    args = ap.parse_args()
    print("| case | dt [s] | bound [s] | set by | steps | wall [s] | balance error | reference |")
    print("|---|---|---|---|---|---|---|---|")
    for p in args.cases:
        print(row(p, args.steps), flush=True)


if __name__ == "__main__":
    main()
