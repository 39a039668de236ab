"""Support reactions per [[fixed]] / [[prescribed_velocity]] group, and what open_results reads."""

import numpy as np
import pytest

from parrbsm import open_results
from parrbsm.model.case import parse_case
from parrbsm.run.simulation import run_case
from conftest import BASE, run_mpi
from test_fracture_energy import FT, SOFT, notched

PLATE = "[case]\nname = \"plate\"\n" + BASE.replace("steps = 10", "end_time = 0.2") + """
[gravity]
g = [0.0, -9.81]
[damping]
mass = 200.0
[[fixed]]
name = "base"
select = { box = [0.0, 0.0, 1.0, 0.2] }
"""


def test_the_base_of_a_plate_at_rest_carries_its_whole_weight(tmp_path):
    """Settled under mass damping, the fixed bottom row's reaction is the weight of the whole
    plate (the free row on it and its own), 2500 x 0.5 x 9.81 = 12262.5 N, with the moment of a
    load at x = 0.5 m; horizontally nothing (measured 12262.49999, 6131.25000 N m, 1e-15 N). The
    damping of the plate's moving row acts on the fixed row through the bonds only."""
    out = run_case(parse_case(PLATE, str(tmp_path / "plate.toml")), out=tmp_path / "plate.h5", quiet=True).output
    res = open_results(out)
    assert res.support_names == ["base"] and (res.support[:, :4] == 0).all() and (res.support[:, 4:] == -1).all()
    t, force, moment = res.support_force("base")
    assert force[-1, 1] == pytest.approx(12262.5, rel=1e-7)
    assert moment[-1] == pytest.approx(0.5 * 12262.5, rel=1e-7)
    assert abs(force[-1, 0]) < 1e-9 * force[-1, 1]
    assert force[0, 1] == pytest.approx(6131.25, rel=1e-12)  # at t = 0: its own weight only
    with pytest.raises(KeyError, match="has no support group 'top'.*base"):
        res.support_force("top")


def test_the_pull_on_a_notched_bar_peaks_at_the_ligament_strength(tmp_path):
    """The two ends of the notched bar of test_fracture_energy pull with equal and opposite
    forces that peak at f_t times the ligament, 3e6 x 0.1 = 300 kN (measured 303.7 kN: the
    ligament's stress ahead of the pull's inertia), and fall to the ringing of the two released
    halves once it has cracked (from 0.2 ms after the last break: within 4.2% of the peak, mean
    2.8e-5 of it, measured)."""
    case = parse_case(notched(20, 6, extra=SOFT) + "[output]\nenergy_every = 1\n", str(tmp_path / "bar.toml"))
    res = open_results(run_case(case, out=tmp_path / "bar.h5", quiet=True).output)
    left = res.support_force("prescribed_velocity[0]")[1][:, 0]
    right = res.support_force("prescribed_velocity[1]")[1][:, 0]
    assert right.max() == pytest.approx(FT * 0.1, rel=0.03)
    assert left.min() == pytest.approx(-right.max(), rel=1e-3)
    after = res.supports["time"] > res.breaks["time"].max() + 2e-4
    assert np.abs(right[after]).max() < 0.1 * right.max() and abs(right[after].mean()) < 3e-4 * right.max()
    # and the file gives the rest: breaks, damage, interfaces, contacts on the notches' faces
    assert len(res.breaks["time"]) == 4 and (res.damage[-1].max(axis=1) >= 1).sum() == 2
    assert res.interface_normal.shape == (res.interface_blocks.shape[0], 2) and res.thickness == 1.0
    assert res.contacts(-1) is not None and res.block_damage.shape == res.rotation.shape


TWO_GROUPS = PLATE.replace('name = "base"\nselect = { box = [0.0, 0.0, 1.0, 0.2] }',
                           'name = "roller"\nselect = { box = [0.0, 0.0, 1.0, 0.2] }\ndofs = ["y", "rz"]\n'
                           '[[fixed]]\nname = "pin"\nselect = { box = [0.0, 0.0, 1.0, 0.2] }\ndofs = ["x"]')


def test_a_block_held_by_two_groups_splits_its_reaction_between_them(tmp_path):
    """The plate's base row held in y and rz by one group and in x by another (a roller and a pin
    on the same blocks): the vertical reaction, the weight, is the roller's alone, the pin carries
    none of it, and the moments split likewise (measured: the pin's force and moment below
    1e-9 of the weight)."""
    assert "pin" in TWO_GROUPS
    res = open_results(run_case(parse_case(TWO_GROUPS, str(tmp_path / "two.toml")), out=tmp_path / "two.h5",
                                quiet=True).output)
    assert (res.support[0, :4] == 1).all() and (res.support[1:, :4] == 0).all()
    _, roller, m_roller = res.support_force("roller")
    _, pin, m_pin = res.support_force("pin")
    assert roller[-1, 1] == pytest.approx(12262.5, rel=1e-7)
    assert np.abs(pin).max() < 1e-9 * 12262.5 and np.abs(m_pin).max() < 1e-9 * 12262.5
    assert m_roller[-1] == pytest.approx(0.5 * 12262.5, rel=1e-7)


@pytest.mark.mpi
def test_reactions_do_not_depend_on_the_rank_count(tmp_path):
    """Per-rank sums reduced every step: equal to round-off on 1 and 3 ranks."""
    case = tmp_path / "plate.toml"
    case.write_text(PLATE)
    out = {}
    for n in (1, 3):
        out[n] = tmp_path / f"p{n}.h5"
        r = run_mpi(n, case, "--out", out[n], "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    a, b = open_results(out[1]).supports, open_results(out[3]).supports
    assert np.array_equal(a["time"], b["time"])
    assert np.allclose(a["force"], b["force"], rtol=0.0, atol=1e-12 * np.abs(a["force"]).max())


@pytest.mark.parametrize("offset", [0.0, 1e4, 1e6])
def test_a_point_on_a_shared_edge_selects_both_blocks_far_from_the_origin(offset):
    """Two 0.1 m squares sharing an edge, turned and moved up to 1e6 m from the origin (UTM-like
    coordinates; an outside trial found a point on the shared edge selected one block or none
    there): a point on the edge selects both, one 1e-6 of the block outside selects neither."""
    import math
    from parrbsm.model.build import _point_in_block
    rng = np.random.default_rng(7)
    h = 0.1
    for _ in range(200):
        a = rng.uniform(0.0, 2.0 * math.pi)
        turn = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        o = offset * rng.uniform(-1.0, 1.0, 2)
        two = np.array([[0, 0], [h, 0], [h, h], [0, h], [h, 0], [2 * h, 0], [2 * h, h], [h, h]]) @ turn.T + o
        s = rng.uniform(0.01, 0.09)
        on = np.array([h, s]) @ turn.T + o
        assert _point_in_block(two, np.array([0, 4, 8]), on).tolist() == [0, 1]
        out = np.array([2 * h + 1e-6 * h, s]) @ turn.T + o
        assert _point_in_block(two, np.array([0, 4, 8]), out).size == 0
