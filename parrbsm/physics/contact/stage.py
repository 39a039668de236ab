"""Contact stage: loose blocks touch through vertex-to-edge contacts (the paper's Figure 2).

Each step, for every candidate pair of the domain (the broad phase, broadphase.py, is run at
rebuilds by the parallel layer and arrives with the domain), every vertex of either block is
tracked against the other block's edges (geometry.py), and the forces of the vertex contacts come
from the contact law (law.py) with the pair's parameters (parameters.py). The forces at the vertex
m on edge e act on A at m and the opposite on B, plus the end taper's force along the edge (the
taper is part of the contact's potential, W = (k_n dn^2 + k_s ds^2) t L_c f / 2).
"""

import math

import numpy as np
from numba import njit

from ..element import point_velocity, strain_forces_at
from ..ledger import spring_dissipation
from ..stage import PairState, Stage, State, slot_ranges
from .geometry import end_taper, find_edge, gap, keeps_edge, place_vertices, polygon_overlap, tributary_length
from ..timestep import contact_mass_scales
from .geometry import longest_edge, within
from .law import coulomb_law, stored_energy
from .parameters import pair_springs


@njit(cache=True)
def contact_forces(q, v, vcur, tcur, elen, voff, radius, pa, pb, pslot, hedge, hanchor, hforce, hshear,
                   hdn, hds, htan, henergy, mat, pkn, pks, pmeff, tan_phi, coh, xi, thickness, dt_prev, eps, corner,
                   contrib, work, pdepth, sq, reach_step, couple):
    """Vertex-to-edge contact forces of every candidate pair into contrib[2p] (on a) and
    contrib[2p + 1] (on b); updates the history (edge, anchor, forces) per vertex slot. Edge
    indices in the history are the domain's vertex indices of the edge's first vertex; pdepth[p]
    gets the pair's deepest delta_n (0 without a contact).

    The energy ledger, per slot, is physics/ledger.spring_dissipation over the gaps delta_n,
    delta_s, with F_t the shear spring's force less the end taper's and
    E = K_n delta_n^2/2 + K_s delta_s^2/2. What it books is dissipated: friction
    (second order in dt, where booking F_s x slip is first order), the dashpots, the changes of
    K with the contact length, and the energy of a contact formed overlapping or let go loaded
    (their jumps, booked here). The history (hdn, hds, htan, henergy) is the last evaluation's
    delta_n, elastic delta_s, F_t and E; a new contact starts from delta_n^{n-1} = delta_n^n +
    v_n dt^{n-1} (where its vertex was a step ago), unloaded.
    Returns (elastic energy, dissipated energy this step, number of active contacts, deepest
    penetration delta_n / (2 R) of the smaller block of its pair, that pair's index).

    The time step's bound (run/dt.py), DOF-level Gershgorin on M^-1/2 K M^-1/2 and M^-1/2 C M^-1/2
    of the contacts that act: the columns from BOUND of contrib get, per pair and block, the
    pair's part of the block's diagonal 3x3 block (six entries, summed over the block's pairs
    before the absolute values are taken, contact/bound.py) and the absolute row sums of the
    pair's off-diagonal 3x3 block, for K and then for C. An acting contact adds
    K_n b_n b_n^T + K_s b_t b_t^T, b_e = (s e, s_theta (r x e)) on the vertex's block and minus that
    on the edge's (r from each centroid to the vertex, s = M^-1/2 per DOF, 0 where fixed: sq),
    and its dashpot c K_n b_n b_n^T. So does every vertex not in contact within reach_step of the
    other polygon (it can touch during the next step, run/dt.py), at its longest L_c, along the
    edge it touches where it has one, else in any direction, max(K_n, K_s) (b_x b_x^T + b_y b_y^T),
    with a dashpot of at most its share
    of the pair's 2 xi sqrt(m_eff K_pair) once it joins (_near_dashpot). A pair's dashpots
    are shared again when a contact comes or goes; the bound follows a step later.
    couple: a (2, 3, 3) work array (the pair's off-diagonal blocks)."""
    energy = 0.0
    lost = 0.0
    active = 0
    deepest = 0.0
    deep_pair = -1
    kcol = contrib.shape[1] - BOUND
    linear = q.shape[0] == 6  # linear elements: strain forces in contrib[:, 3:6]
    for p in range(pa.size):
        a, b = pa[p], pb[p]
        ma, mb = mat[a], mat[b]
        kn, ks, meff = pkn[p], pks[p], pmeff[p]
        for r in range(contrib.shape[1]):
            contrib[2 * p, r] = 0.0
            contrib[2 * p + 1, r] = 0.0
        slot = pslot[p]
        nc = 0
        ktot = 0.0
        pdepth[p] = 0.0
        couple[:] = 0.0
        nnear = 0  # vertices about to touch, kept from the end of work
        for side in range(2):
            A, B = (a, b) if side == 0 else (b, a)
            oA, nA = voff[A], voff[A + 1] - voff[A]
            reach2 = (radius[B] + eps) ** 2
            near2 = (radius[B] + reach_step) ** 2
            qbx, qby = q[0, B], q[1, B]
            longest = -1.0  # B's longest edge, found when a vertex first comes near it
            for k in range(oA, oA + nA):
                s = slot
                slot += 1
                mx, my = vcur[k, 0], vcur[k, 1]
                was = hedge[s]
                e = was
                if was >= 0:  # in contact: keep the edge or let go
                    if not keeps_edge(vcur, tcur, elen, was, mx, my, eps, corner):
                        e = -1
                elif (mx - qbx) ** 2 + (my - qby) ** 2 < reach2:  # within reach: does it enter B?
                    e = find_edge(vcur, tcur, elen, oA, nA, k, voff[B], voff[B + 1] - voff[B], was, mx, my, eps,
                                  corner)
                    if e >= 0:  # a new contact: its anchor is the vertex's foot on the edge
                        hanchor[s] = ((mx - vcur[e, 0]) * tcur[e, 0] + (my - vcur[e, 1]) * tcur[e, 1]) / tcur[e, 2]
                if e != was:  # stores only on change: most slots are far apart and stay so
                    hedge[s] = e  # >= 0: the contact edge; <= -2: the edge that separated them
                if e < 0:
                    if was >= 0:
                        # let go: its force fell to zero over this step, while the vertex moved to
                        # where it is now against the edge it left (the trapezoid to the gap now);
                        # whatever the springs still held is lost (a cohesive contact's shear)
                        gn, gs = gap(vcur, was, hanchor[s] * tcur[was, 2], tcur[was, 0], tcur[was, 1], mx, my)
                        lost += spring_dissipation(hforce[s], htan[s], henergy[s], hdn[s], hds[s],
                                                   0.0, 0.0, 0.0, gn, gs)
                        hforce[s] = 0.0
                        hshear[s] = 0.0
                        hdn[s] = hds[s] = htan[s] = henergy[s] = 0.0
                    if (mx - qbx) ** 2 + (my - qby) ** 2 < near2 and \
                            within(vcur, tcur, elen, voff[B], voff[B + 1] - voff[B], mx, my, reach_step):
                        if longest < 0.0:
                            longest = longest_edge(elen, voff[B], voff[B + 1])
                        kp = k - 1 if k > oA else oA + nA - 1
                        tL = 0.5 * min(max(elen[k], elen[kp]), longest) * thickness
                        _count_near(contrib, couple, p, side, A, B, mx, my, q, sq, tL, kn, ks, 0.0, 0.0)
                        nnear += 1  # its dashpot once the pair's is known
                        wn = work[work.shape[0] - nnear]
                        wn[0], wn[1], wn[2], wn[3], wn[4], wn[5] = mx, my, side, kn * tL, 0.0, 0.0
                    continue
                tx, ty = tcur[e, 0], tcur[e, 1]
                if coh[ma, mb] == 0.0:
                    # touching without overlap carries no force: the anchor just follows the vertex
                    dn, ds = gap(vcur, e, hanchor[s] * tcur[e, 2], tx, ty, mx, my)
                    if dn <= 0.0:
                        hanchor[s] += ds / tcur[e, 2]
                        if was >= 0:
                            lost += spring_dissipation(hforce[s], htan[s], henergy[s], hdn[s], hds[s],
                                                       0.0, 0.0, 0.0, dn, ds)
                            hforce[s] = 0.0
                            hshear[s] = 0.0
                        hdn[s], hds[s], htan[s], henergy[s] = dn, 0.0, 0.0, 0.0
                        if longest < 0.0:
                            longest = longest_edge(elen, voff[B], voff[B + 1])
                        kp = k - 1 if k > oA else oA + nA - 1
                        tL = 0.5 * min(max(elen[k], elen[kp]), longest) * thickness
                        _count_near(contrib, couple, p, side, A, B, mx, my, q, sq, tL, kn, ks, tx, ty)
                        nnear += 1  # its dashpot once the pair's is known
                        wn = work[work.shape[0] - nnear]
                        wn[0], wn[1], wn[2], wn[3], wn[4], wn[5] = mx, my, side, kn * tL, tx, ty
                        continue
                # relative velocity of the material points of A and B at m (v^{n-1/2})
                if q.shape[0] == 6:  # linear elements: the strain rates move the points too
                    dn_now = (my - vcur[e, 1]) * tx - (mx - vcur[e, 0]) * ty
                    vax, vay = point_velocity(q, v, A, mx, my)
                    vbx, vby = point_velocity(q, v, B, mx + dn_now * ty, my - dn_now * tx)
                    rvx, rvy = vax - vbx, vay - vby
                else:
                    rvx = (v[0, A] - v[2, A] * (my - q[1, A])) - (v[0, B] - v[2, B] * (my - q[1, B]))
                    rvy = (v[1, A] + v[2, A] * (mx - q[0, A])) - (v[1, B] + v[2, B] * (mx - q[0, B]))
                Lc = tributary_length(vcur, tcur, elen, oA, nA, k, e)
                w = work[nc]
                w[0], w[1], w[2], w[3] = mx, my, tx, ty
                w[5] = rvx * ty - rvy * tx  # relative velocity along the outward normal: separating > 0
                w[6] = side
                w[7] = s
                w[9] = 1.0 if was < 0 else 0.0  # formed this step: no history yet
                w[10] = Lc
                u = (mx - vcur[e, 0]) * tx + (my - vcur[e, 1]) * ty
                f, rising = end_taper(u, elen[e], corner)
                w[4] = Lc * f
                w[8] = rising * Lc / (2.0 * corner)  # d(L_c f)/du
                ktot += kn * thickness * w[4]
                nc += 1
        # the pair's dashpots share c = 2 xi sqrt(m_eff K_pair) in proportion to their stiffness
        cfac = 2.0 * xi[ma, mb] * math.sqrt(meff / ktot) if (ktot > 0.0 and xi[ma, mb] > 0.0) else 0.0
        for i in range(nnear):
            wn = work[work.shape[0] - 1 - i]
            side = int(wn[2])
            A, B = (a, b) if side == 0 else (b, a)
            _near_dashpot(contrib, couple, p, side, A, B, wn[0], wn[1], q, sq, wn[3], ktot, xi[ma, mb], meff, wn[4],
                          wn[5])
        for c in range(nc):
            w = work[c]
            mx, my, tx, ty, Lc, vn = w[0], w[1], w[2], w[3], w[4], w[5]
            side, s = int(w[6]), int(w[7])
            A, B = (a, b) if side == 0 else (b, a)
            Kn = kn * thickness * Lc
            Ks = ks * thickness * Lc
            dn, ds0 = gap(vcur, hedge[s], hanchor[s] * tcur[hedge[s], 2], tx, ty, mx, my)
            if w[9] > 0.0:  # formed this step: a step ago its vertex was v_n dt further out, unloaded
                dn_prev, ds_prev, fn_prev, ft_prev, e_prev = dn + vn * dt_prev, ds0, 0.0, 0.0, 0.0
            else:
                dn_prev, ds_prev, fn_prev, ft_prev, e_prev = hdn[s], hds[s], hforce[s], htan[s], henergy[s]
            if Kn <= 0.0:  # tapered out past an edge's end (it may taper in again: counted near)
                tL = w[10] * thickness
                _count_near(contrib, couple, p, side, A, B, mx, my, q, sq, tL, kn, ks, tx, ty)
                _near_dashpot(contrib, couple, p, side, A, B, mx, my, q, sq, kn * tL, ktot, xi[ma, mb], meff, tx, ty)
                lost += spring_dissipation(fn_prev, ft_prev, e_prev, dn_prev, ds_prev, 0.0, 0.0, 0.0, dn, ds0)
                hforce[s] = 0.0
                hshear[s] = 0.0
                hdn[s], hds[s], htan[s], henergy[s] = dn, 0.0, 0.0, 0.0
                continue
            fn, fs, ds, slip, friction, viscous = coulomb_law(dn, ds0, vn, Kn, Ks, cfac, tan_phi[ma, mb],
                                                              coh[ma, mb] * thickness * Lc, dt_prev)
            if slip != 0.0:
                hanchor[s] += slip / tcur[hedge[s], 2]
            en, es = stored_energy(dn, ds, Kn, Ks)
            energy += en
            if dn > 0.0:
                pdepth[p] = max(pdepth[p], dn)
                rel = dn / (2.0 * min(radius[a], radius[b]))
                if rel > deepest:
                    deepest, deep_pair = rel, p
            energy += es
            hforce[s] = fn
            hshear[s] = fs
            active += 1
            # the taper's own force along the edge, -dW/du: W = (k_n dn^2 + k_s ds^2) t L_c f / 2
            ft = -0.5 * thickness * (kn * (dn * dn if dn > 0.0 else 0.0) + ks * ds * ds) * w[8]
            # the ledger (see the docstring): what the blocks put in and the springs did not keep
            lost += spring_dissipation(fn_prev, ft_prev, e_prev, dn_prev, ds_prev, fn, fs - ft, en + es, dn, ds0)
            hdn[s], hds[s], htan[s], henergy[s] = dn, ds, fs - ft, en + es
            _add_spring(contrib, couple, p, side, 0, Kn, ty, -tx, A, B, mx, my, q, sq)
            _add_spring(contrib, couple, p, side, 0, Ks, tx, ty, A, B, mx, my, q, sq)
            if cfac > 0.0:
                _add_spring(contrib, couple, p, side, 1, cfac * Kn, ty, -tx, A, B, mx, my, q, sq)
            fx = fn * ty - (fs - ft) * tx
            fy = -fn * tx - (fs - ft) * ty
            ia = 2 * p + (0 if side == 0 else 1)
            ib = 2 * p + (1 if side == 0 else 0)
            contrib[ia, 0] += fx
            contrib[ia, 1] += fy
            contrib[ia, 2] += (mx - q[0, A]) * fy - (my - q[1, A]) * fx
            contrib[ib, 0] -= fx
            contrib[ib, 1] -= fy
            contrib[ib, 2] -= (mx - q[0, B]) * fy - (my - q[1, B]) * fx
            if linear:  # linear elements: the force's work on their strains,
                # on B the normal force at the vertex's foot on the edge, the material point whose
                # motion with B's strain changes delta_n (n_in = (-t_y, t_x), the vertex dn inside),
                # and the shear force at the anchor's mirror c - delta_n n_in, where B's strain rate
                # D does the work F_s delta_n n.D t that the turning, stretching edge gives delta_s
                # (the spin's part acts at the vertex, as for rigid blocks)
                strain_forces_at(contrib, ia, fx, fy, q, A, mx, my)
                fnx, fny = fn * ty, -fn * tx
                strain_forces_at(contrib, ib, -fnx, -fny, q, B, mx + dn * ty, my - dn * tx)
                e = hedge[s]
                an = hanchor[s] * tcur[e, 2]
                strain_forces_at(contrib, ib, fnx - fx, fny - fy, q, B, vcur[e, 0] + an * tx + dn * ty,
                                 vcur[e, 1] + an * ty - dn * tx)
        for m in range(2):  # the off-diagonal blocks' absolute row sums, on a (rows) and on b (columns)
            for i in range(3):
                ra = 0.0
                rb = 0.0
                for j in range(3):
                    ra += abs(couple[m, i, j])
                    rb += abs(couple[m, j, i])
                contrib[2 * p, kcol + 9 * m + 6 + i] = ra
                contrib[2 * p + 1, kcol + 9 * m + 6 + i] = rb
    return energy, lost, active, deepest, deep_pair


