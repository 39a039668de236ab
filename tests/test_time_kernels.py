"""Time integration, damping and partition kernels against closed forms and conservation laws."""

import math

import numpy as np
import pytest

from parrbsm.parallel.partition import recursive_bisection, region_of
from parrbsm.physics.damping import damping_forces
from parrbsm.physics.integrate import integrate_constrained, integrate_free, prescribed_velocities

# dyadic step, forces and masses: every velocity and position below is an exact binary fraction,
# so symplectic Euler's closed forms hold exactly, not just to rounding
DT = 2.0 ** -10


def test_constant_force_from_rest_is_exact():
    """v_N = N dt F / m, x_N = dt^2 F / m N (N + 1) / 2 (x_{n+1} = x_n + dt v_{n+1}); the returned
    kinetic energy at step n is 1/2 m v^{n-1/2} v^{n+1/2} = 1/2 m (dt a)^2 n (n + 1), summed over DOFs."""
    mass = np.array([[2.0, 4.0], [2.0, 4.0], [0.5, 8.0]])
    f = np.array([[6.0, -4.0], [-2.0, 12.0], [1.0, 2.0]])
    a = f / mass                     # 3, -1, -1, 3, 2, 0.25: all exact
    q, v = np.zeros((3, 2)), np.zeros((3, 2))
    N = 1000
    for n in range(N):
        ek, ekp = integrate_free(q, v, f, mass, DT, DT)
        assert ek == (0.5 * mass * (DT * a) ** 2).sum() * n * (n + 1)
        assert ekp == (0.5 * mass * (DT * a) ** 2).sum() * n * n
    assert np.array_equal(v, N * DT * a)
    assert np.array_equal(q, DT * DT * a * N * (N + 1) / 2)


def _oscillator(m, k, dt, steps, x0, v0):
    q, v, f, mass = np.zeros((3, 1)), np.zeros((3, 1)), np.zeros((3, 1)), np.full((3, 1), m)
    q[0, 0], v[0, 0] = x0, v0
    H = np.empty(steps)
    x = np.empty(steps + 1)
    x[0] = x0
    for n in range(steps):
        xn = q[0, 0]
        f[0, 0] = -k * xn
        ek, _ = integrate_free(q, v, f, mass, dt, dt)
        H[n] = ek + 0.5 * k * xn * xn    # 1/2 m v^{n-1/2} v^{n+1/2} + 1/2 k x_n^2
        x[n + 1] = q[0, 0]
    return H, x


def test_harmonic_oscillator_conserves_the_modified_energy_and_has_the_leapfrog_period():
    m, k = 2.0, 8.0
    w = math.sqrt(k / m)
    dt = 0.1 / w
    H, x = _oscillator(m, k, dt, 10_000, 1.0, 0.3)
    # leapfrog conserves H exactly on a linear system; 10^4 steps of rounding: measured 1.6e-14
    assert np.abs(H / H[0] - 1.0).max() <= 1e-13
    # period from the first and last zero crossings (linear interpolation between steps)
    i = np.flatnonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)
    tc = (i + x[i] / (x[i] - x[i + 1])) * dt
    T = 2.0 * (tc[-1] - tc[0]) / (len(tc) - 1)
    wd = (2.0 / dt) * math.asin(w * dt / 2.0)
    # interpolating a sine linearly misplaces a zero by <= (w dt)^3 / (36 sqrt 3) = 1.6e-5 rad; two
    # ends over ~995 rad bound the relative error at 3.2e-8 (measured 2.2e-8). The dispersion itself,
    # wd / w - 1 = 4.2e-4, is 4000x the tolerance.
    assert 2.0 * math.pi / T / wd - 1.0 == pytest.approx(0.0, abs=1e-7)
    assert abs(2.0 * math.pi / T / w - 1.0) > 4e-4


