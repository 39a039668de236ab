"""Drawing a frame of a large result: wall time and peak memory of `parrbsm plot`.

    python scripts/bench_plot.py [--blocks 1000000] [--keep DIR]

Runs the bonded Voronoi lattice of bench_bonds.py (N blocks) for 20 steps (two frames with vertices, no tractions),
then draws its last frame coloured by displacement, each in its own process; prints the plot's
wall time and peak resident memory (getrusage of the child). Targets: under 30 s and 1 GB at
10^6 blocks.
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_bonds import CASE as LATTICE  # the bonded benchmark's Voronoi lattice

OUTPUT = """
[output]
every = 10
interfaces = false
"""


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--blocks", type=int, default=1_000_000)
    p.add_argument("--keep", help="folder to keep the result and the picture in (default: a temporary one)")
    a = p.parse_args()
    w = (a.blocks / 100.0) ** 0.5  # blocks of about 10 cm
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(a.keep or tmp)
        d.mkdir(parents=True, exist_ok=True)
        (d / "case.toml").write_text(LATTICE.format(n=a.blocks, w=w, fix=0.003 * w, steps=20) + OUTPUT)
        parrbsm = [sys.executable, "-m", "parrbsm"]
        t0 = time.perf_counter()
        subprocess.run(parrbsm + [str(d / "case.toml"), "--out", str(d / "r.h5"), "-q"], check=True, cwd=d,
                       capture_output=True)
        run = time.perf_counter() - t0
        # the plot in a process of its own, which reports its own peak (ru_maxrss of itself)
        probe = ("import resource, sys, parrbsm.cli as c; rc = c.main(sys.argv[1:]); "
                 "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)")
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", probe, "plot", str(d / "r.h5"), "--color", "displacement", "-o",
                              str(d / "r.png"), "--overwrite"], check=True, cwd=d, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        peak = int(out.stdout.strip().splitlines()[-1])
        print(f"{a.blocks} blocks: run {run:.1f} s; plot {wall:.1f} s (process start and imports included), "
              f"peak memory {peak / 1024:.0f} MB")


if __name__ == "__main__":
    main()
