"""Are the results of a revision bitwise the same as this checkout's? For refactorings.

    python scripts/same_results.py --before REV [--ranks 1 3] [--cases NAME ...]

Checks REV out into a temporary git worktree, runs every shipped case of that revision (the same
case file for both codes) with REV's code and with this checkout's code, each on every rank count
given, and compares the two master outputs dataset by dataset, bit for bit: frames, energies,
contacts, fracture, static data, and the attributes that describe the physics (dt, its bound,
steps, status). Wall times, version and rank count are not compared. Prints one line per run and
exits 1 if anything differs.
"""

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
IGNORED_ATTRS = {"wall_time", "setup_time", "version", "ranks", "timing",
                 "run_id", "chain"}  # a run's identity: new for every run


def run(code_root, case, out, ranks):
    """parrbsm CASE --out OUT with the package at code_root, on `ranks` ranks (the venv's mpirun)."""
    env = dict(os.environ, PYTHONPATH=str(code_root), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "parrbsm", str(case), "--out", str(out), "-q"]
    if ranks > 1:
        cmd = [str(Path(sys.executable).parent / "mpirun"), "-n", str(ranks)] + cmd
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=out.parent)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}: {done.stderr.strip()[-400:]}")


def datasets(h5):
    found = {}
    h5.visititems(lambda name, obj: found.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return found


def differences(a_path, b_path):
    """Names of what differs between two master files (empty: bitwise the same)."""
    out = []
    with h5py.File(a_path, "r") as a, h5py.File(b_path, "r") as b:
        for k in sorted((set(a.attrs) | set(b.attrs)) - IGNORED_ATTRS):
            va, vb = a.attrs.get(k), b.attrs.get(k)
            if va is None or vb is None:
                continue  # an attribute one version writes and the other does not: not a result
            if np.asarray(va).tobytes() != np.asarray(vb).tobytes():
                out.append(f"attribute {k}")
        da, db = datasets(a), datasets(b)
        for k in sorted(set(da) | set(db)):
            if k not in da or k not in db:
                out.append(f"{k} (only in {'before' if k in da else 'after'})")
            elif da[k].dtype != db[k].dtype or da[k].shape != db[k].shape or da[k].tobytes() != db[k].tobytes():
                out.append(k)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--before", required=True, help="git revision to compare with (e.g. a commit before a refactoring)")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 3])
    p.add_argument("--cases", nargs="*", help="shipped case names (default: all of REV's)")
    args = p.parse_args(argv)
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tree = tmp / "before"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.before],
                       check=True, capture_output=True)
        try:
            cases = sorted((tree / "cases").glob("*.toml"))
            if args.cases:
                cases = [c for c in cases if c.stem in args.cases]
            for case in cases:
                first = None
                for n in args.ranks:
                    runs, note = {}, ""
                    for label, code in (("before", tree), ("after", ROOT)):
                        d = tmp / label / f"{case.stem}-{n}"
                        d.mkdir(parents=True)
                        runs[label] = d / f"{case.stem}.h5"
                        try:
                            run(code, case, runs[label], n)
                        except RuntimeError as exc:
                            if label == "after" or first is None:
                                raise
                            # the earlier code failed here: compare with its first rank count instead
                            note = f" (before failed on {n} ranks: {str(exc).splitlines()[-1][-120:]}; " \
                                   f"compared with before on {args.ranks[0]})"
                            runs[label] = first
                    first = first or runs["before"]
                    diff = differences(runs["before"], runs["after"])
                    bad += bool(diff)
                    print(f"{case.stem:22s} {n} rank{'s' if n > 1 else ' '}: "
                          + ("bitwise identical" if not diff else "DIFFERENT: " + ", ".join(diff)) + note,
                          flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    print(f"{bad} run(s) differ" if bad else "all runs bitwise identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
