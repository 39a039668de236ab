"""Contact kernels one configuration at a time, against hand computations.

Geometry (place_vertices, depth, gap, overlap, tributary_length, end_taper, keeps_edge, find_edge), the
Coulomb law, the restitution calibration, the pair springs and the full per-pair kernel
(ContactStage) on a two-block scene whose forces follow from k_n t L_overlap delta_n by hand.
"""

import math
import types

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from parrbsm.model.build import build_model
from parrbsm.model.case import parse_case
from parrbsm.parallel.domain import Domain
from parrbsm.physics.contact.geometry import (depth, end_taper, entry_edge, find_edge, gap, keeps_edge, overlap,
                                              polygon_overlap,
                                              place_vertices, tributary_length)
from parrbsm.physics.contact.law import coulomb_law, stored_energy
from parrbsm.physics.contact.parameters import damping_ratio, pair_springs, restitution_of
from parrbsm.physics.contact.stage import ContactStage, unresisted_overlap

# Rounding of O(1) coordinates: a few ulps of 1.0 (2.2e-16). The measured errors of the exact
# geometry cases below are <= 1.3e-16, so 1e-15 is within 10x of them.
GEO = 1e-15


def square(cx, cy, s=1.0):
    h = 0.5 * s
    return np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])


def scene(polys, theta=0.0):
    """CSR vertex arrays of CCW polygons (block b's vertices in vrel[voff[b]:voff[b+1]], relative
    to its vertex mean, which for a square or triangle is its centroid), the whole scene rotated by
    theta about the origin through q; returns q, vrel, voff, elen, vcur, tcur after place_vertices."""
    cents = [p.mean(axis=0) for p in polys]
    vrel = np.ascontiguousarray(np.concatenate([p - c for p, c in zip(polys, cents)]))
    voff = np.array([0] + list(np.cumsum([len(p) for p in polys])), np.int64)
    elen = np.empty(len(vrel))
    for b in range(len(polys)):
        o, e = voff[b], voff[b + 1]
        for k in range(o, e):
            k1 = k + 1 if k + 1 < e else o
            elen[k] = math.hypot(*(vrel[k1] - vrel[k]))
    c, s = math.cos(theta), math.sin(theta)
    q = np.zeros((3, len(polys)))
    for b, ce in enumerate(cents):
        q[:, b] = c * ce[0] - s * ce[1], s * ce[0] + c * ce[1], theta
    vcur, tcur = np.zeros_like(vrel), np.zeros_like(vrel)
    place_vertices(q, vrel, voff, elen, vcur, tcur, len(polys))
    return q, vrel, voff, elen, vcur, tcur


# B: unit square at the origin, its top edge is edge 2, from (0.5, 0.5) to (-0.5, 0.5), t = (-1, 0).
# A: unit square whose vertex 0 (global vertex 4) sits at (-0.3, 0.49): 0.01 inside B's top edge.
TOP = 2


def test_place_vertices_and_depth_of_a_vertex_inside_the_top_edge():
    q, _, _, _, vcur, tcur = scene([square(0.0, 0.0), square(0.2, 0.99)])
    assert np.abs(vcur[4] - [-0.3, 0.49]).max() <= GEO
    assert np.abs(tcur[TOP] - [-1.0, 0.0]).max() <= GEO
    # t of every edge of A: (1, 0), (0, 1), (-1, 0), (0, -1)
    assert np.abs(tcur[4:] - [[1, 0], [0, 1], [-1, 0], [0, -1]]).max() <= GEO
    assert abs(depth(vcur, tcur, TOP, *vcur[4]) - 0.01) <= GEO


def test_gap_from_the_foot_and_after_sliding_along_the_edge():
    _, _, _, _, vcur, tcur = scene([square(0.0, 0.0), square(0.2, 0.99)])
    # the foot of (-0.3, 0.49) on the edge from (0.5, 0.5) along (-1, 0): 0.8 from its start
    anchor = (vcur[4, 0] - vcur[TOP, 0]) * tcur[TOP, 0] + (vcur[4, 1] - vcur[TOP, 1]) * tcur[TOP, 1]
    assert abs(anchor - 0.8) <= GEO
    dn, ds = gap(vcur, TOP, anchor, tcur[TOP, 0], tcur[TOP, 1], *vcur[4])
    assert abs(dn - 0.01) <= GEO and abs(ds) <= GEO
    # A moved by 0.003 along t = (-1, 0): delta_s = +0.003 from the same anchor
    _, _, _, _, vcur2, tcur2 = scene([square(0.0, 0.0), square(0.2 - 0.003, 0.99)])
    dn, ds = gap(vcur2, TOP, anchor, tcur2[TOP, 0], tcur2[TOP, 1], *vcur2[4])
    assert abs(dn - 0.01) <= GEO and abs(ds - 0.003) <= GEO


@pytest.mark.parametrize("theta", [0.3, 1.0, 2.5, -0.7])
def test_gap_is_frame_invariant(theta):
    """Both blocks turned by theta about the origin (through q[2] and the rotated centroids): the
    anchor is a distance along B's edge, so the same anchor gives the same (delta_n, delta_s)."""
    polys = [square(0.0, 0.0), square(0.2 - 0.003, 0.99)]
    _, _, _, _, vcur, tcur = scene(polys, theta)
    dn, ds = gap(vcur, TOP, 0.8, tcur[TOP, 0], tcur[TOP, 1], *vcur[4])
    # measured |error| <= 1.3e-16 (rounding of the rotated O(1) coordinates)
    assert abs(dn - 0.01) <= GEO and abs(ds - 0.003) <= GEO
    assert abs(depth(vcur, tcur, TOP, *vcur[4]) - 0.01) <= GEO


