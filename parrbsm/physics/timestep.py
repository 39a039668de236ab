"""Critical time step from a guaranteed bound on the highest frequency.

Bonds: Gershgorin on M^{-1/2} K M^{-1/2} (free DOFs only, rotations included):
    omega_b^2 <= max_i sum_j |K_ij| / sqrt(M_i M_j)
with K the bond stiffness in the reference configuration; the diagonal 3x3 block of each block
is summed exactly before taking absolute values. Contacts: at every rebuild, a block Gershgorin
bound omega_c^2 over the vertex contacts the candidate pairs can form before the next rebuild
(candidate_pair_terms). The two add, omega_max^2 <= omega_b^2 + omega_c^2 (Weyl). Then
    dt_crit = 2 / (omega_max sqrt(1 + alpha_L)) * (sqrt(1 + xi^2) - xi),   xi = (alpha + lambda_C) / (2 omega_max)
for mass-proportional damping alpha, the contact dashpots' lambda_C (a bound on the highest
eigenvalue of M^-1/2 C M^-1/2, from the same rows) and
Cundall local damping alpha_L (which raises the restoring
force to (1 + alpha_L) |F| while a block moves away from equilibrium, i.e. stiffens the system by
1 + alpha_L for half of each cycle), and dt = safety * dt_crit.
"""

import math

import numpy as np
from numba import njit

from ..geometry.edges import block_edges
from .contact.geometry import longest_edge, within
from .contact.law import max_stiffness
from .element import linear_rows
from .springs import kawai_constants
from .stage import slot_ranges


@njit(cache=True)
def _bond_matrix(k, normal, arm_a, arm_b, weight, kn, ks, K):
    """6x6 stiffness of bond k in DOFs (u_a, v_a, th_a, u_b, v_b, th_b): sum_g w B^T D B."""
    for i in range(6):
        for j in range(6):
            K[i, j] = 0.0
    nx, ny = normal[k, 0], normal[k, 1]
    tx, ty = -ny, nx
    B = np.empty(6)
    for g in range(2):
        rax, ray = arm_a[k, g, 0], arm_a[k, g, 1]
        rbx, rby = arm_b[k, g, 0], arm_b[k, g, 1]
        for comp in range(2):
            ex, ey = (nx, ny) if comp == 0 else (tx, ty)
            kk = kn[k] if comp == 0 else ks[k]
            # delta . e as a function of the six DOFs (perp(r) = (-r_y, r_x))
            B[0], B[1], B[2] = -ex, -ey, -(rax * ey - ray * ex)
            B[3], B[4], B[5] = ex, ey, rbx * ey - rby * ex
            for i in range(6):
                for j in range(6):
                    K[i, j] += weight[k] * kk * B[i] * B[j]


@njit(cache=True)
def gershgorin_rows(nblocks, a, b, normal, arm_a, arm_b, weight, kn, ks, mass, free):
    """Upper bound of omega^2 per block (max over its free DOFs); 0 where a block has none."""
    diag = np.zeros((nblocks, 3, 3))
    off = np.zeros((nblocks, 3))
    K = np.empty((6, 6))
    for k in range(a.size):
        _bond_matrix(k, normal, arm_a, arm_b, weight, kn, ks, K)
        ia, ib = a[k], b[k]
        for i in range(3):
            for j in range(3):
                diag[ia, i, j] += K[i, j]
                diag[ib, i, j] += K[3 + i, 3 + j]
        for i in range(3):
            for j in range(3):
                if free[j, ib]:
                    off[ia, i] += abs(K[i, 3 + j]) / math.sqrt(mass[i, ia] * mass[j, ib])
                if free[j, ia]:
                    off[ib, i] += abs(K[3 + i, j]) / math.sqrt(mass[i, ib] * mass[j, ia])
    out = np.zeros(nblocks)
    for n in range(nblocks):
        best = 0.0
        for i in range(3):
            if not free[i, n]:
                continue
            s = off[n, i]
            for j in range(3):
                if free[j, n]:
                    s += abs(diag[n, i, j]) / math.sqrt(mass[i, n] * mass[j, n])
            best = max(best, s)
        out[n] = best
    return out


