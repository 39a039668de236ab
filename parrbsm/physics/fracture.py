"""Fracture: bonds whose Gauss points fail in tension or shear and hand over to contacts."""

import numpy as np
from numba import njit

from .bonds import gauss_gap, gauss_gap_linear, interface_frame, pair_strain_forces, store_pair, strongest_bonds
from .ledger import spring_dissipation
from .stage import Stage, State


@njit(cache=True, _nrt=False)  # no reference counts, as its caller softening.bond_forces_softening: allocates nothing
def retire_released(q, a, b, normal, arm_a, arm_b, w, hgap, hstress, henergy, contrib, traction, k):
    """A retired bond k: no force. In the step after its retirement its points' forces fell to zero
    while the gaps moved on (the trapezoid to the gaps now); what the springs held is lost.
    Returns that loss (0 in the later steps)."""
    lost = 0.0
    if henergy[0] != 0.0 or henergy[1] != 0.0 or hstress[0, 0] != 0.0 or hstress[0, 1] != 0.0 \
            or hstress[1, 0] != 0.0 or hstress[1, 1] != 0.0:
        nx, ny, tx, ty, ca, sa, cb, sb = interface_frame(q, a, b, normal)
        for g in range(2):
            if q.shape[0] == 6:
                _, _, _, _, dn, ds = gauss_gap_linear(q, a, b, arm_a[g], arm_b[g], ca, sa, cb, sb, nx, ny, tx, ty)
            else:
                _, _, _, _, dn, ds = gauss_gap(q, a, b, arm_a[g], arm_b[g], ca, sa, cb, sb, nx, ny, tx, ty)
            lost += spring_dissipation(w * hstress[g, 0], w * hstress[g, 1], henergy[g],
                                       hgap[g, 0], hgap[g, 1], 0.0, 0.0, 0.0, dn, ds)
            henergy[g] = hstress[g, 0] = hstress[g, 1] = 0.0
    for r in range(contrib.shape[1]):
        contrib[2 * k, r] = 0.0
        contrib[2 * k + 1, r] = 0.0
    traction[k, 0, 0] = traction[k, 0, 1] = traction[k, 1, 0] = traction[k, 1, 1] = 0.0
    return lost


@njit(cache=True, inline="always")
def point_forces(w, sig, tau, dn, ds, nx, ny, tx, ty, rax, ray, rbx, rby):
    """A Gauss point's traction (sigma, tau) as the force w (sigma n + tau t) on block a and its
    moments on a and b, each with the rotating-frame term -1/2 dW/dphi (d(delta_n)/dphi = delta_s,
    d(delta_s)/dphi = -delta_n). Returns (l_x, l_y, M_a, M_b)."""
    lx = w * (sig * nx + tau * tx)
    ly = w * (sig * ny + tau * ty)
    frame = -0.5 * w * (sig * ds - tau * dn)
    return lx, ly, rax * ly - ray * lx + frame, -(rbx * ly - rby * lx) + frame


@njit(cache=True, inline="always")
def book_point(k, g, w, sig, tau, eg, dn, ds, hgap, hstress, henergy):
    """What Gauss point g of bond k dissipated over the step (physics/ledger.spring_dissipation
    with the forces w sigma, w tau and stored energy eg), and its history set to this step's."""
    lost = spring_dissipation(w * hstress[k, g, 0], w * hstress[k, g, 1], henergy[k, g], hgap[k, g, 0],
                              hgap[k, g, 1], w * sig, w * tau, eg, dn, ds)
    hgap[k, g, 0], hgap[k, g, 1] = dn, ds
    hstress[k, g, 0], hstress[k, g, 1] = sig, tau
    henergy[k, g] = eg
    return lost


@njit(cache=True, inline="always")
def record_break(events, nev, k, g, mode):
    """Break number nev (bond k, point g, mode) into the events buffer while it has room; the
    count goes on past it, so the stage can find them all. Returns nev + 1."""
    if nev < events.shape[0]:
        events[nev, 0] = k
        events[nev, 1] = g
        events[nev, 2] = mode
    return nev + 1


