"""The paper's general element: a linear displacement field per block (`[model] element = "linear"`).

Each block carries six DOFs, (u_c, v_c, theta, eps_xx, eps_yy, gamma_xy): a material point at
reference arm s = X - X_c (from the centroid) is at
    x = x_c + R(theta) (I + E) s,   E = [[eps_xx, gamma/2], [gamma/2, eps_yy]]
(E, a Biot strain, is measured in the block's rotated frame, so finite rotations stay exact and
rigid motions give no strain). The paper's equation of motion,
    [M_dd M_de; M_ed M_ee] [d''; eps''] + [K_dd K_de; K_ed K_ee + D] [d; eps] = [P_d; P_e],
is integrated element by element as for rigid blocks: the mass matrix is the exact one of the
polygon (kinetic energy 1/2 rho t int |x'|^2 dA at E = 0), translation apart (m I, since
int s dA = 0) and a 4x4 block for (theta, eps) built from the second moments S_ab = rho t int s_a s_b:
    M_tt = S_xx + S_yy,  M_t,exx = -S_xy,  M_t,eyy = S_xy,  M_t,g = (S_xx - S_yy) / 2,
    M_exx = S_xx,  M_eyy = S_yy,  M_gg = (S_xx + S_yy) / 4,  M_exx,g = M_eyy,g = S_xy / 2,
inverted once per block. The element term int sigma : grad(delta u) dV is A t D eps
(element_forces), and a point force F at arm s does the work F . R dE s, i.e. in the block's
frame F_b = R^T F the strain forces (F_bx s_x, F_by s_y, (F_bx s_y + F_by s_x) / 2) (strain_forces).

The interfaces are the hybrid method's penalty, lambda = k delta with k_n = k_s = kappa / h,
kappa = p M_b (M_b the largest eigenvalue of D, E / (1 - nu) in plane stress, E / ((1 +
nu)(1 - 2 nu)) in plane strain, for nu >= 0; p the [model] penalty) and h the distance between the two
blocks' sites along the normal (the Voronoi generators, or the centroids). In a uniform stress
sigma the gaps sigma n h / kappa are then the gradient of sigma x / kappa from site to site
(exactly so where the sites' offsets are normal to the edges: Voronoi, rectangles), so the
interfaces add the compliance of an isotropic nu = 0 layer, eps_i = sigma / kappa, in series
with the elements. The element's constants compensate it exactly,
    D' = (D^-1 - C_i)^-1,   C_i = diag(1, 1, 2) / kappa,
so a uniform stress field is reproduced with the material's own E and nu (the patch test) at any
penalty p > 1, and the interface tractions are sigma n at every Gauss point.
"""

import math

import numpy as np
from numba import njit

from .stage import Stage

def elasticity_matrix(E, nu, formulation):
    """(n, 3, 3) Voigt elasticity D (engineering shear strain) of plane stress or plane strain."""
    E, nu = np.broadcast_arrays(np.asarray(E, float), np.asarray(nu, float))
    if formulation == "plane_strain":
        Es, nus = E / (1.0 - nu ** 2), nu / (1.0 - nu)
    else:
        Es, nus = E, nu
    c = Es / (1.0 - nus ** 2)
    D = np.zeros(E.shape + (3, 3))
    D[..., 0, 0] = D[..., 1, 1] = c
    D[..., 0, 1] = D[..., 1, 0] = c * nus
    D[..., 2, 2] = Es / (2.0 * (1.0 + nus))
    return D


def largest_modulus(E, nu, formulation):
    """The largest eigenvalue of D as a tensor: max(M_b, 2 G), M_b = E / (1 - nu) in plane stress,
    E / ((1 + nu)(1 - 2 nu)) in plane strain (2 G is larger only for nu < 0)."""
    E, nu = np.asarray(E, float), np.asarray(nu, float)
    mb = E / ((1.0 + nu) * (1.0 - 2.0 * nu)) if formulation == "plane_strain" else E / (1.0 - nu)
    return np.maximum(mb, E / (1.0 + nu))


