"""Cluster batch jobs: checkpoints and bitwise restarts on other rank counts, SIGTERM at the
wall-time limit, and a failing or killed rank ending the whole job quickly."""

import os
import re
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import CASES, DATA, MPIRUN, run_mpi

pytestmark = pytest.mark.mpi
PARRBSM = [sys.executable, "-m", "parrbsm"]


def same_frames(a, b, contacts=True):
    with h5py.File(a) as x, h5py.File(b) as y:
        assert np.array_equal(x["frames/step"][()], y["frames/step"][()])
        for k in ("position", "rotation", "velocity"):
            assert np.array_equal(x["frames/" + k][()].view(np.uint64), y["frames/" + k][()].view(np.uint64)), k
        if contacts:
            for k in ("offset", "blocks", "normal_force", "shear_force"):
                assert np.array_equal(x["contacts/" + k][()], y["contacts/" + k][()]), k
        for k in WHOLE_RUN:  # what the output says of the whole run, a restart's part included
            assert k in x.attrs and x.attrs[k] == y.attrs[k], (k, x.attrs.get(k), y.attrs.get(k))
        # a ratio of energy differences from rank sums: the sums' round-off (1e-16 of the energies),
        # over a balance error of 1e-5 and more of them, is 1e-11 of it (5e-11 measured)
        assert np.isclose(x.attrs["balance_error"], y.attrs["balance_error"], rtol=1e-9, atol=1e-14)
        return y.attrs["status"]


# the output's attributes about the whole run, bit for bit (the checks' extremes, the dt's range)
WHOLE_RUN = ("max_penetration", "max_unresisted_overlap", "dt_min", "dt_max", "dt_changes", "dt_last")


