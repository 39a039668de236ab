"""Contact scenes are refused under several ranks with a clear message (not yet distributed)."""

import pytest

from conftest import run_mpi

pytestmark = pytest.mark.mpi

CASE = """
[[block]]
vertices = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
[[block]]
vertices = [[1.1, 0.0], [2.1, 0.0], [2.1, 1.0], [1.1, 1.0]]
[materials.rock]
E = 1.0e9
rho = 2000.0
[time]
steps = 10
"""


def test_contact_scene_under_mpirun_is_refused_clearly(tmp_path):
    p = tmp_path / "loose.toml"
    p.write_text(CASE)
    r = run_mpi(2, p, "--no-output", cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "one rank" in r.stderr
