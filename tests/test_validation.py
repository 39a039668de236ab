"""Every shipped case runs and meets the analytic reference written in its case file."""

import numpy as np
import pytest

from parrbsm import open_results
from parrbsm.model.case import load_case
from parrbsm.run.reference import check_reference
from parrbsm.run.simulation import run_case
from conftest import CASES, run_mpi

SHIPPED = sorted(CASES.glob("*.toml"))
# the longest run on 2 ranks, which the CI machine has: their results are the 1-rank run's bit for
# bit (tests/test_mpi.py, test_notched_beam.py), in 0.6 to 0.75 of its time
TWO_RANKS = {"notched_beam", "kalthoff_winkler"}


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.mpi) if p.stem in TWO_RANKS else p
                                  for p in SHIPPED], ids=[p.stem for p in SHIPPED])
def test_shipped_case_meets_its_reference(path, tmp_path):
    case = load_case(path)
    assert case["reference"], f"{path.name} has no [reference]"
    out = tmp_path / f"{path.stem}.h5"
    if path.stem in TWO_RANKS:
        r = run_mpi(2, path, "--out", out, "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    else:
        out = run_case(case, out=out).output
    res = open_results(out)
    assert res.status == "complete"
    rows = check_reference(case, res)
    assert rows
    for row in rows:
        assert row["ok"], row


def test_pwave_numbers(tmp_path):
    """The P-wave case's own figures: front speed within 2%, particle velocity within 3%."""
    case = load_case(CASES / "pwave_bar.toml")
    rows = check_reference(case, open_results(run_case(case, out=tmp_path / "p.h5").output))
    speed, velocity = rows
    assert abs(speed["error"]) < 0.02 and abs(velocity["error"]) < 0.03


def test_rigid_rotation_of_the_whole_assembly_stores_no_spring_energy(tmp_path):
    """A free Voronoi plate spun as a rigid body through more than a quarter turn stores no spring
    energy beyond the centrifugal stretch, whose share of the kinetic energy is about
    rho omega^2 R^2 / E = 2400 * 20^2 * 0.5^2 / 3e10 = 8e-6; a frame that did not follow the
    rotation would see relative displacements of the block size."""
    text = (CASES / "voronoi_vibration.toml").read_text()
    text = text.replace("select = { box = [0.0, 0.0, 0.5, 1.0] }\nvelocity = [0.0, 1.0]",
                        "select = { all = true }\nvelocity = [2.0, -1.0]\nangular = 20.0\ncenter = [0.5, 0.5]")
    text = text.replace("steps = 10000", "steps = 20000")
    from parrbsm.model.case import parse_case
    case = parse_case(text, str(tmp_path / "spin.toml"))
    s = run_case(case, out=tmp_path / "spin.h5")
    res = open_results(s.output)
    turned = res.rotation[-1].mean()
    assert turned > np.pi / 2
    assert np.ptp(res.rotation[-1]) < 1e-4
    e = res.energy
    assert e["spring"].max() < 1e-4 * e["kinetic"].max()
    assert abs(e["balance_error"]).max() < 1e-6 * e["kinetic"].max()


def _tilted(corners, degrees):
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return [[round(float(c * x - s * y), 12), round(float(s * x + c * y), 12)] for x, y in corners]


@pytest.mark.parametrize("kind", ["sliding_block", "fracture_zones", "splitting_strength"])
def test_a_reference_s_optional_keys_take_their_defaults(tmp_path, kind):
    """A [reference] that leaves out its optional keys (rest_tolerance, min_breaks,
    angle_tolerance) is checked with their documented defaults (an outside trial's cases stopped
    with a KeyError): a block at rest on a 20 degree slope with friction 30 degrees (its drift
    against rest_tolerance = 1e-6), a bar pulled apart (at least min_breaks = 1 break in its
    zone), the shipped Brazilian disc (angle_tolerance = 10 degrees, parsed only)."""
    from parrbsm.model.case import parse_case
    if kind == "splitting_strength":
        text = (CASES / "brazilian.toml").read_text().replace("angle_tolerance = 10.0\n", "")
        assert parse_case(text, "b.toml")["reference"]["angle_tolerance"] == 10.0
        return
    if kind == "sliding_block":
        base = _tilted([[-4.0, -0.5], [4.0, -0.5], [4.0, 0.0], [-4.0, 0.0]], 20.0)
        block = _tilted([[1.8, 0.0], [2.2, 0.0], [2.2, 0.2], [1.8, 0.2]], 20.0)
        text = (f"[[block]]\nvertices = {base}\n[[block]]\nvertices = {block}\n"
                "[materials.granite]\nE = 5.0e8\nnu = 0.2\nrho = 2500.0\n"
                "[contact]\nfriction = 30.0\nrestitution = 0.3\n[gravity]\ng = [0.0, -9.81]\n"
                "[[fixed]]\nselect = { ids = [0] }\n[time]\nend_time = 1.0\n[output]\ninterval = 0.02\n"
                "[reference]\nkind = \"sliding_block\"\nblock = 1\nslope = 20.0\nfriction = 30.0\ntolerance = 0.01\n")
        default = ("rest_tolerance", 1e-6)
    else:
        text = ("[geometry]\nkind = \"grid\"\nsize = [1.0, 0.2]\ncells = [5, 1]\nmaterial = \"m\"\n"
                "[materials.m]\nE = 1.0e9\nrho = 2000.0\ntensile_strength = 1.0e5\n"
                "[[fixed]]\nselect = { box = [0.0, 0.0, 0.2, 0.2] }\n"
                "[[prescribed_velocity]]\nselect = { box = [0.8, 0.0, 1.0, 0.2] }\nvelocity = [0.5, 0.0]\n"
                "[time]\nend_time = 0.002\n"
                "[reference]\nkind = \"fracture_zones\"\nzones = [[0.0, 1.0]]\ntolerance = 0.1\n")
        default = ("min_breaks", 1)
    case = parse_case(text, str(tmp_path / f"{kind}.toml"))
    assert case["reference"][default[0]] == default[1]
    rows = check_reference(case, open_results(run_case(case, out=tmp_path / f"{kind}.h5").output))
    assert rows and all(row["ok"] for row in rows), rows
    if kind == "sliding_block":
        assert rows[0]["tolerance"] == 1e-6
    else:
        assert rows[-1]["expected"] == 1 and rows[-1]["value"] >= 1