def test_restart_on_another_rank_count_is_bitwise(tmp_path):
    wall = DATA / "mpi_wall.toml"  # loose blocks collapsing: contacts, histories, migrations
    assert run_mpi(1, wall, "--out", tmp_path / "full.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(2, wall, "--out", tmp_path / "cut.h5", "--checkpoint-every", "500", "--steps", "700", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "cut.ckpt.h5") as ck:
        assert ck.attrs["step"] == 500 and ck.attrs["ranks"] == 2
        assert "blocks" not in ck["states/domain"] or not len(ck["states/domain/blocks"])  # no rank held it all
        label = ck.attrs["label"]
    folders = list((tmp_path / "cut.ckpt.h5.parts").iterdir())
    assert [f.name for f in folders] == [label]  # the checkpoint at step 500 replaced none, and left one
    ids, keys = [], 0
    for k in range(2):  # each rank wrote its own part: the blocks of its id range, with their pairs
        with h5py.File(folders[0] / f"rank-{k:04d}.h5") as part:
            ids.append(part["ids"][()])
            keys += part["states/contacts/pairs/keys"].size
    assert ids[0].size and ids[1].size and np.array_equal(np.concatenate(ids), np.arange(sum(map(len, ids))))
    assert keys > 100  # the pairs and their histories are in it
    r = run_mpi(3, wall, "--out", tmp_path / "cut.h5", "--restart", tmp_path / "cut.ckpt.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert same_frames(tmp_path / "full.h5", tmp_path / "cut.h5") == "complete"


def whole_and_restarted(tmp_path, case, ranks, cut, args=()):
    """The case run whole, and run cut (`cut`: where it checkpoints and stops) then restarted;
    ranks: the rank counts of the three runs. Returns the two outputs."""
    full, part = tmp_path / "full.h5", tmp_path / "cut.h5"
    assert run_mpi(ranks[0], case, "--out", full, *args, "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(ranks[1], case, "--out", part, *args, *cut, "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = run_mpi(ranks[2], case, "--out", part, "--restart", tmp_path / "cut.ckpt.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    return full, part


def test_restart_across_changes_of_the_automatic_dt_is_bitwise(tmp_path):
    """The automatic dt changes as the blocks settle and the pebble's stiff joint comes near and
    lands (56 changes, measured; the bound of the contacts that act moves with every step): a
    run cut at step 6000 on 2 ranks and restarted on 1 goes through the later changes as the
    uninterrupted run does, with the first run's frame schedule."""
    full, part = whole_and_restarted(tmp_path, DATA / "falling_pebble.toml", (2, 2, 1),
                                     ("--checkpoint-every", "6000", "--steps", "6100"))
    assert same_frames(full, part) == "complete"
    with h5py.File(full) as x, h5py.File(part) as y:
        assert x.attrs["dt_changes"] == y.attrs["dt_changes"] >= 3
        assert x.attrs["dt_min"] == y.attrs["dt_min"] and x.attrs["dt_last"] == y.attrs["dt_last"]
        t = x["frames/time"][()]
        assert np.array_equal(t, y["frames/time"][()])
        # [output] interval = 0.01 s: frame k at the first step at or past k T, whatever dt does
        assert np.array_equal(np.floor(t / 0.01 + 1e-9), np.arange(len(t))) and len(t) == 11
        assert np.all(t - 0.01 * np.arange(len(t)) <= x.attrs["dt_max"])  # within a step
        assert np.abs(x["energy/step_work"][()]).max() > 0.0  # the changes moved energy, booked
        assert x.attrs["balance_error"] < 1e-5  # measured 2.3e-6


def test_unsafe_dt_holds_across_a_restart(tmp_path):
    """A user dt above the bound of the contacts that come (3e-6 s against 1.99e-6 s at step 28529,
    when the pebble lands) stops the run there; with --unsafe-dt it runs on, also after a
    restart, which cannot repeat the flag (the checkpoint carries it)."""
    pebble = DATA / "falling_pebble.toml"
    r = run_mpi(1, pebble, "--out", tmp_path / "safe.h5", "--dt", "3e-6", "-q", cwd=tmp_path)
    assert r.returncode == 3 and "exceeds the stability bound of the contacts acting now" in r.stderr, r.stderr
    # not "use dt <= bound": that bound is of a state the large steps led to (an outside trial's
    # dt = 0.01 s drop was told 7.7e-6 s, where 1.3e-4 s runs)
    assert "use dt = \"auto\"" in r.stderr and "use dt <=" not in r.stderr, r.stderr
    full, part = whole_and_restarted(tmp_path, pebble, (1, 1, 1), ("--checkpoint-every", "20000", "--steps", "20100"),
                                     args=("--dt", "3e-6", "--unsafe-dt"))
    assert same_frames(full, part) == "complete"


def test_restart_of_a_fractured_beam_is_bitwise(tmp_path):
    # bonds break during the run: damage and breaks carried over
    full, part = whole_and_restarted(tmp_path, DATA / "beam_impact.toml", (1, 1, 2),
                                     ("--checkpoint-every", "0.03s", "--steps", "4000"))
    same_frames(full, part)
    with h5py.File(full) as x, h5py.File(part) as y:
        assert x["fracture/bond"].size > 0
        for k in ("time", "bond", "gauss_point", "mode"):
            assert np.array_equal(x["fracture/" + k][()], y["fracture/" + k][()]), k


def test_restart_of_a_cracking_strip_is_bitwise(tmp_path):
    # softening bonds mid-crack at the cut: their damage, slips and ledger history carried over
    full, part = whole_and_restarted(tmp_path, DATA / "mpi_notched.toml", (1, 2, 3),
                                     ("--checkpoint-every", "1000", "--steps", "1100"))
    assert same_frames(full, part) == "complete"
    with h5py.File(full) as x, h5py.File(part) as y:
        d = x["frames/damage"][()]
        assert ((d > 0) & (d < 1)).any()  # some points were part-way through softening
        assert np.array_equal(d.view(np.uint64), y["frames/damage"][()].view(np.uint64))
        # the energy rows (fewer whole, every step cut: --steps 1100 set the schedule) agree
        # where both have one, to the round-off of the ranks' partial sums
        tx, ty = x["energy/time"][()], y["energy/time"][()]
        common, ix, iy = np.intersect1d(tx, ty, return_indices=True)
        wx, wy = x["energy/fracture_work"][()], y["energy/fracture_work"][()]
        assert common.size > 300 and -wx[-1] > 30.0
        assert np.allclose(wx[ix], wy[iy], rtol=0.0, atol=1e-12 * np.abs(wx).max())
        # the support groups' reactions are carried over the restart in the same rows
        fx, fy = x["supports/force"][()], y["supports/force"][()]
        assert np.array_equal(x["supports/time"][()], tx) and np.array_equal(y["supports/time"][()], ty)
        assert np.abs(fx).max() > 1e5  # the pull on the strip (a few hundred kN)
        assert np.allclose(fx[ix], fy[iy], rtol=0.0, atol=1e-12 * np.abs(fx).max())


def wait_for(path, job, timeout=180):
    """Until the time loop runs (its first checkpoint is on disk): set-up may compile kernels."""
    t0 = time.monotonic()
    while not path.exists():
        assert job.poll() is None, job.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.2)


def test_sigterm_writes_a_checkpoint_and_the_restart_continues_bitwise(tmp_path):
    plate = DATA / "mpi_plate.toml"
    cmd = [str(MPIRUN), "-n", "2", *PARRBSM, str(plate), "--out", str(tmp_path / "job.h5"), "--steps", "1000000",
           "--checkpoint-every", "2000"]
    job = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(tmp_path / "job.ckpt.h5", job)
    time.sleep(1.0)
    job.send_signal(signal.SIGTERM)  # what the batch system sends at the time limit
    out, err = job.communicate(timeout=60)
    assert job.returncode == 143, err
    assert "stopped by SIGTERM at step" in err and "Traceback" not in err
    stop = int(re.search(r"at step (\d+)", err).group(1))
    with h5py.File(tmp_path / "job.h5") as h5:  # closed cleanly, renamed, readable
        assert h5.attrs["status"] == "interrupted" and h5["frames/step"][-1] <= stop
    with h5py.File(tmp_path / "job.ckpt.h5") as ck:
        assert ck.attrs["step"] == stop
    total = stop + 300
    r = run_mpi(3, plate, "--out", tmp_path / "job.h5", "--restart", tmp_path / "job.ckpt.h5", "--steps", total,
                "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert run_mpi(2, plate, "--out", tmp_path / "ref.h5", "--steps", total, "-q", cwd=tmp_path).returncode == 0
    assert same_frames(tmp_path / "ref.h5", tmp_path / "job.h5", contacts=False) == "complete"


def test_a_signal_to_one_rank_stops_every_rank_with_its_name(tmp_path):
    """SIGTERM to rank 1 only: rank 0 (which prints) names SIGTERM and every rank exits 143."""
    cmd = [str(MPIRUN), "-n", "2", *PARRBSM, str(DATA / "mpi_plate.toml"), "--out", str(tmp_path / "one.h5"),
           "--steps", "1000000", "--checkpoint-every", "2000"]
    job = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ranks = job.stderr.readline()  # "parrbsm: 2 ranks (rank:pid@host) 0:PID@host 1:PID@host"
    pid = int(re.search(r" 1:(\d+)@", ranks).group(1))
    wait_for(tmp_path / "one.ckpt.h5", job)
    os.kill(pid, signal.SIGTERM)
    out, err = job.communicate(timeout=60)
    assert job.returncode == 143, err
    assert "stopped by SIGTERM at step" in err and "None" not in err


def test_an_error_on_one_rank_ends_the_job_with_its_rank_and_cause(tmp_path):
    # only rank 0 writes the master, at the end: a folder where its temporary file must go fails
    # there alone, while the other rank waits in the closing barrier
    (tmp_path / "run.h5.part").mkdir()
    t0 = time.monotonic()
    r = run_mpi(2, DATA / "mpi_plate.toml", "--out", tmp_path / "run.h5", "--steps", "50", "-q", cwd=tmp_path,
                timeout=120)
    assert time.monotonic() - t0 < 60
    assert r.returncode != 0
    assert re.search(r"rank 0 of 2 failed: \w+Error: .*run\.h5\.part", r.stderr) and "ending the job" in r.stderr


def test_a_killed_rank_ends_the_job_within_seconds(tmp_path):
    cmd = [str(MPIRUN), "-n", "2", *PARRBSM, str(DATA / "mpi_plate.toml"), "--out", str(tmp_path / "k.h5"),
           "--steps", "1000000", "--checkpoint-every", "2000"]
    # a mark in the environment (the launcher passes it on to the ranks, each in its own session)
    # finds the job's processes, so that a launcher that hangs is ended with its ranks (below)
    tag = f"{os.getpid()}-{tmp_path.name}"
    mark = f"PARRBSM_TEST_JOB={tag}"
    job = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=dict(os.environ, PARRBSM_TEST_JOB=tag))
    try:
        wait_for(tmp_path / "k.ckpt.h5", job)
        victim = next((pid for pid, env in _marked(mark) if b"PMI_RANK=1" in env), None)
        assert victim is not None
        os.kill(victim, signal.SIGKILL)  # a node failure, as the rank sees it
        t0 = time.monotonic()
        try:
            out, err = job.communicate(timeout=60)
        except subprocess.TimeoutExpired:  # fail here, not by leaving the job to run beside the other tests
            _kill_marked(mark)
            out, err = job.communicate()
            pytest.fail(f"the job did not end within 60 s of rank 1's SIGKILL:\n{out[-2000:]}\n{err[-2000:]}")
        assert time.monotonic() - t0 < 20
        assert job.returncode != 0
        # the launcher names the first process it saw end badly: the one killed, or one it ended on
        # the way out (seen once in CI); either way parrbsm's start-up line maps each to its rank
        start_up = next(line for line in err.splitlines() if "(rank:pid@host)" in line)
        named = re.findall(r"PID (\d+)", out)
        assert named and "signal 9" in out, out
        assert all(re.search(rf" \d+:{pid}@", start_up) for pid in named), (out, start_up)
        assert f" 1:{victim}@" in start_up
        assert not (tmp_path / "k.h5").exists()  # nothing that looks like whole results
        with h5py.File(tmp_path / "k.ckpt.h5") as ck:  # and the last checkpoint is whole
            assert ck.attrs["step"] > 0
    finally:  # whatever failed, neither the launcher nor a rank runs on beside the other tests
        _kill_marked(mark)
        if job.poll() is None:
            job.kill()
            job.communicate()


def _marked(mark):
    """(pid, environment entries) of the other processes whose environment holds `mark` (NAME=VALUE)."""
    want = mark.encode()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f"/proc/{pid}/environ", "rb") as f:
                env = f.read().split(b"\0")
        except OSError:
            continue
        if want in env:
            yield int(pid), env


def _kill_marked(mark):
    """SIGKILL every process whose environment holds `mark`."""
    for pid, _ in _marked(mark):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            continue


@pytest.mark.parametrize("args,key", [(["--checkpoint-every", "soon"], "--checkpoint-every"),
                                      (["--checkpoint-every", "-5"], "--checkpoint-every"),
                                      (["--restart", "nowhere.ckpt.h5"], "--restart")])
def test_bad_checkpoint_options_are_refused(tmp_path, args, key):
    from conftest import run_cli
    r = run_cli(DATA / "mpi_plate.toml", *args, "--no-output", cwd=tmp_path)
    assert r.returncode == 2 and f"[{key}]" in r.stderr and "Traceback" not in r.stderr


def test_a_checkpoint_restarts_only_its_own_case(tmp_path):
    from conftest import run_cli
    assert run_cli(DATA / "mpi_plate.toml", "--steps", "20", "--checkpoint-every", "10", "--out",
                   tmp_path / "p.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_cli(CASES / "cantilever.toml", "--restart", tmp_path / "p.ckpt.h5", "--no-output", cwd=tmp_path)
    assert r.returncode == 2 and "written by another case text (case mpi_plate)" in r.stderr, r.stderr
    # one value edited: the line names where the texts part (an outside trial's edited friction
    # was told 'a different case (rock_slope)', its own case's name)
    edited = tmp_path / "mpi_plate.toml"
    edited.write_text((DATA / "mpi_plate.toml").read_text().replace("E = 1.0e9", "E = 1.1e9"))
    r = run_cli(edited, "--restart", tmp_path / "p.ckpt.h5", "--no-output", cwd=tmp_path)
    assert r.returncode == 2 and "is 'E = 1.0e9', this case file's is 'E = 1.1e9'" in r.stderr, r.stderr


def test_each_rank_writes_its_part_and_the_master_joins_them(tmp_path):
    from parrbsm import open_results
    outs = {}
    for n in (1, 4):
        out = tmp_path / f"plate{n}.h5"
        r = run_mpi(n, DATA / "mpi_plate.toml", "--out", out, "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        parts = sorted((tmp_path / f"plate{n}.h5.parts").glob("*/rank-*.h5"))
        assert len(parts) == n
        with h5py.File(out) as h5:
            assert h5["frames/position"].is_virtual and h5["frames/traction"].is_virtual
            sources = {s.file_name for s in h5["frames/position"].virtual_sources()}
            assert sources == {f"plate{n}.h5.parts/{p.parent.name}/{p.name}" for p in parts}
        with h5py.File(parts[-1]) as h5:  # a part holds only its range of blocks
            assert h5["frames/position"].shape[1] == h5.attrs["blocks"][1] - h5.attrs["blocks"][0] < 300 or n == 1
        outs[n] = open_results(out)
    a, b = outs[1], outs[4]
    for k in ("time", "position", "rotation", "velocity", "vertices", "traction"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.shape == y.shape and np.array_equal(x, y), k
    # energies are per-rank sums, reduced: equal to round-off of the scene's energy, not bitwise
    scale = np.abs(a.energy["kinetic"] + a.energy["spring"]).max()
    for k in a.energy:
        assert np.allclose(a.energy[k], b.energy[k], rtol=0.0, atol=1e-12 * scale), k


def test_the_slurm_template_stops_at_the_time_limit_and_resubmits_a_restart(tmp_path):
    """The batch script without Slurm: mpirun as the launcher, SIGTERM to the batch shell as
    Slurm's --signal sends it, and an echo in place of sbatch."""
    script = CASES.parent / "scripts" / "slurm" / "parrbsm.sbatch"
    env = dict(os.environ, CASE=str(DATA / "mpi_plate.toml"), OUT=str(tmp_path / "job.h5"), EVERY="2000",
               LAUNCH="mpirun", NTASKS="2", PARRBSM=str(MPIRUN.parent / "parrbsm"), EXTRA="--steps 1000000",
               RESUBMIT="echo would-resubmit", PATH=f"{MPIRUN.parent}:{os.environ['PATH']}")
    job = subprocess.Popen(["bash", str(script)], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    wait_for(tmp_path / "job.ckpt.h5", job)
    job.send_signal(signal.SIGTERM)
    out, err = job.communicate(timeout=120)
    assert job.returncode == 0, err
    assert "srun launch:   srun --kill-on-bad-exit=1 --ntasks=2" in out and "mpirun launch: mpirun -n 2" in out
    assert "time limit near" in out and "would-resubmit" in out, out + err
    with h5py.File(tmp_path / "job.h5") as h5:
        assert h5.attrs["status"] == "interrupted"
    again = subprocess.run(["bash", str(script)], cwd=tmp_path, env=dict(env, DRY_RUN="1"), capture_output=True,
                           text=True)
    assert f"--restart {tmp_path / 'job.ckpt.h5'}" in again.stdout
