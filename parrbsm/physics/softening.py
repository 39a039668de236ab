"""Softening bonds: a cohesive crack with fracture energy at every Gauss point.

A Gauss point of a bond with tensile strength f_t, cohesion c and fracture energies G_I (mode I)
and G_II (mode II at zero normal stress) carries, with the damage D in [0, 1],

    sigma = (1 - D) k_n delta_n           (opening, delta_n > 0)
    sigma = k_n delta_n                   (closed: a crack carries compression)
    tau   = (1 - D) k_s delta_s + D tau_f (tau_f: Coulomb friction on the cracked part,
                                           |tau_f| <= -sigma tan(phi), slip kept per point)

The damage follows the largest normalised effective displacement the point has seen,
    lambda = sqrt((<delta_n>_+ / delta_n0)^2 + (delta_s / delta_s0)^2),
    delta_n0 = f_t / k_n,  delta_s0 = c / k_s            (lambda = 1: the crack starts),
    D = lambda_c (lambda - 1) / (lambda (lambda_c - 1)),  clipped to [D_old, 1],
    lambda_c = (l_n^2 2 G_I k_n / f_t^2 + l_s^2 2 G_II k_s / c^2) / lambda^2
(l_n, l_s the two normalised components; in compression delta_s0 is raised by
q = 1 + <-sigma> tan(phi) / c, so that a crack starts at Mohr-Coulomb's |tau| = c - sigma tan(phi),
and the final slip 2 G_II / c is kept), which is the linear softening secant of each pure
mode: in mode I sigma falls linearly from f_t at delta_n0 to 0 at delta_nc = 2 G_I / f_t, so a
point opened past delta_nc has dissipated the area under that line, G_I per unit area, whatever
the block size (k_n = E / h only moves delta_n0); mode II the same with c and G_II. Mixed modes
interpolate lambda_c by the mode mix (the quadratic initiation criterion of cohesive-zone
models with the mode-weighted final opening). Unloading and reloading follow the damaged secant
to the origin. A bond needs delta_nc > delta_n0, i.e. h < 2 E G_I / f_t^2 (model/build.py
refuses larger blocks): else the spring holds more energy at its strength than the crack may
dissipate (snap-back). A bond whose governing materials give no fracture energy is brittle: it
cracks through (D = 1) by the brittle law's tension cut-off and Mohr-Coulomb, as in a scene
without fracture energies.

What the points dissipate (cracking and the friction of cracked parts) is booked as the
fracture work by physics/ledger.spring_dissipation, with the stored energy
    W = w/2 [(1 - D) k_n <delta_n>_+^2 + k_n <delta_n>_-^2 + (1 - D) k_s delta_s^2
             + D k_s (delta_s - slip)^2],
of which sigma and tau are the gradient at fixed D and slip. A bond cracked through (D = 1 at
both points) is retired to the contact stage as the brittle one (physics/fracture.py).
"""

import numpy as np
from numba import njit

from .bonds import gauss_gap, gauss_gap_linear, interface_frame, pair_strain_forces, store_pair
from .fracture import FractureBondStage, book_point, point_forces, record_break, retire_released, retire_when_free


@njit(cache=True, _nrt=False)  # no reference counts, as its caller bond_forces_softening: allocates nothing
def crack_damage(dn, ds, dn0, ds0, lc_n, lc_s, q, d_old):
    """D of a Gauss point from its gaps (delta_n, delta_s), the gaps at the strength delta_n0,
    delta_s0, the pure modes' final openings over them (lambda_c of mode I and II), the
    confinement q = 1 + <-sigma> tan(phi) / c that raises the shear strength to Mohr-Coulomb's
    c - sigma tan(phi) (delta_s0 -> q delta_s0, the final slip unchanged) and its damage so far.
    A zero strength cracks at the first gap. Returns (D, mode): mode 1 where opening dominates
    lambda, 2 where slip does."""
    if (dn > 0.0 and dn0 <= 0.0) or (ds != 0.0 and ds0 <= 0.0):
        return 1.0, 1 if dn > 0.0 and dn0 <= 0.0 else 2
    ln = dn / dn0 if dn > 0.0 else 0.0
    ls = abs(ds) / (ds0 * q) if ds != 0.0 else 0.0
    lam2 = ln * ln + ls * ls
    mode = 1 if ln >= ls else 2
    if lam2 <= 1.0:
        return d_old, mode
    lam = np.sqrt(lam2)
    lc = (ln * ln * lc_n + ls * ls * lc_s / q) / lam2
    if lc <= 1.0:
        return 1.0, mode
    d = lc * (lam - 1.0) / (lam * (lc - 1.0))
    if d > 1.0:
        d = 1.0
    return max(d, d_old), mode


@njit(cache=True, _nrt=False)  # no reference counts, as its caller bond_forces_softening: allocates nothing
def brittle_crack(dn, ds, kn, ks, ft, coh, tan_phi):
    """The brittle law's criterion (physics/fracture.py) for a bond without fracture energy:
    (cracked, mode) by tension cut-off sigma >= f_t (mode 1) or Mohr-Coulomb
    |tau| >= c - sigma tan(phi) (mode 2) of the intact spring."""
    sig = kn * dn
    if sig >= ft:
        return True, 1
    if abs(ks * ds) >= coh - sig * tan_phi:
        return True, 2
    return False, 0


