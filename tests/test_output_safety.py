"""What a run may write over (issue 15's defects 1, 3, 6, 7, 8, 9): refused before any computing,
one line, exit 2, and nothing the user had is touched."""

import os
import signal
import stat
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import CASES, MPIRUN, run_cli, run_mpi

PLATE = """
[case]
name = "res"
[geometry]
kind = "grid"
size = [1.0, 0.2]
cells = [10, 2]
[materials.m]
E = 1.0e9
nu = 0.0
rho = 2000.0
[[fixed]]
select = { box = [0.0, 0.0, 0.1, 0.2] }
[gravity]
g = [0.0, -9.81]
[time]
steps = 200
[output]
every = 20
"""


def refused(r, fragment):
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and fragment in r.stderr, r.stderr


def test_targets_that_are_not_results_are_refused(write_case, tmp_path):
    case = write_case(PLATE, "a.toml")
    before = case.read_bytes()
    refused(run_cli(case, "--out", "/dev/null", cwd=tmp_path), "is not a regular file")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    refused(run_cli(case, "--out", case, "--overwrite", cwd=tmp_path), "is the case file")
    refused(run_cli(case, "--checkpoint", case, cwd=tmp_path), "is the case file")
    assert case.read_bytes() == before
    refused(run_cli(case, "--out", tmp_path / "r.h5", "--checkpoint", tmp_path / "r.h5", cwd=tmp_path),
            "give the output and the checkpoint different names")
    refused(run_cli(case, "--out", tmp_path / "no" / "such" / "r.h5", cwd=tmp_path), "does not exist")
    refused(run_cli(case, "--out", tmp_path, cwd=tmp_path), "is not a regular file")
    assert not (tmp_path / "r.h5").exists()


def test_an_existing_result_is_replaced_only_when_asked(write_case, tmp_path):
    case = write_case(PLATE, "a.toml")
    assert run_cli(case, "-q", cwd=tmp_path).returncode == 0
    first = (tmp_path / "res.h5").read_bytes()
    refused(run_cli(case, "-q", cwd=tmp_path), "--overwrite")
    assert (tmp_path / "res.h5").read_bytes() == first
    heavier = write_case(PLATE.replace("-9.81", "-30.0"), "b.toml")
    old, = (tmp_path / "res.h5.parts").iterdir()
    (old / "model-rank-0001").mkdir()  # a set-up model's folder that NFS kept (model/on_disk.py)
    (old / "model-rank-0001" / ".nfs0000000001").write_bytes(b"")
    assert run_cli(heavier, "-q", "--overwrite", cwd=tmp_path).returncode == 0
    with h5py.File(tmp_path / "res.h5") as h5:
        assert "-30.0" in h5.attrs["case_text"]
    new, = (tmp_path / "res.h5.parts").iterdir()  # the replaced result's parts went, scratch and all
    assert new != old


def test_a_name_cannot_leave_the_folder_and_outputs_never_share_companions(write_case, tmp_path):
    for bad in ("../escaped", "/abs/x", "a/b", ".."):
        refused(run_cli(write_case(PLATE.replace('name = "res"', f'name = "{bad}"'), "n.toml"), cwd=tmp_path),
                "[case.name]")
    case = write_case(PLATE, "a.toml")
    for out in ("sweep.1", "sweep.2"):
        assert run_cli(case, "--out", tmp_path / out, "--checkpoint-every", "100", "-q", cwd=tmp_path).returncode == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert "sweep.1.xdmf" in names and "sweep.2.xdmf" in names
    assert "sweep.1.ckpt.h5" in names and "sweep.2.ckpt.h5" in names
    assert run_cli(case, "--out", tmp_path / "plain.h5", "-q", cwd=tmp_path).returncode == 0
    assert (tmp_path / "plain.xdmf").exists()  # NAME.h5 keeps its usual companions


