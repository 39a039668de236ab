"""Loose blocks: vertex-to-edge contact with Coulomb friction, against analytic solutions."""

import math

import numpy as np
import pytest

from parrbsm import open_results
from parrbsm.model.case import parse_case
from parrbsm.run.simulation import run_case, scene_pipeline

GROUND = "[[block]]\nvertices = [[-5.0, -1.0], [5.0, -1.0], [5.0, 0.0], [-5.0, 0.0]]\n"
ROCK = """
[materials.rock]
E = 1.0e9
nu = 0.0
rho = 2000.0

[model]
formulation = "plane_stress"
"""


def box(x0, y0, w, h):
    return f"[[block]]\nvertices = [[{x0}, {y0}], [{x0 + w}, {y0}], [{x0 + w}, {y0 + h}], [{x0}, {y0 + h}]]\n"


def run(text, tmp_path, name="c"):
    case = parse_case(text, str(tmp_path / f"{name}.toml"))
    return case, open_results(run_case(case, out=tmp_path / f"{name}.h5").output)


def tilted_gravity(deg):
    b = math.radians(deg)
    return f"[gravity]\ng = [{9.81 * math.sin(b)!r}, {-9.81 * math.cos(b)!r}]\n"


def test_block_slides_down_a_30_degree_incline(tmp_path):
    text = (GROUND + box(0.0, 0.0, 1.0, 0.5) + ROCK + "[contact]\nfriction = 20.0\n" + tilted_gravity(30)
            + "[[fixed]]\nselect = { ids = [0] }\n[time]\nend_time = 1.0\n[output]\ninterval = 0.01\n")
    _, res = run(text, tmp_path)
    a = 9.81 * (math.sin(math.radians(30)) - math.cos(math.radians(30)) * math.tan(math.radians(20)))
    assert abs(res.time[-1] - 1.0) <= res.attrs["dt"]
    s = res.displacement[-1, 1, 0]
    assert s == pytest.approx(a * res.time[-1] ** 2 / 2, rel=0.01)
    assert abs(res.displacement[-1, 1, 1]) < 1e-4 and abs(res.rotation[-1, 1]) < 1e-4


def test_block_sticks_on_a_15_degree_incline(tmp_path):
    text = (GROUND + box(0.0, 0.0, 1.0, 0.5) + ROCK + "[contact]\nfriction = 20.0\nrestitution = 0.2\n"
            + tilted_gravity(15) + "[[fixed]]\nselect = { ids = [0] }\n[time]\nend_time = 1.0\n"
            "[output]\ninterval = 0.01\n")
    _, res = run(text, tmp_path)
    x = res.displacement[:, 1, 0]
    half = np.searchsorted(res.time, 0.5)
    assert abs(x[-1] - x[half]) < 1e-6 * 1.0  # drift after settling, block size 1 m
    assert abs(x[-1]) < 1e-4  # only the elastic shear of the contact


COLLIDE = box(0.0, 0.0, 1.0, 1.0) + box(1.1, 0.0, 1.0, 1.0) + ROCK + """
[[initial_velocity]]
select = { ids = [0] }
velocity = [1.0, 0.0]
[[initial_velocity]]
select = { ids = [1] }
velocity = [-1.0, 0.0]
[time]
end_time = 0.06
safety = 0.1
[output]
every = 1
"""


def test_head_on_collision_exchanges_velocities(tmp_path):
    _, res = run(COLLIDE, tmp_path)
    v = res.velocity[:, :, 0]
    m = res.mass[0]
    p = v @ m
    assert np.abs(p).max() <= 1e-12 * 2 * m[0] * 1.0
    assert v[-1, 0] == pytest.approx(-1.0, rel=0.005) and v[-1, 1] == pytest.approx(1.0, rel=0.005)
    # contact: linear spring K = k t L = E/(h_a + h_b) * 1 * 1 with h = 0.5 m, m_eff = m/2
    K = 1.0e9 / 1.0
    changing = np.flatnonzero(np.abs(np.diff(v[:, 0])) > 0)
    duration = res.time[changing[-1] + 1] - res.time[changing[0]]
    assert duration == pytest.approx(math.pi * math.sqrt(m[0] / 2 / K), rel=0.02)
    assert abs(res.velocity[-1, :, 1:]).max() < 1e-9  # no spurious rotation or lift