@njit(cache=True)
def candidate_pair_terms(q, vcur, tcur, voff, elen, radius, pa, pb, kpair, knormal, meff, xi, inv_m, inv_I, margin,
                         thickness):
    """Per candidate pair p, the terms of a block Gershgorin bound on omega^2 from the vertex
    contacts it can form before the next rebuild (block Gershgorin on M^{-1/2} K M^{-1/2}):
        lambda_max <= max_i ( lambda_max(A_ii) + sum_j ||A_ij||_2 ).
    A vertex contact c at point x with springs K_n, K_s (normal n, tangent t) adds
    K_n b_n b_n^T + K_s b_t b_t^T, b_e = (e / sqrt(m_i), (r_i x e) / sqrt(I_i), -e / sqrt(m_j), ...),
    whose part on block i is bounded by
        tau_ic = max(K_n, K_s) (1/m_i + |r_i|^2 / I_i)          (kpair: max(k_n, k_s), law.max_stiffness)
    (|n| = |t| = 1, (r x n)^2 + (r x t)^2 = |r|^2), so lambda_max(A_ii) <= sum_c tau_ic and, for a
    pair p, ||A_ij|| <= sqrt(T_ip T_jp) with T_ip the sum of tau_ic over the pair's contacts.
    Counted: one contact per vertex of either block within `margin` of the other polygon (a
    vertex has one contact per pair, and no vertex moves margin/2 between rebuilds, so the
    others cannot touch), each as long as it can be, L_c <= half the shorter of the vertex's
    longer edge and the other block's longest edge (tributary_length), K = k t L_c. The arm is
    exact on the vertex's block, |r| <= R on the edge's. inv_m, inv_I are 0 for constrained
    blocks (their DOFs are not part of the system). Not counted: the end taper's coupling of a
    contact whose foot is within `corner` of an edge's end, d^2W / d delta_n du = K delta_n /
    (2 corner), below K while the overlap is under twice the corner (2% of the block size; the
    run's penetration check stops far deeper ones).

    The dashpots, the same way on M^{-1/2} C M^{-1/2}: a pair's dashpots share
    c_p = 2 xi sqrt(m_eff K_pair) in proportion to their normal springs (contact/law.py), so
    C_p = c_p sum_c w_c b_nc b_nc^T with weights w_c summing to 1: its part on block i is at most
    c_p max_c (1/m_i + |r_ic|^2 / I_i) = c_p g_i, the coupling at most c_p sqrt(g_i g_j), with
    K_pair at most the sum of the counted contacts' k_n t L_c (knormal: k_n per pair).
    Returns terms (npairs, 4): the pair's stiffness row terms on a and on b, T_a + sqrt(T_a T_b)
    and T_b + sqrt(T_a T_b), and its damping row terms the same way (gershgorin_sum adds them
    up per block)."""
    terms = np.zeros((pa.size, 4))
    for p in range(pa.size):
        a, b = pa[p], pb[p]
        kmax = kpair[p] * thickness
        ta = 0.0
        tb = 0.0
        ga = 0.0  # largest (1/m + |r|^2 / I) of the pair's contacts, on a and on b
        gb = 0.0
        ktot = 0.0  # the pair's normal springs, all counted contacts at their longest
        for side in range(2):
            A, B = (a, b) if side == 0 else (b, a)
            oA, eA, oB, eB = voff[A], voff[A + 1], voff[B], voff[B + 1]
            longest = longest_edge(elen, oB, eB)
            reach2 = (radius[B] + margin) ** 2
            for k in range(oA, eA):
                mx, my = vcur[k, 0], vcur[k, 1]
                if (mx - q[0, B]) ** 2 + (my - q[1, B]) ** 2 > reach2:  # beyond B's circle and the margin
                    continue
                if not within(vcur, tcur, elen, oB, eB - oB, mx, my, margin):
                    continue
                kp = k - 1 if k > oA else eA - 1
                Lc = 0.5 * min(max(elen[k], elen[kp]), longest)
                K = kmax * Lc
                ktot += knormal[p] * thickness * Lc
                rA2 = (mx - q[0, A]) ** 2 + (my - q[1, A]) ** 2
                gA = inv_m[A] + rA2 * inv_I[A]
                gB = inv_m[B] + radius[B] ** 2 * inv_I[B]
                if side == 0:
                    ta += K * gA
                    tb += K * gB
                    ga, gb = max(ga, gA), max(gb, gB)
                else:
                    ta += K * gB
                    tb += K * gA
                    ga, gb = max(ga, gB), max(gb, gA)
        o = math.sqrt(ta * tb)
        terms[p, 0] = ta + o
        terms[p, 1] = tb + o
        if xi[p] > 0.0 and ktot > 0.0 and math.isfinite(meff[p]):  # two constrained blocks: no free DOF
            c = 2.0 * xi[p] * math.sqrt(meff[p] * ktot)
            o = c * math.sqrt(ga * gb)
            terms[p, 2] = c * ga + o
            terms[p, 3] = c * gb + o
    return terms