def test_a_second_run_on_a_live_output_is_refused_and_a_killed_runs_lock_is_taken_over(write_case, tmp_path):
    case = write_case(PLATE.replace("steps = 200", "steps = 100000000"), "long.toml")
    first = subprocess.Popen([sys.executable, "-m", "parrbsm", str(case), "--out", str(tmp_path / "x.h5"), "-q"],
                             cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = tmp_path / "x.h5.lock"
    t0 = time.monotonic()
    while not lock.exists():
        assert first.poll() is None and time.monotonic() - t0 < 120, first.communicate()
        time.sleep(0.1)
    try:
        second = run_cli(write_case(PLATE, "short.toml"), "--out", tmp_path / "x.h5", "--overwrite", cwd=tmp_path)
        refused(second, f"in use by pid {first.pid}")
        assert first.poll() is None  # the first run goes on
    finally:
        first.send_signal(signal.SIGKILL)
        first.communicate()
    assert lock.exists()  # a killed run cannot clean up: the next one takes its lock over
    again = run_cli(write_case(PLATE, "short.toml"), "--out", tmp_path / "x.h5", "--overwrite", "-q", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert not lock.exists()


def test_a_damaged_checkpoint_is_refused(write_case, tmp_path):
    case = write_case(PLATE.replace("steps = 200", "steps = 400"), "a.toml")
    r = run_cli(case, "--out", tmp_path / "c.h5", "--checkpoint-every", "200", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ckpt = tmp_path / "c.ckpt.h5"
    with h5py.File(ckpt) as h5:
        part = tmp_path / "c.ckpt.h5.parts" / h5.attrs["label"] / "rank-0000.h5"
    with h5py.File(part, "r+") as h5:  # one mantissa bit of one velocity
        v = h5["states/domain/blocks/v"][()]
        bits = v.view(np.uint64)
        bits[1, 3] ^= np.uint64(1)
        h5["states/domain/blocks/v"][...] = bits.view(np.float64)
    refused(run_cli(case, "--restart", ckpt, "--out", tmp_path / "c.h5", cwd=tmp_path), "fails its checksum")
    with h5py.File(ckpt, "r+") as h5:  # and the master's own figures
        h5.attrs["time"] = h5.attrs["time"] * (1 + 1e-15)
    refused(run_cli(case, "--restart", ckpt, "--out", tmp_path / "c.h5", cwd=tmp_path), "fails its checksum")


@pytest.mark.mpi
def test_more_ranks_than_blocks(tmp_path):
    """Two blocks on three ranks: a rank with no blocks writes an empty part, and the output reads
    back as the one-rank run's."""
    case = CASES / "block_on_slope.toml"
    assert run_cli(case, "--steps", "300", "--out", tmp_path / "one.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(3, case, "--steps", "300", "--out", tmp_path / "three.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "one.h5") as a, h5py.File(tmp_path / "three.h5") as b:
        for k in ("position", "rotation", "velocity", "vertices"):
            assert np.array_equal(a["frames/" + k][()], b["frames/" + k][()]), k
    assert MPIRUN.exists()


def test_a_run_that_fails_while_closing_leaves_the_earlier_result_whole(write_case, tmp_path):
    """Issue 15's reproduction: the XDMF's temporary name is taken by a folder, so the second run
    fails at its very end; the first result (its master, parts and XDMF) reads as before."""
    a = write_case(PLATE, "a.toml")
    assert run_cli(a, "-q", cwd=tmp_path).returncode == 0
    with h5py.File(tmp_path / "res.h5") as h5:
        before = h5["frames/position"][()]
    (tmp_path / "res.xdmf.part").mkdir()
    b = write_case(PLATE.replace("-9.81", "-30.0"), "b.toml")
    r = run_cli(b, "-q", "--overwrite", cwd=tmp_path)
    assert r.returncode != 0
    with h5py.File(tmp_path / "res.h5") as h5:
        assert h5.attrs["status"] == "complete" and "-9.81" in h5.attrs["case_text"]
        assert np.array_equal(h5["frames/position"][()], before)  # its own parts, not b's
    assert not (tmp_path / "res.h5.lock").exists()


def test_a_restart_takes_over_only_its_own_runs_result(write_case, tmp_path):
    a = write_case(PLATE, "a.toml")
    b = write_case(PLATE.replace("-9.81", "-30.0"), "b.toml")
    out = tmp_path / "r.h5"
    assert run_cli(b, "--out", out, "--checkpoint-every", "100", "-q", cwd=tmp_path).returncode == 0
    ckpt = tmp_path / "r.ckpt.h5"
    # its own result: the restart takes over the frames up to the checkpoint
    assert run_cli(b, "--out", out, "--restart", ckpt, "-q", cwd=tmp_path).returncode == 0
    with h5py.File(out) as h5:
        assert h5["frames/step"][0] == 0 and "-30.0" in h5.attrs["case_text"]
    # another run's result at --out (the edited case rerun there) is refused, then replaced on request
    assert run_cli(a, "--out", out, "--overwrite", "-q", cwd=tmp_path).returncode == 0
    refused(run_cli(b, "--out", out, "--restart", ckpt, cwd=tmp_path), "holds another run's result")
    assert run_cli(b, "--out", out, "--restart", ckpt, "--overwrite", "-q", cwd=tmp_path).returncode == 0
    with h5py.File(ckpt) as ck:
        at = int(ck.attrs["step"])
    with h5py.File(out) as h5:  # none of a's frames: it starts after the restart's step
        assert h5["frames/step"][0] > at and "-30.0" in h5.attrs["case_text"]


def test_two_killed_runs_keep_both_runs_parts(write_case, tmp_path):
    case = write_case(PLATE.replace("steps = 200", "steps = 100000000"), "long.toml")
    for _ in range(2):
        p = subprocess.Popen([sys.executable, "-m", "parrbsm", str(case), "--out", str(tmp_path / "k.h5"), "-q",
                              "--overwrite"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        t0 = time.monotonic()
        while len(list((tmp_path / "k.h5.parts").glob("*/rank-0000.h5.part"))) < _ + 1:
            assert p.poll() is None and time.monotonic() - t0 < 120
            time.sleep(0.1)
        p.send_signal(signal.SIGKILL)
        p.communicate()
    assert len(list((tmp_path / "k.h5.parts").glob("*/rank-0000.h5.part"))) == 2


def test_a_run_killed_before_it_wrote_a_master_is_continued_with_all_its_frames(write_case, tmp_path):
    """A first run killed (no master yet): its restart takes the frames from its parts folder."""
    case = write_case(PLATE.replace("steps = 200", "steps = 100000000"), "long.toml")
    out, ckpt = tmp_path / "k.h5", tmp_path / "k.ckpt.h5"
    p = subprocess.Popen([sys.executable, "-m", "parrbsm", str(case), "--out", str(out), "-q",
                          "--checkpoint-every", "100"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while True:
        try:
            with h5py.File(ckpt, "r") as ck:
                if ck.attrs["step"] >= 1000:
                    break
        except OSError:
            pass
        assert p.poll() is None and time.monotonic() - t0 < 120
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.communicate()
    assert not out.exists()
    with h5py.File(ckpt, "r") as ck:
        total = int(ck.attrs["step"]) + 300
    assert run_cli(case, "--out", out, "--restart", ckpt, "--steps", total, "-q", cwd=tmp_path).returncode == 0
    assert run_cli(case, "--out", tmp_path / "ref.h5", "--steps", total, "-q", cwd=tmp_path).returncode == 0
    with h5py.File(out) as y, h5py.File(tmp_path / "ref.h5") as x:
        assert y["frames/step"][0] == 0 and np.array_equal(x["frames/step"][()], y["frames/step"][()])
        for k in ("position", "rotation", "velocity", "traction"):
            assert np.array_equal(x["frames/" + k][()].view(np.uint64), y["frames/" + k][()].view(np.uint64)), k
    assert len(list((tmp_path / "k.h5.parts").iterdir())) == 1  # the killed run's folder, merged, is gone


def _no_bigger_than(nbytes):
    def limit():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return limit


def check_failed_write(r, out, fragment):
    """One line naming the file and the cause, exit 1, and the earlier result as it was."""
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "intact" in lines[0], r.stderr[:3000]
    with h5py.File(out) as h5:
        assert h5.attrs["status"] == "complete" and "-9.81" in h5.attrs["case_text"]
        assert h5["frames/position"].shape == (11, 20, 2) and np.isfinite(h5["frames/position"][()]).all()


def test_a_write_that_fails_mid_run_is_one_line_and_the_earlier_result_stays(write_case, tmp_path):
    """A write HDF5 cannot make (here: past a file-size limit, EFBIG) is reported by h5py only as
    thousands of ignored errors at deallocation: it must end the run in one line, exit 1."""
    a = write_case(PLATE)
    b = write_case(PLATE.replace("steps = 200", "steps = 200000").replace("every = 20", "every = 1"), "b.toml")
    out = tmp_path / "res.h5"
    assert run_cli(a, "--out", out, "-q", cwd=tmp_path).returncode == 0
    r = subprocess.run([sys.executable, "-m", "parrbsm", str(b), "--out", str(out), "--overwrite", "-q"],
                       cwd=tmp_path, capture_output=True, text=True, preexec_fn=_no_bigger_than(64 << 20), timeout=300)
    check_failed_write(r, out, "File too large")


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MB file system (tmpfs), where this machine lets the tests mount one."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    yield disk
    subprocess.run(["umount", "-l", str(disk)])


def test_a_disk_that_fills_mid_run_is_one_line_and_the_earlier_result_stays(small_disk):
    (small_disk / "a.toml").write_text(PLATE)
    (small_disk / "b.toml").write_text(PLATE.replace("steps = 200", "steps = 200000").replace("every = 20", "every = 1"))
    out = small_disk / "res.h5"
    assert run_cli(small_disk / "a.toml", "--out", out, "-q", cwd=small_disk).returncode == 0
    r = run_cli(small_disk / "b.toml", "--out", out, "--overwrite", "-q", "--checkpoint-every", "1000",
                cwd=small_disk)
    check_failed_write(r, out, "no space left on device")
    assert not list(small_disk.glob("*.part")) and not list(small_disk.glob("*.room"))


def test_an_output_file_the_case_names_is_refused_under_the_case_s_key(tmp_path):
    """[output] file in a folder that does not exist: the line names the case file and
    [output.file], not the command line's --out (outside trial); given with --out, --out."""
    from conftest import BASE
    case = tmp_path / "o.toml"
    case.write_text(BASE + '\n[output]\nfile = "sub/x.h5"\n')
    r = run_cli(case, cwd=tmp_path)
    assert r.returncode == 2 and f"{case}: [output.file] folder" in r.stderr and "does not exist" in r.stderr, r.stderr
    r = run_cli(case, "--out", tmp_path / "nowhere" / "y.h5", cwd=tmp_path)
    assert r.returncode == 2 and "command line: [--out] folder" in r.stderr, r.stderr