# the columns of a contact contribution after the forces: K's diagonal block (xx, yy, tt, xy, xt, yt)
# and off-diagonal row sums (x, y, t), then C's (contact/bound.py)
BOUND = 18
# a vertex within this many times the largest vertex move of a step since the last rebuild of another
# polygon counts as about to touch: four steps at twice the speed and twice the dt (run/dt.RISE_MAX)
NEAR_STEPS = 8.0


@njit(cache=True, inline="always")
def _add_spring(contrib, couple, p, side, m, K, ex, ey, A, B, mx, my, q, sq):
    """K b b^T of a spring along e at the vertex m (A: the vertex's block, B: the edge's) into the
    bound's columns of pair p (m = 0: stiffness, 1: dashpot): its diagonal blocks on a and b and
    its off-diagonal block, couple[m] (a's DOFs by b's)."""
    base = contrib.shape[1] - BOUND + 9 * m
    u0, u1 = ex * sq[0, A], ey * sq[1, A]
    u2 = ((mx - q[0, A]) * ey - (my - q[1, A]) * ex) * sq[2, A]
    w0, w1 = -ex * sq[0, B], -ey * sq[1, B]
    w2 = -((mx - q[0, B]) * ey - (my - q[1, B]) * ex) * sq[2, B]
    if side == 1:  # A is b
        u0, u1, u2, w0, w1, w2 = w0, w1, w2, u0, u1, u2
    for r, x0, x1, x2 in ((2 * p, u0, u1, u2), (2 * p + 1, w0, w1, w2)):
        contrib[r, base] += K * x0 * x0
        contrib[r, base + 1] += K * x1 * x1
        contrib[r, base + 2] += K * x2 * x2
        contrib[r, base + 3] += K * x0 * x1
        contrib[r, base + 4] += K * x0 * x2
        contrib[r, base + 5] += K * x1 * x2
    for i, ui in ((0, u0), (1, u1), (2, u2)):
        couple[m, i, 0] += K * ui * w0
        couple[m, i, 1] += K * ui * w1
        couple[m, i, 2] += K * ui * w2