def compensated_elasticity(E, nu, formulation, kappa):
    """D' = (D^-1 - diag(1, 1, 2) / kappa)^-1: the element's elasticity that, in series with the
    interfaces' compliance, gives the material's D (see the module's docstring)."""
    D = elasticity_matrix(E, nu, formulation)
    C = np.linalg.inv(D)
    Ci = np.zeros_like(C)
    kappa = np.asarray(kappa, float)
    Ci[..., 0, 0] = Ci[..., 1, 1] = 1.0 / kappa
    Ci[..., 2, 2] = 2.0 / kappa
    return np.linalg.inv(C - Ci)


def second_moments(rel, offsets):
    """(n, 3) int s_x^2, int s_y^2, int s_x s_y dA of each polygon, s the vertices relative to its
    centroid (CCW): the triangle-fan sums 1/12 sum c_i (x_i^2 + x_i x_j + x_j^2), and
    1/24 sum c_i (x_i y_j + 2 x_i y_i + 2 x_j y_j + x_j y_i), c_i = x_i y_j - x_j y_i, j = i + 1."""
    nv = rel.shape[0]
    owner = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    nxt = np.arange(1, nv + 1)
    nxt[offsets[1:] - 1] = offsets[:-1]
    x, y = rel[:, 0], rel[:, 1]
    xn, yn = x[nxt], y[nxt]
    c = x * yn - xn * y
    n = len(offsets) - 1
    sxx = np.bincount(owner, c * (x * x + x * xn + xn * xn), minlength=n) / 12.0
    syy = np.bincount(owner, c * (y * y + y * yn + yn * yn), minlength=n) / 12.0
    sxy = np.bincount(owner, c * (x * yn + 2 * x * y + 2 * xn * yn + xn * y), minlength=n) / 24.0
    return np.stack([sxx, syy, sxy], axis=1)


def rotation_strain_mass(moments, rho_t):
    """(n, 4, 4) mass of (theta, eps_xx, eps_yy, gamma) from the second moments (the module's
    docstring)."""
    sxx, syy, sxy = (rho_t * moments[:, k] for k in range(3))
    M = np.zeros((len(sxx), 4, 4))
    M[:, 0, 0] = sxx + syy
    M[:, 0, 1] = M[:, 1, 0] = -sxy
    M[:, 0, 2] = M[:, 2, 0] = sxy
    M[:, 0, 3] = M[:, 3, 0] = 0.5 * (sxx - syy)
    M[:, 1, 1] = sxx
    M[:, 2, 2] = syy
    M[:, 3, 3] = 0.25 * (sxx + syy)
    M[:, 1, 3] = M[:, 3, 1] = 0.5 * sxy
    M[:, 2, 3] = M[:, 3, 2] = 0.5 * sxy
    return M


@njit(cache=True, inline="always")  # per Gauss point or contact: inlined into the kernels
def stretched_arm(q, i, sx, sy):
    """(I + E_i) s: the arm in the block's rotated frame before R(theta_i)."""
    exx, eyy, g = q[3, i], q[4, i], 0.5 * q[5, i]
    return sx + exx * sx + g * sy, sy + g * sx + eyy * sy


@njit(cache=True, inline="always")  # per Gauss point or contact: inlined into the kernels
def strain_forces(contrib, row, fx, fy, c, s, sx, sy):
    """Adds to contrib[row, 3:6] the strain forces of the force (fx, fy) at reference arm s on a
    block rotated by (c, s) = (cos theta, sin theta): F_b = R^T F, (F_bx s_x, F_by s_y,
    (F_bx s_y + F_by s_x) / 2)."""
    bx = c * fx + s * fy
    by = -s * fx + c * fy
    contrib[row, 3] += bx * sx
    contrib[row, 4] += by * sy
    contrib[row, 5] += 0.5 * (bx * sy + by * sx)


@njit(cache=True, inline="always")  # per contact: inlined into the kernels
def reference_arm(q, i, px, py):
    """(cos theta, sin theta, p - x_c, s) of the current point p of linear element i, s = (I + E)^-1
    R^T (p - x_c) the reference arm of the material point there."""
    c, sn = math.cos(q[2, i]), math.sin(q[2, i])
    dx, dy = px - q[0, i], py - q[1, i]
    bx = c * dx + sn * dy
    by = -sn * dx + c * dy
    a11, a22, a12 = 1.0 + q[3, i], 1.0 + q[4, i], 0.5 * q[5, i]
    det = a11 * a22 - a12 * a12
    return c, sn, dx, dy, (a22 * bx - a12 * by) / det, (a11 * by - a12 * bx) / det


