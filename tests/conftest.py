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


def run_mpi(n, *args, cwd=None, timeout=600):
    if os.environ.get("PYTEST_XDIST_WORKER"):  # scripts/test.sh runs unmarked tests side by side
        pytest.fail("a test that runs mpirun must be marked mpi (pytest.mark.mpi): it needs the cores alone")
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
