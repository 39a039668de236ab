"""Linear elements (`[model] element = "linear"`, physics/element.py): the paper's general element
with strain DOFs, against the patch test, the elastic constants of the material, wave speeds,
momentum and energy."""

import h5py
import numpy as np
import pytest

from parrbsm import open_results
from parrbsm.model.build import build_model
from parrbsm.model.case import parse_case
from parrbsm.parallel.domain import Domain
from parrbsm.physics.element import mass_times, rotation_strain_mass, second_moments
from parrbsm.run.pipeline import build_pipeline
from parrbsm.run.reference import check_reference
from parrbsm.run.simulation import Context, run_case
from conftest import CASES, DATA, run_mpi

E, NU, S0 = 30.0e9, 0.2, 1.0e6

PLATE = """
[case]
name = "plate"
[geometry]
{geometry}
material = "c"
[materials.c]
E = 30.0e9
nu = 0.2
rho = 2400.0
[model]
formulation = "{formulation}"
element = "linear"
thickness = 0.1
{loads}
[damping]
local = 0.8
[time]
steps = {steps}
[output]
every = {steps}
"""

VORONOI = 'kind = "voronoi"\nsize = [1.0, 1.0]\nblocks = {n}\nseed = 1\nrelax = 2'


def _edge_loads(sxx, syy, txy):
    """[[edge_load]]s of the traction sigma n on the four sides of the unit square."""
    sides = [([-1e-4, 1e-4, 1e-4, 1 - 1e-4], (-sxx, -txy)), ([1 - 1e-4, 1e-4, 1 + 1e-4, 1 - 1e-4], (sxx, txy)),
             ([1e-4, -1e-4, 1 - 1e-4, 1e-4], (-txy, -syy)), ([1e-4, 1 - 1e-4, 1 - 1e-4, 1 + 1e-4], (txy, syy))]
    return "\n".join(f"[[edge_load]]\nselect = {{ box = {box} }}\ntraction = [{float(t[0])!r}, {float(t[1])!r}]"
                     for box, t in sides if t != (0.0, 0.0) and t != (-0.0, -0.0))


def _forces_at(model, q):
    """Every stage's force on every block at the state q (one rank), and the bond tractions."""
    dom = Domain(model, 0, 1, state=(q, np.zeros_like(q)))
    stages = build_pipeline(model, dom, None)
    ctx = Context(dt=1e-12, dt_prev=1e-12, reactions=np.zeros((len(model.support_names), 3)))
    for s in stages:
        if s.name != "integrate":
            s(ctx)
    return dom.f.copy(), dom.traction.copy()


def _triangle_mesh(path):
    """A Delaunay triangulation of 200 random points in the unit square (its sides' points
    included), written for meshio: triangles whose circumcentres are their sites."""
    import meshio
    from scipy.spatial import Delaunay
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 9)[1:-1]
    side = np.concatenate([np.stack([s, 0 * s], 1), np.stack([s, 0 * s + 1], 1), np.stack([0 * s, s], 1),
                           np.stack([0 * s + 1, s], 1), [[0, 0], [1, 0], [1, 1], [0, 1]]])
    pts = np.concatenate([0.03 + 0.94 * rng.random((170, 2)), side])
    tri = Delaunay(pts).simplices
    meshio.write(str(path), meshio.Mesh(np.column_stack([pts, np.zeros(len(pts))]), [("triangle", tri)]))
    return f'kind = "mesh"\nfile = "{path}"'


@pytest.mark.parametrize("formulation", ["plane_stress", "plane_strain"])
@pytest.mark.parametrize("geometry", [VORONOI.format(n=300), 'kind = "grid"\nsize = [1.0, 1.0]\ncells = [7, 5]',
                                      "triangles"])