@njit(cache=True, inline="always")  # per Gauss point or contact: inlined into the kernels
def strain_forces_at(contrib, row, fx, fy, q, i, px, py):
    """strain_forces of the force (fx, fy) at the current point p of block i, whose reference arm
    is s = (I + E)^-1 R^T (p - x_c) (contacts: the point is where the force acts on the block)."""
    c, sn, _, _, sx, sy = reference_arm(q, i, px, py)
    strain_forces(contrib, row, fx, fy, c, sn, sx, sy)


@njit(cache=True, inline="always")  # per Gauss point or contact: inlined into the kernels
def point_velocity(q, v, i, px, py):
    """Velocity of the material point of linear element i now at p: v_c + omega x (p - x_c) +
    R E' s, s = (I + E)^-1 R^T (p - x_c) its reference arm."""
    c, sn, dx, dy, sx, sy = reference_arm(q, i, px, py)
    ex = v[3, i] * sx + 0.5 * v[5, i] * sy
    ey = 0.5 * v[5, i] * sx + v[4, i] * sy
    return (v[0, i] - v[2, i] * dy + c * ex - sn * ey, v[1, i] + v[2, i] * dx + sn * ex + c * ey)


@njit(cache=True)
def element_forces(q, f, stiff, n_own):
    """f_e -= A t D' eps per block (the paper's element term, D in the element's frame); returns
    the strain energy 1/2 eps . A t D' eps."""
    energy = 0.0
    for i in range(n_own):
        e0, e1, e2 = q[3, i], q[4, i], q[5, i]
        s0 = stiff[i, 0, 0] * e0 + stiff[i, 0, 1] * e1 + stiff[i, 0, 2] * e2
        s1 = stiff[i, 1, 0] * e0 + stiff[i, 1, 1] * e1 + stiff[i, 1, 2] * e2
        s2 = stiff[i, 2, 0] * e0 + stiff[i, 2, 1] * e1 + stiff[i, 2, 2] * e2
        f[3, i] -= s0
        f[4, i] -= s1
        f[5, i] -= s2
        energy += 0.5 * (s0 * e0 + s1 * e1 + s2 * e2)
    return energy


@njit(cache=True)
def mass_times(m4, mass, dv, out):
    """out = M dv per block (translation diagonal, (theta, eps) by the 4x4 block)."""
    for i in range(dv.shape[1]):
        out[0, i] = mass[0, i] * dv[0, i]
        out[1, i] = mass[1, i] * dv[1, i]
        for a in range(4):
            s = 0.0
            for b in range(4):
                s += m4[i, a, b] * dv[2 + b, i]
            out[2 + a, i] = s


@njit(cache=True)
def linear_bond_rows(nblocks, a, b, normal, arm_a, arm_b, weight, kn, ks, stiff, lmass):
    """Upper bound of omega^2 per block for linear elements (block Gershgorin on L^-1 K L^-T,
    M = L L^T per block): lambda_max <= max_i (lambda_max(A_ii) + sum_j ||A_ij||_2), with A_ii the
    6x6 diagonal block (bonds and the element's A t D') and ||A_ij||_2 bounded by the Frobenius
    norm of the bond's coupling block. lmass: (n, 6, 6) L^-1 (zero
    rows and columns for held DOFs, which are not part of the system). Returns the scaled diagonal
    blocks L_i^-1 K_ii L_i^-T (n, 6, 6) and the sums of the couplings' Frobenius norms (n,)."""
    diag = np.zeros((nblocks, 6, 6))
    off = np.zeros(nblocks)
    Kb = np.zeros((12, 12))
    B = np.zeros(12)
    for k in range(a.size):
        for i in range(12):
            for j in range(12):
                Kb[i, j] = 0.0
        nx, ny = normal[k, 0], normal[k, 1]
        tx, ty = -ny, nx
        for g in range(2):
            sax, say = arm_a[k, g, 0], arm_a[k, g, 1]
            sbx, sby = arm_b[k, g, 0], arm_b[k, g, 1]
            for comp in range(2):
                ex, ey = (nx, ny) if comp == 0 else (tx, ty)
                kk = kn[k] if comp == 0 else ks[k]
                # delta . e in the twelve DOFs; the strain part of x is E s
                B[0], B[1], B[2] = -ex, -ey, -(sax * ey - say * ex)
                B[3], B[4], B[5] = -ex * sax, -ey * say, -0.5 * (ex * say + ey * sax)
                B[6], B[7], B[8] = ex, ey, sbx * ey - sby * ex
                B[9], B[10], B[11] = ex * sbx, ey * sby, 0.5 * (ex * sby + ey * sbx)
                for i in range(12):
                    for j in range(12):
                        Kb[i, j] += weight[k] * kk * B[i] * B[j]
        ia, ib = a[k], b[k]
        for i in range(6):
            for j in range(6):
                diag[ia, i, j] += Kb[i, j]
                diag[ib, i, j] += Kb[6 + i, 6 + j]
        # ||L_a^-1 K_ab L_b^-T||_F
        s = 0.0
        for i in range(6):
            for j in range(6):
                x = 0.0
                for p in range(6):
                    for r in range(6):
                        x += lmass[ia, i, p] * Kb[p, 6 + r] * lmass[ib, j, r]
                s += x * x
        s = math.sqrt(s)
        off[ia] += s
        off[ib] += s
    scaled = np.zeros((nblocks, 6, 6))
    for n in range(nblocks):
        for i in range(3):
            for j in range(3):
                diag[n, 3 + i, 3 + j] += stiff[n, i, j]
        for i in range(6):
            for j in range(6):
                x = 0.0
                for p in range(6):
                    for r in range(6):
                        x += lmass[n, i, p] * diag[n, p, r] * lmass[n, j, r]
                scaled[n, i, j] = x
    return scaled, off