@njit(cache=True, inline="always")
def retire_when_free(broken, k, dn_g0, dn_g1, slid):
    """Retire bond k (broken = 2 on both points; returns 1) once both points are broken and it
    has opened along its whole length (the opening at the edge's ends, extrapolated from the
    Gauss points at -+L/(2 sqrt 3)) or a point slid by more than half its length."""
    mid, half = 0.5 * (dn_g0 + dn_g1), 0.5 * np.sqrt(3.0) * (dn_g1 - dn_g0)
    opened = mid - abs(half) > 0.0
    if broken[k, 0] >= 1 and broken[k, 1] >= 1 and (opened or slid > 0):
        broken[k, 0] = broken[k, 1] = 2
        return 1
    return 0


@njit(cache=True)
def bond_forces_fracture(q, la, lb, normal, arm_a, arm_b, weight, kn, ks, length, ft, coh, tan_phi, broken,
                         slip, hgap, hstress, henergy, contrib, traction, events):
    """bond_forces with failure at the Gauss points (tension positive):
        tension cut-off  sigma >= f_t,   Mohr-Coulomb  |tau| >= c - sigma tan(phi).
    A broken Gauss point keeps only a frictional contact: sigma = k_n min(delta_n, 0),
    |tau| <= -sigma tan(phi) with the slip kept in `slip`; a bond with both points broken is
    retired (broken = 2 on both) and left to the contact stage once it has opened along its whole
    length (no force on either side, so the hand-over is continuous) or slid by more than half
    its length. New breaks are written to events
    (bond, gauss point, mode 1 tension / 2 shear). Returns (spring energy, dissipated energy,
    number of events, number of bonds retired).

    The dissipated energy is booked per Gauss point as the contacts book theirs,
    physics/ledger.spring_dissipation with the forces w sigma, w tau over the gaps and the stored
    energy w (sigma delta_n + tau (delta_s - slip))/2. That covers a
    break (the energy the spring held at the step before, and what the step put in, not the
    trial energy of a spring that never held it) and the friction of broken points, second order.
    The history (hgap: delta_n, delta_s; hstress: sigma, tau; henergy) is the last evaluation's."""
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
            sig = kn[k] * dn
            tau = ks[k] * (ds - slip[k, g])
            if broken[k, g] == 0:
                mode = 0
                if sig >= ft[k]:
                    mode = 1
                elif abs(tau) >= coh[k] - sig * tan_phi[k]:
                    mode = 2
                if mode > 0:
                    broken[k, g] = 1
                    nev = record_break(events, nev, k, g, mode)
                    if sig > 0.0:
                        sig = 0.0
                    cap = -sig * tan_phi[k]
                    if abs(tau) > cap:
                        tau = cap if tau > 0.0 else -cap
                    slip[k, g] = ds - tau / ks[k] if ks[k] > 0.0 else ds
            else:
                if sig > 0.0:
                    sig = 0.0
                cap = -sig * tan_phi[k]
                if abs(tau) > cap:
                    tnew = cap if tau > 0.0 else -cap
                    slip[k, g] = ds - tnew / ks[k]
                    tau = tnew
            traction[k, g, 0] = sig
            traction[k, g, 1] = tau
            lx, ly, dma, dmb = point_forces(w, sig, tau, dn, ds, nx, ny, tx, ty, rax, ray, rbx, rby)
            if linear:
                pair_strain_forces(contrib, k, g, lx, ly, ca, sa, cb, sb, arm_a, arm_b)
            fax += lx
            fay += ly
            ma += dma
            mb += dmb
            eg = 0.5 * w * (sig * dn + tau * (ds - slip[k, g]))
            energy += eg
            lost += book_point(k, g, w, sig, tau, eg, dn, ds, hgap, hstress, henergy)  # the docstring's ledger
        retired += retire_when_free(broken, k, dn_g0, dn_g1, slid)
        store_pair(contrib, k, fax, fay, ma, mb)
    return energy, lost, nev, retired