def test_overlap_and_tributary_length_of_a_half_offset_face_contact():
    """A (unit square at [0, 1] x [0.49, 1.49]) on B ([-0.5, 0.5]^2), offset by half a side: A's
    bottom face overlaps B's top face over 0.5. Each end of the overlap is a vertex contact (A's
    vertex 0 on B's edge 2, B's vertex 2 on A's edge 0), each of tributary length 0.25."""
    _, _, voff, elen, vcur, tcur = scene([square(0.0, 0.0), square(0.5, 0.99)])
    # projection of A's bottom edge (vertices 4, 5) on B's top edge: u from 0.5 down to -0.5 -> [0, 0.5]
    assert abs(overlap(vcur, tcur, elen, TOP, *vcur[4], *vcur[5]) - 0.5) <= GEO
    la = tributary_length(vcur, tcur, elen, 4, 4, 4, TOP)   # vertex 4 of A on B's edge 2
    lb = tributary_length(vcur, tcur, elen, 0, 4, 2, 4)     # vertex 2 of B on A's edge 4 (bottom)
    assert abs(la - 0.25) <= GEO and abs(lb - 0.25) <= GEO
    assert abs(la + lb - 0.5) <= GEO  # the two ends share the overlap


def test_tributary_length_has_a_floor_of_a_tenth_of_the_shorter_edge():
    # overlap 0.1 (A at [0.4, 1.4]): half of it, 0.05, is below 0.1 x min(1, 1)
    _, _, _, elen, vcur, tcur = scene([square(0.0, 0.0), square(0.9, 0.99)])
    assert abs(overlap(vcur, tcur, elen, TOP, *vcur[4], *vcur[5]) - 0.1) <= GEO
    assert abs(tributary_length(vcur, tcur, elen, 4, 4, 4, TOP) - 0.1) <= GEO


@pytest.mark.parametrize("u,f,side", [
    (-0.02, 0.0, 0.0), (-0.01, 0.0, 0.0), (-0.005, 0.25, 1.0), (0.0, 0.5, 1.0), (0.0025, 0.625, 1.0),
    (0.01, 1.0, 0.0), (0.3, 1.0, 0.0), (0.99, 1.0, 0.0), (0.9975, 0.625, -1.0), (1.0, 0.5, -1.0),
    (1.005, 0.25, -1.0), (1.01, 0.0, 0.0), (1.5, 0.0, 0.0)])
def test_end_taper(u, f, side):
    """f = 1/2 + min(u, L - u) / (2 corner) clipped to [0, 1] (by hand, L = 1, corner = 0.01);
    side +1 on the rising ramp at the start, -1 on the falling ramp at the end, 0 where flat."""
    got, s = end_taper(u, 1.0, 0.01)
    # near the far end L - u loses the ulp of 1 (1.1e-16 to 2.2e-16), times 1/(2 corner) = 50:
    # measured |error| <= 5.3e-15 (u = 1.005); 5e-14 is within 10x
    assert abs(got - f) <= 5e-14 and s == side


def test_end_taper_slope_is_side_over_two_corners():
    corner, h = 0.01, 1e-6
    for u in (-0.007, 0.004, 0.996, 1.006):
        fp, fm = end_taper(u + h, 1.0, corner)[0], end_taper(u - h, 1.0, corner)[0]
        s = end_taper(u, 1.0, corner)[1]
        # f is linear there: the central difference is exact up to the rounding of u +- h (ulp 2.2e-16
        # at u ~ 1) times df/du = 50 over 2 h: <= 5.5e-9; measured <= 4.1e-9
        assert abs((fp - fm) / (2 * h) - s / (2 * corner)) <= 1e-8


# edge tracking on B = unit square at the origin (block 0, edges 0..3), corner 0.01, eps 1e-9
CORNER, EPS = 0.01, 1e-9
REACH2 = (math.sqrt(0.5) + EPS) ** 2  # B's bounding radius + eps


def _track(vcur, tcur, elen, voff, e, mx, my):
    """One vertex slot of A (block 1's first vertex) against B, as contact_forces tracks it: an edge
    in contact is kept or let go (keeps_edge); within B's reach a new one is searched (find_edge).
    Returns (edge code, whether a contact forms now)."""
    if e >= 0:
        return (e, False) if keeps_edge(vcur, tcur, elen, e, mx, my, EPS, CORNER) else (-1, False)
    if mx * mx + my * my >= REACH2:
        return e, False
    f = find_edge(vcur, tcur, elen, voff[1], voff[2] - voff[1], voff[1], 0, 4, e, mx, my, EPS, CORNER)
    return f, f >= 0


def test_new_contact_near_a_corner_takes_the_face_that_faces_a_face():
    """A is the right triangle v0, v0 + (1, 0), v0 + (1, 1) with v0 = (0.4982, 0.498): v0 sits 0.0018
    inside B's right edge and 0.002 inside its top edge, both within the corner tolerance. The
    shallowest edge is the right one, but A's bottom face (t = (1, 0)) runs antiparallel along B's
    top edge (t = (-1, 0)), while A's hypotenuse meets B's right edge at 45 degrees: the rule picks
    the top edge (score 1 x 0.0018 against cos 45 x 0.002 = 0.0014)."""
    v0 = np.array([0.5 - 0.0018, 0.5 - 0.002])
    _, _, voff, elen, vcur, tcur = scene([square(0.0, 0.0), np.array([v0, v0 + [1, 0], v0 + [1, 1]])])
    k = 4
    d = [depth(vcur, tcur, j, *vcur[k]) for j in range(4)]
    assert abs(d[1] - 0.0018) <= GEO and abs(d[2] - 0.002) <= GEO and min(d) == d[1]  # right is shallowest
    assert entry_edge(vcur, tcur, elen, 4, 3, k, 0, 4, CORNER) == TOP
    assert _track(vcur, tcur, elen, voff, -1, *vcur[k]) == (TOP, True)


def test_vertex_outside_returns_the_separating_edge():
    _, _, voff, elen, vcur, tcur = scene([square(0.0, 0.0), square(0.2, 2.0)])
    # (0.3, 0.6) is within B's bounding circle (0.45 < 0.5) and 0.1 outside its top edge (index 2)
    assert _track(vcur, tcur, elen, voff, -1, 0.3, 0.6) == (-2 - TOP, False)
    assert _track(vcur, tcur, elen, voff, -3, 0.3, 0.6) == (-2 - TOP, False)  # starting from edge 1
    # beyond the bounding circle (0.6^2 + 0.6^2 > 0.5) nothing is tested: the code comes back as it was
    assert _track(vcur, tcur, elen, voff, -1, 0.6, 0.6) == (-1, False)
    assert _track(vcur, tcur, elen, voff, -5, 0.6, 0.6) == (-5, False)


