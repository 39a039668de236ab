"""Numerical stability on stiff and extreme scenes: at the automatic dt a run is stable, refused at
set-up, or stopped by the solver with a message; never an unnoticed blow-up. The dt bound is a
priori valid as the scene changes (rotations, new contacts)."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from parrbsm.model.case import parse_case
from parrbsm.model.build import build_model
from parrbsm.run.outcome import run_outcome
from parrbsm.physics.timestep import omega_max_bound


def box(x0, y0, w, h, material="rock"):
    return (f"[[block]]\nvertices = [[{x0!r}, {y0!r}], [{x0 + w!r}, {y0!r}], [{x0 + w!r}, {y0 + h!r}], "
            f"[{x0!r}, {y0 + h!r}]]\nmaterial = \"{material}\"\n")


def materials(E, rho, ratio):
    return (f"[materials.rock]\nE = {E!r}\nnu = 0.2\nrho = {rho!r}\n"
            f"[materials.odd]\nE = {E!r}\nnu = 0.2\nrho = {rho * ratio!r}\n")


@st.composite
def extreme_scene(draw):
    """A small scene with stiffness, mass, size, speed and friction drawn over wide ranges."""
    E = 10.0 ** draw(st.floats(6, 12))
    rho = 10.0 ** draw(st.floats(2, 4))
    ratio = 10.0 ** draw(st.floats(-6, 6))       # mass contrast of the odd block
    size = 10.0 ** draw(st.floats(-3, 1))        # block size [m]
    aspect = 10.0 ** draw(st.floats(0, 3))       # slivers
    speed = 10.0 ** draw(st.floats(-2, 3))       # impact speed [m/s]
    spin = draw(st.floats(-1, 1)) * 10.0 ** draw(st.floats(0, 4))
    friction = draw(st.floats(0, 89))
    restitution = draw(st.floats(0.2, 1.0))
    penalty = 10.0 ** draw(st.floats(0, 6))
    kind = draw(st.sampled_from(["loose", "bonded"]))
    w, h = size, size / aspect
    text = '[case]\nname = "hyp"\n' + materials(E, rho, ratio)
    if kind == "loose":
        text += box(-5 * size, -size, 10 * size, size)
        text += box(0.0, 0.0, w, h, "odd") + box(0.1 * w, h + 0.05 * size, w, h)
        text += (f"[contact]\nfriction = {friction!r}\nrestitution = {restitution!r}\npenalty = {penalty!r}\n"
                 "[[fixed]]\nselect = { ids = [0] }\n"
                 f"[[initial_velocity]]\nselect = {{ ids = [2] }}\nvelocity = [0.0, {-speed!r}]\nangular = {spin!r}\n")
    else:
        text += (f'[geometry]\nkind = "grid"\nsize = [{4 * w!r}, {2 * h!r}]\ncells = [4, 2]\nmaterial = "rock"\n'
                 f"[[material_region]]\nselect = {{ ids = [5] }}\nmaterial = \"odd\"\n[model]\npenalty = {penalty!r}\n"
                 f"[[fixed]]\nselect = {{ ids = [0, 4] }}\n"
                 f"[[initial_velocity]]\nselect = {{ ids = [3, 7] }}\nvelocity = [0.0, {-speed!r}]\nangular = {spin!r}\n")
    return text + "[gravity]\ng = [0.0, -9.81]\n[time]\nsteps = 400\n[output]\nevery = 20\nvertices = false\n"


# derandomized: CI draws the same 40 scenes every run (explore more with --hypothesis-seed=N)
@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(extreme_scene())
def test_no_unnoticed_blow_up_at_the_automatic_dt(text):
    r = run_outcome(text, "hyp")
    assert r["outcome"] in ("stable", "refused", "stopped"), f"{r['outcome']}: {r['message']}\n{text}"
    if r["outcome"] != "refused":
        assert math.isfinite(r["dt"]) and r["dt"] > 0
    if r["outcome"] == "stable":
        assert r["energy_error"] <= 0.15


def test_bonded_bound_holds_after_large_rotations_and_strain():
    """The Gershgorin bound from the reference configuration also bounds the tangent stiffness of
    a rotated, strained assembly (finite differences of the bond forces)."""
    from parrbsm.physics.bonds import bond_forces
    from parrbsm.parallel.domain import Domain
    text = ('[case]\nname = "rot"\n[geometry]\nkind = "voronoi"\nsize = [1.0, 1.0]\nblocks = 12\nseed = 3\n'
            "[materials.rock]\nE = 1.0e9\nnu = 0.2\nrho = 2000.0\n[time]\nsteps = 1\n")
    case = parse_case(text, "rot.toml")
    model = build_model(case)
    dom = Domain(model, 0, 1)
    n = model.nblocks
    w2 = omega_max_bound(model) ** 2
    rng = np.random.default_rng(1)
    for angle in (0.0, 0.7, math.pi / 2, 2.5):
        q0 = dom.q.copy()
        c, s = math.cos(angle), math.sin(angle)
        x, y = model.centroid[:, 0], model.centroid[:, 1]
        q0[0, :n] = c * x - s * y + 1e-4 * rng.standard_normal(n)  # rigid turn plus 1e-4 strain
        q0[1, :n] = s * x + c * y + 1e-4 * rng.standard_normal(n)
        q0[2, :n] = angle + 1e-4 * rng.standard_normal(n)

        def force(q):
            dom.contrib[:] = 0.0
            bond_forces(q, dom.bond_a, dom.bond_b, dom.bond_normal, dom.bond_arm_a, dom.bond_arm_b, dom.bond_weight,
                        dom.bond_kn, dom.bond_ks, dom.contrib, dom.traction)
            f = np.zeros((3, n))
            for k in range(dom.bond_a.size):
                f[:, dom.bond_a[k]] += dom.contrib[2 * k]
                f[:, dom.bond_b[k]] += dom.contrib[2 * k + 1]
            return f.ravel()

        K = np.zeros((3 * n, 3 * n))
        h = 1e-7
        for j in range(3 * n):
            dq = np.zeros((3, n))
            dq.ravel()[j] = h
            qp, qm = q0.copy(), q0.copy()
            qp[:, :n] += dq
            qm[:, :n] -= dq
            K[:, j] = -(force(qp) - force(qm)) / (2 * h)
        minv = 1.0 / np.sqrt(model.mass.ravel())
        A = minv[:, None] * 0.5 * (K + K.T) * minv[None, :]
        assert np.linalg.eigvalsh(A).max() <= w2 * (1 + 1e-6), angle


def test_contact_bound_holds_for_the_contacts_that_form():
    """The bound from the candidate pairs of the last rebuild (contact_bounds, the set-up's dt)
    bounds the tangent stiffness of the contacts a collapsing pile actually forms at every step
    until the next rebuild (finite differences of the contact forces, history held fixed), and so
    does the bound of the contacts that acted at the step (physics/contact/bound.py, the run's dt);
    neither is loose beyond use (measured: 0.067 to 0.196 of the first, 0.041 to 0.280 of the
    second, every 250 steps: the second counts every vertex within 40 vertex steps of another
    block at its longest, in any direction)."""
    from parrbsm.run.simulation import RunOptions, Simulation
    from parrbsm.run.tangent import contact_tangent_eigenvalue
    blocks = [box(-3.0, -1.0, 6.0, 1.0)]
    rng = np.random.default_rng(4)
    for k in range(6):  # tilted, offset blocks falling onto each other
        blocks.append(box(-0.3 + 0.1 * (k % 3) + 0.05 * rng.random(), 0.02 + 0.55 * k, 0.5 + 0.3 * rng.random(), 0.5))
    text = ('[case]\nname = "pile"\n' + "".join(blocks) + materials(1e9, 2000.0, 1.0)
            + "[contact]\nfriction = 30.0\nrestitution = 0.5\n[gravity]\ng = [0.0, -9.81]\n"
            "[[fixed]]\nselect = { ids = [0] }\n[[initial_velocity]]\nselect = { ids = [1, 2, 3, 4, 5, 6] }\n"
            "velocity = [0.3, -2.0]\nangular = 3.0\n[time]\nsteps = 1\n")
    case = parse_case(text, "pile.toml")
    sim = Simulation(case, options=RunOptions(out=False))
    ratios, acting, most = [], [], 0
    for step in range(6000):
        sim.step(step)
        if step % 250 != 249 or sim.pipeline.stage("contacts").count == 0:
            continue
        lam, active = contact_tangent_eigenvalue(sim)
        most = max(most, active)
        ratios.append(lam / sim._contact_bounds()[0])
        acting.append(lam / sim.ctx.contact_rows[0])
    assert most >= 6  # the pile formed its contacts
    print("tangent / bound:", np.round(ratios, 3), "tangent / acting bound:", np.round(acting, 3))
    assert 0.0 < max(ratios) <= 1.0
    assert max(ratios) > 0.1
    assert 0.0 < max(acting) <= 1.0
    assert min(acting) > 0.01 and max(acting) > 0.1


def _resting_block(width, height, restitution, slope=0.0):
    """A width x height block resting on a fixed base, on a slope of `slope` degrees."""
    b = math.radians(slope)
    return parse_case(
        '[case]\nname = "resting"\n' + box(-5.0, -1.0, 10.0, 1.0) + box(0.0, 0.0, width, height)
        + materials(1e9, 2000.0, 1.0)
        + f"[contact]\nfriction = 30.0\nrestitution = {restitution!r}\n"
        f"[gravity]\ng = [{9.81 * math.sin(b)!r}, {-9.81 * math.cos(b)!r}]\n"
        "[[fixed]]\nselect = { ids = [0] }\n[time]\nsteps = 1\n", "resting.toml")


@pytest.mark.parametrize("width,height,restitution,slope", [
    (1.6, 0.5, 0.137, 0.0),   # measured 0.891 of the limit (1.11 with xi applied to omega_max)
    (1.0, 0.5, 0.137, 30.0),  # 0.876 (0.984)
    (2.0, 0.1, 0.3, 0.0),     # 0.897 (0.744)
    (0.5, 1.0, 0.3, 0.0),     # 0.736 (0.438)
])
def test_automatic_dt_is_below_the_linearised_limit_with_dashpots(width, height, restitution, slope):
    """The automatic dt (safety 0.9 of the bound) is below the exact stability limit of leapfrog
    with the lagged dashpots for the contacts as they are (run/tangent.linear_critical_dt), on
    blocks resting on a fixed base at the strongest damping the case files allow. The dashpots
    damp a rocking mode sqrt(3) times stiffer than the pair's normal one by more than the pair's
    damping ratio: with xi applied to omega_max, a 1.6 x 0.5 block got 1.11 of the limit, and a
    1e-9 m/s kick grew to 9 mm/s in 100 steps."""
    from parrbsm.run.simulation import RunOptions, Simulation
    from parrbsm.run.tangent import linear_critical_dt
    sim = Simulation(_resting_block(width, height, restitution, slope), options=RunOptions(out=False))
    for step in range(400):
        sim.step(step)
    crit, lam_k, lam_c = linear_critical_dt(sim)
    assert lam_c > 0.0 and sim.pipeline.stage("contacts").count >= 2
    assert sim.dt <= crit
    assert sim.dt >= 0.5 * crit  # not loose beyond use (measured 0.736 to 0.897: safety 0.9 of a tight bound)


def test_the_linearised_limit_is_the_solver_s():
    """linear_critical_dt predicts the solver's own stability: on the block stack of the shipped
    case (settled, restitution 0.2), a 1e-9 m/s kick does not grow at 0.9 of the limit and grows more
    than a hundredfold in 100 steps at 1.1 of it (measured: at most 1.34 times the kick; 2.8e7 times). A probe
    of the unkicked stack misses it: the symmetric stack at rest never excites its unstable
    rocking mode."""
    from parrbsm.model.case import load_case
    from parrbsm.run.simulation import RunOptions, Simulation
    from parrbsm.run.tangent import linear_critical_dt
    from pathlib import Path
    case = load_case(Path(__file__).parents[1] / "cases" / "block_stack.toml")
    sim = Simulation(case, options=RunOptions(out=False))
    for step in range(1500):
        sim.step(step)
    crit, _, _ = linear_critical_dt(sim)
    growth = {}
    for f in (0.9, 1.1):
        runs = [Simulation(case, options=RunOptions(out=False, dt=f * crit, unsafe_dt=True)) for _ in range(2)]
        for step in range(1500):
            for r in runs:
                r.step(step)
        runs[1].dom.v[:, 1:] += 1e-9 * np.random.default_rng(3).standard_normal(runs[1].dom.v[:, 1:].shape)
        for step in range(1500, 1600):
            for r in runs:
                r.step(step)
        growth[f] = np.abs(runs[0].dom.v - runs[1].dom.v).max() / 1e-9
    print("growth of the kick over 100 steps:", growth)
    assert growth[0.9] < 10.0
    assert growth[1.1] > 100.0
