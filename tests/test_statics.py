"""The linear static solution (run/statics.py), against beam theory and the patch test."""

import numpy as np
import pytest

from parrbsm.model.build import build_model
from parrbsm.model.case import parse_case
from parrbsm.run.statics import static_solution
from conftest import CASES


def test_the_static_cantilever_of_rigid_blocks_is_timoshenkos():
    """The shipped cantilever (rigid blocks, nu = 0, 4 blocks deep) solved statically: the tip
    deflection is Timoshenko's with L from the clamp column's centroids to 4.2e-4 (measured
    -4.22e-4; the explicit run to rest reads the same within its 3% reference)."""
    model = build_model(parse_case((CASES / "cantilever.toml").read_text(), "cantilever.toml"))
    q, v = static_solution(model, time=10.0)  # the load's ramp is over
    tip = np.flatnonzero(model.centroid[:, 0] > 3.9)
    d = -np.mean(q[1, tip] - model.centroid[tip, 1] + q[2, tip] * (4.0 - model.centroid[tip, 0]))
    E, H, P, L = 1.0e9, 0.4, 1000.0, 4.05
    ref = P * L ** 3 / (3 * E * H ** 3 / 12) + P * L / (5 / 6 * E / 2 * H)
    assert d / ref - 1 == pytest.approx(-4.22e-4, abs=5e-5)
    assert not v.any()


def test_a_scene_free_to_move_is_refused():
    """No support: K is singular (rigid-body modes), and the solution says so."""
    text = (CASES / "cantilever.toml").read_text().replace("[[fixed]]\nselect = { box = [-0.1, 0.0, 0.0, 0.4] }\n", "")
    with pytest.raises(ValueError, match="singular"):
        static_solution(build_model(parse_case(text, "free.toml")), time=10.0)


def test_the_root_stresses_of_a_linear_cantilever_follow_beam_theory():
    """The cantilever of linear elements, 8 blocks deep, solved statically: in the second and
    fourth columns from the clamp, sigma_xx of every block (D' eps, and the boundary average,
    which agree to 1.7e-4 of the peak, asserted 1e-3) is M y_c / I, M = P (L - x_c): measured
    within 1.6% and 1.7% of the outer fibres' (asserted 2.5%); the shear D' gamma sums to P over
    the column's height to round-off (asserted 1e-9: equilibrium of the column's cut)."""
    import sys
    from conftest import ROOT
    sys.path.insert(0, str(ROOT / "scripts"))
    from linear_elements import cantilever_text
    from parrbsm.physics.block_stress import block_stress, element_stress
    from test_linear_elements import _forces_at
    model = build_model(parse_case(cantilever_text(8, "linear"), "cantilever.toml"))
    q, _ = static_solution(model, time=10.0)
    _, traction = _forces_at(model, q)
    scale = np.array([model.functions[k](10.0) for k in model.loads.function])
    bs = block_stress(model, q, traction, None, scale)
    es = element_stress(model, q)
    h = 0.05
    for col in (2, 4):
        sel = np.flatnonzero(np.abs(model.centroid[:, 0] - (col - 0.5) * h) < 1e-9)
        y = model.centroid[sel, 1] - 0.2
        ref = 1000.0 * (4.0 - model.centroid[sel, 0]) * y / (0.4 ** 3 / 12)
        peak = np.abs(ref).max()
        assert np.abs(es[sel, 0] - ref).max() < 2.5e-2 * peak
        assert np.abs(bs[sel, 0] - es[sel, 0]).max() < 1e-3 * peak
        shear = -(es[sel, 2] * h).sum() * 1.0  # tau_xy over the height, thickness 1
        assert shear == pytest.approx(1000.0, rel=1e-9)


def test_every_linear_element_of_a_pulled_voronoi_plate_carries_the_traction():
    """The Voronoi plate of 400 linear elements pulled by +-1 MPa (one block held against the
    rigid-body motion, which the balanced loads do not excite), solved statically: D' eps of every
    block, boundary ones included, is (S0, 0, 0) to 2.6e-9 of S0 (asserted 1e-8, the issue's figure;
    rigid blocks scatter by 7%, test_block_stress.py)."""
    from parrbsm.physics.block_stress import element_stress
    from test_linear_elements import PLATE, VORONOI, _edge_loads
    text = PLATE.format(geometry=VORONOI.format(n=400), formulation="plane_stress",
                        loads=_edge_loads(1.0e6, 0.0, 0.0), steps=1) + "\n[[fixed]]\nselect = { ids = [0] }\n"
    model = build_model(parse_case(text, "plate.toml"))
    q, _ = static_solution(model)
    assert np.abs(element_stress(model, q) - [1.0e6, 0.0, 0.0]).max() < 1e-8 * 1.0e6