@pytest.mark.parametrize("x,kept", [(0.505, True), (0.5099, True), (0.5101, False), (0.515, False),
                                    (-0.505, True), (-0.5099, True), (-0.5101, False), (0.0, True)])
def test_tracked_edge_is_kept_within_the_corner_tolerance_past_its_ends(x, kept):
    """Vertex 0.001 below the line of B's top edge, at u = 0.5 - x along it (edge from x = 0.5 to
    -0.5): kept for -corner <= u <= L + corner, dropped beyond."""
    _, _, voff, elen, vcur, tcur = scene([square(0.0, 0.0), square(0.2, 2.0)])
    assert _track(vcur, tcur, elen, voff, TOP, x, 0.499) == ((TOP, False) if kept else (-1, False))


def test_tracked_edge_is_dropped_once_the_vertex_is_eps_outside():
    _, _, voff, elen, vcur, tcur = scene([square(0.0, 0.0), square(0.2, 2.0)])
    assert _track(vcur, tcur, elen, voff, TOP, 0.0, 0.5 + 0.5 * EPS) == (TOP, False)
    assert _track(vcur, tcur, elen, voff, TOP, 0.0, 0.5 + 2.0 * EPS) == (-1, False)


# Coulomb law, with dyadic numbers so that every product is exact
KN, KS, TAN = 2.0 ** 20, 2.0 ** 19, 0.5
DN = 2.0 ** -10  # K_n dn = 1024, cap tan_phi F_n = 512


