"""Softening bonds with fracture energy (physics/softening.py): the law against its analytic
envelope, and the energy a crack dissipates against G_f times its area on three block sizes."""

import h5py
import numpy as np
import pytest

from parrbsm.model.case import parse_case
from parrbsm.physics.softening import bond_forces_softening
from parrbsm.run.simulation import run_case
from conftest import DATA, run_mpi

FT, C, GI, GII, E = 3.0e6, 6.0e6, 100.0, 1000.0, 30.0e9


def _pair(kn, ks, ft=FT, c=C, gI=GI, gII=GII, tan_phi=0.7):
    """Two unit squares sharing the edge x = 0.5 (unit thickness) as the kernel's arrays, with a
    function stepping block b to a gap (delta_n, delta_s) and returning (sigma, tau, dissipated)."""
    g = 1.0 / (2.0 * np.sqrt(3.0))
    arrs = dict(la=np.array([0]), lb=np.array([1]), normal=np.array([[1.0, 0.0]]),
                arm_a=np.array([[[0.5, -g], [0.5, g]]]), arm_b=np.array([[[-0.5, -g], [-0.5, g]]]),
                weight=np.array([0.5]), kn=np.array([kn]), ks=np.array([ks]), length=np.array([1.0]),
                ft=np.array([ft]), coh=np.array([c]), dn0=np.array([ft / kn]), ds0=np.array([c / ks]), lc_n=np.array([2 * gI * kn / ft ** 2]),
                lc_s=np.array([2 * gII * ks / c ** 2]), tan_phi=np.array([tan_phi]))
    state = dict(damage=np.zeros((1, 2)), broken=np.zeros((1, 2), np.int8), slip=np.zeros((1, 2)),
                 hgap=np.zeros((1, 2, 2)), hstress=np.zeros((1, 2, 2)), henergy=np.zeros((1, 2)),
                 contrib=np.zeros((2, 3)), traction=np.zeros((1, 2, 2)), events=np.zeros((8, 3), np.int64))

    def step(dn, ds):
        q = np.array([[0.0, 1.0 + dn], [0.0, ds], [0.0, 0.0]])
        _, lost, _, _ = bond_forces_softening(q, *arrs.values(), *state.values())
        return state["traction"][0, 0, 0], state["traction"][0, 0, 1], lost
    return step, state


def test_mode_I_follows_the_linear_softening_envelope_and_unloads_on_the_secant():
    """sigma(delta) on virgin loading is f_t (delta_c - delta) / (delta_c - delta_0) past the
    strength; unloading and reloading follow the secant of the largest opening; a closed crack
    carries compression at full k_n; opened through, the point has dissipated G_I per unit
    area, booked step by step by the ledger."""
    kn = E / 0.1
    d0, dc = FT / kn, 2 * GI / FT
    step, state = _pair(kn, E / 0.1)
    envelope = lambda d: kn * d if d <= d0 else max(FT * (dc - d) / (dc - d0), 0.0)  # noqa: E731
    path = np.concatenate([np.linspace(0, 0.5 * dc, 4001), np.linspace(0.5 * dc, -d0, 4001),
                           np.linspace(-d0, 0.8 * dc, 4001), np.linspace(0.8 * dc, 1.2 * dc, 2001)])
    lost, peak = 0.0, 0.0
    for d in path[1:]:
        sig, tau, dl = step(d, 0.0)
        lost += dl
        virgin = d >= peak
        peak = max(peak, d)
        if d < 0:
            expected = kn * d
        elif virgin:
            expected = envelope(d)
        else:
            expected = envelope(peak) * d / peak  # the secant to the origin
        assert sig == pytest.approx(expected, rel=1e-9, abs=1e-9 * FT), (d, peak)
        assert tau == 0.0
    assert (state["damage"] == 1.0).all() and (state["broken"] == 2).all()  # retired to the contacts
    # unit thickness, L = 1: G_I per unit area (measured 1 + 3e-8: the trapezoid per step)
    assert lost == pytest.approx(GI, rel=1e-6)


@pytest.mark.parametrize("direction", [(0.0, 1.0), (1.0, 1.0), (1.0, 0.3)], ids=["mode II", "45 deg", "mostly I"])
def test_proportional_mixed_mode_dissipates_the_law_energy(direction):
    """Opening and sliding in proportion (delta_n / delta_n0 : delta_s / delta_s0 = c_n : c_s,
    c_n^2 + c_s^2 = 1): with lambda_c = c_n^2 lambda_cI + c_s^2 lambda_cII the secant law
    dissipates G = lambda_c / 2 (c_n^2 f_t^2 / k_n + c_s^2 c^2 / k_s) per unit area (the
    integral of (1 - D) lambda over the path); in pure mode II, G_II."""
    kn, ks = E / 0.1, E / 0.1 / 1.2
    d0, s0 = FT / kn, C / ks
    cn, cs = np.array(direction) / np.hypot(*direction)
    lc = cn ** 2 * 2 * GI * kn / FT ** 2 + cs ** 2 * 2 * GII * ks / C ** 2
    expected = 0.5 * lc * (cn ** 2 * FT ** 2 / kn + cs ** 2 * C ** 2 / ks)
    if cn == 0.0:
        assert expected == pytest.approx(GII, rel=1e-12)
    step, state = _pair(kn, ks)
    lost = sum(step(lam * cn * d0, lam * cs * s0)[2] for lam in np.linspace(0, 1.05 * lc, 40001)[1:])
    assert (state["damage"] == 1.0).all()
    assert lost == pytest.approx(expected, rel=1e-6)  # measured within 1e-7


