"""Bond stage: interface forces lambda = k delta of bonded blocks, with finite rotations.

For Gauss point g of the bond between blocks a and b (arms r_a0, r_b0 in the reference frame):
    delta = (x_b + R(theta_b) r_b0) - (x_a + R(theta_a) r_a0)   (the two material points that
                                                                 coincided at the start)
    n = R(phi) n_0, t = R(phi) t_0,  phi = (theta_a + theta_b) / 2   (interface frame)
    delta_n = delta . n (opening > 0),  delta_s = delta . t
    lambda = k_n delta_n n + k_s delta_s t                          (the paper's lambda = k delta)
    W = w/2 (k_n delta_n^2 + k_s delta_s^2),  w = thickness * L / 2
The forces are the exact gradient of W (the paper's - oint N_d^T t dGamma on each block):
    F_a = +w lambda, F_b = -w lambda, M_a = r_a x w lambda, M_b = -r_b x w lambda,
    plus -w (k_n - k_s) delta_n delta_s / 2 on each block from the rotating frame,
so a rigid motion of any size gives no force and the undamped energy balance stays exact. For
linear elements the arms are R (I + E) r_0 and the strain DOFs take F . R dE r_0
(physics/element.py); the same kernels serve both.
"""

import numpy as np
from numba import njit

from .element import strain_forces, stretched_arm
from .stage import Stage


@njit(cache=True, _nrt=False)  # no reference counts, as its caller softening.bond_forces_softening: allocates nothing
def interface_frame(q, a, b, n0):
    """Normal n = R(phi) n_0 and tangent t of the interface, phi = (theta_a + theta_b) / 2, and the
    rotations of both blocks (cos, sin)."""
    ca, sa = np.cos(q[2, a]), np.sin(q[2, a])
    cb, sb = np.cos(q[2, b]), np.sin(q[2, b])
    phi = 0.5 * (q[2, a] + q[2, b])
    cp, sp = np.cos(phi), np.sin(phi)
    nx = cp * n0[0] - sp * n0[1]
    ny = sp * n0[0] + cp * n0[1]
    return nx, ny, -ny, nx, ca, sa, cb, sb


@njit(cache=True, _nrt=False)  # no reference counts, as its caller softening.bond_forces_softening: allocates nothing
def gauss_gap(q, a, b, arm_a, arm_b, ca, sa, cb, sb, nx, ny, tx, ty):
    """Current arms of the Gauss point on both blocks and the relative displacement of its two
    material points, delta = (x_b + R_b r_b0) - (x_a + R_a r_a0), as (delta_n, delta_s), for
    rigid blocks; linear elements call gauss_gap_linear (a branch in here keeps LLVM from
    inlining it, and the rigid kernels slow down 3 times)."""
    rax = ca * arm_a[0] - sa * arm_a[1]
    ray = sa * arm_a[0] + ca * arm_a[1]
    rbx = cb * arm_b[0] - sb * arm_b[1]
    rby = sb * arm_b[0] + cb * arm_b[1]
    dx = (q[0, b] + rbx) - (q[0, a] + rax)
    dy = (q[1, b] + rby) - (q[1, a] + ray)
    return rax, ray, rbx, rby, dx * nx + dy * ny, dx * tx + dy * ty


@njit(cache=True, _nrt=False)  # no reference counts, as its caller softening.bond_forces_softening: allocates nothing
def gauss_gap_linear(q, a, b, arm_a, arm_b, ca, sa, cb, sb, nx, ny, tx, ty):
    """gauss_gap of linear elements: the arms R (I + E) r_0."""
    sax, say = stretched_arm(q, a, arm_a[0], arm_a[1])
    sbx, sby = stretched_arm(q, b, arm_b[0], arm_b[1])
    rax = ca * sax - sa * say
    ray = sa * sax + ca * say
    rbx = cb * sbx - sb * sby
    rby = sb * sbx + cb * sby
    dx = (q[0, b] + rbx) - (q[0, a] + rax)
    dy = (q[1, b] + rby) - (q[1, a] + ray)
    return rax, ray, rbx, rby, dx * nx + dy * ny, dx * tx + dy * ty