def test_coulomb_sticking():
    ds = 2.0 ** -12  # K_s ds = 128 < 512
    fn, fs, ds_el, slip, fric, visc = coulomb_law(DN, ds, 0.0, KN, KS, 0.0, TAN, 0.0, 1e-3)
    assert (fn, fs, ds_el, slip, fric, visc) == (1024.0, 128.0, ds, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_coulomb_sliding(sign):
    ds = sign * 2.0 ** -8  # trial K_s ds = 2048 > cap 512
    fn, fs, ds_el, slip, fric, visc = coulomb_law(DN, ds, 0.0, KN, KS, 0.0, TAN, 0.0, 1e-3)
    assert fn == 1024.0 and fs == sign * 512.0
    assert ds_el == sign * 2.0 ** -10            # fs / K_s
    assert slip == sign * 3.0 * 2.0 ** -10       # ds - fs / K_s
    assert fric == 512.0 * 3.0 * 2.0 ** -10      # |fs| x |slip| = 1.5
    assert visc == 0.0


def test_no_tension_without_cohesion():
    fn, fs, ds_el, slip, fric, visc = coulomb_law(-DN, 2.0 ** -12, -3.0, KN, KS, 2.0 ** -6, TAN, 0.0, 1e-3)
    assert fn == 0.0 and fs == 0.0 and ds_el == 0.0 and slip == 2.0 ** -12 and fric == 0.0 and visc == 0.0
    assert stored_energy(-DN, 0.0, KN, KS) == (0.0, 0.0)


def test_dashpot_adds_to_the_normal_force_while_approaching():
    c, vn, dt = 2.0 ** -6, -2.0, 2.0 ** -10  # approaching: vn < 0
    fn, fs, _, _, _, visc = coulomb_law(DN, 0.0, vn, KN, KS, c, TAN, 0.0, dt)
    assert fn == 1024.0 + c * KN * 2.0            # K_n dn - c K_n vn
    assert visc == (fn - 1024.0) * vn * dt        # = -c K_n vn^2 dt
    assert visc == -c * KN * vn * vn * dt and fs == 0.0


def test_dashpot_cannot_pull():
    c, vn, dt = 2.0 ** -6, 2.0 ** -4, 2.0 ** -10  # separating fast: K_n dn - c K_n vn = 1024 - 1024 = 0
    fn, *_, visc = coulomb_law(DN, 0.0, vn, KN, KS, c, TAN, 0.0, dt)
    assert fn == 0.0 and visc == -1024.0 * vn * dt
    fn, *_, visc = coulomb_law(DN, 0.0, 4 * vn, KN, KS, c, TAN, 0.0, dt)  # would be -3072: clipped
    assert fn == 0.0 and visc == -1024.0 * 4 * vn * dt                       # (fn - K_n dn) vn dt


def test_cohesion_raises_the_cap():
    coh = 256.0
    ds = 2.0 ** -8                      # trial 2048 > 512 + 256
    fn, fs, ds_el, slip, fric, _ = coulomb_law(DN, ds, 0.0, KN, KS, 0.0, TAN, coh, 1e-3)
    assert fs == 768.0 and ds_el == 768.0 / KS and slip == ds - 768.0 / KS and fric == 768.0 * slip
    ds = 2.0 ** -10 * 1.25              # trial 640: sticks with cohesion, would slide without
    assert coulomb_law(DN, ds, 0.0, KN, KS, 0.0, TAN, coh, 1e-3)[1] == 640.0
    assert coulomb_law(DN, ds, 0.0, KN, KS, 0.0, TAN, 0.0, 1e-3)[1] == 512.0
    # open (dn < 0) but cohesive: no normal force, the shear spring holds up to the cohesion
    fn, fs, *_ = coulomb_law(-DN, 2.0 ** -12, 0.0, KN, KS, 0.0, TAN, coh, 1e-3)
    assert fn == 0.0 and fs == 128.0


@pytest.mark.parametrize("e", [0.2, 0.5, 0.9])
def test_damping_ratio_inverts_restitution(e):
    # brentq's xtol = 1e-14 on xi times |de/dxi| ~ 1-2 bounds it at ~2e-14; measured <= 1.7e-15
    assert abs(restitution_of(damping_ratio(e)) - e) <= 2e-14


@pytest.mark.parametrize("xi", [0.05, 0.2, 0.45, 0.7, 0.95])
def test_restitution_against_a_numerical_no_tension_impact(xi):
    """x'' + 2 xi x' + x = 0 (unit omega_0), x(0) = 0, x'(0) = 1 (overlap x grows), integrated until
    the contact force x + 2 xi x' falls to zero: e = -x'(t*). Independent of the closed form."""
    from scipy.integrate import solve_ivp

    def force(t, y):
        return y[0] + 2.0 * xi * y[1]
    force.terminal, force.direction = True, -1
    sol = solve_ivp(lambda t, y: [y[1], -2.0 * xi * y[1] - y[0]], (0.0, 20.0), [0.0, 1.0], method="DOP853",
                    rtol=1e-12, atol=1e-14, events=force)
    e = -sol.y_events[0][0][1]
    # rtol 1e-12: measured relative differences <= 1.0e-12 (at xi = 0.05, the longest contact)
    assert e == pytest.approx(restitution_of(xi), rel=1e-11)
    assert restitution_of(0.0) == 1.0


def _kawai(E, nu, h, plane_strain):
    """Kawai's constants per unit area, as written in physics/springs.py's docstring."""
    if plane_strain:
        kn = (1 - nu) * E / ((1 + nu) * (1 - 2 * nu) * h)
    else:
        kn = E / ((1 - nu ** 2) * h)
    return kn, E / ((1 + nu) * h)


@pytest.mark.parametrize("plane_strain", [True, False])
def test_pair_springs_blocks_stiffness_is_kawais(plane_strain):
    """Blocks 0 (E 10 GPa, nu 0.2, h 0.5) and 1 (E 30 GPa, nu 0.3, h 0.25), material 0 and 1 with
    "blocks" stiffness and penalty 2: E = (10 x 0.5 + 30 x 0.25) / 0.75 = 16.667 GPa, nu = 0.2333,
    h = 0.75; block 2 is fixed (infinite mass)."""
    pa, pb = np.array([0, 0], np.int64), np.array([1, 2], np.int64)
    mat = np.array([0, 1, 1], np.int64)
    E, nu, hs = np.array([10e9, 30e9, 30e9]), np.array([0.2, 0.3, 0.3]), np.array([0.5, 0.25, 0.25])
    mcon = np.array([3.0, 6.0, np.inf])
    joint = np.zeros((2, 2), dtype=bool)
    zero, pen = np.zeros((2, 2)), np.full((2, 2), 2.0)
    kn, ks, meff = pair_springs(pa, pb, mat, E, nu, hs, mcon, joint, zero, zero, pen, plane_strain)
    Em = (10e9 * 0.5 + 30e9 * 0.25) / 0.75
    num = (0.2 * 0.5 + 0.3 * 0.25) / 0.75
    kn0, ks0 = _kawai(Em, num, 0.75, plane_strain)
    # the same formula; measured difference 0, 1e-15 leaves ~4 ulps for another order of operations
    assert kn[0] == pytest.approx(2 * kn0, rel=1e-15) and ks[0] == pytest.approx(2 * ks0, rel=1e-15)
    assert meff[0] == pytest.approx(2.0, rel=1e-15) and meff[1] == 3.0  # 1/(1/3 + 1/6); 1/(1/3 + 0)
    if plane_strain:  # by hand: (1 - nu) E / ((1 + nu)(1 - 2 nu) h) = 0.7667 E / (0.6222 x 0.75)
        assert kn[0] == pytest.approx(2 * (1 - 0.7 / 3) * Em / ((1 + 0.7 / 3) * (1 - 1.4 / 3) * 0.75), rel=1e-15)


def test_pair_springs_joint_stiffness():
    pa, pb = np.array([0], np.int64), np.array([1], np.int64)
    joint = np.ones((1, 1), dtype=bool)
    kn, ks, _ = pair_springs(pa, pb, np.zeros(2, np.int64), np.ones(2), np.zeros(2), np.ones(2), np.ones(2),
                             joint, np.full((1, 1), 3e8), np.full((1, 1), 1e8), np.full((1, 1), 0.5), True)
    assert kn[0] == 1.5e8 and ks[0] == 5e7


# -- the full per-pair kernel on two loose blocks -----------------------------------------------------

def _box(x0, y0, w, h):
    return (f"[[block]]\nvertices = [[{x0!r}, {y0!r}], [{x0 + w!r}, {y0!r}], [{x0 + w!r}, {y0 + h!r}], "
            f"[{x0!r}, {y0 + h!r}]]\n")


TWO = _box(0.0, 0.0, 1.0, 1.0) + _box(0.5, 1.0, 1.0, 1.0) + """
[materials.rock]
E = 1.0e9
nu = 0.25
rho = 2000.0
[model]
formulation = "plane_strain"
thickness = 0.5
[time]
steps = 1
"""
DEPTH = 0.01


def _pair(contact, theta=0.0, step=0):
    """Block 0 = [0, 1]^2, block 1 = [0.5, 1.5] x [1, 2] pushed DEPTH down into it (the model is
    built touching; the overlap is set through q), the scene optionally turned by theta about the
    origin. Returns the model, the stage and its context after one call at `step`."""
    model = build_model(parse_case(TWO + contact, "two.toml"))
    dom = Domain(model, 0, 1, pairs=(np.array([0], np.int64), np.array([1], np.int64)))
    dom.q[1, 1] -= DEPTH
    c, s = math.cos(theta), math.sin(theta)
    x, y = dom.q[0].copy(), dom.q[1].copy()
    dom.q[0], dom.q[1], dom.q[2] = c * x - s * y, s * x + c * y, theta
    stage = ContactStage(model, dom)
    ctx = types.SimpleNamespace(dt=1e-5, dt_prev=1e-5, step=step, vertex_step=0.0, bound_due=True, ledger=np.zeros(3), work=np.zeros(5), penetration=0.0,
                                deepest=0.0, unresisted=0.0, max_unresisted=0.0)
    stage(ctx)
    return model, dom, stage, ctx


# k_n by hand: the joint's 1e8 Pa/m, or Kawai plane strain with E = 1e9, nu = 0.25, h = 0.5 + 0.5:
# (0.75 x 1e9) / (1.25 x 0.5 x 1) = 1.2e9 Pa/m
KINDS = [("[contact]\nkn = 1.0e8\nks = 5.0e7\n", 1.0e8), ("", 1.2e9)]


@pytest.mark.parametrize("contact,kn", KINDS)
def test_contact_forces_of_a_half_offset_face_contact(contact, kn):
    """A's vertex (0.5, 0.99) on B's top edge and B's vertex (1, 1) on A's bottom edge, each at
    depth 0.01 and tributary length 0.25 (full taper: both feet are 0.5 from the edge ends):
    F_y on A = k_n t L_overlap delta_n = k_n x 0.5 x 0.5 x 0.01, half at each vertex, no shear."""
    model, dom, stage, ctx = _pair(contact)
    F = kn * 0.5 * 0.5 * DEPTH
    cb, ca = stage.contrib[0], stage.contrib[1]   # rows: on pair's a (block 0, B), on b (block 1, A)
    # k_n x 1 x depth rounding: the depth 0.01 comes from 0.99 - 1.0 (measured 9e-16 relative)
    assert ca[1] == pytest.approx(F, rel=1e-14) and cb[1] == pytest.approx(-F, rel=1e-14)
    assert ca[0] == 0.0 and cb[0] == 0.0  # no shear: both anchors are the feet
    # momentum: the two blocks' forces cancel exactly (the kernel adds and subtracts the same fx, fy)
    assert ca[0] + cb[0] == 0.0 and ca[1] + cb[1] == 0.0
    # moments by hand: on A (centroid (1, 1.49)) F/2 at x = 0.5 and x = 1: -F/4; on B (centroid
    # (0.5, 0.5)) -F/2 at x = 0.5 and x = 1: -F/4
    assert ca[2] == pytest.approx(-F / 4, rel=1e-14) and cb[2] == pytest.approx(-F / 4, rel=1e-14)
    assert stage.count == 2
    # energy: two springs of K_n = k_n t 0.25, each 0.5 K_n dn^2
    assert ctx.ledger[1] == pytest.approx(2 * 0.5 * kn * 0.5 * 0.25 * DEPTH ** 2, rel=2e-14)  # measured 1.8e-15
    # at step 0 an overlap is the initial state (the checks count it in E^0): nothing is booked
    assert not ctx.work.any()
    # formed overlapping later, at rest: nothing put it there, so its energy is booked as the
    # contacts' work (the jump, so that the balance holds); nothing else (no slip, restitution 1)
    *_, later = _pair(contact, step=1)
    assert later.work[3] == pytest.approx(later.ledger[1], rel=1e-14) and not later.work[[0, 1, 2, 4]].any()
    # dn / (2 R), R = sqrt(1/2): measured 8.9e-16 relative, the depth's own rounding
    assert ctx.deepest == pytest.approx(DEPTH / (2 * math.sqrt(0.5)), rel=1e-14)


@pytest.mark.parametrize("theta", [0.0, 0.4, 2.0])
@pytest.mark.parametrize("contact,kn", KINDS)
def test_contact_moments_balance_about_any_point_and_forces_turn_with_the_frame(contact, kn, theta):
    model, dom, stage, ctx = _pair(contact, theta)
    F = kn * 0.5 * 0.5 * DEPTH
    c = stage.contrib
    for px, py in ((0.0, 0.0), (3.0, -7.0), (-0.4, 12.0)):
        m = sum(c[i, 2] + (dom.q[0, i] - px) * c[i, 1] - (dom.q[1, i] - py) * c[i, 0] for i in range(2))
        # a cancellation of terms up to ~12 F (arms up to 12 m): measured |m| <= 2.5e-15 F
        assert abs(m) <= 2e-14 * F
    # A's force is F along the turned normal (0, 1): (-sin theta, cos theta) F. The turned vertices
    # carry ~1e-16 m of rounding against a depth of 0.01 m: measured <= 6.0e-15 F
    assert np.abs(c[1, :2] - F * np.array([-math.sin(theta), math.cos(theta)])).max() <= 3e-14 * F
    assert np.abs(c[0, :2] + c[1, :2]).max() == 0.0


# -- no missed overlap (issue 12): the entry edge, and the check of the contacts against the polygons

def test_a_crown_corner_deep_across_the_joint_is_pushed_out_through_the_joint():
    """The crown hinge of an arch: B = [-1, 0] x [0, 1], A a unit square turned 0.05 rad about its
    top-left corner, which sits 0.015 across B's joint face (x = 0) and 0.001 under B's top
    edge. The shallowest edge for that vertex is the top one, but the blocks overlap along its
    normal by nearly the whole block: the contact must take the joint face, depth 0.015."""
    alpha = 0.05
    c, s = math.cos(alpha), math.sin(alpha)
    corner = np.array([-0.015, 0.999])
    # A CCW from its top-left corner: down the joint, along the bottom, up, back along the top
    local = np.array([[0.0, 0.0], [0.0, -1.0], [1.0, -1.0], [1.0, 0.0]])
    A = corner + local @ np.array([[c, s], [-s, c]])
    A = np.roll(A, -1, axis=0)  # CCW order starting at the bottom-left: [bl, br, tr, tl]
    B = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [-1.0, 1.0]])
    _, _, voff, elen, vcur, tcur = scene([B, A])
    k = 4 + 3  # A's top-left corner
    assert np.abs(vcur[k] - corner).max() <= GEO
    d = [depth(vcur, tcur, j, *vcur[k]) for j in range(4)]
    assert abs(d[1] - 0.015) <= 1e-12 and abs(d[2] - 0.001) <= 1e-12  # joint face 1, top edge 2
    assert entry_edge(vcur, tcur, elen, 4, 4, k, 0, 4, CORNER) == 1
    assert polygon_overlap(vcur, tcur, 0, 4, 4, 4) == pytest.approx(0.015, abs=1e-12)


