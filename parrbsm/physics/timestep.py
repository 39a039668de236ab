"""Critical time step from a guaranteed bound on the highest frequency.

Gershgorin on M^{-1/2} K M^{-1/2} (free DOFs only, rotations included):
    omega_max^2 <= max_i sum_j |K_ij| / sqrt(M_i M_j)
with K the bond stiffness in the reference configuration; the diagonal 3x3 block of each block
is summed exactly before taking absolute values. Then
    dt_crit = 2 / (omega_max sqrt(1 + alpha_L)) * (sqrt(1 + xi^2) - xi),   xi = alpha / (2 omega_max)
for mass-proportional damping alpha (or the contact dashpots' damping ratio, if larger) and
Cundall local damping alpha_L (which raises the restoring
force to (1 + alpha_L) |F| while a block moves away from equilibrium, i.e. stiffens the system by
1 + alpha_L for half of each cycle), and dt = safety * dt_crit.
"""

import math

import numpy as np
from numba import njit

from ..geometry.edges import block_edges
from .contact.law import max_stiffness
from .springs import kawai_constants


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


def contact_rows(model):
    """A priori Gershgorin rows of the contact springs, per block (0 where none can act).

    Assumes at most 2 n_v contacts on a block of n_v vertices (its own vertices on other edges, one
    foreign vertex per edge), each a normal and a tangential spring K = k t L_c with the stiffest
    k the block can meet and L_c half the block's longest edge (a contact's length is half an
    overlap along one of the block's edges). A contact spring along unit e
    at arms r_i, r_j adds K b b^T, b = (e, r_i x e, -e, -r_j x e), so its row for a DOF of block i
    is at most K max(1/sqrt(m_i), R_i/sqrt(I_i)) (sqrt2/sqrt(m_i) + R_i/sqrt(I_i) + S_j), with
    S_j the same sum for the lightest free partner."""
    if model.contacts is None or model.nblocks == 0:
        return np.zeros(model.nblocks)
    K, counts, m, I, R, free = contact_springs(model)
    S = np.where(free, math.sqrt(2.0) / np.sqrt(m) + R / np.sqrt(I), 0.0)
    rows = 2 * counts * K * np.maximum(1.0 / np.sqrt(m), R / np.sqrt(I)) * (S + S.max())
    return np.where(free, rows, 0.0)


def contact_springs(model):
    """Per block: the stiffest vertex contact spring K = k t L_c it can meet (k the contact law's
    max_stiffness of the stiffest pair parameters it can meet, L_c half its longest edge), its
    vertex count, mass, inertia, bounding radius and whether it is free."""
    nb = model.nblocks
    counts = np.diff(model.offsets)
    owner, _, nxt = block_edges(model.vertices, model.offsets)
    R = model.radius
    Lc = np.zeros(nb)  # a contact on block i lies along one of i's edges: L_c <= half its longest
    np.maximum.at(Lc, owner, 0.5 * np.hypot(*(model.vertices[nxt] - model.vertices).T))
    m, I = model.mass[0], model.mass[2]
    free = model.free.any(axis=0)
    t = model.case["model"]["thickness"]
    k = stiffest_contacts(model)
    return k * t * Lc, counts, m, I, R, free


def stiffest_contacts(model):
    """Per block, the largest max_stiffness (Pa/m) of the contact law over the parameters of the
    pairs it can form: a joint's k_n, k_s, or Kawai's from the blocks (the smallest h in the
    scene gives the stiffest)."""
    tab = model.contacts
    h = 0.5 * np.sqrt(model.area)
    mat = model.material
    k = np.zeros(model.nblocks)
    for mi in np.unique(mat):
        sel = mat == mi
        kmax = 0.0
        for mj in np.unique(mat):
            if tab.joint[mi, mj]:
                kk = tab.penalty[mi, mj] * max_stiffness(tab.kn[mi, mj], tab.ks[mi, mj])
                kmax = max(kmax, kk)
        k[sel] = kmax
        blocks = ~np.array([tab.joint[mi, mj] for mj in np.unique(mat)]).all()
        if blocks:  # stiffness from the blocks: the smallest h in the scene gives the stiffest
            pen = tab.penalty[mi].max()
            kn, ks = kawai_constants(model.E.max(), model.nu.max(), h[sel] + h.min(),
                                     model.case["model"]["formulation"], pen)
            k[sel] = np.maximum(k[sel], max_stiffness(kn, ks))
    return k