def test_restitution_coefficient(tmp_path):
    _, res = run(COLLIDE.replace("[time]", "[contact]\nrestitution = 0.5\n[time]"), tmp_path)
    v = res.velocity[-1, :, 0]
    assert (v[1] - v[0]) / 2.0 == pytest.approx(0.5, rel=0.02)


def test_stack_at_rest_carries_the_weight_above(tmp_path):
    text = GROUND + "".join(box(0.0, 0.5 * k, 1.0, 0.5) for k in range(5)) + ROCK + """
[contact]
friction = 30.0
restitution = 0.2
[gravity]
g = [0.0, -9.81]
[[fixed]]
select = { ids = [0] }
[time]
steps = 100000
[output]
every = 10000
"""
    _, res = run(text, tmp_path)
    import h5py
    with h5py.File(res.path) as h5:
        c = h5["contacts"]
        i0, i1 = c["offset"][-2], c["offset"][-1]
        blocks, fn = c["blocks"][i0:i1], c["normal_force"][i0:i1]
    m = res.mass[0]
    for j in range(1, 6):
        joint = (blocks.min(axis=1) == j - 1) & (blocks.max(axis=1) == j)
        # on the wide ground: the block's two corners; between aligned blocks: a vertex of either
        # block at each end, each with half the stiffness (the end taper)
        assert joint.sum() == (2 if j == 1 else 4)
        assert fn[joint].sum() == pytest.approx(9.81 * m[j:].sum(), rel=1e-3)
    drift = np.abs(res.position[-1, 1:] - res.position[1, 1:]).max()
    assert drift < 1e-9


@pytest.mark.parametrize("offset,topples", [(-1.0, False), (1.0, True)])
def test_tall_block_topples_beyond_atan_b_over_h(tmp_path, offset, topples):
    tilt = math.degrees(math.atan(0.2 / 1.0)) + offset
    text = (GROUND + box(0.0, 0.0, 0.2, 1.0) + ROCK + "[contact]\nfriction = 40.0\nrestitution = 0.5\n"
            + tilted_gravity(tilt) + "[[fixed]]\nselect = { ids = [0] }\n[time]\nend_time = 3.0\n"
            "[output]\ninterval = 0.05\n")
    _, res = run(text, tmp_path)
    turned = abs(res.rotation[-1, 1])
    if topples:
        assert turned == pytest.approx(math.pi / 2, abs=0.05)  # lies on its side
    else:
        assert turned < 0.01


@pytest.mark.parametrize("angle", [0.5, 2.0])
def test_edge_to_edge_at_small_angles(tmp_path, angle):
    """Blocks meeting face to face at small angles: momentum kept, energy balanced, they part."""
    a = math.radians(angle)
    c, s = math.cos(a), math.sin(a)
    pts = [[1.6 + c * x - s * y, 0.5 + s * x + c * y] for x, y in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))]
    # at 0.04 of the bound (about the dt this was written at, 3e-5 s): at 0.1 (7e-5 s) the corner
    # that strikes first enters 1.4e-4 m deep and the elastic pair leaves with 4e-4 more energy
    # (booked: the balance holds), at 0.04 with 4e-4 less (measured)
    text = (box(0.0, 0.0, 1.0, 1.0) + "[[block]]\nvertices = " + repr(pts) + "\n" + ROCK
            + COLLIDE.split(ROCK)[1].replace("safety = 0.1", "safety = 0.04"))
    _, res = run(text, tmp_path)
    m = res.mass[0]
    p = (res.velocity[:, :, :2] * m[None, :, None]).sum(axis=1)
    assert np.abs(p).max() < 1e-9 * m.sum()
    # they bounce apart; the corner that hits first sets the tilted block spinning, so the
    # translational rebound is below the elastic 2 m/s
    assert res.velocity[-1, 1, 0] - res.velocity[-1, 0, 0] > 1.0
    e = res.energy
    assert abs(e["balance_error"]).max() < 0.05 * e["kinetic"].max()
    assert e["kinetic"][-1] <= e["kinetic"][0] * (1 + 1e-6)