def _mirror_hinge(alpha=0.004, g=0.001):
    """A = the quad (-1, 0), (0, 0), (0, 1), (-1, 0.9) turned by -alpha about (0, 0) and moved g/2
    left, B its mirror image in x = 0: the tops of a symmetric joint closing. Their top corners
    (84 degrees, as in a jittered mesh) are 0.007 past each other, each 6.7e-4 above the other's top
    edge, which slopes down away from the axis."""
    c, s = math.cos(alpha), math.sin(alpha)
    A = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [-1.0, 0.9]]) @ np.array([[c, -s], [s, c]]) - [g / 2, 0.0]
    return A, (A * [-1.0, 1.0])[[1, 0, 3, 2]]  # mirrored, still CCW: [bl, br, tr, tl]


def _centroid(P):
    """Area centroid of a CCW polygon (shoelace)."""
    x, y = P[:, 0], P[:, 1]
    cr = x * np.roll(y, -1) - np.roll(x, -1) * y
    return np.array([((x + np.roll(x, -1)) * cr).sum(), ((y + np.roll(y, -1)) * cr).sum()]) / (3.0 * cr.sum())


def test_mirror_image_corners_passing_beside_each_other_push_across_the_joint():
    """Neither top corner is inside the other block, yet the polygons overlap (the edges cross by
    the corners): a vertex-inside test sees no contact. Each corner takes the face it has crossed
    (A's top-right B's left face, B's top-left A's right face), at the depth the polygons overlap."""
    A, B = _mirror_hinge()
    _, _, voff, elen, vcur, tcur = scene([A, B])
    kA, kB = 2, 4 + 3  # A's top-right, B's top-left
    for k, oY in ((kA, 4), (kB, 0)):
        assert min(depth(vcur, tcur, j, *vcur[k]) for j in range(oY, oY + 4)) < -EPS  # outside
    sat = polygon_overlap(vcur, tcur, 0, 4, 4, 4)
    assert sat > 0.0069
    assert find_edge(vcur, tcur, elen, 0, 4, kA, 4, 4, -1, *vcur[kA], EPS, CORNER) == 4 + 3  # B's left face
    assert find_edge(vcur, tcur, elen, 4, 4, kB, 0, 4, -1, *vcur[kB], EPS, CORNER) == 1  # A's right face
    assert depth(vcur, tcur, 4 + 3, *vcur[kA]) == pytest.approx(sat, rel=1e-9)
    assert keeps_edge(vcur, tcur, elen, 4 + 3, *vcur[kA], EPS, CORNER)