def test_a_crack_under_compression_starts_at_mohr_coulomb():
    """Held closed at sigma = -4 MPa and slid, a point starts to crack where the intact shear
    traction reaches c - sigma tan(phi) = 6 + 4 x 0.7 = 8.8 MPa (the first damaged step within
    one slip increment of it), and ends carrying the friction -sigma tan(phi) = 2.8 MPa."""
    kn = ks = E / 0.1
    step, state = _pair(kn, ks)
    dn = -4.0e6 / kn
    tau_start, last = None, None
    for ds in np.linspace(0.0, 2 * 2 * GII / C * 2, 20001)[1:]:
        sig, tau, _ = step(dn, ds)
        if tau_start is None and state["damage"][0, 0] > 0:
            tau_start = ks * ds
        last = (sig, tau)
    assert tau_start == pytest.approx(C + 4.0e6 * 0.7, rel=1e-3)
    assert last[0] == pytest.approx(-4.0e6, rel=1e-9) and last[1] == pytest.approx(4.0e6 * 0.7, rel=1e-9)


def test_a_bond_without_fracture_energy_cracks_by_the_brittle_criterion():
    """In a scene where other bonds soften, a bond whose materials give no fracture energy breaks
    as in the brittle stage: at sigma = f_t in tension (not before), at once."""
    kn = E / 0.1
    step, state = _pair(kn, kn, gI=0.0, gII=0.0)
    for dn in np.linspace(0.0, 0.999 * FT / kn, 50)[1:]:
        step(dn, 0.0)
    assert state["damage"][0, 0] == 0.0
    sig, _, _ = step(1.001 * FT / kn, 0.0)
    assert state["damage"][0, 0] == 1.0 and sig == 0.0


def test_a_zero_strength_cracks_at_the_first_gap_in_a_softening_scene(tmp_path):
    """cohesion = 0 (a cohesionless joint material) beside a softening one: no division by zero;
    its bonds crack through at the first slip and the run ends complete."""
    text = layer(5).replace("[model]", "[materials.joint]\nE = 30.0e9\nnu = 0.0\nrho = 2400.0\n"
                            "tensile_strength = 0.0\ncohesion = 0.0\n[[material_region]]\n"
                            "select = { box = [0.0, 0.1, 1.0, 0.2] }\nmaterial = \"joint\"\n[model]")
    r = run_case(parse_case(text, "zero.toml"), out=False, quiet=True, steps=200)
    assert r.status == "complete"
    damage = r.pipeline.stage("bonds").bond_damage.max(axis=1)
    assert (damage >= 1.0).sum() >= 5  # the layer's interface (and the joint row's own bonds)


def notched(cells, rows, v=0.005, extra=""):
    """A double-edge-notched concrete bar 1 m x 0.3 m of cells x rows blocks pulled apart at both
    ends (ramped to +-v): two joints cut the outer thirds of its mid-length section, so the
    ligament (0.1 m) carries three times the bar's stress and the crack localises there."""
    end = (2 * GI / FT + 1e-4) / (2 * v) * 1.3  # past the full opening 2 G_I / f_t
    return f"""
[geometry]
kind = "grid"
size = [1.0, 0.3]
cells = [{cells}, {rows}]
material = "concrete"
[materials.concrete]
E = {E}
nu = 0.0
rho = 2400.0
tensile_strength = {FT}
cohesion = {C}
{extra}
[model]
formulation = "plane_stress"
[[joint]]
polyline = [[0.5, 0.0], [0.5, 0.1]]
[[joint]]
polyline = [[0.5, 0.2], [0.5, 0.3]]
[[prescribed_velocity]]
select = {{ box = [0.0, 0.0, {0.99 / cells}, 0.3] }}
velocity = [{-v}, 0.0]
function = {{ kind = "ramp", duration = 1.0e-3 }}
[[prescribed_velocity]]
select = {{ box = [{1 - 0.99 / cells}, 0.0, 1.0, 0.3] }}
velocity = [{v}, 0.0]
function = {{ kind = "ramp", duration = 1.0e-3 }}
[time]
end_time = {end}
"""


SOFT = f"fracture_energy = {GI}\nshear_fracture_energy = {GII}"