@njit(cache=True)
def gershgorin_sum(nblocks, pa, pb, terms):
    """Rows (stiffness, damping) per block: the sums of its pairs' terms, in pair order."""
    rows = np.zeros((2, nblocks))
    for p in range(pa.size):
        rows[0, pa[p]] += terms[p, 0]
        rows[0, pb[p]] += terms[p, 1]
        rows[1, pa[p]] += terms[p, 2]
        rows[1, pb[p]] += terms[p, 3]
    return rows


def polygons_of(model, ids):
    """The vertices of blocks ids in the model's layout: offsets (len(ids) + 1,), vertices
    relative to the centroid and edge lengths (both (n_vertices, ...), block after block)."""
    counts = np.diff(model.offsets)[ids]
    voff = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    take = np.repeat(model.offsets[ids], counts) + slot_ranges(counts)
    return voff, np.ascontiguousarray(model.relative_vertices[take]).reshape(-1, 2), model.edge_length[take].copy()


def contact_bounds(model, q, lo, hi, ids=None, rows=None, polygons=None):
    """Bounds (omega_c^2, lambda_C) on the highest eigenvalues of M^-1/2 K M^-1/2 and
    M^-1/2 C M^-1/2 of the contacts candidate pairs (lo, hi) (global ids) can form before the next
    rebuild, at positions q (candidate_pair_terms; (0, 0) without pairs): of all blocks, or of
    the blocks `ids` (sorted) of a rank's neighbourhood, whose own blocks `rows` (indices into ids)
    it bounds; each rank holds every pair of its own blocks, in key order, so each own row is the
    sum the global list would give, and the maximum over the ranks is the global bound, bitwise.
    polygons: polygons_of(model, ids), where the caller has them."""
    from .contact.geometry import place_vertices
    from .contact.parameters import pair_springs
    if model.contacts is None or len(lo) == 0 or (rows is not None and len(rows) == 0):
        return 0.0, 0.0
    tab = model.contacts
    q = np.ascontiguousarray(q, dtype=float)
    ids = np.arange(model.nblocks) if ids is None else ids
    voff, vrel, elen = polygons_of(model, ids) if polygons is None else polygons
    vcur, tcur = np.empty_like(vrel), np.empty_like(vrel)
    place_vertices(q, vrel, voff, elen, vcur, tcur, len(ids))
    mcon = np.where((~model.free[:, ids]).any(axis=0), np.inf, model.mass[0, ids])
    lo, hi = np.searchsorted(ids, lo), np.searchsorted(ids, hi)
    mat = model.material[ids]
    kn, ks, meff = pair_springs(lo, hi, mat, model.E[ids], model.nu[ids], 0.5 * np.sqrt(model.area[ids]),
                                mcon, tab.joint, tab.kn, tab.ks, tab.penalty,
                                model.case["model"]["formulation"] == "plane_strain")
    inv_m, inv_I = contact_inverse_masses(model, ids)
    reach = candidate_reach(model)
    terms = candidate_pair_terms(q, vcur, tcur, voff, elen, model.radius[ids], lo, hi, max_stiffness(kn, ks), kn, meff,
                                 tab.xi[mat[lo], mat[hi]], inv_m, inv_I, reach, model.case["model"]["thickness"])
    k_rows, c_rows = gershgorin_sum(len(ids), lo, hi, terms)
    if rows is not None:
        k_rows, c_rows = k_rows[rows], c_rows[rows]
    return float(k_rows.max()), float(c_rows.max())


def contact_inverse_masses(model, ids):
    """Per block of ids, 1/m and 1/I as the contact bounds use them: 0 where the block has no free
    translation (rotation); the larger of a partly fixed block's; a linear element's strains
    move its vertices too (element.contact_inv_inertia)."""
    free, mass = model.free[:, ids], model.mass[:, ids]
    inv_m = np.where(free[0] | free[1], 1.0 / np.minimum(mass[0], mass[1]), 0.0)
    inv_I = np.where(free[2], 1.0 / mass[2], 0.0)
    if model.element is not None:
        inv_I = model.element.contact_inv_inertia[ids]
    return np.ascontiguousarray(inv_m), np.ascontiguousarray(inv_I)


