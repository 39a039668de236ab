"""A blow-up is caught within a few steps, exit 3, and the last good state is kept."""

import numpy as np
import h5py
import pytest

from parrbsm import open_results
from conftest import CASES, run_cli, run_mpi


def test_forced_dt_above_the_bound_is_stopped(tmp_path):
    case = CASES / "voronoi_vibration.toml"
    out = tmp_path / "boom.h5"
    r = run_cli(case, "--dt", "7e-6", "--unsafe-dt", "--out", out, "-q", cwd=tmp_path)  # bound 4.67e-6
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr
    assert "instability at step" in r.stderr and "block(s)" in r.stderr
    assert "most loaded interface(s) there: bond " in r.stderr  # and where it started: the interfaces
    step = int(r.stderr.split("instability at step ")[1].split()[0])
    assert step < 60  # growth ~ 50x per step from round-off: a few tens of steps
    res = open_results(out)
    assert res.status == "unstable"
    lg = res.last_good
    assert lg is not None and lg["step"] <= step
    assert np.isfinite(lg["position"]).all() and np.isfinite(lg["velocity"]).all()
    # the saved state is not yet blown up: speeds stay of the order of the initial 1 m/s
    assert np.abs(lg["velocity"][:, :2]).max() < 10.0
    with h5py.File(out) as h5:
        assert "failure" in h5.attrs
    info = run_cli("info", out, cwd=tmp_path)  # what a user sees of it
    assert info.returncode == 0
    assert "voronoi_vibration: unstable" in info.stdout and f"last good   step {lg['step']}," in info.stdout
    assert "stopped     instability at step" in info.stdout


def test_nonfinite_input_cannot_run(tmp_path):
    # nan cannot even be written as a valid value: the case file is refused
    p = tmp_path / "nan.toml"
    p.write_text((CASES / "voronoi_vibration.toml").read_text().replace("velocity = [0.0, 1.0]",
                                                                       "velocity = [0.0, nan]"))
    r = run_cli(p, cwd=tmp_path)
    assert r.returncode == 2 and "initial_velocity[0].velocity" in r.stderr


@pytest.mark.mpi
def test_the_last_good_state_on_two_ranks_is_the_one_rank_state(tmp_path):
    """On 2 ranks the blow-up stops at the same step, and the last good state, gathered on the
    master alone (run/simulation._close_unstable), is the 1-rank run's bit for bit."""
    case = CASES / "voronoi_vibration.toml"
    got = {}
    for n in (1, 2):
        out = tmp_path / f"boom{n}.h5"
        r = run_mpi(n, case, "--dt", "7e-6", "--unsafe-dt", "--out", out, "-q", cwd=tmp_path)
        assert r.returncode == 3, r.stderr
        got[n] = open_results(out).last_good
    assert got[1]["step"] == got[2]["step"]
    for k in ("position", "velocity"):
        assert np.array_equal(got[1][k], got[2][k]), k


def test_a_run_stopped_unstable_keeps_the_breaks_before_its_last_good_state(tmp_path, monkeypatch):
    """The falling block breaks the bonded beam; the run is then stopped by an instability (one
    injected into the checks stage after its own checks, so the last good state is that step's):
    the output keeps /fracture with the breaks up to the last good state, those of the complete
    run up to then (an outside trial's unstable run had lost them, 'broken Gauss points 0')."""
    from parrbsm.errors import InstabilityError
    from parrbsm.model.case import load_case
    from parrbsm.run import checks
    from parrbsm.run.simulation import run_case
    from conftest import DATA
    case = load_case(DATA / "beam_impact.toml")
    full = open_results(run_case(case, out=tmp_path / "full.h5", steps=3000, quiet=True).output)
    stop = 2500
    assert 0 < (full.breaks["time"] < full.time[-1] * stop / 3000).sum() < len(full.breaks["time"])
    checked = checks.StabilityCheck.__call__

    def stopped(self, ctx):
        checked(self, ctx)
        if ctx.step == stop:
            raise InstabilityError("injected at step 2500", step=ctx.step)

    monkeypatch.setattr(checks.StabilityCheck, "__call__", stopped)
    with pytest.raises(InstabilityError):
        run_case(case, out=tmp_path / "cut.h5", steps=3000, quiet=True)
    cut = open_results(tmp_path / "cut.h5")
    assert cut.status == "unstable" and cut.last_good["step"] == stop + 1
    upto = cut.last_good["time"]
    kept = full.breaks["time"] <= upto
    assert 0 < kept.sum() == len(cut.breaks["time"])
    for k in full.breaks:
        assert np.array_equal(np.asarray(full.breaks[k])[kept], np.asarray(cut.breaks[k])), k


@pytest.mark.parametrize("unsafe", [False, True])
def test_an_unloaded_scene_at_rest_runs_and_its_blow_up_is_still_caught(tmp_path, unsafe):
    """A Voronoi plate that nothing loads (no gravity, loads, supports or motion: checking a model
    before loading it) holds only round-off in its springs; the balance check's floor is then the
    energy of the scene at a strain of 1e-8, not zero (an outside trial's such scene was stopped
    as unstable at step 1, 'energy balance error 0.337'). At 1.45 times its bound it still blows
    up from that round-off, and is stopped within 60 steps."""
    case = tmp_path / "rest.toml"
    case.write_text("[geometry]\nkind = \"voronoi\"\nsize = [1.0, 1.0]\nblocks = 10\n"
                    "[materials.rock]\nE = 1.0e9\nrho = 1000.0\n[time]\nsteps = 3000\n")
    r = run_cli(case, "--no-output", *(("--dt", "1.0e-4", "--unsafe-dt") if unsafe else ()), cwd=tmp_path)
    if not unsafe:
        assert r.returncode == 0, r.stderr
        assert float(r.stdout.split("energy balance error ")[1].split()[0]) < 1e-9
        return
    assert r.returncode == 3, r.stderr
    assert int(r.stderr.split("instability at step ")[1].split()[0]) < 60
    assert "round-off floor of a scene nothing loads" in r.stderr
