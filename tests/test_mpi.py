"""MPI: results do not depend on the number of ranks, bit for bit."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import DATA, run_mpi

pytestmark = pytest.mark.mpi


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mpi")
    out = {}
    for n in (1, 2, 3, 4):
        path = tmp / f"plate_n{n}.h5"
        r = run_mpi(n, DATA / "mpi_plate.toml", "--out", path, "--pipeline", cwd=tmp)
        assert r.returncode == 0, r.stderr
        out[n] = (path, r.stdout)
    return out


@pytest.mark.parametrize("n", [2, 3, 4])
def test_bitwise_identical_to_one_rank(runs, n):
    with h5py.File(runs[1][0]) as a, h5py.File(runs[n][0]) as b:
        assert b.attrs["ranks"] == n
        assert a["frames/step"][-1] == 600 and a["blocks/centroid0"].shape[0] == 300
        for k in ("position", "rotation", "velocity", "traction"):
            x, y = a["frames/" + k][()], b["frames/" + k][()]
            assert x.shape == y.shape
            assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), k
        # and the run did something: blocks moved and interfaces carry force
        assert np.abs(a["frames/position"][-1] - a["blocks/centroid0"][()]).max() > 1e-5
        assert np.abs(a["frames/traction"][-1]).max() > 1e3


def test_halo_stages_only_with_several_ranks(runs):
    assert "halo" not in runs[1][1]
    out = runs[2][1]
    assert "halo-forward" in out and "halo-reverse" in out
    assert out.count("pipeline of") == 1  # rank 0 alone prints
    assert out.count("parrbsm mpi_plate: complete") == 1


def test_launcher_mismatch_is_a_clear_error(tmp_path):
    env = dict(os.environ, OMPI_COMM_WORLD_SIZE="2")
    r = subprocess.run([sys.executable, "-m", "parrbsm", str(DATA / "mpi_plate.toml"), "--no-output"],
                       env=env, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "different MPI" in r.stderr and "Traceback" not in r.stderr