def contact_mass_scales(model, ids):
    """Per block of ids, M^-1/2 per DOF as the acting contacts' bound uses it, (3, len(ids)): 0 on
    a fixed DOF; a linear element's rotation scale from element.contact_inv_inertia (its strains
    move its vertices too)."""
    free, mass = model.free[:, ids], model.mass[:, ids]
    sq = np.where(free, 1.0 / np.sqrt(mass), 0.0)
    if model.element is not None:
        sq[2] = np.sqrt(model.element.contact_inv_inertia[ids])
    return np.ascontiguousarray(sq)


def candidate_reach(model):
    """How near another polygon a vertex is counted as a candidate contact: the margin, and at
    least `corner` (a contact keeps its edge while its foot is within `corner` of it and forms
    within eps, contact/stage.py)."""
    return max(model.contact_margin, 0.01 * model.size) + 1e-9 * model.size


def contact_springs(model, scene=None):
    """Per block: the stiffest vertex contact spring K = k t L_c it can meet (k the contact law's
    max_stiffness of the stiffest pair parameters it can meet, L_c half its longest edge), its
    vertex count, mass, inertia, bounding radius and whether it is free. scene: scene_extremes,
    where the model is a region's."""
    nb = model.nblocks
    counts = np.diff(model.offsets)
    owner, _, nxt = block_edges(model.vertices, model.offsets)
    R = model.radius
    Lc = np.zeros(nb)  # a contact on block i lies along one of i's edges: L_c <= half its longest
    np.maximum.at(Lc, owner, 0.5 * np.hypot(*(model.vertices[nxt] - model.vertices).T))
    m, I = model.mass[0], model.mass[2]
    free = model.free.any(axis=0)
    t = model.case["model"]["thickness"]
    k = stiffest_contacts(model, scene)
    return k * t * Lc, counts, m, I, R, free


def scene_extremes(model):
    """What the a priori contact bounds read of the whole scene, from this model's blocks: the
    materials present, the largest E and nu, the smallest h = sqrt(A)/2, the lowest vertex along
    gravity (a region's combine them over the ranks: the union, maxima and minima)."""
    h = 0.5 * np.sqrt(model.area)
    out = {"materials": np.unique(model.material), "E": float(model.E.max()) if model.nblocks else -np.inf,
           "nu": float(model.nu.max()) if model.nblocks else -np.inf,
           "h": float(h.min()) if model.nblocks else np.inf, "lowest": -np.inf}
    if model.gravity is not None and np.any(model.gravity) and model.nblocks:
        g = np.asarray(model.gravity, float) * model.gravity_peak
        out["lowest"] = float((model.vertices @ (g / np.linalg.norm(g))).max())
    return out


def stiffest_contacts(model, scene=None):
    """Per block, the largest max_stiffness (Pa/m) of the contact law over the parameters of the
    pairs it can form: a joint's k_n, k_s, or Kawai's from the blocks (the smallest h in the
    scene gives the stiffest). scene: scene_extremes of the whole scene (default: this model's)."""
    tab = model.contacts
    scene = scene or scene_extremes(model)
    h = 0.5 * np.sqrt(model.area)
    mat = model.material
    present = scene["materials"]
    k = np.zeros(model.nblocks)
    for mi in np.unique(mat):
        sel = mat == mi
        kmax = 0.0
        for mj in present:
            if tab.joint[mi, mj]:
                kk = tab.penalty[mi, mj] * max_stiffness(tab.kn[mi, mj], tab.ks[mi, mj])
                kmax = max(kmax, kk)
        k[sel] = kmax
        blocks = ~np.array([tab.joint[mi, mj] for mj in present]).all()
        if blocks:  # stiffness from the blocks: the smallest h in the scene gives the stiffest
            pen = tab.penalty[mi].max()
            kn, ks = kawai_constants(scene["E"], scene["nu"], h[sel] + scene["h"],
                                     model.case["model"]["formulation"], pen)
            k[sel] = np.maximum(k[sel], max_stiffness(kn, ks))
    return k


def impact_penetration(model, scene=None):
    """A priori overlap of the worst impact, as (fraction of the block's size 2R, block, speed,
    overlap): a block's translational kinetic energy (initial motion and fall under gravity, see
    block_speeds) into its stiffest contact on a whole edge, K = 2 K_vertex, against a fixed face:
        delta = v sqrt(m / K).
    Spin is left to the run's own check: a spinning corner that strikes sheds most of its spin
    into a bounce (a square at 10^4 rad/s overlaps 0.08 of its size, where putting all of its
    rotational energy into the contact would predict 1.5)."""
    if model.contacts is None or model.nblocks == 0:
        return 0.0, -1, 0.0, 0.0
    K, _, m, _, R, free = contact_springs(model, scene)
    v, _ = block_speeds(model, split=True, scene=scene)
    delta = v * np.sqrt(m / (2.0 * K))
    frac = np.where(free, delta / (2.0 * R), 0.0)
    i = int(np.argmax(frac))
    return float(frac[i]), i, float(v[i]), float(delta[i])


