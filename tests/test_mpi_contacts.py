"""Contacts across ranks with migrating blocks: bitwise identical for 1, 2, 3 and 4 ranks."""

import h5py
import numpy as np
import pytest

from conftest import DATA, run_mpi

pytestmark = pytest.mark.mpi


@pytest.fixture(scope="module")
def walls(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wall")
    out = {}
    for n in (1, 2, 3, 4):
        path = tmp / f"wall_n{n}.h5"
        r = run_mpi(n, DATA / "mpi_wall.toml", "--out", path, cwd=tmp)
        assert r.returncode == 0, r.stderr
        out[n] = (path, r.stdout)
    return out


@pytest.mark.parametrize("n", [2, 3, 4])
def test_collapsing_wall_is_bitwise_identical_with_migration(walls, n):
    path, stdout = walls[n]
    migrations = int(stdout.split(" block migrations")[0].split(", ")[-1])
    assert migrations > 0  # blocks did change rank during the run
    with h5py.File(walls[1][0]) as a, h5py.File(path) as b:
        assert a["blocks/centroid0"].shape[0] >= 200
        for k in ("position", "rotation", "velocity"):
            x, y = a["frames/" + k][()], b["frames/" + k][()]
            assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), k
        for k in ("blocks", "normal_force", "shear_force"):
            assert np.array_equal(a["contacts/" + k][()], b["contacts/" + k][()]), k
        moved = np.abs(a["frames/position"][-1] - a["blocks/centroid0"][()]).max()
        assert moved > 0.5  # the wall really collapsed
