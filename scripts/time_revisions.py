"""Wall time of the time loop of a case with an earlier revision's code and with this checkout's,
in interleaved runs (measure before and after an optimisation or a refactoring).

    python scripts/time_revisions.py --before REV CASE [--ranks 1] [--reps 5] [--steps N]

Runs `parrbsm CASE --no-output` alternately with REV's code (a temporary git worktree) and this
checkout's, REPS times each, and prints each code's wall times (the summary line's, which is the
time loop: rebuilds, migration and checks included, set-up and compilation not).
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def wall_of(code_root, case, ranks, extra):
    env = dict(os.environ, PYTHONPATH=str(code_root))
    cmd = [sys.executable, "-m", "parrbsm", str(Path(case).resolve()), "--no-output", *extra]
    if ranks > 1:
        cmd = [str(Path(sys.executable).parent / "mpirun"), "-n", str(ranks)] + cmd
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tempfile.gettempdir())
    found = re.search(r": complete, .* wall ([0-9.]+) s", done.stdout)
    if done.returncode != 0 or not found:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}: {done.stderr.strip()[-300:]}")
    return float(found.group(1))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("case")
    p.add_argument("--before", required=True, help="git revision to compare with")
    p.add_argument("--ranks", type=int, default=1)
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--steps", type=int)
    args = p.parse_args(argv)
    extra = ["--steps", str(args.steps)] if args.steps else []
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "before"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.before],
                       check=True, capture_output=True)
        try:
            times = {"before": [], "after": []}
            for code in (tree, ROOT):  # compile and cache both first
                wall_of(code, args.case, args.ranks, ["--steps", "3"])
            for _ in range(args.reps):
                for label, code in (("before", tree), ("after", ROOT)):
                    times[label].append(wall_of(code, args.case, args.ranks, extra))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    for label, ts in times.items():
        print(f"{label:6s} ({args.before if label == 'before' else 'this checkout'}): "
              + ", ".join(f"{t:.2f}" for t in sorted(ts)) + f" s  (min {min(ts):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