class FractureBondStage(Stage):
    """The bond stage of a scene whose materials have strengths: bonds break and hand over to
    contacts; every break is recorded (time, bond, Gauss point, mode)."""
    name = "bonds"

    def strongest(self, gids, n=2):
        return strongest_bonds(self.dom, gids, n)

    def __init__(self, dom, strength, length):
        self.dom = dom
        self.length = length[dom.bond_rows].copy()
        ft, coh, tp = strength[:3]
        self.ft, self.coh, self.tan_phi = ft[dom.bond_rows].copy(), coh[dom.bond_rows].copy(), tp[dom.bond_rows].copy()
        self.broken = np.zeros((dom.bonds_local, 2), dtype=np.int8)
        self.slip = np.zeros((dom.bonds_local, 2))
        # the ledger's history per Gauss point: last (delta_n, delta_s), (sigma, tau), stored energy
        self.hgap = np.zeros((dom.bonds_local, 2, 2))
        self.hstress = np.zeros((dom.bonds_local, 2, 2))
        self.henergy = np.zeros((dom.bonds_local, 2))
        self.events = np.zeros((max(64, dom.bonds_local // 8), 3), dtype=np.int64)
        self.breaks = []  # (time, global bond id, gauss point, mode)

    def describe(self):
        return (f"bonds: lambda = k delta on {self.dom.bonds_local} interfaces, 2 Gauss points each, "
                "breaking by tension cut-off and Mohr-Coulomb")

    def _forces(self):
        d = self.dom
        return bond_forces_fracture(
            d.q, d.bond_a, d.bond_b, d.bond_normal, d.bond_arm_a, d.bond_arm_b, d.bond_weight, d.bond_kn,
            d.bond_ks, self.length, self.ft, self.coh, self.tan_phi, self.broken, self.slip, self.hgap,
            self.hstress, self.henergy, d.contrib, d.traction, self.events)

    def __call__(self, ctx):
        d = self.dom
        e, lost, nev, retired = self._forces()
        ctx.ledger[1] += e
        ctx.work[4] -= lost  # the springs' energy at the breaks, and friction on broken Gauss points
        if nev:
            if nev > self.events.shape[0]:  # more breaks in one step than the buffer: find them all
                self.events = np.zeros((2 * nev, 3), dtype=np.int64)
            for k, g, mode in self.events[:min(nev, self.events.shape[0])]:
                self.breaks.append((ctx.time, int(d.bond_gid[k]), int(g), int(mode)))
        if retired:  # their blocks may touch now: new contact pairs from the next step on
            ctx.rebuild_requested = True

    def holding(self):
        """Bonds not yet retired keep their blocks out of contact."""
        return self.broken[:, 0] < 2

    def pack(self):
        breaks = np.array(self.breaks, dtype=float).reshape(-1, 4)
        return State(bonds={"broken": self.broken, "slip": self.slip, "gap": self.hgap, "stress": self.hstress,
                            "energy": self.henergy}, values={"breaks": (breaks, "rows")})

    def unpack(self, state):
        self.broken[:] = state.bonds["broken"]
        self.slip[:] = state.bonds["slip"]
        self.hgap[:], self.hstress[:], self.henergy[:] = (state.bonds[k] for k in ("gap", "stress", "energy"))
        self.breaks = [(float(t), int(k), int(g), int(m)) for t, k, g, m in state.values["breaks"]]

    @property
    def intact(self):
        """Intact Gauss points per local bond (2 whole, 0 retired)."""
        return (2 - np.minimum(self.broken, 1).sum(axis=1)).astype(np.int8)

    @property
    def bond_damage(self):
        """(n_bonds, 2) damage of each Gauss point: 1 broken, 0 intact (brittle)."""
        return (self.broken >= 1).astype(float)

    @property
    def retired(self):
        return self.broken[:, 0] == 2