def test_mirror_image_corners_are_carried_by_the_contact_stage():
    """The same hinge through the contact stage, detected afresh: no overlap is left unresisted,
    the force on A is along -x (its y part round-off: the pair is symmetric) and turns A back."""
    alpha = 0.004
    A, B = _mirror_hinge(alpha)
    A0, B0 = _mirror_hinge(0.0)  # built apart, then turned through q
    text = "".join(f"[[block]]\nvertices = {P.tolist()!r}\n" for P in (A0, B0)) + TWO[TWO.index("[materials"):]
    model = build_model(parse_case(text, "hinge.toml"))
    dom = Domain(model, 0, 1, pairs=(np.array([0], np.int64), np.array([1], np.int64)))
    dom.q[:2, 0], dom.q[2, 0] = _centroid(A), -alpha
    dom.q[:2, 1], dom.q[2, 1] = _centroid(B), alpha
    stage = ContactStage(model, dom)
    ctx = types.SimpleNamespace(dt=1e-5, dt_prev=1e-5, step=0, vertex_step=0.0, bound_due=True, ledger=np.zeros(3),
                                work=np.zeros(5), penetration=0.0, deepest=0.0, unresisted=0.0, max_unresisted=0.0)
    stage(ctx)
    assert stage.count == 2
    assert ctx.unresisted <= 1e-12
    f = stage.contrib[0]
    assert f[0] < 0.0 and abs(f[1]) <= 1e-12 * abs(f[0]) and f[2] > 0.0


def _corner_code(A, B, k):
    """find_edge for A's vertex k against B (both 4- or 5-gons, A first), with no history."""
    _, _, voff, elen, vcur, tcur = scene([A, B])
    nA, nB = len(A), len(B)
    return find_edge(vcur, tcur, elen, 0, nA, k, nA, nB, -1, *vcur[k], EPS, CORNER), vcur, tcur


def test_a_corner_beside_another_forms_no_contact_where_the_blocks_only_touch_or_another_carries_them():
    """Four near misses of the corner-on-corner rule, each within CORNER of B's corner and just
    outside one of B's edges, where a contact across the neighbouring face would be spurious:
    0. a block 1e-5 above B, overhanging B's top-left corner by 0.004: apart, though its corner is
       inside B's left face (no edge of A at the corner enters B);
    1. a block rocking on its base, its right side flush with B's: the lifted corner is inside B's
       right face by 1e-5 but the blocks meet only at the far end of the base (no edge of A at the
       corner enters B near it);
    2. a corner just outside B's right face, 7e-4 below B's top: it is below the top edge's line,
       not across it (the blocks overlap along the top's normal by the whole height);
    3. a corner 1e-5 above B's top, 0.004 right of B's top-left corner, A's base sloping into B:
       B's corner is inside A, and its own contact carries the overlap."""
    B = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    m = np.array([0.004, 1.0 + 1e-5])
    over = np.array([m - [1.0, 0.0], m, m + [0.0, 1.0], m + [-1.0, 1.0]])
    code, vcur, tcur = _corner_code(over, B, 1)
    assert code < 0 and polygon_overlap(vcur, tcur, 0, 4, 4, 4) < 0.0
    th = 0.005
    c, s = math.cos(th), math.sin(th)
    rock = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) @ np.array([[c, s], [-s, c]]) + [0.0, 1.0 - 1e-6]
    code, vcur, tcur = _corner_code(rock, B, 1)
    assert code < 0 and depth(vcur, tcur, 4 + 1, *vcur[1]) > 0.0  # inside B's right face, no contact
    Bl = B - [1.0, 0.0]  # right face x = 0, top-right corner (0, 1)
    m = np.array([1e-5, 1.0 - 7e-4])
    wedge = np.array([m, m + [-0.005, -0.005], m + [-0.005, -1.0], m + [1.0, -1.0], m + [1.0, 0.0]])
    code, vcur, tcur = _corner_code(wedge, Bl, 0)
    assert code < 0 and polygon_overlap(vcur, tcur, 0, 5, 5, 4) > 0.004
    beta = math.atan(0.05)
    cb, sb = math.cos(beta), math.sin(beta)
    m = np.array([0.004, 1.0 + 1e-5])
    slab = np.array([m - [cb, sb], m, m + [-sb, cb], m - [cb, sb] + [-sb, cb]])
    code, vcur, tcur = _corner_code(slab, B, 1)
    assert code < 0
    assert min(depth(vcur, tcur, j, *vcur[4 + 3]) for j in range(4)) > 0.0  # B's corner is inside A