def test_corner_to_corner_impact(tmp_path):
    """Two squares meeting exactly corner on corner along their diagonal: momentum is kept, they
    rebound symmetrically along the diagonal, no energy is created, and the energy balance holds:
    the kinetic energy that does not come back (about 17%) went into friction where the corners
    slid over each other."""
    text = (box(0.0, 0.0, 1.0, 1.0) + box(1.05, 1.05, 1.0, 1.0) + ROCK
            + COLLIDE.split(ROCK)[1].replace("velocity = [1.0, 0.0]", "velocity = [1.0, 1.0]")
            .replace("velocity = [-1.0, 0.0]", "velocity = [-1.0, -1.0]").replace("every = 1", "every = 10"))
    _, res = run(text, tmp_path)
    m = res.mass[0]
    p = (res.velocity[:, :, :2] * m[None, :, None]).sum(axis=1)
    assert np.abs(p).max() < 1e-9 * m.sum()
    v = res.velocity[-1]
    assert v[0, 0] < -0.5 and v[0, 0] == pytest.approx(v[0, 1], rel=1e-9)  # back along the diagonal
    assert np.allclose(v[1], -v[0])
    e = res.energy
    assert e["kinetic"][-1] <= e["kinetic"][0]
    assert abs(e["balance_error"]).max() < 0.01 * e["kinetic"].max()
    assert -e["friction_work"][-1] > 0.1 * e["kinetic"][0]  # the loss is friction, accounted for
    assert e["damping_work"][-1] == 0.0