@njit(cache=True, _nrt=False)  # no reference counts (as contact/stage.contact_forces): 8% of its time
def bond_forces_softening(q, la, lb, normal, arm_a, arm_b, weight, kn, ks, length, ft, coh, dn0, ds0, lc_n, lc_s,
                          tan_phi, damage, broken, slip, hgap, hstress, henergy, contrib, traction, events):
    """Forces, tractions and ledger of softening bonds (the module's law); a bond with no fracture
    energy in either mode (lambda_c = 0) cracks by the brittle law's criterion. broken: 0 intact or
    cracking, 1 cracked through at that point (D = 1), 2 retired; events: the points that cracked
    through this step (bond, point, mode). Returns (spring energy, dissipated energy, number of
    events, number of bonds retired)."""
    energy = 0.0
    lost = 0.0
    linear = contrib.shape[1] == 6  # linear elements (physics/element.py)
    nev = 0
    retired = 0
    for k in range(la.size):
        a, b = la[k], lb[k]
        if broken[k, 0] == 2:
            lost += retire_released(q, a, b, normal[k], arm_a[k], arm_b[k], weight[k], hgap[k], hstress[k],
                                    henergy[k], contrib, traction, k)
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
            if linear:
                rax, ray, rbx, rby, dn, ds = gauss_gap_linear(q, a, b, arm_a[k, g], arm_b[k, g], ca, sa, cb, sb,
                                                              nx, ny, tx, ty)
            else:
                rax, ray, rbx, rby, dn, ds = gauss_gap(q, a, b, arm_a[k, g], arm_b[k, g], ca, sa, cb, sb,
                                                       nx, ny, tx, ty)
            if g == 0:
                dn_g0 = dn
            else:
                dn_g1 = dn
            if abs(ds) > 0.5 * length[k]:
                slid += 1
            if lc_n[k] == 0.0 and lc_s[k] == 0.0:
                d, mode = damage[k, g], 0
                if d < 1.0:
                    cracked, mode = brittle_crack(dn, ds, kn[k], ks[k], ft[k], coh[k], tan_phi[k])
                    if cracked:
                        d = 1.0
            else:
                conf = 1.0
                if dn < 0.0 and coh[k] > 0.0 and coh[k] < np.inf:
                    conf = 1.0 - kn[k] * dn * tan_phi[k] / coh[k]
                d, mode = crack_damage(dn, ds, dn0[k], ds0[k], lc_n[k], lc_s[k], conf, damage[k, g])
            damage[k, g] = d
            if d >= 1.0 and broken[k, g] == 0:
                broken[k, g] = 1
                nev = record_break(events, nev, k, g, mode)
            sig = kn[k] * dn
            if dn > 0.0:
                sig *= 1.0 - d
            # the cracked part's friction: a spring on delta_s - slip, capped by Coulomb
            tf = ks[k] * (ds - slip[k, g])
            cap = -sig * tan_phi[k] if sig < 0.0 else 0.0
            if abs(tf) > cap:
                tf = cap if tf > 0.0 else -cap
                slip[k, g] = ds - tf / ks[k] if ks[k] > 0.0 else ds
            tau = (1.0 - d) * ks[k] * ds + d * tf
            traction[k, g, 0] = sig
            traction[k, g, 1] = tau
            lx, ly, dma, dmb = point_forces(w, sig, tau, dn, ds, nx, ny, tx, ty, rax, ray, rbx, rby)
            if linear:
                pair_strain_forces(contrib, k, g, lx, ly, ca, sa, cb, sb, arm_a, arm_b)
            fax += lx
            fay += ly
            ma += dma
            mb += dmb
            ef = ks[k] * (ds - slip[k, g]) ** 2
            eg = 0.5 * w * (sig * dn + (1.0 - d) * ks[k] * ds * ds + d * ef)
            energy += eg
            lost += book_point(k, g, w, sig, tau, eg, dn, ds, hgap, hstress, henergy)
        retired += retire_when_free(broken, k, dn_g0, dn_g1, slid)
        store_pair(contrib, k, fax, fay, ma, mb)
    return energy, lost, nev, retired


class SofteningBondStage(FractureBondStage):
    """The bond stage of a scene whose materials give a fracture energy: cohesive cracks that
    soften to friction and hand over to contacts; a crack through a Gauss point is recorded as a
    break (time, bond, point, mode)."""

    def __init__(self, dom, strength, length):
        super().__init__(dom, strength, length)
        g = dom.bond_rows
        ft, coh, _, gI, gII = strength
        kn, ks = dom.bond_kn, dom.bond_ks
        with np.errstate(divide="ignore", invalid="ignore"):
            self.dn0 = ft[g] / kn
            self.ds0 = np.where(ks > 0.0, coh[g] / ks, np.inf)
            self.lc_n = np.where(np.isfinite(ft[g]), 2.0 * gI[g] * kn / ft[g] ** 2, 0.0)
            self.lc_s = np.where(np.isfinite(coh[g]) & (ks > 0.0), 2.0 * gII[g] * ks / coh[g] ** 2, 0.0)
        self.damage = np.zeros((dom.bonds_local, 2))

    def describe(self):
        return (f"bonds: lambda = k delta on {self.dom.bonds_local} interfaces, 2 Gauss points each, "
                "softening with fracture energy (cohesive crack, then friction)")

    def _forces(self):
        d = self.dom
        return bond_forces_softening(
            d.q, d.bond_a, d.bond_b, d.bond_normal, d.bond_arm_a, d.bond_arm_b, d.bond_weight, d.bond_kn,
            d.bond_ks, self.length, self.ft, self.coh, self.dn0, self.ds0, self.lc_n, self.lc_s, self.tan_phi, self.damage,
            self.broken, self.slip, self.hgap, self.hstress, self.henergy, d.contrib, d.traction, self.events)

    def pack(self):
        state = super().pack()
        state.bonds["damage"] = self.damage
        return state

    def unpack(self, state):
        super().unpack(state)
        self.damage[:] = state.bonds["damage"]

    @property
    def bond_damage(self):
        """(n_bonds, 2) damage D of each Gauss point (1: cracked through)."""
        return np.where(self.broken >= 1, 1.0, self.damage)