def impact_penetration(model):
    """A priori overlap of the worst impact, as (fraction of the block's size 2R, block, speed,
    overlap): a block's translational kinetic energy (initial motion and fall under gravity, see
    block_speeds) into its stiffest contact on a whole edge, K = 2 K_vertex, against a fixed face:
        delta = v sqrt(m / K).
    Spin is left to the run's own check: a spinning corner that strikes sheds most of its spin
    into a bounce (a square at 10^4 rad/s overlaps 0.08 of its size, where putting all of its
    rotational energy into the contact would predict 1.5)."""
    if model.contacts is None or model.nblocks == 0:
        return 0.0, -1, 0.0, 0.0
    K, _, m, _, R, free = contact_springs(model)
    v, _ = block_speeds(model, split=True)
    delta = v * np.sqrt(m / (2.0 * K))
    frac = np.where(free, delta / (2.0 * R), 0.0)
    i = int(np.argmax(frac))
    return float(frac[i]), i, float(v[i]), float(delta[i])


def omega_max_bound(model, blocks=None, parts=False):
    """Bound on the highest angular frequency over the given blocks (all by default); with
    parts=True, also the bound from the bonds alone and from the contacts alone."""
    bd = model.bonds
    if bd.count:
        rows = gershgorin_rows(model.nblocks, bd.a, bd.b, bd.normal, bd.arm_a, bd.arm_b, bd.weight, bd.kn,
                               bd.ks, np.ascontiguousarray(model.mass), np.ascontiguousarray(model.free))
    else:
        rows = np.zeros(model.nblocks)
    crow = contact_rows(model)
    if blocks is not None:
        rows, crow = rows[blocks], crow[blocks]
    top = lambda r: math.sqrt(r.max()) if r.size else 0.0
    total = top(rows + crow)
    return (total, top(rows), top(crow)) if parts else total


def speed_bound(model):
    """A priori bound on the speed of any vertex during the run (contact scenes):
        v_i <= sqrt(|v0_i|^2 + 2 |g| dH_i) + |omega0_i| R_i,    v_max = 2 max_i v_i
    with dH_i the height block i can fall (its centroid above the scene's lowest vertex along g)
    and prescribed (moving support) speeds at their peak; the factor 2 covers a light block struck
    by a heavy one (it leaves with up to twice the striker's speed). Loads other than gravity and
    chains of collisions that pass momentum on can exceed it: the run still checks every step."""
    v = block_speeds(model)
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


def block_speeds(model, split=False):
    """Per block: sqrt(|v0|^2 + 2 |g| dH) + |omega0| R, the fastest a vertex of it can move from
    its own initial motion and fall (dH: its centroid's height above the scene's lowest vertex);
    split=True: the translational speed and |omega0| apart."""
    radius = model.radius
    v0 = model.velocity0 if model.velocity0 is not None else np.zeros((3, model.nblocks))
    fall = np.zeros(model.nblocks)
    if model.gravity is not None and np.any(model.gravity):
        g = np.asarray(model.gravity, float) * model.gravity_peak
        down = g / np.linalg.norm(g)
        # x . down grows downwards: the lowest vertex has the largest
        fall = 2.0 * np.linalg.norm(g) * np.maximum((model.vertices @ down).max() - model.centroid @ down, 0.0)
    v = np.sqrt(v0[0] ** 2 + v0[1] ** 2 + fall)
    return (v, np.abs(v0[2])) if split else v + np.abs(v0[2]) * radius


def critical_dt(omega_max, alpha=0.0, alpha_local=0.0, xi_contact=0.0):
    """xi_contact: the largest damping ratio of the contact dashpots (restitution < 1)."""
    if omega_max <= 0.0:
        return math.inf
    xi = max(alpha / (2.0 * omega_max), xi_contact)
    return 2.0 / (omega_max * math.sqrt(1.0 + alpha_local)) * (math.sqrt(1.0 + xi * xi) - xi)