@njit(cache=True)
def _count_near(contrib, couple, p, side, A, B, mx, my, q, sq, tL, kn, ks, tx, ty):
    """A vertex at m that can touch during the next step, its contact's springs at K = k t L_c
    (tL: t L_c): along its edge's normal and tangent where it has one (tangent t), else in any
    direction, max(k_n, k_s) tL (b_x b_x^T + b_y b_y^T)."""
    if tx == 0.0 and ty == 0.0:
        K = max(kn, ks) * tL
        _add_spring(contrib, couple, p, side, 0, K, 1.0, 0.0, A, B, mx, my, q, sq)
        _add_spring(contrib, couple, p, side, 0, K, 0.0, 1.0, A, B, mx, my, q, sq)
    else:
        _add_spring(contrib, couple, p, side, 0, kn * tL, ty, -tx, A, B, mx, my, q, sq)
        _add_spring(contrib, couple, p, side, 0, ks * tL, tx, ty, A, B, mx, my, q, sq)


@njit(cache=True)
def _near_dashpot(contrib, couple, p, side, A, B, mx, my, q, sq, Kn, ktot, xi, meff, tx, ty):
    """Its dashpot (along the normal where it has an edge, else in any direction): joining the
    pair's acting springs ktot, its share of the pair's c = 2 xi sqrt(m_eff K_pair) is
    2 xi sqrt(m_eff) K / sqrt(ktot + K), at most that at its stiffest K_n (the others' shares
    only fall)."""
    if xi <= 0.0 or not math.isfinite(meff):
        return
    c = 2.0 * xi * math.sqrt(meff) * Kn / math.sqrt(ktot + Kn)
    if tx == 0.0 and ty == 0.0:
        _add_spring(contrib, couple, p, side, 1, c, 1.0, 0.0, A, B, mx, my, q, sq)
        _add_spring(contrib, couple, p, side, 1, c, 0.0, 1.0, A, B, mx, my, q, sq)
    else:
        _add_spring(contrib, couple, p, side, 1, c, ty, -tx, A, B, mx, my, q, sq)


