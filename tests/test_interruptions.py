"""Fault injection (issue 15, defect 5): a chain of interruptions on the MPI wall (a SIGTERM, a
SIGKILL of one rank, a restart refused in between, a SIGKILL of the launcher, restarts on other
rank counts) ends in one output that holds every frame, bitwise equal to an uninterrupted run.

Each interruption is sent once the run's checkpoint has passed a step; where the run then is
when the signal lands is left to chance, as on a cluster."""

import os
import re
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import DATA, MPIRUN, run_mpi

pytestmark = pytest.mark.mpi
WALL = DATA / "mpi_wall.toml"
# dt 1e-4 s: 10000 steps (1.0 s, before the heap presses soft corners 0.25 deep into the
# footing) take seconds, long
# enough to be interrupted three times
RUN = ["--dt", "1e-4", "--steps", "10000"]
RESTART = ["--steps", "10000"]  # a restart keeps the checkpoint's dt


def launch(n, tmp_path, *extra):
    cmd = [str(MPIRUN), "-n", str(n), sys.executable, "-m", "parrbsm", str(WALL), "--out", str(tmp_path / "w.h5"),
           "--checkpoint-every", "500", *extra]
    return subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))


def checkpoint_step(path):
    try:
        with h5py.File(path, "r") as ck:
            return int(ck.attrs["step"])
    except (OSError, KeyError):
        return -1


def when_past(job, ckpt, step, timeout=240):
    """Return once the run's checkpoint is at `step` or later."""
    t0 = time.monotonic()
    while checkpoint_step(ckpt) < step:
        assert job.poll() is None, job.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.05)


def rank_pids(job, n):
    line = job.stderr.readline()  # "parrbsm: N ranks (rank:pid@host) 0:PID@host ..."
    pids = {int(r): int(p) for r, p in re.findall(r" (\d+):(\d+)@", line)}
    assert len(pids) == n, line
    return pids


def gone(pids, timeout=60):
    t0 = time.monotonic()
    while any(os.path.exists(f"/proc/{p}") and "zombie" not in _state(p) for p in pids):
        assert time.monotonic() - t0 < timeout, "a rank outlived its launcher"
        time.sleep(0.1)


def _state(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            return f.read()
    except OSError:
        return "zombie"


def test_a_chain_of_interruptions_ends_in_every_frame_bitwise(tmp_path):
    ref = tmp_path / "ref"
    ref.mkdir()
    r = run_mpi(2, WALL, "--out", ref / "w.h5", *RUN, "-q", cwd=ref)
    assert r.returncode == 0, r.stderr
    out, ckpt = tmp_path / "w.h5", tmp_path / "w.ckpt.h5"

    a = launch(2, tmp_path, *RUN)  # 1. SIGTERM to the launcher, as a batch system does
    rank_pids(a, 2)
    when_past(a, ckpt, 2000)
    a.send_signal(signal.SIGTERM)
    _, err = a.communicate(timeout=120)
    assert a.returncode == 143, err
    first = checkpoint_step(ckpt)

    b = launch(3, tmp_path, "--restart", str(ckpt), *RESTART)  # 2. SIGKILL of one rank (a node fails)
    pids = rank_pids(b, 3)
    when_past(b, ckpt, first + 2000)
    os.kill(pids[1], signal.SIGKILL)
    b.communicate(timeout=120)
    assert b.returncode != 0
    gone(pids.values())
    second = checkpoint_step(ckpt)
    assert second >= first + 2000

    r = run_mpi(2, WALL, "--out", out, "--restart", ckpt, "--steps", "100", cwd=tmp_path)  # 3. refused
    assert r.returncode == 2 and "at or past" in r.stderr, r.stderr

    d = launch(2, tmp_path, "--restart", str(ckpt), *RESTART)  # 4. SIGKILL of the launcher
    pids = rank_pids(d, 2)
    when_past(d, ckpt, second + 2000)
    d.kill()
    d.communicate(timeout=120)
    gone(pids.values())
    third = checkpoint_step(ckpt)
    assert third >= second + 2000 and third < 10000

    r = run_mpi(1, WALL, "--out", out, "--restart", ckpt, *RESTART, cwd=tmp_path)  # 5. to the end, serial
    assert r.returncode == 0, r.stderr
    assert "missing" not in r.stderr, r.stderr

    with h5py.File(ref / "w.h5") as x, h5py.File(out) as y:
        assert y.attrs["status"] == "complete" and y.attrs["missing_frames"] == 0
        steps = y["frames/step"][()]
        assert np.array_equal(steps, np.append(np.arange(0, 10000, 150), 10000)), steps  # every frame, and the last
        assert np.array_equal(x["frames/step"][()], steps)
        for k in ("time", "position", "rotation", "velocity", "vertices"):
            assert np.array_equal(x["frames/" + k][()].view(np.uint64), y["frames/" + k][()].view(np.uint64)), k
        for k in ("offset", "blocks", "point", "normal", "normal_force", "shear_force"):
            assert np.array_equal(x["contacts/" + k][()], y["contacts/" + k][()]), k
        assert np.array_equal(x["energy/time"][()], y["energy/time"][()])
        # energies are sums over the ranks, in an order that depends on the rank count (measured:
        # 1.4e-15 to 7.6e-15 of the largest value); the frames above are bitwise
        for k in ("kinetic", "spring", "external_work", "damping_work", "friction_work"):
            a, b = x["energy/" + k][()], y["energy/" + k][()]
            assert np.max(np.abs(a - b)) <= 5e-14 * max(np.max(np.abs(a)), 1e-300), k
    # the killed segments' folders were merged and are gone; nothing but the result set is left
    assert [p.name for p in (tmp_path / "w.h5.parts").iterdir()] == [str(h5py.File(out).attrs["run_id"])]