@njit(cache=True, inline="always")  # per Gauss point: inlined into the bond kernels
def pair_strain_forces(contrib, k, g, lx, ly, ca, sa, cb, sb, arm_a, arm_b):
    """Linear elements (the caller checks contrib.shape[1] == 6): the strain forces of bond k's
    Gauss point g's force (lx, ly) on a and -(lx, ly) on b into contrib[2k, 3:6] and
    contrib[2k+1, 3:6] (cleared at g = 0). arm_a, arm_b: the bonds' whole arrays (a view per
    point would cost the rigid kernels a reference count each)."""
    if g == 0:
        for r in range(3, 6):
            contrib[2 * k, r] = 0.0
            contrib[2 * k + 1, r] = 0.0
    strain_forces(contrib, 2 * k, lx, ly, ca, sa, arm_a[k, g, 0], arm_a[k, g, 1])
    strain_forces(contrib, 2 * k + 1, -lx, -ly, cb, sb, arm_b[k, g, 0], arm_b[k, g, 1])


@njit(cache=True, _nrt=False)  # no reference counts, as its caller softening.bond_forces_softening: allocates nothing
def store_pair(contrib, k, fax, fay, ma, mb):
    """Force and moment on a in contrib[2k], the opposite force and b's moment in contrib[2k+1]."""
    contrib[2 * k, 0] = fax
    contrib[2 * k, 1] = fay
    contrib[2 * k, 2] = ma
    contrib[2 * k + 1, 0] = -fax
    contrib[2 * k + 1, 1] = -fay
    contrib[2 * k + 1, 2] = mb


@njit(cache=True)
def bond_forces(q, la, lb, normal, arm_a, arm_b, weight, kn, ks, contrib, traction):
    """Writes each bond's force and moment on a (contrib[2k]) and on b (contrib[2k+1]) and the
    tractions (sigma, tau) at its two Gauss points; returns the spring energy."""
    energy = 0.0
    linear = contrib.shape[1] == 6
    for k in range(la.size):
        a, b = la[k], lb[k]
        nx, ny, tx, ty, ca, sa, cb, sb = interface_frame(q, a, b, normal[k])
        w = weight[k]
        fax = 0.0
        fay = 0.0
        ma = 0.0
        mb = 0.0
        for g in range(2):
            if linear:
                rax, ray, rbx, rby, dn, ds = gauss_gap_linear(q, a, b, arm_a[k, g], arm_b[k, g], ca, sa, cb, sb,
                                                              nx, ny, tx, ty)
            else:
                rax, ray, rbx, rby, dn, ds = gauss_gap(q, a, b, arm_a[k, g], arm_b[k, g], ca, sa, cb, sb,
                                                       nx, ny, tx, ty)
            sig = kn[k] * dn
            tau = ks[k] * ds
            traction[k, g, 0] = sig
            traction[k, g, 1] = tau
            lx = w * (sig * nx + tau * tx)
            ly = w * (sig * ny + tau * ty)
            frame = -0.5 * w * (kn[k] - ks[k]) * dn * ds
            if linear:
                pair_strain_forces(contrib, k, g, lx, ly, ca, sa, cb, sb, arm_a, arm_b)
            fax += lx
            fay += ly
            ma += rax * ly - ray * lx + frame
            mb += -(rbx * ly - rby * lx) + frame
            energy += 0.5 * w * (sig * dn + tau * ds)
        store_pair(contrib, k, fax, fay, ma, mb)
    return energy


def strongest_bonds(dom, gids, n=2):
    """(traction, label) of the n most loaded bonds touching the blocks gids (instability reports)."""
    ga, gb = dom.gid[dom.bond_a], dom.gid[dom.bond_b]
    near = np.flatnonzero(np.isin(ga, gids) | np.isin(gb, gids))
    if near.size == 0:
        return []
    t = np.abs(dom.traction[near]).reshape(near.size, -1).max(axis=1)
    t[~np.isfinite(t)] = np.inf
    top = near[np.argsort(-t)[:n]]
    return [(float(np.abs(dom.traction[k]).max()) if np.isfinite(dom.traction[k]).all() else np.inf,
             f"bond {int(dom.bond_gid[k])} (blocks {int(ga[k])}-{int(gb[k])}, "
             f"|traction| {float(np.abs(dom.traction[k]).max()):.3g} Pa)") for k in top]


class BondStage(Stage):
    name = "bonds"

    def __init__(self, dom):
        self.dom = dom

    def holding(self):
        """Every bond holds (no strength given: bonds never break)."""
        return np.ones(self.dom.bonds_local, dtype=bool)

    def strongest(self, gids, n=2):
        return strongest_bonds(self.dom, gids, n)

    def describe(self):
        d = self.dom
        return f"bonds: lambda = k delta on {d.bonds_local} interfaces, 2 Gauss points each"

    def __call__(self, ctx):
        d = self.dom
        ctx.ledger[1] += bond_forces(d.q, d.bond_a, d.bond_b, d.bond_normal, d.bond_arm_a, d.bond_arm_b,
                                    d.bond_weight, d.bond_kn, d.bond_ks, d.contrib, d.traction)