def omega_max_bound(model, blocks=None):
    """Bound on the highest angular frequency of the bonds over the given blocks (all by
    default); the contacts' part comes from contact_bounds at each rebuild, and the two add as
    omega^2 (Weyl: lambda_max(K_b + K_c) <= lambda_max(K_b) + lambda_max(K_c))."""
    bd = model.bonds
    if model.element is not None:  # linear elements: the bonds and the elements' own D (element.py)
        rows = linear_rows(model)
        if blocks is not None:
            rows = rows[blocks]
        return math.sqrt(rows.max()) if rows.size else 0.0
    if not bd.count:
        return 0.0
    rows = gershgorin_rows(model.nblocks, bd.a, bd.b, bd.normal, bd.arm_a, bd.arm_b, bd.weight, bd.kn,
                           bd.ks, np.ascontiguousarray(model.mass), np.ascontiguousarray(model.free))
    if blocks is not None:
        rows = rows[blocks]
    return math.sqrt(rows.max()) if rows.size else 0.0


def speed_bound(model, scene=None):
    """A priori bound on the speed of any vertex during the run (contact scenes):
        v_i <= sqrt(|v0_i|^2 + 2 |g| dH_i) + |omega0_i| R_i,    v_max = 2 max_i v_i
    with dH_i the height block i can fall (its centroid above the scene's lowest vertex along g)
    and prescribed (moving support) speeds at their peak; the factor 2 covers a light block struck
    by a heavy one (it leaves with up to twice the striker's speed). Loads other than gravity and
    chains of collisions that pass momentum on can exceed it: the run still checks every step."""
    v = block_speeds(model, scene=scene)
    free = model.free.any(axis=0)
    top = float(v[free].max()) if free.any() else 0.0
    radius = model.radius
    moving = model.prescribed_group >= 0
    if moving.any():
        pv = model.prescribed_velocity
        peak = np.array([model.functions[k].peak for k in model.prescribed_group[moving]])
        top = max(top, float(((np.hypot(pv[0, moving], pv[1, moving]) + np.abs(pv[2, moving]) * radius[moving])
                             * peak).max()))
    return 2.0 * top


def block_speeds(model, split=False, scene=None):
    """Per block: sqrt(|v0|^2 + 2 |g| dH) + |omega0| R, the fastest a vertex of it can move from
    its own initial motion and fall (dH: its centroid's height above the scene's lowest vertex);
    split=True: the translational speed and |omega0| apart. scene: scene_extremes of the whole
    scene (default: this model's)."""
    radius = model.radius
    v0 = model.velocity0 if model.velocity0 is not None else np.zeros((3, model.nblocks))
    fall = np.zeros(model.nblocks)
    if model.gravity is not None and np.any(model.gravity):
        g = np.asarray(model.gravity, float) * model.gravity_peak
        down = g / np.linalg.norm(g)
        # x . down grows downwards: the lowest vertex has the largest
        lowest = (model.vertices @ down).max() if scene is None else scene["lowest"]
        fall = 2.0 * np.linalg.norm(g) * np.maximum(lowest - model.centroid @ down, 0.0)
    v = np.sqrt(v0[0] ** 2 + v0[1] ** 2 + fall)
    return (v, np.abs(v0[2])) if split else v + np.abs(v0[2]) * radius


def critical_dt(omega_max, alpha=0.0, alpha_local=0.0, damping=0.0):
    """damping: the bound on lambda_max(M^-1/2 C M^-1/2) of the contact dashpots (1/s), which add
    to the mass-proportional alpha (C = alpha M): leapfrog with the lagged dashpot is stable while
    dt^2/4 K + dt/2 C <= M (run/tangent.py), i.e. xi = (alpha + damping) / (2 omega_max)."""
    if omega_max <= 0.0:
        return 2.0 / (alpha + damping) if alpha + damping > 0.0 else math.inf
    xi = (alpha + damping) / (2.0 * omega_max)
    return 2.0 / (omega_max * math.sqrt(1.0 + alpha_local)) * (math.sqrt(1.0 + xi * xi) - xi)
