"""Running a benchmark's worker under the venv's mpirun and reading back its JSON line."""

import json
import subprocess
import sys
from pathlib import Path


def run_worker(script, ranks, *args):
    """`mpirun -n RANKS python SCRIPT --worker ARGS...` with the launcher beside this Python
    (the same MPI as mpi4py); returns the worker's last stdout line as a dict, or raises
    RuntimeError with the last line of stderr."""
    mpirun = Path(sys.executable).parent / "mpirun"
    cmd = [str(mpirun), "-n", str(ranks), sys.executable, str(script), "--worker", *map(str, args)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines()
        raise RuntimeError(lines[-1] if lines else f"exit status {out.returncode}")
    return json.loads(out.stdout.strip().splitlines()[-1])
