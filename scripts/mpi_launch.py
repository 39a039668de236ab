"""Running a benchmark's worker under the venv's mpirun and reading back its JSON line."""

import json
import subprocess
import sys
from pathlib import Path


def cpu_ticks():
    """(ticks stolen by the hypervisor, all ticks) of this machine's CPUs so far (Linux'
    /proc/stat; None elsewhere)."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    return fields[7] if len(fields) > 7 else 0, sum(fields[:8])


def run_worker(script, ranks, *args):
    """`mpirun -n RANKS python SCRIPT --worker ARGS...` with the launcher beside this Python
    (the same MPI as mpi4py); returns the worker's last stdout line as a dict, with "steal": the
    share of the machine's CPU time that its hypervisor took while the job ran (a virtual machine
    whose host is busy runs every rank slower, by this much), or raises RuntimeError with the last
    line of stderr."""
    mpirun = Path(sys.executable).parent / "mpirun"
    cmd = [str(mpirun), "-n", str(ranks), sys.executable, str(script), "--worker", *map(str, args)]
    before = cpu_ticks()
    out = subprocess.run(cmd, capture_output=True, text=True)
    after = cpu_ticks()
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines()
        raise RuntimeError(lines[-1] if lines else f"exit status {out.returncode}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    if before and after and after[1] > before[1]:
        row.setdefault("steal", (after[0] - before[0]) / (after[1] - before[1]))
    return row
