"""Interface springs: Kawai constants, exact Gauss integration, rigid motions give no force."""

import math

import numpy as np
import pytest

from parrbsm.physics.bonds import bond_forces
from parrbsm.model.case import parse_case
from parrbsm.physics.springs import kawai_constants
from parrbsm.model.build import build_model
from conftest import BASE


def _model(text):
    return build_model(parse_case(text))


def _forces(model, q):
    bd = model.bonds
    contrib = np.zeros((2 * bd.count, 3))
    tr = np.zeros((bd.count, 2, 2))
    e = bond_forces(q, bd.a, bd.b, bd.normal, bd.arm_a, bd.arm_b, bd.weight, bd.kn, bd.ks, contrib, tr)
    return contrib, tr, e


def test_kawai_constants():
    E, nu, h = 2e10, 0.25, 0.3
    kn, ks = kawai_constants(E, nu, h, "plane_strain")
    assert kn == pytest.approx((1 - nu) * E / ((1 + nu) * (1 - 2 * nu) * h))
    assert ks == pytest.approx(E / ((1 + nu) * h))
    kn, ks = kawai_constants(E, nu, h, "plane_stress", penalty=10.0)
    assert kn == pytest.approx(10 * E / ((1 - nu ** 2) * h))
    assert ks == pytest.approx(10 * E / ((1 + nu) * h))


def test_spring_constants_of_a_grid_use_h_a_plus_h_b():
    m = _model(BASE)  # 4 x 2 blocks of 0.25 x 0.25, E = 1e9, nu = 0.2, plane strain
    kn, _ = kawai_constants(1e9, 0.2, 0.25, "plane_strain")
    assert np.allclose(m.bonds.kn, kn)
    assert np.allclose(m.bonds.weight, 0.25 / 2)


VORONOI = BASE.replace('kind = "grid"\nsize = [1.0, 0.5]\ncells = [4, 2]',
                       'kind = "voronoi"\nsize = [1.0, 0.5]\nblocks = 60\nseed = 5')


@pytest.mark.parametrize("angle", [0.3, math.pi / 2, math.pi, -2.5])
@pytest.mark.parametrize("text", [BASE, VORONOI], ids=["grid", "voronoi"])
def test_rigid_motion_gives_no_spring_force(text, angle):
    m = _model(text)
    c0 = m.centroid
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    pos = (c0 - c0.mean(0)) @ R.T + np.array([3.7, -1.2])
    q = np.ascontiguousarray(np.stack([pos[:, 0], pos[:, 1], np.full(m.nblocks, angle)]))
    contrib, tr, e = _forces(m, q)
    kscale = m.bonds.kn.max() * m.size  # traction of a relative displacement of one block size
    assert np.abs(tr).max() < 1e-12 * kscale
    assert abs(e) < 1e-20 * kscale * m.size ** 2
    # and a small deformation does produce force, so the check above can fail
    q[0, 0] += 1e-6 * m.size
    assert np.abs(_forces(m, q)[1]).max() > 1e-8 * kscale


def test_gauss_points_give_the_exact_relative_rotation_stiffness():
    text = BASE.replace("size = [1.0, 0.5]\ncells = [4, 2]", "size = [2.0, 1.0]\ncells = [2, 1]")
    m = _model(text)
    bd = m.bonds
    L, kn, ks, t = 1.0, bd.kn[0], bd.ks[0], 1.0
    eps = 1e-7
    mid = np.array([1.0, 0.5])
    R = np.array([[math.cos(eps), -math.sin(eps)], [math.sin(eps), math.cos(eps)]])
    q = np.ascontiguousarray(np.stack([m.centroid[:, 0], m.centroid[:, 1], np.zeros(2)]))
    q[:2, 1] = mid + R @ (m.centroid[1] - mid)  # block b turns about the edge midpoint
    q[2, 1] = eps
    contrib, _, e = _forces(m, q)
    assert abs(contrib[0, 0]) < 1e-6 * kn * eps and abs(contrib[0, 1]) < 1e-6 * kn * eps
    assert contrib[0, 2] == pytest.approx(kn * t * L ** 3 / 12 * eps, rel=1e-6)
    assert e == pytest.approx(0.5 * kn * t * L ** 3 / 12 * eps ** 2, rel=1e-6)
    # pure normal and tangential translation of b
    for comp, k in ((0, kn), (1, ks)):
        q = np.ascontiguousarray(np.stack([m.centroid[:, 0], m.centroid[:, 1], np.zeros(2)]))
        q[comp, 1] += eps
        contrib, _, _ = _forces(m, q)
        assert contrib[1, comp] == pytest.approx(-k * t * L * eps, rel=1e-9)
        assert contrib[0, comp] == pytest.approx(k * t * L * eps, rel=1e-9)


def test_forces_are_the_gradient_of_the_spring_energy():
    m = _model(VORONOI)
    rng = np.random.default_rng(1)
    q = np.ascontiguousarray(np.stack([m.centroid[:, 0], m.centroid[:, 1], np.zeros(m.nblocks)]))
    q[:2] += 1e-3 * m.size * rng.standard_normal((2, m.nblocks))
    q[2] += 0.4 + 1e-2 * rng.standard_normal(m.nblocks)  # large common rotation, small relative ones
    contrib, _, e0 = _forces(m, q)
    f = np.zeros((3, m.nblocks))
    np.add.at(f.T, m.bonds.a, contrib[0::2])
    np.add.at(f.T, m.bonds.b, contrib[1::2])
    for blk in (0, 17, 42):
        for d in range(3):
            h = 1e-6 * (m.size if d < 2 else 1.0)
            qp, qm = q.copy(), q.copy()
            qp[d, blk] += h
            qm[d, blk] -= h
            grad = (_forces(m, qp)[2] - _forces(m, qm)[2]) / (2 * h)
            assert -grad == pytest.approx(f[d, blk], rel=1e-5, abs=1e-7 * np.abs(f).max())
