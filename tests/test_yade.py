"""YADE cross-check (validation/yade): small versions of the cases run in both codes and compared
with each other and with the analytic solution. Skipped, with the reason, where `yade` is missing;
.ci/run installs it. Tolerances are justified in validation/yade/README.md."""

import math
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent.parent / "validation" / "yade"
sys.path.insert(0, str(HERE))

import compare  # noqa: E402
import mapping  # noqa: E402
import observables  # noqa: E402

needs_yade = pytest.mark.skipif(compare.yade_program() is None, reason=compare.MISSING)


def both(case, variant=None, young=mapping.Y):
    r = compare.run_both(case, variant, young=young, fraction=mapping.BASE_FRACTION[case], small=True)
    return r["scene"], r["parrbsm"]["observables"], r["yade"]["observables"], r["analytic"]


def rel(a, b):
    return abs(a - b) / abs(b)


def test_committed_twins_are_the_mapping_of_the_cases():
    for case, variants in mapping.RUNS.items():
        for v in variants:
            s = mapping.scene(case, variant=v)
            shipped = (HERE / "twins" / f"{s['name']}.toml").read_text()
            assert shipped == mapping.twin_case(s, safety=mapping.BASE_FRACTION[case]), (
                f"twins/{s['name']}.toml is stale: run python validation/yade/run.py --write-twins")


def test_stiffness_mapping_gives_the_same_flat_contact_spring():
    s = mapping.scene("collide")
    kn, ks = mapping.parrbsm_contact(s)
    L, t = s["contact_length"], s["thickness"]
    assert kn * t * L == pytest.approx(s["young"] / 2 * L * t)        # YADE: F = (Y/2) V, V = L t delta
    assert ks * t * L == pytest.approx(s["young"] * s["shear_ratio"] / 2)  # YADE: k_s = Y P / 2


def test_rocking_time_matches_the_equation_of_motion():
    from scipy.integrate import solve_ivp
    a = mapping.ROCK_ALPHA
    p2 = 3 * 9.81 / (4 * 0.5 * math.hypot(mapping.ROCK_B, mapping.ROCK_H))
    for theta0, target in ((0.9 * a, 0.0), (1.1 * a, math.pi / 4)):
        ev = lambda t, y: y[0] - target  # noqa: E731
        ev.terminal = True
        sol = solve_ivp(lambda t, y: [y[1], -p2 * math.sin(a - y[0])], [0, 5], [theta0, 0.0], events=ev,
                        rtol=1e-12, atol=1e-14)
        assert observables.rocking_time(theta0, target) == pytest.approx(sol.t_events[0][0], rel=1e-8)


# parrbsm alone against the rigid-block solutions (no YADE needed): the rocking block and the wall
def test_parrbsm_rocking_block_follows_housner():
    s = mapping.scene("rocking", variant="return", small=True)
    obs = compare.run_parrbsm("rocking", "return", fraction=0.5, small=True)["observables"]
    assert obs["first impact time [s]"] == pytest.approx(observables.rocking_time(s["theta0"], 0.0), rel=5e-3)
    assert obs["largest tilt / alpha"] == pytest.approx(0.9, abs=1e-3)
    s = mapping.scene("rocking", variant="topple", small=True)
    obs = compare.run_parrbsm("rocking", "topple", fraction=0.5, small=True)["observables"]
    assert obs["time to 45 deg [s]"] == pytest.approx(observables.rocking_time(s["theta0"], math.pi / 4), rel=5e-3)


def test_parrbsm_wall_courses_sink_by_the_joint_compression():
    s = mapping.scene("wall", small=True)
    obs = compare.run_parrbsm("wall", fraction=0.5, small=True)["observables"]
    for k, v in observables.expected(s, obs).items():
        if k.startswith("settlement"):
            assert obs[k] == pytest.approx(v, rel=0.01), k
    assert obs["largest horizontal drift [m]"] < 1e-6


@pytest.mark.yade
@needs_yade
def test_yade_sliding_block():
    s, p, y, ref = both("slide", "slide")
    exp = observables.expected(s, p)
    assert rel(p["distance at T [m]"], y["distance at T [m]"]) < 5e-3
    assert rel(p["distance at T [m]"], exp["distance at T [m]"]) < 0.01
    assert rel(y["distance at T [m]"], observables.expected(s, y)["distance at T [m]"]) < 0.01
    assert rel(p["acceleration [m/s^2]"], ref["acceleration [m/s^2]"]) < 5e-3
    assert rel(y["acceleration [m/s^2]"], ref["acceleration [m/s^2]"]) < 5e-3


@pytest.mark.yade
@needs_yade
def test_yade_block_sticks_below_the_friction_angle():
    _, p, y, _ = both("slide", "stick")
    assert abs(p["drift over the second half [m]"]) < 1e-6 and abs(y["drift over the second half [m]"]) < 1e-6
    # only the elastic shear of the contact: both codes have the same spring, so the same offset
    assert abs(p["displacement at T [m]"]) < 1e-4 and abs(y["displacement at T [m]"]) < 1e-4


@pytest.mark.yade
@needs_yade
def test_yade_head_on_collision():
    _, p, y, ref = both("collide")
    for o in (p, y):
        assert o["momentum error (of m v0)"] < 1e-12
        assert o["velocity of block 0 after [m/s]"] == pytest.approx(-1.0, abs=5e-3)
        assert o["velocity of block 1 after [m/s]"] == pytest.approx(1.0, abs=5e-3)
        assert rel(o["contact duration [s]"], ref["contact duration [s]"]) < 0.02
    assert rel(p["contact duration [s]"], y["contact duration [s]"]) < 0.025


@pytest.mark.yade
@needs_yade
def test_yade_rocking_and_toppling():
    s, p, y, ref = both("rocking", "return")
    t1 = ref["first impact time [s]"]
    assert rel(p["first impact time [s]"], t1) < 5e-3
    # YADE's pivot is a corner whose overlap volume grows with the square of its depth: soft, so its
    # block falls back later than the rigid one; it still returns (never tilts beyond theta0)
    assert y["first impact time [s]"] > t1 and y["largest tilt / alpha"] <= 0.9 + 1e-3
    s, p, y, ref = both("rocking", "topple")
    t45 = ref["time to 45 deg [s]"]
    assert rel(p["time to 45 deg [s]"], t45) < 5e-3
    assert rel(y["time to 45 deg [s]"], t45) < 0.06


@pytest.mark.yade
@needs_yade
def test_yade_stack_at_rest():
    _, p, y, ref = both("stack")
    for k, w in ref.items():
        assert rel(p[k], w) < 1e-3 and rel(y[k], w) < 1e-3, k


@pytest.mark.yade
@needs_yade
def test_yade_wall_settles():
    s, p, y, _ = both("wall")
    exp = observables.expected(s, p)
    for k, v in exp.items():
        if k.startswith("settlement"):
            assert rel(p[k], v) < 0.01 and rel(y[k], v) < 0.01 and rel(p[k], y[k]) < 0.01, k


@pytest.mark.yade
@needs_yade
def test_parrbsm_validate_writes_the_report(tmp_path):
    from parrbsm.cli import main
    assert main(["validate", "--cases", "collide", "--no-sweep", "--small", "--out", str(tmp_path)]) == 0
    report = (tmp_path / "REPORT.md").read_text()
    assert "| collide | contact duration [s] |" in report and (tmp_path / "collide.png").stat().st_size > 0