def test_patch_test_a_uniform_stress_field_is_an_equilibrium_with_tractions_sigma_n(geometry, formulation, tmp_path):
    """The patch test: a general uniform stress (sigma_xx, sigma_yy, tau_xy) = (1, -0.6, 0.35) 100 MPa on a
    Voronoi assembly, a grid and a Delaunay triangle mesh read by meshio. Each block takes the strain D'^-1 sigma and its site the offset
    C_i sigma x_site of the interfaces' compliance (physics/element.py): every Gauss point then
    carries lambda = sigma n and every block, boundary ones with their edge loads included, is in
    equilibrium. Measured: tractions to 3.4e-12 of the stress on the Voronoi plate, and to 8e-11
    (plane stress) and 1.2e-10 (plane strain) on the triangles; residual forces 3e-12 and 6e-11 of
    a side's load. What is left is round-off, k ulp(x) in gaps that are differences of positions of
    order 1 m, with k large where a Delaunay pair's heights nearly cancel (h = 0.023 of the
    centroids'): asserted 2e-10 (the issue's figure is 1e-10; at 1 MPa the same round-off is 1e-8
    of the stress)."""
    # 100 MPa (strains 3e-3: the gaps are exactly linear at theta = 0, and 100 times wider than
    # at 1 MPa against the round-off of the positions they are differences of)
    sig = np.array([1.0e8, -0.6e8, 0.35e8])
    if geometry == "triangles":
        geometry = _triangle_mesh(tmp_path / "triangles.vtu")
    case = parse_case(PLATE.format(geometry=geometry, formulation=formulation, loads=_edge_loads(*sig), steps=1),
                      "patch.toml")
    model = build_model(case)
    el = model.element
    Dp = el.stiffness / (model.area * 0.1)[:, None, None]     # D' per block
    eps_e = np.linalg.solve(Dp, np.broadcast_to(sig, (model.nblocks, 3))[..., None])[..., 0]
    kap = el.kappa
    Ei = np.stack([sig[0] / kap, sig[1] / kap, 2 * sig[2] / kap], axis=1)  # C_i sigma, Voigt

    def tensor(e):
        return np.stack([np.stack([e[:, 0], 0.5 * e[:, 2]], -1), np.stack([0.5 * e[:, 2], e[:, 1]], -1)], -2)

    u = np.einsum("bij,bj->bi", tensor(eps_e), model.centroid) + np.einsum("bij,bj->bi", tensor(Ei), el.sites)
    q = np.zeros((6, model.nblocks))
    q[:2] = (model.centroid + u).T
    q[3:] = eps_e.T
    f, traction = _forces_at(model, q)
    n = model.bonds.normal
    S = np.array([[sig[0], sig[2]], [sig[2], sig[1]]])
    expect = np.stack([np.einsum("bi,ij,bj->b", n, S, n),
                       np.einsum("bi,ij,bj->b", np.stack([-n[:, 1], n[:, 0]], 1), S, n)], 1)
    assert np.abs(traction - expect[:, None, :]).max() < 2e-10 * sig[0]
    # the residual: the gaps are differences of positions of order 1 m, so round-off leaves
    # k ulp(1 m) in each traction, summed over a block's sides
    scale = sig[0] * np.sqrt(model.area).max() * 0.1  # a traction on one block's side
    assert np.abs(f[:2]).max() < 2e-10 * scale
    assert np.abs(f[2:] / np.sqrt(model.area)).max() < 2e-10 * scale


def test_the_mass_matrix_is_the_polygon_kinetic_energy():
    """1/2 v M v from the second moments equals rho t/2 int |v_c + L s|^2 dA over the polygon,
    L = [[e_xx', gamma'/2 - omega], [gamma'/2 + omega, e_yy']], integrated on a fine triangle fan
    (an L-shaped hexagon, off-axis, so every coupling of M is non-zero): measured 1e-16."""
    poly = np.array([[0.0, 0.0], [2.0, 0.3], [2.1, 1.0], [1.0, 1.1], [0.9, 2.0], [-0.2, 1.8]])
    from parrbsm.geometry.polygons import polygon_properties
    area, c, _ = polygon_properties(poly, np.array([0, 6]))
    rel = poly - c[0]
    S = second_moments(rel, np.array([0, 6]))
    m4 = rotation_strain_mass(S, 3.0)
    rng = np.random.default_rng(2)
    v = rng.normal(size=6)
    mass = np.array([[3.0 * area[0]], [3.0 * area[0]], [m4[0, 0, 0]]])
    Mv = np.zeros((6, 1))
    mass_times(m4, mass, v[:, None], Mv)
    ek = 0.5 * float(v @ Mv[:, 0])
    # quadrature: each fan triangle split by barycentric points, the field is quadratic in s
    L = np.array([[v[3], 0.5 * v[5] - v[2]], [0.5 * v[5] + v[2], v[4]]])
    pts = []
    wts = []
    gp = np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]])
    for k in range(6):
        a, b = rel[k], rel[(k + 1) % 6]
        A = 0.5 * (a[0] * b[1] - a[1] * b[0])
        for g in gp:
            pts.append(g[0] * a + g[1] * b)
            wts.append(A / 3)
    pts, wts = np.array(pts), np.array(wts)
    vel = v[:2][None] + pts @ L.T
    exact = 0.5 * 3.0 * float((wts * (vel ** 2).sum(1)).sum())
    assert abs(ek - exact) < 1e-13 * exact