def test_mirror_image_blocks_closing_a_joint_rebound_as_a_rigid_impulse_at_their_corners(tmp_path):
    """Two mirror-image quads (84 degree top corners, as in a jittered mesh) 1 mm apart, turning
    into each other at 1 rad/s: their top corners meet on the axis and pass beside each other,
    neither inside the other block (physics/contact/geometry.corner_entry). The rebound is the
    rigid elastic impulse J = 2 w r_y / (1/m + r_y^2/I) along x at the corners (r_y the corners'
    height above the centroid): v_x = -J/m, w' = -w + J r_y / I. Measured: v_x 0.07% and the
    turn's change 0.10% off (the corners meet turned by 1e-3 rad and turn 3e-3 rad more while in
    contact), the kinetic energy back to 0.06%, mirror symmetric to 1.6e-13 m/s (v_y 2.6e-14). Before the corners could meet this way,
    the run was stopped as a missed overlap."""
    w, g = 1.0, 1e-3
    quad = [[-1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [-1.0, 0.9]]
    A = [[x - g / 2, y] for x, y in quad]
    B = [[-x, y] for x, y in (A[1], A[0], A[3], A[2])]
    text = (f"[[block]]\nvertices = {A!r}\n[[block]]\nvertices = {B!r}\n" + ROCK
            + "[contact]\nfriction = 30.0\n"
            + "".join(f"[[initial_velocity]]\nselect = {{ ids = [{i}] }}\nvelocity = [0.0, 0.0]\nangular = {a!r}\n"
                      for i, a in ((0, -w), (1, w)))
            + f"[time]\nend_time = {g / w + 0.01!r}\nsafety = 0.1\n[output]\nevery = 100\n")
    case, res = run(text, tmp_path)
    m, inertia = res.mass[0, 0], res.mass[2, 0]
    ry = 1.0 - res.centroid0[0, 1]
    J = 2.0 * w * ry / (1.0 / m + ry * ry / inertia)
    v = res.velocity[-1]
    assert v[0, 0] == pytest.approx(-J / m, rel=0.005)
    assert v[0, 2] - (-w) == pytest.approx(J * ry / inertia, rel=0.005)
    assert abs(v[0, 1]) <= 3e-13 and np.abs(v[1] - v[0] * [-1.0, 1.0, -1.0]).max() <= 1e-12
    e = res.energy
    assert e["kinetic"][-1] == pytest.approx(e["kinetic"][0], rel=0.005) and e["spring"][-1] == 0.0


def test_a_symmetric_brittle_beam_struck_at_its_middle_stays_symmetric(tmp_path):
    """An outside trial's scene: a fixed-ended beam of 24 x 4 jittered quads, mirror-symmetric
    about x = 0 (the mesh's nodes and the impactor mirrored exactly, cells in random order),
    brittle, struck on the axis at 30 m/s. Its cracks close corner on corner on the axis and
    beside it; before corners could pass beside each other (corner_entry) the run stopped at
    step 561 as a missed overlap. Now it runs to its end with no overlap unresisted, its motion
    mirror-symmetric to round-off (measured 3.5e-13 of the largest displacement) and every break
    matched by its mirror image (115 on each side, 8 on the axis)."""
    import meshio
    rng = np.random.default_rng(11)
    n, ny, W, H = 12, 4, 1.2, 0.4
    xs, ys = np.linspace(-W, W, 2 * n + 1), np.linspace(0.0, H, ny + 1)
    J = 0.3 * (rng.random((ny + 1, n + 1, 2)) - 0.5) * [W / n, H / ny]
    J[[0, -1], :, 1] = 0.0
    J[:, [0, -1], 0] = 0.0
    P = np.zeros((ny + 1, 2 * n + 1, 2))
    for j in range(ny + 1):
        for k in range(2 * n + 1):
            P[j, k] = [xs[k] + np.sign(k - n) * J[j, abs(k - n), 0], ys[j] + J[j, abs(k - n), 1]]
    P[:, n, 0] = 0.0
    P[:, :n, 0] = -P[:, 2 * n:n:-1, 0]
    P[:, :n, 1] = P[:, 2 * n:n:-1, 1]
    node = lambda j, k: j * (2 * n + 1) + k
    cells = np.array([[node(j, k), node(j, k + 1), node(j + 1, k + 1), node(j + 1, k)]
                      for j in range(ny) for k in range(2 * n)])[rng.permutation(2 * n * ny)]
    pts = P.reshape(-1, 2)
    meshio.Mesh(np.c_[pts, np.zeros(len(pts))], [("quad", cells)]).write(tmp_path / "beam.vtu")
    ends = [i for i, c in enumerate(cells) if abs(pts[c].mean(axis=0)[0]) > W - W / n]
    impactor = [[-0.1, 0.45], [0.1, 0.45], [0.12, 0.6], [0.0, 0.7], [-0.12, 0.6]]
    text = (f'[geometry]\nkind = "mesh"\nfile = "beam.vtu"\nmaterial = "m"\n'
            f'[[block]]\nvertices = {impactor!r}\nmaterial = "m"\n'
            "[materials.m]\nE = 1e9\nnu = 0.2\nrho = 2000.0\ntensile_strength = 1.0e6\ncohesion = 2.0e6\n"
            "[contact]\nfriction = 30.0\nrestitution = 0.5\n"
            f"[[initial_velocity]]\nselect = {{ ids = [{len(cells)}] }}\nvelocity = [0.0, -30.0]\n"
            "[gravity]\ng = [0.0, -9.81]\n"
            f"[[fixed]]\nselect = {{ ids = {ends!r} }}\n[time]\nend_time = 0.012\n[output]\ninterval = 0.001\n")
    case = parse_case(text, str(tmp_path / "beam.toml"))
    summary = run_case(case, out=tmp_path / "beam.h5")
    res = open_results(summary.output)
    assert summary.status == "complete" and summary.max_unresisted <= 1e-12
    c0 = res.centroid0
    mirror = np.linalg.norm(c0[:, None] - (c0 * [-1.0, 1.0])[None], axis=-1).argmin(axis=1)
    u, th = res.displacement, res.rotation
    scale = np.abs(u).max()
    assert np.abs(u[:, :, 0] + u[:, mirror, 0]).max() <= 1e-11 * scale
    assert np.abs(u[:, :, 1] - u[:, mirror, 1]).max() <= 1e-11 * scale
    assert np.abs(th + th[:, mirror]).max() <= 1e-9 * np.abs(th).max()
    p, t = np.asarray(res.breaks["point"]), np.asarray(res.breaks["time"])
    assert len(t) > 100
    for i in range(len(t)):  # every break has its mirror image: same time, mirrored point
        assert (np.linalg.norm(p - p[i] * [-1.0, 1.0], axis=1) + np.abs(t - t[i]) <= 1e-9).any()


def test_bond_breaks_in_tension_at_the_tensile_strength(tmp_path):
    text = """
[geometry]
kind = "grid"
size = [2.0, 1.0]
cells = [2, 1]
[materials.m]
E = 1.0e9
nu = 0.0
rho = 2000.0
tensile_strength = 1.0e5
[model]
formulation = "plane_stress"
[[fixed]]
select = { ids = [0] }
[[prescribed_velocity]]
select = { ids = [1] }
velocity = [0.01, 0.0]
[time]
end_time = 0.02
dt = 1.0e-5
[output]
every = 10
"""
    _, res = run(text, tmp_path)  # no free block bounds dt: it is given
    import h5py
    with h5py.File(res.path) as h5:
        t = h5["fracture/time"][()]
        mode = h5["fracture/mode"][()]
    # sigma = k_n * v * t with k_n = E / h, h = 1 m: both Gauss points reach f_t together
    t_expected = 1.0e5 / (1.0e9 * 0.01)
    assert len(t) == 2 and (mode == 1).all()
    dt = res.attrs["dt"]
    assert abs(t[0] - t_expected) <= 2 * dt
    assert np.abs(res.traction[-1]).max() == 0.0  # a broken interface carries no tension
    assert (res.intact[-1] == 0).all()


def test_pipeline_has_contacts_only_with_loose_blocks(tmp_path):
    loose = parse_case(COLLIDE, str(tmp_path / "c.toml"))
    assert "contacts" in scene_pipeline(loose).names
    from conftest import CASES
    from parrbsm.model.case import load_case
    assert "contacts" not in scene_pipeline(load_case(CASES / "cantilever.toml")).names


JOINTED = """
[geometry]
kind = "grid"
size = [2.0, 1.0]
cells = [4, 2]
[materials.m]
E = 1.0e9
nu = 0.0
rho = 2000.0
[model]
formulation = "plane_stress"
[time]
steps = 10
"""


@pytest.mark.parametrize("joint,cut", [
    ("line = [[1.0, -1.0], [1.0, 2.0]]", 2),                        # the vertical joint at x = 1
    ("polyline = [[0.0, 0.5], [1.0, 0.5], [1.0, 1.0]]", 3),         # bed joint to x = 1, then up
])
def test_joints_remove_the_bonds_along_them(joint, cut):
    from parrbsm.model.build import build_model
    bonded = build_model(parse_case(JOINTED)).bonds.count
    m = build_model(parse_case(JOINTED + "[[joint]]\n" + joint + "\n"))
    assert bonded - m.bonds.count == cut
    assert (m.contacts is not None)  # a jointed scene has loose faces: the contact stage is on


def test_a_joint_that_cuts_no_bond_is_refused():
    """Through block interiors, no edge on it: it would switch the contact stage on (and lower dt)
    for nothing."""
    from parrbsm.errors import CaseError
    from parrbsm.model.build import build_model
    with pytest.raises(CaseError, match=r"\[joint\[0\]\] cuts no bond"):
        build_model(parse_case(JOINTED + "[[joint]]\nline = [[0.25, 0.0], [0.25, 1.0]]\n"))


def test_joint_by_mesh_group(tmp_path):
    import meshio
    pts = np.array([[x, y, 0.0] for y in (0.0, 1.0) for x in (0.0, 1.0, 2.0, 3.0)])
    quads = np.array([[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6]])
    meshio.write(tmp_path / "m.msh", meshio.Mesh(pts, [("quad", quads)], cell_data={
        "gmsh:physical": [np.array([1, 1, 2])], "gmsh:geometrical": [np.array([1, 1, 2])]},
        field_data={"left": np.array([1, 2]), "right": np.array([2, 2])}), file_format="gmsh22")
    from parrbsm.model.build import build_model
    text = JOINTED.replace('kind = "grid"\nsize = [2.0, 1.0]\ncells = [4, 2]', 'kind = "mesh"\nfile = "m.msh"')
    m = build_model(parse_case(text + '[[joint]]\ngroup = "right"\n', str(tmp_path / "c.toml")))
    assert m.bonds.count == 1  # only the bond inside "left" remains


def test_a_block_faster_than_the_margin_per_step_is_an_error(tmp_path):
    from conftest import run_cli
    p = tmp_path / "fast.toml"
    p.write_text(COLLIDE.replace("velocity = [1.0, 0.0]", "velocity = [1.0e5, 0.0]"))
    # a user dt below the stiffness bound: 1 m per step, five times half the margin
    r = run_cli(p, "--no-output", "--dt", "1e-5", cwd=tmp_path)
    assert r.returncode == 3 and "dt is too large for the velocity" in r.stderr and "Traceback" not in r.stderr


def test_an_impact_the_contact_cannot_stop_is_refused_or_stopped(tmp_path):
    from conftest import run_cli
    p = tmp_path / "fast.toml"
    # 1e5 m/s: the blocks would need to overlap by about v sqrt(m / K) = 100 m to stop: refused
    p.write_text(COLLIDE.replace("velocity = [1.0, 0.0]", "velocity = [1.0e5, 0.0]"))
    r = run_cli(p, "--no-output", cwd=tmp_path)
    assert r.returncode == 2 and "[initial_velocity]" in r.stderr and "times stiffer" in r.stderr
    # 100 m/s head on: the set-up estimate (0.08 of the size, against a fixed face) passes a limit of
    # 0.1, the closing speed of both blocks overlaps them by 0.135: stopped in the run
    p.write_text(COLLIDE.replace("velocity = [1.0, 0.0]", "velocity = [100.0, 0.0]")
                 .replace("velocity = [-1.0, 0.0]", "velocity = [-100.0, 0.0]") + "[checks]\npenetration = 0.1\n")
    r = run_cli(p, "--no-output", cwd=tmp_path)
    assert r.returncode == 3 and "too soft for this impact" in r.stderr and "blocks 0 and 1" in r.stderr


def test_user_dt_above_the_contact_bound_is_refused(tmp_path):
    from conftest import run_cli
    p = tmp_path / "stiff.toml"
    p.write_text(COLLIDE.replace("safety = 0.1", "dt = 0.01"))
    r = run_cli(p, "--no-output", cwd=tmp_path)
    assert r.returncode == 2 and "contact stiffness" in r.stderr and "[time.dt]" in r.stderr


def test_a_joint_through_a_voronoi_mass_follows_the_cells_it_crosses():
    from parrbsm.model.build import build_model
    text = JOINTED.replace('kind = "grid"\nsize = [2.0, 1.0]\ncells = [4, 2]',
                           'kind = "voronoi"\nsize = [2.0, 1.0]\nblocks = 80\nseed = 3')
    whole = build_model(parse_case(text))
    cut = build_model(parse_case(text + "[[joint]]\nline = [[0.0, 0.2], [2.0, 0.8]]\n"))
    removed = whole.bonds.count - cut.bonds.count
    assert removed > 0
    # the removed bonds are exactly those whose centroid-to-centroid segment crosses the line
    from parrbsm.model.build import _crosses_polyline
    c = whole.centroid
    crossing = _crosses_polyline(c[whole.bonds.a], c[whole.bonds.b], np.array([[0.0, 0.2], [2.0, 0.8]]))
    assert removed == crossing.sum()


SLIDE = box(-2.0, -0.5, 4.0, 0.5) + box(0.0, 0.0, 0.4, 0.2) + """
[materials.rock]
E = 1.0e8
nu = 0.2
rho = 2500.0
[contact]
friction = 30.0
[gravity]
g = [0.0, -9.81]
[[fixed]]
select = { box = [-3.0, -1.0, 3.0, -0.1] }
[[initial_velocity]]
select = { box = [-0.1, -0.01, 0.5, 0.3] }
velocity = [2.0, 0.0]
[time]
end_time = 0.6
"""


def test_the_contact_ledger_closes_to_second_order_in_dt():
    """A block thrown along a fixed base: 400 J of kinetic energy go into friction as it skids to
    rest. The per-slot trapezoid ledger (contact/stage.py) is second order: the balance error at
    the automatic dt (5.43e-4 s, from the contacts) is 6.7e-10 of the largest energy and halving dt
    divides it by 7.1, 5.1, then 4.0 (measured; the first-order F_s x slip booking before it gave
    2.6e-4, 1.3e-4, 6.6e-5 at a dt 3.4 times smaller)."""
    case = parse_case(SLIDE, "slide.toml")
    auto = run_case(case, out=False, quiet=True)
    assert auto.balance_error <= 2e-9
    errors = [run_case(case, out=False, quiet=True, dt=auto.dt * f).balance_error for f in (1.0, 0.5, 0.25)]
    assert errors[0] <= 2e-9  # the automatic dt's last value, held (the automatic run changes it as the block slows)
    assert errors[1] <= errors[0] / 3 and errors[2] <= errors[1] / 2.5, errors
    # all into friction (measured 399.998 J of 400: the rest rings in the soft contact)
    assert abs(auto.energies[5]) == pytest.approx(0.5 * 2500 * 0.08 * 2.0 ** 2, rel=5e-5)


SHEARED = """
[geometry]
kind = "grid"
size = [1.0, 1.0]
cells = [1, 2]
[materials.m]
E = 1.0e8
nu = 0.2
rho = 2000.0
cohesion = 2.0e4
friction = 30.0
[contact]
friction = 30.0
[gravity]
g = [0.0, -9.81]
[[fixed]]
select = { ids = [0] }
[[initial_velocity]]
select = { ids = [1] }
velocity = [1.5, 0.0]
[time]
end_time = 0.5
"""


def test_a_bond_broken_in_shear_hands_over_to_sliding_contact_without_losing_the_balance():
    """A block bonded on a fixed one, thrown sideways at 1.5 m/s (1125 J): the bond breaks in shear
    at once, its broken Gauss points slide with friction, the bond retires and the contacts carry
    the rest of the slide. Booked per Gauss point in the leapfrog-exact form (fracture.py), the
    balance closes to 4.2e-6 of the largest energy at the automatic dt, which starts at the bond's
    bound (2.8e-3 s) and is lowered 4.6 times at the rebuild where the pair's contacts appear
    (measured). At a constant dt the error is second order: 1.7e-6, 4.1e-7, 1.1e-7 at dt/2, dt/4,
    dt/8, dt = 8.77e-4 s the smallest automatic dt (measured; 1.1e-6 at dt itself, before the
    asymptotic range; the trial-energy booking before it lost 49 J at the break step)."""
    case = parse_case(SHEARED, "sheared.toml")
    auto = run_case(case, out=False, quiet=True)
    assert auto.status == "complete" and auto.balance_error <= 1e-5 and auto.dt_changes >= 1
    dt = auto.dt_range[0]  # the smallest automatic dt, held: the pair's contacts at their stiffest
    errors = [run_case(case, out=False, quiet=True, dt=dt * f).balance_error for f in (0.5, 0.25, 0.125)]
    assert errors[1] <= errors[0] / 3 and errors[2] <= errors[1] / 3, errors
    assert errors[2] <= 1e-6  # the hand-over closes to 1e-6 of the energy involved
    # the throw and gravity's work end in friction (on the broken bond, then on the contacts),
    # less what is left moving and in the springs, and what the changes of dt moved (booked)
    ek, es, wext, *_ = auto.energies
    wdt = auto.energies[7]
    assert -(auto.energies[5] + auto.energies[6]) == pytest.approx(1125.0 + wext + wdt - ek - es, rel=1e-5)