def linear_rows(model):
    """Per block, lambda_max(A_ii) + sum_j ||A_ij|| (linear_bond_rows, A_ii's exactly): the bound
    on omega^2 of the bonds and elements of linear elements."""
    bd, el = model.bonds, model.element
    if model.nblocks == 0:
        return np.zeros(0)
    lmass = inverse_cholesky(model.mass, el.m4, model.free)
    scaled, off = linear_bond_rows(model.nblocks, bd.a, bd.b, bd.normal, bd.arm_a, bd.arm_b, bd.weight, bd.kn,
                                   bd.ks, np.ascontiguousarray(el.stiffness), lmass)
    return np.linalg.eigvalsh(scaled)[:, -1] + off


def contact_inertia(minv4):
    """Per block, the bound b^T M_4^-1 b <= 2.25 lambda_max(M_4^-1) |r|^2 of the (theta, eps) part
    of a point force's direction at arm r (|b|^2 = (r x e)^2 + s_x^2 e_x^2 + s_y^2 e_y^2 +
    (e_x s_y + e_y s_x)^2 / 4 <= |r|^2 + |s|^2 + |s|^2 / 4, with |s| ~ |r| at small strain): the
    1/I that the contact bound uses for rigid blocks."""
    return 2.25 * np.linalg.eigvalsh(minv4)[:, -1]


def inverse_cholesky(mass, m4, free):
    """(n, 6, 6) L^-1 of each block's mass M = L L^T over its free DOFs (held DOFs zeroed)."""
    n = mass.shape[1]
    M = np.zeros((n, 6, 6))
    M[:, 0, 0], M[:, 1, 1] = mass[0], mass[1]
    M[:, 2:, 2:] = m4
    keep = np.concatenate([free[:3], np.ones((3, n), bool)]).T.astype(float)  # (n, 6)
    # held DOFs: unit mass and then zero rows/columns, so L^-1 stays defined
    Mk = M * keep[:, :, None] * keep[:, None, :] + np.eye(6)[None] * (1.0 - keep)[:, :, None]
    Linv = np.linalg.inv(np.linalg.cholesky(Mk))
    return np.ascontiguousarray(Linv * keep[:, :, None] * keep[:, None, :])


class ElementStage(Stage):
    name = "elements"

    def __init__(self, dom, reset=False):
        self.dom = dom
        self.reset = reset  # no earlier stage wrote f this step

    def describe(self):
        return (f"elements: linear field per block, f_eps -= A t D' eps on {self.dom.n_own} blocks "
                "(strain DOFs eps_xx, eps_yy, gamma_xy)")

    def __call__(self, ctx):
        d = self.dom
        if self.reset:
            d.f.fill(0.0)
        ctx.ledger[1] += element_forces(d.q, d.f, d.element_stiffness, d.n_own)