@pytest.mark.parametrize("formulation", ["plane_stress", "plane_strain"])
def test_a_voronoi_plate_in_tension_has_the_materials_E_and_nu(tmp_path, formulation):
    """The issue's plate (400 Voronoi blocks, E = 30 GPa, nu = 0.2) pulled by +-S0, damped to rest:
    the apparent E and nu (a linear fit of the blocks' centroid displacements) are the input's,
    measured +5.4e-4 / +5.3e-4 in plane stress and +4.7e-4 / +4.0e-4 in plane strain (what is left
    is the fit's: a centroid's displacement carries the interfaces' share sigma/kappa of the strain
    at its site, not at itself), asserted 1e-3; rigid blocks give nu 0.054 (-74%). D' eps of every
    block is S0 to 1.1e-6 (what the damping left; asserted 1e-5), and the boundary average agrees
    to O(eps) = 1.7e-5 (asserted 1e-4)."""
    loads = _edge_loads(S0, 0.0, 0.0)
    case = parse_case(PLATE.format(geometry=VORONOI.format(n=400), formulation=formulation, loads=loads, steps=20000),
                      str(tmp_path / "plate.toml"))
    res = open_results(run_case(case, out=tmp_path / "plate.h5", quiet=True).output)
    x0 = res.centroid0
    u = res.position[-1] - x0
    A = np.column_stack([x0, np.ones(len(x0))])
    exx = np.linalg.lstsq(A, u[:, 0], rcond=None)[0][0]
    eyy = np.linalg.lstsq(A, u[:, 1], rcond=None)[0][1]
    Ea, nua = S0 / exx, -eyy / exx
    if formulation == "plane_strain":  # E* = E / (1 - nu^2), nu* = nu / (1 - nu)
        nua = nua / (1 + nua)
        Ea = Ea * (1 - nua ** 2)
    assert abs(Ea / E - 1) < 1e-3 and abs(nua / NU - 1) < 1e-3
    with h5py.File(tmp_path / "plate.h5") as h:
        es = h["frames/element_stress"][-1]
        bs = h["frames/block_stress"][-1]
    assert np.abs(es - [S0, 0, 0]).max() < 1e-5 * S0
    assert np.abs(bs - [S0, 0, 0]).max() < 1e-4 * S0


def test_the_bar_carries_the_wave_at_sqrt_E_over_rho(tmp_path):
    """The shipped P-wave bar (200 blocks, plane stress, nu = 0) in linear elements: the front's
    speed -0.81% (the chain's dispersion at the half-height arrival) and the particle velocity
    sigma_0 / (rho c) -0.05% (the case's reference, asserted 1%, as the issue asks, and 0.1%)."""
    text = (CASES / "pwave_bar.toml").read_text().replace('formulation = "plane_stress"',
                                                          'formulation = "plane_stress"\nelement = "linear"')
    case = parse_case(text, str(tmp_path / "pwave_bar.toml"))
    rows = {row["observable"]: row for row in
            check_reference(case, open_results(run_case(case, out=tmp_path / "p.h5", quiet=True).output))}
    assert abs(rows["wave speed [m/s]"]["error"]) < 1e-2
    assert abs(rows["particle velocity [m/s]"]["error"]) < 1e-3


def test_an_undamped_voronoi_plate_vibrates_with_its_energy_kept(tmp_path):
    """The shipped vibrating Voronoi plate (400 blocks, 10,000 steps) in linear elements: the
    leapfrog's energy balance closes to 1.41e-8 (rigid blocks: 6.8e-8), and to 1.42e-9 when the
    plate is set moving ten times slower. The balance is exact for a linear system; what is left
    is the finite rotations' nonlinearity, which falls with the amplitude. Asserted 1e-7, and a
    ratio between 5 and 20 for the tenfold amplitude."""
    text = (CASES / "voronoi_vibration.toml").read_text().replace("[reference]",
                                                                   '[model]\nelement = "linear"\n\n[reference]')
    errs = []
    for speed in ("1.0", "0.1"):
        src = text.replace("velocity = [0.0, 1.0]", f"velocity = [0.0, {speed}]")
        errs.append(run_case(parse_case(src, str(tmp_path / "vib.toml")), out=False, quiet=True).balance_error)
    assert errs[0] < 1e-7 and 5 < errs[0] / errs[1] < 20