def test_constrained_dofs_keep_their_velocity_and_report_the_reaction():
    """Block 0 free; block 1 with x prescribed (0.25 m/s), y free, rotation fixed (0)."""
    mass = np.array([[2.0, 4.0], [2.0, 4.0], [0.5, 8.0]])
    free = np.array([[True, False], [True, True], [True, False]])
    vpres = np.array([[0.0, 0.25], [0.0, 0.0], [0.0, 0.0]])
    q, v = np.zeros((3, 2)), np.array([[1.0, 0.5], [0.0, -1.0], [0.0, 2.0]])
    f = np.array([[6.0, -4.0], [-2.0, 12.0], [1.0, 2.0]])
    rprev = np.zeros((3, 2))
    v_old = v.copy()
    ek, ekp, dw = integrate_constrained(q, v, f, mass, free, vpres, rprev, DT, DT, DT, True)
    # free DOFs: v + dt F / m; constrained: the prescribed value
    expect = v_old + DT * f / mass
    expect[0, 1], expect[2, 1] = 0.25, 0.0
    assert np.array_equal(v, expect) and np.array_equal(q, DT * expect)
    # reactions R = M (v_new - v_old) / dt - F: x: 4 (0.25 - 0.5) / dt + 4 = -1020, rz: 8 (0 - 2) / dt - 2
    assert rprev[0, 1] == 4.0 * (0.25 - 0.5) / DT + 4.0 == -1020.0
    assert rprev[2, 1] == 8.0 * (0.0 - 2.0) / DT - 2.0 == -16386.0
    assert rprev[:, 0].tolist() == [0.0, 0.0, 0.0] and rprev[1, 1] == 0.0
    assert dw == 0.0  # first step: no trapezoid yet
    assert ek == (0.5 * mass * v_old * expect).sum() and ekp == (0.5 * mass * v_old ** 2).sum()
    # second step: the velocity is already the prescribed one, R = -F; work 1/2 (R_prev + R) dt v^{n-1/2}
    ek, ekp, dw = integrate_constrained(q, v, f, mass, free, vpres, rprev, DT, DT, DT, False)
    assert rprev[0, 1] == 4.0 and rprev[2, 1] == -2.0
    assert dw == 0.5 * (-1020.0 + 4.0) * DT * 0.25 + 0.5 * (-16386.0 - 2.0) * DT * 0.0
    assert v[0, 1] == 0.25 and v[2, 1] == 0.0


def test_prescribed_velocities():
    base = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    group = np.array([1, -1, 0], np.int64)
    vpres = np.full((3, 3), np.nan)
    prescribed_velocities(vpres, base, group, np.array([0.5, -2.0]))
    assert vpres[:, 0].tolist() == [-2.0, -8.0, -14.0]  # group 1: f = -2
    assert vpres[:, 1].tolist() == [0.0, 0.0, 0.0]      # group -1: fixed
    assert vpres[:, 2].tolist() == [1.5, 3.0, 4.5]      # group 0: f = 0.5


def test_mass_proportional_damping_decays_by_the_central_difference_factor_and_books_its_work():
    alpha, dt = 50.0, 1e-3
    r = (1.0 - 0.5 * alpha * dt) / (1.0 + 0.5 * alpha * dt)
    mass = np.array([[2.0], [2.0], [0.3]])
    q, v = np.zeros((3, 1)), np.array([[1.5], [-0.7], [4.0]])
    fprev = np.zeros((3, 1))
    K, W = [], 0.0
    for n in range(20):
        f = np.zeros((3, 1))
        vo = v.copy()
        dw = damping_forces(f, v, mass, np.zeros((0, 4, 4)), np.ones((3, 1), bool), alpha, 0.0, dt, dt, fprev, n == 0)
        # F_d = -alpha M (v^{n-1/2} + v^{n+1/2}) / 2 solved for F_d
        assert np.abs(f / (-alpha * mass * vo * (1.0 + r) / 2.0) - 1.0).max() <= 4e-15  # measured 4.4e-16
        W += dw
        ek, _ = integrate_free(q, v, f, mass, dt, dt)
        K.append(ek)
        # one step multiplies v by (1 - alpha dt / 2) / (1 + alpha dt / 2): measured <= 1.1e-16 relative
        assert np.abs(v / vo / r - 1.0).max() <= 1e-15
    # trapezoid bookkeeping: sum over steps 1..n of 1/2 (F_{n-1} + F_n) dt v^{n-1/2} is exactly
    # K_n - K_0 with K_n = 1/2 v^{n-1/2} M v^{n+1/2}; measured 2.2e-16 relative to the loss
    assert W < 0.0
    assert W == pytest.approx(K[-1] - K[0], rel=2e-15)


def test_cundall_local_damping_opposes_the_velocity_with_a_fraction_of_the_force():
    f = np.array([[3.0, -2.0], [5.0, -8.0], [1.0, 4.0]])
    v = np.array([[1.0, 1.0], [-4.0, -1.0], [0.0, 2.0]])
    fprev = np.zeros((3, 2))
    F0 = f.copy()
    damping_forces(f, v, np.ones((3, 2)), np.zeros((0, 4, 4)), np.ones((3, 2), bool), 0.0, 0.25, 1e-3, 1e-3, fprev, True)
    # F_d = -alpha_L |F| sign(v): by hand per DOF
    expect = np.array([[-0.75, -0.5], [1.25, 2.0], [0.0, -1.0]])
    assert np.array_equal(fprev, expect) and np.array_equal(f, F0 + expect)


