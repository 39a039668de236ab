"""What the terminal shows: the summary line (also with -q), no progress bar in logs, the
per-phase timing table on 1 and 2 ranks, the list of shipped cases."""

import re

import pytest

from conftest import CASES, DATA, run_cli, run_mpi


def test_quiet_keeps_the_summary_line_and_logs_get_no_bar(tmp_path):
    quiet = run_cli(CASES / "block_on_slope.toml", "--steps", "300", "--no-output", "-q", cwd=tmp_path)
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout.startswith("parrbsm block_on_slope: complete, 300 steps")
    # stderr is a pipe here, not a terminal: no progress bar, no carriage returns in the log
    loud = run_cli(CASES / "block_on_slope.toml", "--steps", "300", "--no-output", cwd=tmp_path)
    assert loud.returncode == 0 and "\r" not in loud.stderr + loud.stdout and "step/s" not in loud.stderr
    untimed = [re.sub(r"wall [^,]+, [^,]+ block-steps/s", "", r.stdout.splitlines()[0]) for r in (quiet, loud)]
    assert untimed[0] == untimed[1]


@pytest.mark.mpi
def test_timing_table_names_every_stage_on_one_and_two_ranks(tmp_path):
    one = run_cli(DATA / "mpi_wall.toml", "--steps", "300", "--no-output", "--timing", cwd=tmp_path)
    assert one.returncode == 0, one.stderr
    assert "timing over 1 rank" in one.stdout
    for phase in ("contacts", "integrate", "checks", "rebuild: broad phase", "other"):
        assert f"  {phase} " in one.stdout, phase
    two = run_mpi(2, DATA / "mpi_wall.toml", "--steps", "300", "--no-output", "--timing", cwd=tmp_path)
    assert two.returncode == 0, two.stderr
    assert "timing over 2 ranks" in two.stdout and "  halo-forward " in two.stdout
    shares = [float(line.split()[-1].rstrip("%")) for line in two.stdout.splitlines()
              if line.startswith("  ") and line.rstrip().endswith("%")]
    assert abs(sum(shares) - 100.0) < 1.0  # the phases and "other" cover the time loop


def test_list_names_every_shipped_case(tmp_path):
    out = run_cli("--list", cwd=tmp_path)
    assert out.returncode == 0
    assert sorted(line.split()[0] for line in out.stdout.splitlines()) == sorted(p.stem for p in CASES.glob("*.toml"))


def test_no_case_is_one_line_and_exit_2(tmp_path):
    out = run_cli(cwd=tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "--list" in out.stderr


def test_info_gives_the_set_up_dt_and_the_run_s_range(tmp_path):
    """`parrbsm info` labels the dt and bound it prints as the set-up's and adds the range the
    summary line gives (an outside trial read the set-up's bound beside the summary's last one
    as two figures for one thing): the collapsing wall's dt changes as contacts come and go."""
    out = tmp_path / "w.h5"
    r = run_cli(DATA / "mpi_wall.toml", "--steps", "300", "--out", out, "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    import h5py
    with h5py.File(out) as h5:
        a = dict(h5.attrs)
    assert a["dt_min"] < a["dt_max"]
    info = run_cli("info", out, cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    assert f"at the set-up (stability bound then {a['dt_bound']:.6g} s)" in info.stdout
    assert (f"dt over the run {a['dt_min']:.6g} .. {a['dt_max']:.6g} s ({a['dt_changes']} changes, "
            f"last {a['dt_last']:.6g} s)") in info.stdout
    summary = r.stdout.splitlines()[0]
    assert f"dt = {a['dt_min']:.4g}..{a['dt_max']:.4g} s" in summary


def test_the_summary_says_when_nothing_bounds_the_last_step():
    """A run that ends with nothing in contact and no bonds (a block in flight) has no stiffness
    bound at its last step: the line says so instead of printing 'bound inf s' (outside trial)."""
    from parrbsm.run.summary import RunSummary
    common = dict(name="drop", steps=10, dt=1e-4, wall=1.0, blocks=2, bonds=0, ranks=1, balance_error=0.0,
                  output=None, status="complete")
    assert "(no bond or contact bounds it at the end)" in RunSummary(dt_bound=float("inf"), **common).line()
    assert "inf" not in RunSummary(dt_bound=float("inf"), dt_changes=2, dt_range=(1e-5, 1e-4), **common).line()
    assert "(bound 0.0002 s)" in RunSummary(dt_bound=2e-4, **common).line()


def test_info_of_a_run_that_nothing_bounded_at_its_set_up(tmp_path):
    """A block dropped from above its base: at the set-up only its speed bounds dt (no bond, no
    contact yet), and info says so rather than 'stability bound then inf s'."""
    case = tmp_path / "drop.toml"
    case.write_text("[[block]]\nvertices = [[-1.0, -0.4], [1.0, -0.4], [1.0, 0.0], [-1.0, 0.0]]\n"
                    "[[block]]\nvertices = [[-0.15, 0.5], [0.15, 0.5], [0.15, 0.8], [-0.15, 0.8]]\n"
                    "[materials.concrete]\nE = 2.0e9\nnu = 0.15\nrho = 2300.0\n[contact]\nrestitution = 0.5\n"
                    "[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n[time]\nend_time = 0.4\n")
    r = run_cli(case, "--out", tmp_path / "drop.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    info = run_cli("info", tmp_path / "drop.h5", cwd=tmp_path)
    assert "from velocity at the set-up (no bond or contact bounded it then)" in info.stdout, info.stdout
    assert "inf" not in info.stdout.splitlines()[1]


def test_a_scene_far_from_the_origin_is_warned_about(tmp_path):
    """Positions are float64 in absolute coordinates: 1e6 m from the origin they round at 2e-10 m,
    a noise every spring feels (an outside trial's crack took another path there). Such a scene
    runs, with one warning line naming the distance and the remedy; near the origin, none."""
    text = "[geometry]\nkind = \"grid\"\nsize = [1.0, 0.2]\ncells = [10, 2]\n{origin}[materials.rock]\n" \
           "E = 1.0e9\nnu = 0.0\nrho = 2500.0\n[time]\nsteps = 5\n"
    for origin, warned in (("", False), ("origin = [1.0e6, 2.0e5]\n", True)):
        case = tmp_path / "far.toml"
        case.write_text(text.format(origin=origin))
        r = run_cli(case, "--no-output", "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if "warning" in ln]
        assert len(lines) == (1 if warned else 0), r.stderr
        if warned:
            assert "blocks lie up to 1e+06 m from the origin" in lines[0] and "move the scene near the origin" in lines[0]


def test_the_timing_table_keeps_the_output_s_close_out_of_the_loop_s_shares(tmp_path):
    """--timing with output: closing the output (joining the parts, the XDMF) happens after the
    time loop, so it is listed below the loop's phases without a share; the loop's shares add up
    to 100% with no negative "other" (an outside trial saw output 609%, other -562%)."""
    r = run_cli(CASES / "block_on_slope.toml", "--steps", "200", "--out", tmp_path / "s.h5", "--timing", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = [ln for ln in r.stdout.splitlines() if ln.startswith("  ") and not ln.startswith("  reference:")]
    shares = [float(ln.rsplit(None, 1)[1].rstrip("%")) for ln in rows if ln.endswith("%")]
    assert min(shares) >= 0.0 and sum(shares) == pytest.approx(100.0, abs=0.5)
    assert rows[-1].startswith("  after the loop: output") and not rows[-1].endswith("%")