COLLIDE = """
[case]
name = "collide"
[[block]]
vertices = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
[[block]]
vertices = [[1.05, 0.2], [2.05, 0.3], [2.0, 1.3], [1.0, 1.2]]
[materials.stone]
E = 1.0e7
nu = 0.2
rho = 2200.0
[model]
element = "linear"
[contact]
friction = {friction}
restitution = {restitution}
[[initial_velocity]]
select = {{ ids = [0] }}
velocity = [3.0, 0.5]
angular = 0.3
[time]
end_time = 0.1
[output]
every = 10
"""


@pytest.mark.parametrize("friction,restitution", [(0.0, 1.0), (0.0, 0.3), (30.0, 1.0)])
def test_two_linear_blocks_collide_keeping_momentum_and_energy(tmp_path, friction, restitution):
    """An off-centre, spinning collision of two soft linear blocks (strains to 0.9%): momentum to
    1.8e-15 (asserted 1e-12). Without friction the energy balance is second order in dt: 5.1e-7 and
    3.2e-8 at dt 2e-4 and 5e-5 s (asserted 2e-6, ratio > 8); with dashpots 6.1e-7 and 3.8e-8. With
    friction it stays at 2.9e-6 and 2.7e-6 (an O(eps) mismatch left where a contact sits in an
    edge's end taper, whose length is the reference one, see docs/method.md; asserted 3e-5; it
    was 3.0e-4 with the shear force's strain work at the anchor instead of its mirror)."""
    errs = []
    for dt in (2e-4, 5e-5):
        case = parse_case(COLLIDE.format(friction=friction, restitution=restitution), str(tmp_path / "c.toml"))
        r = run_case(case, out=tmp_path / "c.h5", quiet=True, dt=dt, overwrite=True)
        res = open_results(r.output)
        p = (res.velocity[:, :, :2] * res.mass[0][None, :, None]).sum(axis=1)
        assert np.abs(p - p[0]).max() < 1e-12 * np.abs(p[0]).max()
        assert np.abs(res.strain).max() > 1e-3  # the blocks did strain
        errs.append(r.balance_error)
    if friction == 0.0:
        assert errs[0] < 2e-6 and errs[0] / errs[1] > 8
    else:
        assert errs[1] < 3e-5


@pytest.mark.mpi
def test_linear_elements_give_the_same_bits_on_one_to_four_ranks(tmp_path):
    """The MPI plate (bonds, gravity, supports, loads, both dampings) and the dry-stone wall
    (contacts that migrate) in linear elements: every frame, strains and stresses included, bit
    for bit on 1, 2, 3 and 4 ranks."""
    for name in ("mpi_plate", "mpi_wall"):
        src = (DATA / f"{name}.toml").read_text() + '\n[model]\nelement = "linear"\n'
        path = tmp_path / f"{name}.toml"
        path.write_text(src)
        out = {}
        for n in (1, 2, 3, 4):
            out[n] = tmp_path / f"{name}_{n}.h5"
            r = run_mpi(n, path, "--out", out[n], cwd=tmp_path)
            assert r.returncode == 0, r.stderr
        keys = ["position", "rotation", "velocity", "strain", "block_stress"]
        if name == "mpi_plate":
            keys += ["traction", "element_stress"]
        with h5py.File(out[1]) as a:
            assert np.abs(a["frames/strain"][-1]).max() > 1e-5
            for n in (2, 3, 4):
                with h5py.File(out[n]) as b:
                    for k in keys:
                        x, y = a["frames/" + k][()], b["frames/" + k][()]
                        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), (name, n, k)


@pytest.mark.mpi
def test_a_linear_run_cut_on_one_rank_and_restarted_on_three_is_the_uninterrupted_run(tmp_path):
    """The MPI plate in linear elements, whole on 2 ranks, against a run cut at step 300 on 1
    rank and restarted on 3: the same frames bit for bit (the strain DOFs and their rates are in
    the checkpoint, by global block)."""
    from test_cluster import same_frames, whole_and_restarted
    case = tmp_path / "p.toml"
    case.write_text((DATA / "mpi_plate.toml").read_text() + '\n[model]\nelement = "linear"\n')
    full, part = whole_and_restarted(tmp_path, case, (2, 1, 3), ("--checkpoint-every", "300", "--steps", "400"))
    assert same_frames(full, part, contacts=False) == "complete"
    with h5py.File(full) as x, h5py.File(part) as y:
        assert np.array_equal(x["frames/strain"][()].view(np.uint64), y["frames/strain"][()].view(np.uint64))