# -- recursive coordinate bisection ----------------------------------------------------------------

def _bound(parts):
    """Largest |weight of a part - W / parts| / w_max the recursion allows: the cut gives the left
    side its share less under one point, so a child's deviation is at most its share of its
    parent's deviation plus one point."""
    def dev(count, e):
        if count == 1:
            return e
        left = count // 2
        return max(dev(left, e * left / count + 1.0), dev(count - left, e * (count - left) / count + 1.0))
    return dev(parts, 0.0)


def _points(seed, n):
    rng = np.random.default_rng(seed)
    return rng.random((n, 2)) * [rng.uniform(0.5, 3.0), 1.0], rng.uniform(0.5, 3.0, n)


@pytest.mark.parametrize("parts", [2, 3, 4, 5, 8])
def test_bisection_balances_the_weight(parts):
    assert _bound(2) == 1.0 and _bound(3) == 1.5 and _bound(4) == 1.5  # by hand
    for seed in range(20):
        c, w = _points(seed, 150)
        own = recursive_bisection(c, w, parts)
        W = np.bincount(own, weights=w, minlength=parts)
        dev = np.abs(W - w.sum() / parts).max() / w.max()
        # two parts: within one point of W / 2; more: the recursion's bound, which is nearly
        # reached (worst over these 20 sets: 0.92 of 1 point for 2 parts, 1.23 of 1.5 for 3, 1.11
        # of 1.5 for 4, 1.30 of 1.83 for 5, 1.21 of 1.75 for 8)
        assert dev < _bound(parts)


def test_bisection_is_equivariant_under_relabelling_without_ties():
    c, w = _points(7, 120)
    own = recursive_bisection(c, w, 5)
    p = np.random.default_rng(3).permutation(len(c))  # new id i is old block p[i]
    own_p = recursive_bisection(c[p], w[p], 5)
    assert np.array_equal(own_p, own[p])


def test_bisection_breaks_ties_by_id():
    """3 x 3 grid of unit weights, 2 parts: x and y extents tie, the cut is across x; sorted by
    (x, id) the first 4 go left: the column x = 0 and, of the tied column x = 1, its lowest id."""
    g = np.array([[i, j] for i in range(3) for j in range(3)], float)  # id 3 k + j at (k, j)
    assert recursive_bisection(g, np.ones(9), 2).tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1]
    rev = g[::-1].copy()  # id 8 - (3 k + j) at (k, j): the lowest id of column x = 1 is now at (1, 2)
    own = recursive_bisection(rev, np.ones(9), 2)
    assert own[3] == 0 and tuple(rev[3]) == (1.0, 2.0)
    assert own.tolist() == [1, 1, 1, 0, 1, 1, 0, 0, 0]  # left: ids 6, 7, 8 (x = 0) and 3
    # all points at one place: only the ids decide
    assert recursive_bisection(np.zeros((4, 2)), np.ones(4), 2).tolist() == [0, 0, 1, 1]


@pytest.mark.parametrize("parts", [2, 3, 4, 6])
def test_bisection_regions_hold_exactly_their_points(parts):
    for seed in range(10):
        c, w = _points(seed, 80)
        own, regions = recursive_bisection(c, w, parts, boxes=True)
        assert np.array_equal(own, recursive_bisection(c, w, parts))
        assert np.array_equal(region_of(c, regions), own)
        # the half-open boxes tile the plane: any point lies in exactly one
        x, y = (np.random.default_rng(seed).random((2, 500)) * 8.0 - 3.0)
        inside = ((x[:, None] >= regions[:, 0]) & (x[:, None] < regions[:, 2])
                  & (y[:, None] >= regions[:, 1]) & (y[:, None] < regions[:, 3]))
        assert (inside.sum(axis=1) == 1).all()