@pytest.mark.parametrize("cells,rows", [(10, 3), (20, 6), (40, 12)])
def test_a_notched_bar_dissipates_G_f_times_its_ligament_whatever_the_block_size(cells, rows):
    """Opened through, the ligament has dissipated G_I x 0.1 m x 1 m = 10 J on all three block
    sizes (measured 1 + 9.0e-7, 8.4e-7, 8.3e-7), and only the ligament's bonds cracked."""
    r = run_case(parse_case(notched(cells, rows, extra=SOFT), "notched.toml"), out=False, quiet=True)
    assert r.status == "complete" and r.balance_error < 1e-7  # measured up to 3.4e-9
    assert -r.energies[6] == pytest.approx(GI * 0.1, rel=1e-5)
    damage = r.pipeline.stage("bonds").bond_damage.max(axis=1)
    assert (damage >= 1.0).sum() == rows // 3 and (damage > 0).sum() == rows // 3


@pytest.mark.parametrize("fraction", [0.5, 0.25])
def test_the_dissipated_energy_does_not_change_with_dt(fraction):
    """At 0.5 and 0.25 of the automatic dt the same 10 J (measured 1 + 1.7e-7 and 6.2e-8)."""
    case = parse_case(notched(10, 3, extra=SOFT), "notched.toml")
    auto = run_case(case, out=False, quiet=True)
    r = run_case(case, out=False, quiet=True, dt=auto.dt * fraction)
    assert -r.energies[6] == pytest.approx(-auto.energies[6], rel=1e-5)


def test_the_brittle_law_dissipates_what_the_spring_held_so_it_depends_on_the_block_size():
    """Without a fracture energy a bond breaks at f_t and loses its spring's energy,
    f_t^2 / (2 k_n) = f_t^2 h / (2 E) per unit area: 15, 7.5 and 3.75 J/m^2 for blocks of 0.1,
    0.05 and 0.025 m (measured +0.18%, +3.1%, -5.5%: the ligament's points do not all break in
    the same step; once the crack opens the automatic dt is 0.9 of the bonds' bound, where the
    candidate contacts' ringing rule held it 4 times lower before 2026-12-13 and gave -0.05%,
    -2.8%, +0.7%): the mesh dependence the fracture energy removes."""
    for cells, rows in ((10, 3), (20, 6), (40, 12)):
        r = run_case(parse_case(notched(cells, rows), "brittle.toml"), out=False, quiet=True)
        h = 1.0 / cells
        assert -r.energies[6] == pytest.approx(FT ** 2 * h / (2 * E) * 0.1, rel=0.08)


def layer(cells, v=0.01):
    """Two rows of blocks 1 m long: the bottom fixed, the top driven sideways (ramped to v), so
    the bonds between the rows slide in pure mode II (no normal gap)."""
    end = (2 * GII / C + 2e-4) / v * 1.2
    return f"""
[geometry]
kind = "grid"
size = [1.0, 0.2]
cells = [{cells}, 2]
material = "concrete"
[materials.concrete]
E = {E}
nu = 0.0
rho = 2400.0
tensile_strength = {FT}
cohesion = {C}
{SOFT}
[model]
formulation = "plane_stress"
[[fixed]]
select = {{ box = [0.0, 0.0, 1.0, 0.099] }}
[[prescribed_velocity]]
select = {{ box = [0.0, 0.101, 1.0, 0.2] }}
velocity = [{v}, 0.0]
function = {{ kind = "ramp", duration = 1.0e-3 }}
[time]
end_time = {end}
dt = 2.0e-6
"""


@pytest.mark.parametrize("cells", [5, 10, 20])
def test_a_sheared_layer_dissipates_G_II_times_its_area_whatever_the_block_size(cells):
    """Slid through, the 1 m interface has dissipated G_II x 1 m^2 = 1000 J (measured
    1 + 8.5e-10 on all three)."""
    r = run_case(parse_case(layer(cells), "layer.toml"), out=False, quiet=True)
    assert -r.energies[6] == pytest.approx(GII * 1.0, rel=1e-8)
    damage = r.pipeline.stage("bonds").bond_damage.max(axis=1)
    assert (damage >= 1.0).sum() == cells


@pytest.mark.mpi
def test_cracking_across_ranks_is_bitwise_identical(tmp_path):
    """A Voronoi notched strip whose crack runs where the ranks' regions meet: frames, damage
    and breaks identical on 1, 2, 3 and 4 ranks."""
    out = {}
    for n in (1, 2, 3, 4):
        out[n] = tmp_path / f"n{n}.h5"
        r = run_mpi(n, DATA / "mpi_notched.toml", "--out", out[n], "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    with h5py.File(out[1]) as a:
        ref = {k: a["frames/" + k][()] for k in ("position", "velocity", "traction", "damage", "block_damage")}
        breaks = a["fracture/bond"][()]
        assert (ref["damage"][-1] >= 1).sum() >= 10 and breaks.size >= 10  # it did crack (22 points)
    for n in (2, 3, 4):
        with h5py.File(out[n]) as b:
            for k, x in ref.items():
                assert np.array_equal(x.view(np.uint64), b["frames/" + k][()].view(np.uint64)), (n, k)
            assert np.array_equal(breaks, b["fracture/bond"][()])