@njit(cache=True)
def copy_histories(same, src_start, nslot, pslot, pa, pb, voff, edge, anchor, fn, fs, dn, ds, ft, energy,
                   hedge, hanchor, hforce, hshear, hdn, hds, htan, henergy):
    """The histories of the pairs `same` (this stage's indices) from a packed state whose slots
    start at src_start: slot k of pair p is a's vertex k (its edge on b) for k < n_a, else b's
    (its edge on a); the packed edge is relative to the edge's block. One pass, no temporaries
    (the rebuilds' set-up: 0.43 s per rebuild at 10^5 blocks as numpy fancy indexing)."""
    for i in range(same.size):
        p = same[i]
        a, b = pa[p], pb[p]
        na = voff[a + 1] - voff[a]
        for k in range(nslot[p]):
            src, dst = src_start[i] + k, pslot[p] + k
            rel = edge[src]
            hedge[dst] = voff[b if k < na else a] + rel if rel >= 0 else -1
            hanchor[dst] = anchor[src]
            hforce[dst] = fn[src]
            hshear[dst] = fs[src]
            hdn[dst] = dn[src]
            hds[dst] = ds[src]
            htan[dst] = ft[src]
            henergy[dst] = energy[src]


OVERLAP_EVERY = 10  # steps between checks of the contacts against the polygons (each costs ~1.5 steps)


