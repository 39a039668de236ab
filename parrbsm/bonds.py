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
so a rigid motion of any size gives no force and the undamped energy balance stays exact.
"""

import numpy as np
from numba import njit


@njit(cache=True)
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


@njit(cache=True)
def gauss_gap(q, a, b, arm_a, arm_b, ca, sa, cb, sb, nx, ny, tx, ty):
    """Current arms of the Gauss point on both blocks and the relative displacement of its two
    material points, delta = (x_b + R_b r_b0) - (x_a + R_a r_a0), as (delta_n, delta_s)."""
    rax = ca * arm_a[0] - sa * arm_a[1]
    ray = sa * arm_a[0] + ca * arm_a[1]
    rbx = cb * arm_b[0] - sb * arm_b[1]
    rby = sb * arm_b[0] + cb * arm_b[1]
    dx = (q[0, b] + rbx) - (q[0, a] + rax)
    dy = (q[1, b] + rby) - (q[1, a] + ray)
    return rax, ray, rbx, rby, dx * nx + dy * ny, dx * tx + dy * ty


@njit(cache=True)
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
    for k in range(la.size):
        a, b = la[k], lb[k]
        nx, ny, tx, ty, ca, sa, cb, sb = interface_frame(q, a, b, normal[k])
        w = weight[k]
        fax = 0.0
        fay = 0.0
        ma = 0.0
        mb = 0.0
        for g in range(2):
            rax, ray, rbx, rby, dn, ds = gauss_gap(q, a, b, arm_a[k, g], arm_b[k, g], ca, sa, cb, sb,
                                                   nx, ny, tx, ty)
            sig = kn[k] * dn
            tau = ks[k] * ds
            traction[k, g, 0] = sig
            traction[k, g, 1] = tau
            lx = w * (sig * nx + tau * tx)
            ly = w * (sig * ny + tau * ty)
            frame = -0.5 * w * (kn[k] - ks[k]) * dn * ds
            fax += lx
            fay += ly
            ma += rax * ly - ray * lx + frame
            mb += -(rbx * ly - rby * lx) + frame
            energy += 0.5 * w * (sig * dn + tau * ds)
        store_pair(contrib, k, fax, fay, ma, mb)
    return energy


@njit(cache=True)
def assemble_forces(f, contrib, ptr, slot):
    """f_i += sum of the interface contributions of block i, in global bond order (ptr/slot
    are sorted by global bond id), so the sum is the same whatever the rank count."""
    for i in range(ptr.size - 1):
        fx = f[0, i]
        fy = f[1, i]
        m = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            s = slot[k]
            fx += contrib[s, 0]
            fy += contrib[s, 1]
            m += contrib[s, 2]
        f[0, i] = fx
        f[1, i] = fy
        f[2, i] = m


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


class BondStage:
    name = "bonds"

    def __init__(self, dom):
        self.dom = dom

    def strongest(self, gids, n=2):
        return strongest_bonds(self.dom, gids, n)

    def describe(self):
        d = self.dom
        return f"bonds: lambda = k delta on {d.bonds_local} interfaces, 2 Gauss points each"

    def __call__(self, ctx):
        d = self.dom
        ctx.ledger[1] += bond_forces(d.q, d.bond_a, d.bond_b, d.bond_normal, d.bond_arm_a, d.bond_arm_b,
                                    d.bond_weight, d.bond_kn, d.bond_ks, d.contrib, d.traction)


class AssemblyStage:
    name = "assembly"

    def __init__(self, dom, sources, reset=False):
        self.dom = dom
        self.sources = sources  # objects with contrib, csr_ptr, csr_slot: bonds first, then contacts
        self.reset = reset      # no external stage wrote f this step

    def describe(self):
        what = " and ".join(getattr(s, "assembly_name", "interface") for s in self.sources)
        return f"assembly: sum {what} forces per block in global order"

    def __call__(self, ctx):
        f = self.dom.f
        if self.reset:
            f.fill(0.0)
        for src in self.sources:
            assemble_forces(f, src.contrib, src.csr_ptr, src.csr_slot)


@njit(cache=True)
def bond_forces_fracture(q, la, lb, normal, arm_a, arm_b, weight, kn, ks, length, ft, coh, tan_phi, broken,
                         slip, contrib, traction, events):
    """bond_forces with failure at the Gauss points (tension positive):
        tension cut-off  sigma >= f_t,   Mohr-Coulomb  |tau| >= c - sigma tan(phi).
    A broken Gauss point keeps only a frictional contact: sigma = k_n min(delta_n, 0),
    |tau| <= -sigma tan(phi) with the slip kept in `slip`; a bond with both points broken is
    retired (broken = 2 on both) and left to the contact stage once it has opened along its whole
    length (no force on either side, so the hand-over is continuous) or slid by more than half
    its length. New breaks are written to events
    (bond, gauss point, mode 1 tension / 2 shear). Returns (spring energy, dissipated energy,
    number of events, number of bonds retired)."""
    energy = 0.0
    lost = 0.0
    nev = 0
    retired = 0
    for k in range(la.size):
        a, b = la[k], lb[k]
        if broken[k, 0] == 2:
            for r in range(3):
                contrib[2 * k, r] = 0.0
                contrib[2 * k + 1, r] = 0.0
            traction[k, 0, 0] = traction[k, 0, 1] = traction[k, 1, 0] = traction[k, 1, 1] = 0.0
            continue
        nx, ny, tx, ty, ca, sa, cb, sb = interface_frame(q, a, b, normal[k])
        w = weight[k]
        fax = 0.0
        fay = 0.0
        ma = 0.0
        mb = 0.0
        dn_g0 = 0.0
        dn_g1 = 0.0
        slid = 0
        for g in range(2):
            rax, ray, rbx, rby, dn, ds = gauss_gap(q, a, b, arm_a[k, g], arm_b[k, g], ca, sa, cb, sb,
                                                   nx, ny, tx, ty)
            if g == 0:
                dn_g0 = dn
            else:
                dn_g1 = dn
            if abs(ds) > 0.5 * length[k]:
                slid += 1
            sig = kn[k] * dn
            tau = ks[k] * (ds - slip[k, g])
            if broken[k, g] == 0:
                mode = 0
                if sig >= ft[k]:
                    mode = 1
                elif abs(tau) >= coh[k] - sig * tan_phi[k]:
                    mode = 2
                if mode > 0:
                    e_before = 0.5 * w * (sig * dn + tau * ds)
                    broken[k, g] = 1
                    if nev < events.shape[0]:
                        events[nev, 0] = k
                        events[nev, 1] = g
                        events[nev, 2] = mode
                    nev += 1
                    if sig > 0.0:
                        sig = 0.0
                    cap = -sig * tan_phi[k]
                    if abs(tau) > cap:
                        tau = cap if tau > 0.0 else -cap
                    slip[k, g] = ds - tau / ks[k] if ks[k] > 0.0 else ds
                    lost += e_before - 0.5 * w * (sig * dn + tau * tau / ks[k])
            else:
                if sig > 0.0:
                    sig = 0.0
                cap = -sig * tan_phi[k]
                if abs(tau) > cap:
                    tnew = cap if tau > 0.0 else -cap
                    snew = ds - tnew / ks[k]
                    lost += w * abs(tnew * (snew - slip[k, g]))
                    slip[k, g] = snew
                    tau = tnew
            traction[k, g, 0] = sig
            traction[k, g, 1] = tau
            lx = w * (sig * nx + tau * tx)
            ly = w * (sig * ny + tau * ty)
            # rotating-frame term: -1/2 dW/dphi with d(delta_n)/dphi = delta_s, d(delta_s)/dphi = -delta_n
            dse = ds - slip[k, g]
            frame = -0.5 * w * (sig * ds - tau * dn)
            fax += lx
            fay += ly
            ma += rax * ly - ray * lx + frame
            mb += -(rbx * ly - rby * lx) + frame
            energy += 0.5 * w * (sig * dn + tau * dse)
        # opening at the edge's ends, extrapolated from the Gauss points at -+L/(2 sqrt 3)
        mid, half = 0.5 * (dn_g0 + dn_g1), 0.5 * np.sqrt(3.0) * (dn_g1 - dn_g0)
        opened = mid - abs(half) > 0.0
        if broken[k, 0] >= 1 and broken[k, 1] >= 1 and (opened or slid > 0):
            broken[k, 0] = broken[k, 1] = 2
            retired += 1
        store_pair(contrib, k, fax, fay, ma, mb)
    return energy, lost, nev, retired


class FractureBondStage:
    """The bond stage of a scene whose materials have strengths: bonds break and hand over to
    contacts; every break is recorded (time, bond, Gauss point, mode)."""
    name = "bonds"

    def strongest(self, gids, n=2):
        return strongest_bonds(self.dom, gids, n)

    def __init__(self, dom, strength, contacts, length):
        self.dom = dom
        self.length = length[dom.bond_gid].copy()
        ft, coh, tp = strength
        self.ft, self.coh, self.tan_phi = ft[dom.bond_gid].copy(), coh[dom.bond_gid].copy(), tp[dom.bond_gid].copy()
        self.broken = np.zeros((dom.bonds_local, 2), dtype=np.int8)
        self.slip = np.zeros((dom.bonds_local, 2))
        self.events = np.zeros((max(64, dom.bonds_local // 8), 3), dtype=np.int64)
        self.breaks = []  # (time, global bond id, gauss point, mode)
        self.contacts = contacts

    def describe(self):
        return (f"bonds: lambda = k delta on {self.dom.bonds_local} interfaces, 2 Gauss points each, "
                "breaking by tension cut-off and Mohr-Coulomb")

    def __call__(self, ctx):
        d = self.dom
        e, lost, nev, retired = bond_forces_fracture(
            d.q, d.bond_a, d.bond_b, d.bond_normal, d.bond_arm_a, d.bond_arm_b, d.bond_weight, d.bond_kn,
            d.bond_ks, self.length, self.ft, self.coh, self.tan_phi, self.broken, self.slip, d.contrib,
            d.traction, self.events)
        ctx.ledger[1] += e
        ctx.work[1] -= lost
        if nev:
            if nev > self.events.shape[0]:  # more breaks in one step than the buffer: find them all
                self.events = np.zeros((2 * nev, 3), dtype=np.int64)
            for k, g, mode in self.events[:min(nev, self.events.shape[0])]:
                self.breaks.append((ctx.time, int(d.bond_gid[k]), int(g), int(mode)))
        if retired and self.contacts is not None:
            intact = self.broken[:, 0] < 2
            self.contacts.set_bonded(d.gid[d.bond_a[intact]], d.gid[d.bond_b[intact]])

    @property
    def intact(self):
        """Intact Gauss points per local bond (2 whole, 0 retired)."""
        return (2 - np.minimum(self.broken, 1).sum(axis=1)).astype(np.int8)

    @property
    def retired(self):
        return self.broken[:, 0] == 2
