import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CASES = ROOT / "cases"
DATA = Path(__file__).resolve().parent / "data"
# the launcher must come from the same MPI as mpi4py: the one installed beside this Python
MPIRUN = Path(sys.executable).parent / "mpirun"

BASE = """
[geometry]
kind = "grid"
size = [1.0, 0.5]
cells = [4, 2]

[materials.rock]
E = 1.0e9
nu = 0.2
rho = 2500.0

[time]
steps = 10
"""


def run_cli(*args, cwd=None, timeout=600):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "parrbsm", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def run_here(*args, cwd=None):
    """parrbsm's command line (cli.main) on one rank in this process, in cwd: its exit status and
    what it printed, as subprocess.run gives them. Only for runs that end by returning a status:
    a failed output write ends the process (os._exit), which would end pytest."""
    from parrbsm.cli import main
    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # argparse's errors
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["parrbsm", *map(str, args)], code, out.getvalue(), err.getvalue())


def run_mpi(n, *args, cwd=None, timeout=600):
    """`mpirun -n n python -m parrbsm args` in cwd; on one rank the command line runs in this
    process instead (run_here), which spares the MPI tests a launch's start of about 2 s."""
    if os.environ.get("PYTEST_XDIST_WORKER"):  # scripts/test.sh runs unmarked tests side by side
        pytest.fail("a test that runs mpirun must be marked mpi (pytest.mark.mpi): it needs the cores alone")
    if n == 1:
        return run_here(*args, cwd=cwd)
    if not MPIRUN.exists():
        pytest.skip(f"no mpirun beside {sys.executable}")
    return subprocess.run([str(MPIRUN), "-n", str(n), sys.executable, "-m", "parrbsm", *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def write_case(tmp_path):
    def write(text, name="case.toml"):
        p = tmp_path / name
        p.write_text(text)
        return p
    return write