@pytest.mark.parametrize("cells,rows", [(10, 3), (20, 6)])
def test_a_notched_bar_of_linear_elements_dissipates_G_f_times_its_ligament(cells, rows):
    """test_fracture_energy's double-edge-notched bar in linear elements: opened through, the
    ligament has dissipated G_I x 0.1 m x 1 m = 10 J (measured 1 + 6e-8 and 1 + 5.3e-7; 6.3e-7
    on 40 x 12), only the ligament's bonds cracked, and the balance closes to 4e-9."""
    from test_fracture_energy import GI, SOFT, notched
    text = notched(cells, rows, extra=SOFT).replace('formulation = "plane_stress"',
                                                    'formulation = "plane_stress"\nelement = "linear"')
    r = run_case(parse_case(text, "notched.toml"), out=False, quiet=True)
    assert r.status == "complete" and r.balance_error < 4e-8
    assert -r.energies[6] == pytest.approx(GI * 0.1, rel=5e-6)
    damage = r.pipeline.stage("bonds").bond_damage.max(axis=1)
    assert (damage >= 1.0).sum() == rows // 3 and (damage > 0).sum() == rows // 3


@pytest.mark.mpi
def test_cracking_linear_elements_across_ranks_is_bitwise_identical(tmp_path):
    """The softening Voronoi strip of the MPI tests (its crack runs where the ranks' regions meet)
    in linear elements: frames, strains, damage and the breaks' list bit for bit on 1 and 3
    ranks, and it did crack (22 Gauss points through, measured)."""
    text = (DATA / "mpi_notched.toml").read_text().replace('formulation = "plane_stress"',
                                                          'formulation = "plane_stress"\nelement = "linear"')
    case = tmp_path / "notched.toml"
    case.write_text(text)
    for n in (1, 3):
        r = run_mpi(n, case, "--out", tmp_path / f"n{n}.h5", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "n1.h5") as a, h5py.File(tmp_path / "n3.h5") as b:
        for k in ("position", "rotation", "velocity", "strain", "damage", "traction"):
            x, y = a["frames/" + k][()], b["frames/" + k][()]
            assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), k
        assert np.array_equal(a["fracture/bond"][()], b["fracture/bond"][()])
        assert a["fracture/bond"].size >= 10


PLANE_FRONT = """
[case]
name = "plane_front"
[geometry]
kind = "voronoi"
size = [1.0, 1.0]
blocks = 2500
seed = 5
relax = 2
[materials.rock]
E = 1.0e9
nu = 0.25
rho = 2000.0
[model]
formulation = "{formulation}"
element = "linear"
[[edge_load]]
select = {{ box = [-0.001, 0.0, 0.001, 1.0] }}
traction = [1.0e6, 0.0]
[time]
end_time = 0.8e-3
[output]
interval = 2e-6
"""


@pytest.mark.parametrize("formulation,modulus", [
    ("plane_strain", 1.0e9 * 0.75 / (1.25 * 0.5)),   # the P-wave modulus E (1 - nu) / ((1 + nu)(1 - 2 nu))
    ("plane_stress", 1.0e9 / (1.0 - 0.25 ** 2))])   # a plane front in a sheet: E / (1 - nu^2)
def test_a_plane_front_in_a_voronoi_plate_runs_at_the_p_wave_speed(tmp_path, formulation, modulus):
    """A step pressure over the whole side of a 1 m square plate of 2500 Voronoi linear elements
    (nu = 0.25): on the centre line, far from the free sides' release, the front's half-height
    arrival between x = 0.25 and 0.55 m gives sqrt(M / rho), M the P-wave modulus (plane strain:
    +0.61%, +0.33% on 10^4 blocks) or E / (1 - nu^2) (plane stress: +0.39%, +0.20%); asserted 1%.
    Rigid blocks cannot: their nu is a quarter of the input's."""
    case = parse_case(PLANE_FRONT.format(formulation=formulation), str(tmp_path / "front.toml"))
    res = open_results(run_case(case, out=tmp_path / "front.h5", quiet=True).output)
    c = np.sqrt(modulus / 2000.0)
    v_half = 0.5 * 1.0e6 / (2000.0 * c)
    arrivals = []
    for x in (0.25, 0.55):
        g = np.flatnonzero((np.abs(res.centroid0[:, 0] - x) < 0.02) & (np.abs(res.centroid0[:, 1] - 0.5) < 0.15))
        v = np.abs(res.velocity[:, g, 0].mean(axis=1))
        k = int(np.argmax(v >= v_half))
        t = res.time[k - 1] + (v_half - v[k - 1]) * (res.time[k] - res.time[k - 1]) / (v[k] - v[k - 1])
        arrivals.append((t, res.centroid0[g, 0].mean()))
    speed = (arrivals[1][1] - arrivals[0][1]) / (arrivals[1][0] - arrivals[0][0])
    assert abs(speed / c - 1) < 1e-2
