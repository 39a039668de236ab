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