@pytest.mark.parametrize("aspect, cut_across_y", [(1.0, True), (1.08, True), (1.5, False)])
def test_bisection_regions_keep_blocks_home_where_either_axis_will_do(aspect, cut_across_y):
    """home: the rank each point is on. A scene built by region starts on id shares, strips of
    its rows (the lower half on rank 0 here). Within `square` (1.1) of a square, either cut makes
    the same interface, and the one across y keeps every point home, where the longer x would
    move half of them; a scene 1.5 times wider is cut across x all the same (a shorter interface
    beats a migration at the set-up). The regions still tile the plane and hold half the points."""
    from mpi4py import MPI

    from parrbsm.parallel.partition import bisection_regions
    rng = np.random.default_rng(11)
    c = rng.random((4000, 2))
    c = (c - c.min(axis=0)) / np.ptp(c, axis=0) * [aspect * 1.0001, 1.0]  # x is the longer extent, just
    home = (c[:, 1] >= np.median(c[:, 1])).astype(np.int64)
    w = np.ones(len(c), np.int64)
    plain = bisection_regions(MPI.COMM_SELF, c, w, 2)
    assert np.isfinite(plain[0, 2]) and np.isinf(plain[0, 3])  # without home: across the longer x
    regions = bisection_regions(MPI.COMM_SELF, c, w, 2, home=home)
    own = region_of(c, regions)
    assert (own >= 0).all() and abs(int((own == 0).sum()) - 2000) <= 40  # halves, to a histogram bin
    if cut_across_y:
        assert np.isinf(regions[0, 2]) and np.isfinite(regions[0, 3])
        assert (own != home).sum() <= 40
    else:
        assert np.array_equal(regions, plain)


def test_bisection_regions_of_one_part_are_the_whole_plane():
    """No cut for one part (a cut there left a lower bound, and the points below it in no region)."""
    from mpi4py import MPI

    from parrbsm.parallel.partition import bisection_regions
    c = np.random.default_rng(2).random((100, 2))
    regions = bisection_regions(MPI.COMM_SELF, c, np.ones(100, np.int64), 1)
    assert np.isinf(regions).all() and (region_of(c, regions) == 0).all()


@pytest.mark.parametrize("parts", [3, 4])
def test_bisection_regions_with_home_stay_balanced_below_the_first_cut(parts):
    """Deeper groups of a bisection with home: a square of points homed in strips of y (rank r
    the r-th strip) is cut across y first, where that moves none; the groups below it are
    longer than square and cut across x, each region holding its share of the points."""
    from mpi4py import MPI

    from parrbsm.parallel.partition import bisection_regions
    rng = np.random.default_rng(parts)
    c = rng.random((6000, 2))
    c = (c - c.min(axis=0)) / np.ptp(c, axis=0)
    home = np.minimum((np.argsort(np.argsort(c[:, 1])) * parts) // len(c), parts - 1)
    regions = bisection_regions(MPI.COMM_SELF, c, np.ones(len(c), np.int64), parts, home=home)
    own = region_of(c, regions)
    assert (own >= 0).all()
    counts = np.bincount(own, minlength=parts)
    assert np.abs(counts - len(c) / parts).max() <= 0.02 * len(c)  # each its share, to the histogram's bins
    half = parts // 2  # the first cut: across y, the lower ranks' regions below it
    assert np.isfinite(regions[:half, 3]).all() and np.isfinite(regions[half:, 1]).all()
    assert ((own < half) == (home < half)).mean() > 0.98


def test_near_box_keeps_the_points_within_their_reach_of_a_region():
    """The neighbourhood's selection against the distance from a point to a box computed apart
    (the nearest point of the box, clipped coordinate by coordinate), for boxes with infinite
    sides as the outer regions have; a point exactly at its reach is kept."""
    from parrbsm.parallel.partition import near_box
    rng = np.random.default_rng(3)
    p = rng.uniform(-2.0, 2.0, (2000, 2))
    reach = rng.uniform(0.0, 0.5, 2000)
    for box in ([-0.5, -0.5, 0.5, 0.5], [0.0, -np.inf, np.inf, np.inf], [-np.inf, -np.inf, 0.3, 1.0]):
        box = np.array(box)
        nearest = np.clip(p, box[:2], box[2:])
        dist = np.hypot(*(p - nearest).T)
        assert np.array_equal(near_box(p, reach, box), np.flatnonzero(dist <= reach))
    edge = np.array([[1.5, 0.0]])  # 1.0 from the box's right side
    assert near_box(edge, np.array([1.0]), np.array([-0.5, -0.5, 0.5, 0.5])).tolist() == [0]
    assert near_box(edge, np.array([np.nextafter(1.0, 0.0)]), np.array([-0.5, -0.5, 0.5, 0.5])).size == 0
