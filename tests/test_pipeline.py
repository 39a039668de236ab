"""A scene runs only the stages it needs."""

from parrbsm.model.case import load_case
from parrbsm.run.simulation import scene_pipeline
from conftest import CASES, DATA


def test_stage_lists_follow_the_scene():
    vib = scene_pipeline(load_case(CASES / "voronoi_vibration.toml"))
    assert vib.names == ["bonds", "assembly", "integrate", "checks"]
    cant = scene_pipeline(load_case(CASES / "cantilever.toml"))
    assert cant.names == ["external", "bonds", "assembly", "damping", "integrate", "checks"]
    full = scene_pipeline(load_case(DATA / "mpi_plate.toml"))
    assert full.names == ["external", "bonds", "assembly", "damping", "integrate", "checks"]
    text = str(cant)
    assert "damping: mass-proportional alpha = 36" in text and "4 point/edge loads" in text


def test_unneeded_stages_allocate_nothing():
    vib = scene_pipeline(load_case(CASES / "voronoi_vibration.toml"))
    integ = next(s for s in vib if s.name == "integrate")
    assert not integ.constrained and not hasattr(integ, "vpres") and not hasattr(integ, "rprev")
    dom = integ.dom
    assert dom.load_block.size == 0 and dom.contrib.shape[0] == 2 * dom.bonds_local


def test_cli_prints_the_pipeline():
    from conftest import run_cli
    r = run_cli("voronoi_vibration", "--dry-run")
    assert r.returncode == 0
    assert "1. bonds" in r.stdout and "external" not in r.stdout and "damping" not in r.stdout