@njit(cache=True)
def unresisted_overlap(vcur, tcur, voff, radius, pa, pb, pdepth):
    """The check of the contacts against the polygons themselves: per candidate pair, the overlap
    of the two polygons (polygon_overlap, from the vertices alone) less the deepest delta_n its
    contacts carry; returns the largest / (2 R) of the smaller block, and its pair. Where the
    contacts hold every vertex on the right edge this is <= 0 (a contact's delta_n along its
    edge's normal is at least the polygons' overlap); a vertex held by the wrong edge, or by none,
    shows as an overlap no force resists."""
    worst, pair = 0.0, -1
    for p in range(pa.size):
        a, b = pa[p], pb[p]
        d = polygon_overlap(vcur, tcur, voff[a], voff[a + 1] - voff[a], voff[b], voff[b + 1] - voff[b])
        if d > pdepth[p]:
            rel = (d - pdepth[p]) / (2.0 * min(radius[a], radius[b]))
            if rel > worst:
                worst, pair = rel, p
    return worst, pair


class ContactStage(Stage):
    """Narrow phase and forces every step, over the candidate pairs the domain brought."""
    name = "contacts"
    assembly_name = "contact"

    def __init__(self, model, dom):
        self.dom = dom
        tab = model.contacts
        g = dom.rows
        counts = np.diff(model.offsets)[g]
        self.voff = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        take = np.repeat(model.offsets[g], counts) + slot_ranges(counts)
        rel = model.relative_vertices
        self.vrel = np.ascontiguousarray(rel[take]) if dom.n_local else np.zeros((0, 2))
        self.radius = model.radius[g].copy()
        self.elen = model.edge_length[take].copy()
        self.vcur = np.zeros_like(self.vrel)
        self.tcur = np.ones((self.vrel.shape[0], 3))  # unit tangent, and the edge's stretch (1: rigid)
        self.mat = model.material[g].copy()
        self.E, self.nu = model.E[g].copy(), model.nu[g].copy()
        self.hsize = 0.5 * np.sqrt(model.area[g])
        constrained = (~model.free[:, g]).any(axis=0)
        self.mcon = np.where(constrained, np.inf, model.mass[0, g])
        self.tab = tab
        self.plane_strain = model.case["model"]["formulation"] == "plane_strain"
        self.thickness = model.case["model"]["thickness"]
        self.margin = model.contact_margin
        self.eps = 1e-9 * model.size
        self.corner = 0.01 * model.size  # "near a corner": within 1% of the block size of two edges
        self.work = np.zeros((2 * int(counts.max()) if dom.n_local else 1, 11))
        self.nglobal = model.nblocks
        plan = dom.pairs
        self.pa, self.pb = plan.a.astype(np.int64), plan.b.astype(np.int64)
        self.keys = g[self.pa] * self.nglobal + g[self.pb]
        self.nslot = np.diff(self.voff)[self.pa] + np.diff(self.voff)[self.pb]
        self.pslot = np.concatenate([[0], np.cumsum(self.nslot)]).astype(np.int64)
        n = int(self.pslot[-1])
        self.hedge = np.full(n, -1, np.int64)
        self.hanchor, self.hforce, self.hshear = np.zeros(n), np.zeros(n), np.zeros(n)
        # the ledger's history: last delta_n, elastic delta_s, tangential force and stored energy
        self.hdn, self.hds, self.htan, self.henergy = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        self.contrib, self.csr_ptr, self.csr_slot = plan.contrib, plan.csr_ptr, plan.csr_slot
        self.pkn, self.pks, self.pmeff = pair_springs(self.pa, self.pb, self.mat, self.E, self.nu, self.hsize,
                                                      self.mcon, tab.joint, tab.kn, tab.ks, tab.penalty,
                                                      self.plane_strain)
        self.sq = contact_mass_scales(model, g)
        self.couple = np.zeros((2, 3, 3))
        self.count = 0
        self.deepest = 0.0  # this step's deepest penetration / (2 R) of the smaller block
        self.deep = -1      # and the index of its pair
        self.pdepth = np.zeros(self.pa.size)  # each pair's deepest delta_n this step
        self.unresisted = 0.0  # this step's largest overlap no contact carries / (2 R), and its pair
        self.missed = -1

    def describe(self):
        return (f"contacts: vertex-to-edge, Coulomb friction, {self.pa.size} candidate pairs here "
                f"(broad phase margin {self.margin:.3g} m, rebuilt when a vertex moves margin/2)")

    def __call__(self, ctx):
        d = self.dom
        t = self.tab
        place_vertices(d.q, self.vrel, self.voff, self.elen, self.vcur, self.tcur, d.n_local)
        e, lost, n, self.deepest, self.deep = contact_forces(
            d.q, d.v, self.vcur, self.tcur, self.elen, self.voff, self.radius, self.pa, self.pb, self.pslot,
            self.hedge, self.hanchor, self.hforce, self.hshear, self.hdn, self.hds, self.htan, self.henergy,
            self.mat, self.pkn, self.pks, self.pmeff,
            t.tan_phi, t.cohesion, t.xi, self.thickness, ctx.dt_prev, self.eps, self.corner, self.contrib, self.work,
            self.pdepth, self.sq, NEAR_STEPS * ctx.vertex_step + self.eps, self.couple)
        if ctx.step % OVERLAP_EVERY == 0:
            self.unresisted, self.missed = unresisted_overlap(self.vcur, self.tcur, self.voff, self.radius, self.pa,
                                                              self.pb, self.pdepth)
        ctx.unresisted = self.unresisted
        ctx.max_unresisted = max(ctx.max_unresisted, self.unresisted)
        ctx.ledger[1] += e
        if ctx.step > 0:  # at step 0 the springs' energy is the initial state's, counted in E^0 by the checks
            ctx.work[3] -= lost  # friction, dashpots, the booked jumps of the springs
        self.count = n
        ctx.deepest = self.deepest
        if self.deepest > ctx.penetration:
            ctx.penetration = self.deepest

    @property
    def deep_pair(self):
        """Global ids of the pair with this step's deepest penetration (None without one)."""
        g = self.dom.gid
        return (int(g[self.pa[self.deep]]), int(g[self.pb[self.deep]])) if self.deep >= 0 else None

    @property
    def missed_pair(self):
        """Global ids of the pair with this step's largest unresisted overlap (None without one)."""
        g = self.dom.gid
        return (int(g[self.pa[self.missed]]), int(g[self.pb[self.missed]])) if self.missed >= 0 else None

    def strongest(self, gids, n=2):
        """(force, label) of the n strongest contacts touching the blocks gids (instability reports)."""
        g = self.dom.gid
        want = np.isin(g[self.pa], gids) | np.isin(g[self.pb], gids)
        out = []
        for p in np.flatnonzero(want):
            s0, s1 = self.pslot[p], self.pslot[p + 1]
            f = float(np.abs(self.hforce[s0:s1]).max()) if s1 > s0 else 0.0
            if f > 0 or not np.isfinite(f):
                out.append((f if np.isfinite(f) else np.inf, f"contact {g[self.pa[p]]}-{g[self.pb[p]]} (F_n {f:.3g} N)"))
        return sorted(out, key=lambda x: -x[0])[:n]

    # -- state: the pairs' histories ---------------------------------------------------------------

    def pack(self):
        """Histories per vertex slot with edges relative to the edge's block (domain-independent)."""
        na = np.diff(self.voff)[self.pa]
        k = slot_ranges(self.nslot)
        edge_block = np.where(k < np.repeat(na, self.nslot), np.repeat(self.pb, self.nslot),
                              np.repeat(self.pa, self.nslot))
        rel = np.where(self.hedge >= 0, self.hedge - self.voff[edge_block], -1)
        pairs = PairState(self.keys, self.nslot, {"edge": rel, "anchor": self.hanchor, "normal_force": self.hforce,
                                                  "shear_force": self.hshear, "depth": self.hdn,
                                                  "shear_gap": self.hds, "tangential_force": self.htan,
                                                  "stored_energy": self.henergy})
        return State(pairs=pairs)

    def unpack(self, state):
        """Histories of the pairs found in the state (pairs it lacks start untouched); its pairs
        may come as a list of PairStates (kept here, arrived from other ranks), disjoint."""
        parts = state.pairs if isinstance(state.pairs, list) else [state.pairs]
        for hist in parts:
            if hist is None or not hist.keys.size or not self.keys.size:
                continue
            pos = np.minimum(np.searchsorted(hist.keys, self.keys), hist.keys.size - 1)
            same = np.flatnonzero(hist.keys[pos] == self.keys)
            if not same.size:
                continue
            h = hist.slots
            copy_histories(same, hist.starts[pos[same]], self.nslot, self.pslot, self.pa, self.pb, self.voff,
                           h["edge"], h["anchor"], h["normal_force"], h["shear_force"], h["depth"], h["shear_gap"],
                           h["tangential_force"], h["stored_energy"], self.hedge, self.hanchor, self.hforce,
                           self.hshear, self.hdn, self.hds, self.htan, self.henergy)

    def snapshot(self):
        """Active contacts of own pairs: (blocks gid (n, 2), point, outward normal on the vertex's
        block, normal force, shear force); the vertex belongs to blocks[:, 0]."""
        d = self.dom
        act = np.flatnonzero(self.hedge >= 0)
        pair = np.searchsorted(self.pslot, act, side="right") - 1
        a, b = self.pa[pair], self.pb[pair]
        k = act - self.pslot[pair]  # slot within the pair: a's vertices, then b's
        na = np.diff(self.voff)[a]
        vertex_on_b = k >= na
        first = np.where(vertex_on_b, b, a)
        second = np.where(vertex_on_b, a, b)
        vertex = self.voff[first] + np.where(vertex_on_b, k - na, k)
        edge = self.hedge[act]
        # geometry of the last evaluation (vcur, tcur hold the current step's positions)
        point = self.vcur[vertex]
        normal = np.stack([self.tcur[edge, 1], -self.tcur[edge, 0]], axis=1)
        keep = np.minimum(a, b) < d.n_own
        blocks = np.stack([d.gid[first], d.gid[second]], axis=1)[keep]
        return blocks, point[keep], normal[keep], self.hforce[act][keep], self.hshear[act][keep]