def test_a_vertex_takes_an_edge_its_foot_lies_on():
    """A brick course's bottom face split at a head joint into collinear edges (x from -1 to 0,
    then 0 to 1): a vertex at x = -0.3 under it takes the edge above it, not the one its
    neighbouring face overlaps more (there keeps_edge would drop it at once, and no force would
    ever act)."""
    B = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [-1.0, 1.0]])
    A = np.array([[-0.3, 0.03], [-0.5, -0.2], [0.6, -0.2], [0.6, 0.03 - 0.9 * 0.001]])
    e1, e2 = A[1] - A[0], A[2] - A[0]
    A = A[::-1] if e1[0] * e2[1] - e1[1] * e2[0] < 0 else A
    _, _, voff, elen, vcur, tcur = scene([B, A])
    k = 5 + int(np.flatnonzero((np.abs(A - [-0.3, 0.03]) < 1e-12).all(axis=1))[0])
    e = entry_edge(vcur, tcur, elen, 5, 4, k, 0, 5, CORNER)
    assert e == 0  # from (-1, 0) to (0, 0): the foot (-0.3, 0) is on it


def _rotating_pair(angles, fresh):
    """Two unit squares corner on corner: B = [0, 1]^2, A's bottom-left corner pressed 0.004 into
    B's top-right corner along the diagonal, A turned by each angle about that corner. With
    fresh, every angle starts without history; otherwise one stage follows the rotation."""
    case = parse_case(_box(0.0, 0.0, 1.0, 1.0) + _box(1.0, 1.0, 1.0, 1.0) + TWO[TWO.index("[materials"):], "r.toml")
    model = build_model(case)
    out = []
    stage = None
    for th in angles:
        dom = Domain(model, 0, 1, pairs=(np.array([0], np.int64), np.array([1], np.int64))) if stage is None or fresh \
            else stage.dom
        pivot = np.array([1.0, 1.0]) - 0.004 / math.sqrt(2.0)
        rel = np.array([0.5, 0.5])
        c, s = math.cos(th), math.sin(th)
        dom.q[:2, 1] = pivot + [c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]]
        dom.q[2, 1] = th
        if stage is None or fresh:
            stage = ContactStage(model, dom)
        ctx = types.SimpleNamespace(dt=1e-5, dt_prev=1e-5, step=0, vertex_step=0.0, bound_due=True, ledger=np.zeros(3), work=np.zeros(5), penetration=0.0, deepest=0.0,
                                    unresisted=0.0, max_unresisted=0.0)
        stage(ctx)
        out.append((th, stage.contrib[1].copy(), dom.q[:2, 1] - dom.q[:2, 0], ctx.unresisted,
                    polygon_overlap(stage.vcur, stage.tcur, 0, 4, 4, 4)))
    return out


@pytest.mark.parametrize("fresh", [True, False])
def test_two_squares_turning_corner_on_corner_keep_a_contact_that_pushes_them_apart(fresh):
    """Over +-60 degrees of A's turn about the touching corners, the polygons overlap (0.004 along
    the diagonal at 0, less as A turns) and at every angle some contact carries that overlap
    (no unresisted overlap beyond round-off) and pushes A away from B."""
    for th, f, arm, unresisted, sat in _rotating_pair(np.linspace(-1.05, 1.05, 43), fresh):
        assert sat > 0.0
        assert unresisted <= 1e-12, (th, unresisted, sat)
        assert f[0] * arm[0] + f[1] * arm[1] > 0.0, th


def test_polygon_overlap_of_squares_by_hand():
    """Unit squares offset by (1 - d, 0.3): they overlap by d along x; 0.2 apart: -0.2; turned 45
    degrees about their centres' line, a square's corner 0.05 into a face: 0.05."""
    for dd in (0.001, 0.01, 0.1):
        _, _, _, _, vcur, tcur = scene([square(0.0, 0.0), square(1.0 - dd, 0.3)])
        assert polygon_overlap(vcur, tcur, 0, 4, 4, 4) == pytest.approx(dd, abs=1e-14)
    _, _, _, _, vcur, tcur = scene([square(0.0, 0.0), square(1.2, 0.3)])
    assert polygon_overlap(vcur, tcur, 0, 4, 4, 4) == pytest.approx(-0.2, abs=1e-14)
    h = math.sqrt(0.5)
    diamond = np.array([[0.5 - 0.05, 0.0], [0.5 - 0.05 + h, -h], [0.5 - 0.05 + 2 * h, 0.0], [0.5 - 0.05 + h, h]])
    _, _, _, _, vcur, tcur = scene([square(0.0, 0.0), diamond])
    assert polygon_overlap(vcur, tcur, 0, 4, 4, 4) == pytest.approx(0.05, abs=1e-14)


def test_an_overlap_no_contact_carries_is_reported_by_pair():
    _, _, voff, _, vcur, tcur = scene([square(0.0, 0.0), square(0.99, 0.3), square(5.0, 0.0)])
    radius = np.full(3, math.sqrt(0.5))
    pa, pb = np.array([0, 0], np.int64), np.array([1, 2], np.int64)
    worst, pair = unresisted_overlap(vcur, tcur, voff, radius, pa, pb, np.zeros(2))
    assert pair == 0 and worst == pytest.approx(0.01 / (2 * math.sqrt(0.5)), rel=1e-12)
    worst, pair = unresisted_overlap(vcur, tcur, voff, radius, pa, pb, np.array([0.01, 0.0]))
    assert worst <= 1e-14 * 0.01  # the contact carries it


def _convex(points):
    from scipy.spatial import ConvexHull
    h = ConvexHull(points)
    return points[h.vertices]  # CCW in 2D


def _width(P):
    """The convex polygon's smallest width (over its edge normals)."""
    t = np.roll(P, -1, axis=0) - P
    n = np.stack([t[:, 1], -t[:, 0]], axis=1) / np.hypot(*t.T)[:, None]
    proj = P @ n.T
    return float((proj.max(axis=0) - proj.min(axis=0)).min())


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.0, 2 * math.pi), st.floats(1e-4, 0.02))
def test_random_convex_pairs_in_shallow_overlap_find_contacts_that_carry_it(seed, direction, dd):
    """Random convex polygons (hulls of 3 to 9 random points, no slivers), B brought from touching A
    along a random direction dd of the smaller width further in (and less than a fifth of the
    shortest edge), detected afresh: some vertex is inside, takes an edge it stays on, and the
    deepest delta_n carries the polygons' overlap. (Deeper, edges can cross past each other, and
    the polygons overlap more than any vertex is deep, up to crossing without a vertex inside
    either: a vertex-to-edge method must see contacts while they are shallow, which the time step
    ensures and the overlap check watches.)"""
    rng = np.random.default_rng(seed)
    A = _convex(rng.uniform(-1, 1, (rng.integers(3, 10), 2)))
    B = _convex(rng.uniform(-1, 1, (rng.integers(3, 10), 2)))
    if min(_width(A), _width(B)) < 0.1:
        return
    u = np.array([math.cos(direction), math.sin(direction)])
    # slide B along u until the two just touch (bisection on the SAT overlap), then dd further in
    def sat(shift):
        _, _, _, _, vc, tc = scene([A, B + shift * u])
        return polygon_overlap(vc, tc, 0, len(A), len(A), len(B))
    lo, hi = 0.0, 6.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sat(mid) > 0 else (lo, mid)
    size = min(_width(A), _width(B))
    shift = hi - dd * size
    shortest = min(np.hypot(*(np.roll(P, -1, axis=0) - P).T).min() for P in (A, B))
    if dd * size > 0.2 * shortest:  # deeper than a fifth of an edge: edges may cross past each other
        return
    model_vertices = [A, B + shift * u]
    _, _, voff, elen, vcur, tcur = scene(model_vertices)
    ov = polygon_overlap(vcur, tcur, 0, len(A), len(A), len(B))
    if ov <= 1e-9 * size:  # the slide along u met a sliver: not a shallow overlap
        return
    # every vertex inside the other polygon takes a contact edge; the deepest delta_n among them
    # must carry the polygons' overlap
    deepest, inside = 0.0, False
    for (oX, nX, oY, nY) in ((0, len(A), len(A), len(B)), (len(A), len(B), 0, len(A))):
        for k in range(oX, oX + nX):
            if min(depth(vcur, tcur, j, *vcur[k]) for j in range(oY, oY + nY)) > 0:
                inside = True
                e = entry_edge(vcur, tcur, elen, oX, nX, k, oY, nY, 0.01 * size)
                assert e >= 0
                assert keeps_edge(vcur, tcur, elen, e, *vcur[k], 1e-12, 0.01 * size)
                deepest = max(deepest, depth(vcur, tcur, e, *vcur[k]))
    if not inside:
        # two corners whose edges cross with neither vertex inside (1 case in 2000 here): where
        # they cross as they meet, corner beside corner, corner_entry takes them (the mirror-image
        # test below); reached deeper at once, the overlap check reports them
        return
    assert deepest >= ov * (1 - 1e-9) - 1e-12, (deepest, ov)


def test_random_mirror_image_pairs_in_shallow_overlap_find_contacts_that_carry_it():
    """Random convex polygons (as above), turned at random, touching the axis x = 0 from the left,
    against their mirror image, the two pushed dd of the smaller width into each other: the
    configuration of a symmetric joint closing, where corners meet corner on corner on the axis.
    Detected afresh (find_edge for every vertex), the contacts carry the overlap: measured,
    exactly in 961 of the 972 pairs (seeds 0 to 999, 28 with slivers skipped), and never less
    than 0.940 of it (the rest: the entry edge's choice within the corner tolerance of the
    shallowest), with 600 contacts formed beside a corner (corner_entry). Without that rule, 311
    pairs kept overlap no contact resisted, most with no contact at all."""
    exact = carried = beside = 0
    worst = 1.0
    for seed in range(1000):
        rng = np.random.default_rng(seed)
        P = _convex(rng.uniform(-1, 1, (rng.integers(3, 10), 2)))
        if _width(P) < 0.1:
            continue
        th = rng.uniform(0, 2 * math.pi)
        c, s = math.cos(th), math.sin(th)
        P = P @ np.array([[c, s], [-s, c]])
        P = P - [P[:, 0].max(), 0.0]
        size = _width(P)
        dd = rng.uniform(1e-4, 0.005) * size
        A = P + [dd / 2, 0.0]
        B = (A * [-1.0, 1.0])[::-1]  # mirrored, still CCW
        if dd > 0.2 * min(np.hypot(*(np.roll(Q, -1, axis=0) - Q).T).min() for Q in (A, B)):
            continue
        _, _, voff, elen, vcur, tcur = scene([A, B])
        nA = len(A)
        ov = polygon_overlap(vcur, tcur, 0, nA, nA, nA)
        if ov <= 1e-9 * size:
            continue
        deepest = 0.0
        for oX, oY in ((0, nA), (nA, 0)):
            for k in range(oX, oX + nA):
                e = find_edge(vcur, tcur, elen, oX, nA, k, oY, nA, -1, *vcur[k], 1e-12, 0.01 * size)
                if e >= 0:
                    assert keeps_edge(vcur, tcur, elen, e, *vcur[k], 1e-12, 0.01 * size)
                    beside += min(depth(vcur, tcur, j, *vcur[k]) for j in range(oY, oY + nA)) <= 0.0
                    deepest = max(deepest, depth(vcur, tcur, e, *vcur[k]))
        carried += 1
        exact += deepest >= ov * (1 - 1e-9)
        worst = min(worst, deepest / ov)
    print(f"{exact} of {carried} exactly, worst {worst:.3f}, {beside} contacts beside a corner")
    assert carried > 900 and beside > 0.4 * carried
    assert exact >= 0.98 * carried
    assert worst >= 0.9
