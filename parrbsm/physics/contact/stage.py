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
from ..stage import PairState, Stage, State, give_back, slot_ranges, spare_array
from .geometry import end_taper, find_edge, gap, keeps_edge, place_vertices, polygon_overlap, tributary_length
from ..timestep import contact_mass_scales
from .geometry import longest_edge, within
from .law import coulomb_law, stored_energy
from .parameters import pair_springs


# no reference counts (numba's _nrt=False; the kernel allocates nothing): they are atomic, and on its
# helpers' array arguments they took 30% of the 10^4-block heap's steps (docs/performance.md)
@njit(cache=True, _nrt=False)
def contact_forces(q, v, vcur, tcur, elen, voff, radius, pa, pb, pslot, hedge, hanchor, hforce, hshear,
                   hdn, hds, htan, henergy, mat, pkn, pks, pmeff, tan_phi, coh, xi, thickness, dt_prev, eps, corner,
                   contrib, bound, work, pdepth, sq, reach_step, couple, nmax, bound_step):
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
    of the contacts that act: the BOUND columns of `bound` (its rows are contrib's) get, per pair
    and block, the pair's part of the block's diagonal 3x3 block (six entries, summed over the
    block's pairs before the absolute values are taken, contact/bound.py) and the absolute row
    sums of the pair's off-diagonal 3x3 block, for K and then for C. An acting contact adds
    K_n b_n b_n^T + K_s b_t b_t^T, b_e = (s e, s_theta (r x e)) on the vertex's block and minus that
    on the edge's (r from each centroid to the vertex, s = M^-1/2 per DOF, 0 where fixed: sq),
    and its dashpot c K_n b_n b_n^T. So does every vertex not in contact within reach_step of the
    other polygon (it can touch during the next step, run/dt.py), at its longest L_c, in any
    direction, max(K_n, K_s) (b_x b_x^T + b_y b_y^T), as absolute row sums (_near_rows); one that
    touches its edge without overlap, or is tapered out at its end, along that edge. Whichever of
    them join, their dashpots share at most 2 xi sqrt(m_eff sum K_n) of the pair's, counted on
    each row at the largest of their unit row sums. A pair's dashpots are shared again when a
    contact comes or goes; the bound follows at the next evaluation.
    couple: a (2, 3, 3) work array (the pair's off-diagonal blocks). Only where bound_step (`bound`
    is left as it is otherwise, BOUND_EVERY: apart from the forces, so that the steps between
    read and write the forces' narrow rows only)."""
    energy = 0.0
    lost = 0.0
    active = 0
    deepest = 0.0
    deep_pair = -1
    linear = q.shape[0] == 6  # linear elements: strain forces in contrib[:, 3:6]
    for p in range(pa.size):
        a, b = pa[p], pb[p]
        ma, mb = mat[a], mat[b]
        kn, ks, meff = pkn[p], pks[p], pmeff[p]
        for r in range(contrib.shape[1]):
            contrib[2 * p, r] = 0.0
            contrib[2 * p + 1, r] = 0.0
        for r in range(BOUND if bound_step else 0):
            bound[2 * p, r] = 0.0
            bound[2 * p + 1, r] = 0.0
        slot = pslot[p]
        nc = 0
        ktot = 0.0
        pdepth[p] = 0.0
        if bound_step:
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
                    if bound_step and (mx - qbx) ** 2 + (my - qby) ** 2 < near2 and \
                            within(vcur, tcur, elen, voff[B], voff[B + 1] - voff[B], mx, my, reach_step):
                        nnear, longest = _keep_near(work, nnear, elen, voff, B, k, oA, nA, longest, thickness,
                                                    mx, my, side, 0.0, 0.0)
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
                        if bound_step:
                            nnear, longest = _keep_near(work, nnear, elen, voff, B, k, oA, nA, longest, thickness,
                                                        mx, my, side, tx, ty)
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
        near_kn = 0.0  # the normal springs of the vertices about to touch (their dashpots' rows: nmax)
        nmax[:] = 0.0
        for i in range(nnear):
            wn = work[work.shape[0] - 1 - i]
            side = int(wn[2])
            A, B = (a, b) if side == 0 else (b, a)
            tL = wn[3]
            near_kn += kn * tL
            if wn[4] == 0.0 and wn[5] == 0.0:  # no edge yet: in any direction
                _near_rows(bound, p, side, A, B, wn[0], wn[1], q, sq, max(kn, ks) * tL, nmax, 0.0, 0.0)
            else:  # touching its edge without overlap: along that edge, as if acting at its longest
                _add_unloaded(bound, couple, p, side, kn * tL, ks * tL, wn[4], wn[5], A, B, wn[0], wn[1], q, sq, nmax)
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
                if bound_step:  # along its edge, as if acting at its untapered length
                    tL = w[10] * thickness
                    near_kn += kn * tL
                    _add_unloaded(bound, couple, p, side, kn * tL, ks * tL, tx, ty, A, B, mx, my, q, sq, nmax)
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
            if bound_step:
                _add_contact(bound, couple, p, side, Kn, Ks, cfac * Kn, tx, ty, A, B, mx, my, q, sq)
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
        if bound_step and near_kn > 0.0 and xi[ma, mb] > 0.0 and math.isfinite(meff):
            # whichever set S of them joins shares at most 2 xi sqrt(m_eff) sum_S K g / sqrt(sum_S K)
            # <= 2 xi sqrt(m_eff sum K) max g of the pair's dashpot, on each row
            cn = 2.0 * xi[ma, mb] * math.sqrt(meff * near_kn)
            for i in range(3):
                bound[2 * p, 15 + i] += cn * nmax[i]
                bound[2 * p + 1, 15 + i] += cn * nmax[3 + i]
        for m in range(2 if bound_step else 0):  # the off-diagonal blocks' row sums, on a (rows) and b (columns)
            for i in range(3):
                ra = 0.0
                rb = 0.0
                for j in range(3):
                    ra += abs(couple[m, i, j])
                    rb += abs(couple[m, j, i])
                bound[2 * p, 9 * m + 6 + i] += ra  # beside the vertices about to touch
                bound[2 * p + 1, 9 * m + 6 + i] += rb
    return energy, lost, active, deepest, deep_pair


# the columns of a contact's bound terms (rows as its contributions'): K's diagonal block (xx, yy,
# tt, xy, xt, yt) and off-diagonal row sums (x, y, t), then C's (contact/bound.py)
BOUND = 18
# the bound is evaluated at every BOUND_EVERY-th step, and at the first after a set-up or rebuild
# (contact/bound.py): it costs as much as the forces of the contacts it counts
BOUND_EVERY = 5
# a vertex within this many times BOUND_EVERY times the largest vertex move of a step since the
# last rebuild (s) of another polygon counts as about to touch: two vertices close by at most 2 s
# a step, 8 s at twice the speed and twice the dt (run/dt.RISE_MAX)
NEAR_STEPS = 8.0


@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact_forces: allocates nothing
def _add_contact(bound, couple, p, side, Kn, Ks, c, tx, ty, A, B, mx, my, q, sq):
    """An acting contact's K_n b_n b_n^T + K_s b_t b_t^T and dashpot c b_n b_n^T (normal
    n = (t_y, -t_x), A the vertex's block, B the edge's) into the bound's columns of pair p: the
    diagonal blocks on a and b, and the off-diagonal blocks couple[0] (springs), couple[1]
    (dashpot), a's DOFs by b's."""
    nx, ny = ty, -tx
    ra_x, ra_y = mx - q[0, A], my - q[1, A]
    rb_x, rb_y = mx - q[0, B], my - q[1, B]
    # b_n, b_t on A (u) and on B (w), scaled by M^-1/2
    un = (nx * sq[0, A], ny * sq[1, A], (ra_x * ny - ra_y * nx) * sq[2, A])
    ut = (tx * sq[0, A], ty * sq[1, A], (ra_x * ty - ra_y * tx) * sq[2, A])
    wn = (-nx * sq[0, B], -ny * sq[1, B], -(rb_x * ny - rb_y * nx) * sq[2, B])
    wt = (-tx * sq[0, B], -ty * sq[1, B], -(rb_x * ty - rb_y * tx) * sq[2, B])
    if side == 1:  # A is b
        un, ut, wn, wt = wn, wt, un, ut
    ra, rb = 2 * p, 2 * p + 1
    for k in range(6):
        i = (0, 1, 2, 0, 0, 1)[k]
        j = (0, 1, 2, 1, 2, 2)[k]
        bound[ra, k] += Kn * un[i] * un[j] + Ks * ut[i] * ut[j]
        bound[rb, k] += Kn * wn[i] * wn[j] + Ks * wt[i] * wt[j]
    for i in range(3):
        for j in range(3):
            couple[0, i, j] += Kn * un[i] * wn[j] + Ks * ut[i] * wt[j]
    if c == 0.0:  # no dashpot: a contact that carries no force now (_add_unloaded), or an undamped pair
        return
    for k in range(6):
        i = (0, 1, 2, 0, 0, 1)[k]
        j = (0, 1, 2, 1, 2, 2)[k]
        bound[ra, 9 + k] += c * un[i] * un[j]
        bound[rb, 9 + k] += c * wn[i] * wn[j]
    for i in range(3):
        for j in range(3):
            couple[1, i, j] += c * un[i] * wn[j]


@njit(cache=True, inline="always")
def _add_unloaded(bound, couple, p, side, Kn, Ks, tx, ty, A, B, mx, my, q, sq, nmax):
    """A contact on its edge that carries no force now (touching without overlap, or tapered out
    past the edge's end) but can within the next steps: its springs as if acting at their longest
    (_add_contact, no dashpot of its own), and its share of the pair's dashpot along the edge's
    normal (_near_rows' nmax)."""
    _add_contact(bound, couple, p, side, Kn, Ks, 0.0, tx, ty, A, B, mx, my, q, sq)
    _near_rows(bound, p, side, A, B, mx, my, q, sq, 0.0, nmax, tx, ty)


@njit(cache=True, inline="always")
def _keep_near(work, nnear, elen, voff, B, k, oA, nA, longest, thickness, mx, my, side, tx, ty):
    """Keeps a vertex about to touch at the end of work, to be counted once the pair's dashpot is
    known: (m, side, t L_c at its longest, its edge's tangent or 0). Returns the new count and
    B's longest edge (found at the first such vertex; -1 before)."""
    if longest < 0.0:
        longest = longest_edge(elen, voff[B], voff[B + 1])
    kp = k - 1 if k > oA else oA + nA - 1
    wn = work[work.shape[0] - nnear - 1]
    wn[0], wn[1], wn[2] = mx, my, side
    wn[3] = 0.5 * min(max(elen[k], elen[kp]), longest) * thickness
    wn[4], wn[5] = tx, ty
    return nnear + 1, longest


@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact_forces: allocates nothing
def _near_rows(bound, p, side, A, B, mx, my, q, sq, K, nmax, tx, ty):
    """A vertex at m that can touch during the next step: its springs, at most K (b_x b_x^T +
    b_y b_y^T) in any direction (K = max(k_n, k_s) t L_c at its longest), added as absolute row
    sums, K |b_i| sum_j |b_j| per direction, to the pair's off-diagonal row sums (a bound of
    their part of each Gershgorin row, |x + y| <= |x| + |y|); and the same rows per unit of
    dashpot into nmax, the largest over the pair's vertices about to touch (a on 0..2, b on
    3..5), along the normal of its edge where it has one (tangent t; the dashpot acts along the
    normal only)."""
    ax, ay = abs(mx - q[0, A]), abs(my - q[1, A])
    bx, by = abs(mx - q[0, B]), abs(my - q[1, B])
    a0, a1, a2 = sq[0, A], sq[1, A], sq[2, A]
    b0, b1, b2 = sq[0, B], sq[1, B], sq[2, B]
    lx = a0 + ay * a2 + b0 + by * b2  # |b_x|_1: e = x moves x and, through r x e = -r_y, the spin
    ly = a1 + ax * a2 + b1 + bx * b2
    ua = (a0 * lx, a1 * ly, a2 * (ay * lx + ax * ly))
    ub = (b0 * lx, b1 * ly, b2 * (by * lx + bx * ly))
    da, db = ua, ub
    if tx != 0.0 or ty != 0.0:  # the dashpot along n = (t_y, -t_x) only
        ra_n = abs((mx - q[0, A]) * (-tx) - (my - q[1, A]) * ty)
        rb_n = abs((mx - q[0, B]) * (-tx) - (my - q[1, B]) * ty)
        na = (abs(ty) * a0, abs(tx) * a1, ra_n * a2)
        nb = (abs(ty) * b0, abs(tx) * b1, rb_n * b2)
        ln = na[0] + na[1] + na[2] + nb[0] + nb[1] + nb[2]
        da = (na[0] * ln, na[1] * ln, na[2] * ln)
        db = (nb[0] * ln, nb[1] * ln, nb[2] * ln)
    if side == 1:  # A is b
        ua, ub = ub, ua
        da, db = db, da
    ra, rb = 2 * p, 2 * p + 1
    for i in range(3):
        if K != 0.0:  # 0 from _add_unloaded, whose springs are in the exact form
            bound[ra, 6 + i] += K * ua[i]
            bound[rb, 6 + i] += K * ub[i]
        nmax[i] = max(nmax[i], da[i])
        nmax[3 + i] = max(nmax[3 + i], db[i])


def bound_due(ctx):
    """Whether this step evaluates the time step's bound: every BOUND_EVERY-th step, and the first
    after the set-up or a rebuild (ctx.bound_due)."""
    return ctx.step % BOUND_EVERY == 0 or ctx.bound_due


@njit(cache=True)
def copy_histories(same, src_start, nslot, pslot, pa, pb, voff, edge, anchor, fn, fs, dn, ds, ft, energy,
                   hedge, hanchor, hforce, hshear, hdn, hds, htan, henergy):
    """The histories of the pairs `same` (this stage's indices) from a packed state whose slots
    start at src_start: slot k of pair p is a's vertex k (its edge on b) for k < n_a, else b's
    (its edge on a); the packed edge is relative to the edge's block. A slot out of contact
    (edge < 0) holds nothing a later step reads (its forces and ledger terms are zero, and its
    anchor is set afresh when it touches: contact_forces), so only its edge is written, and its
    other values are read only where this slot was in contact. One pass, no temporaries (the
    rebuilds' set-up: 0.43 s per rebuild at 10^5 blocks as numpy fancy indexing)."""
    for i in range(same.size):
        p = same[i]
        a, b = pa[p], pb[p]
        na = voff[a + 1] - voff[a]
        for k in range(nslot[p]):
            src, dst = src_start[i] + k, pslot[p] + k
            rel = edge[src]
            if rel < 0:
                if hedge[dst] >= 0:
                    hanchor[dst] = hforce[dst] = hshear[dst] = 0.0
                    hdn[dst] = hds[dst] = htan[dst] = henergy[dst] = 0.0
                hedge[dst] = -1
                continue
            hedge[dst] = voff[b if k < na else a] + rel
            hanchor[dst] = anchor[src]
            hforce[dst] = fn[src]
            hshear[dst] = fs[src]
            hdn[dst] = dn[src]
            hds[dst] = ds[src]
            htan[dst] = ft[src]
            henergy[dst] = energy[src]


@njit(cache=True)
def common_keys(a, b):
    """(i, j) with a[i] == b[j] for the keys both strictly increasing arrays hold, ascending: one
    merge pass (searching one in the other costs log n cache misses a key)."""
    i = np.empty(min(a.size, b.size), np.int64)
    j = np.empty(min(a.size, b.size), np.int64)
    n = 0
    x = y = 0
    while x < a.size and y < b.size:
        if a[x] < b[y]:
            x += 1
        elif a[x] > b[y]:
            y += 1
        else:
            i[n], j[n] = x, y
            n += 1
            x += 1
            y += 1
    return i[:n], j[:n]


@njit(cache=True)
def relative_edges(hedge, pslot, pa, pb, voff):
    """Each slot's contact edge relative to the edge's block, -1 out of contact (pack()): slot k of
    pair p is a's vertex k, its edge on b, for k < n_a, else b's, its edge on a. One pass: at 10^5
    blocks the slots are some 3 million, and numpy's temporaries took 60 ms a rebuild."""
    out = np.empty(hedge.size, np.int64)
    for p in range(pa.size):
        a, b = pa[p], pb[p]
        na = voff[a + 1] - voff[a]
        for s in range(pslot[p], pslot[p + 1]):
            e = hedge[s]
            out[s] = e - voff[b if s - pslot[p] < na else a] if e >= 0 else -1
    return out


OVERLAP_EVERY = 10  # steps between checks of the contacts against the polygons (each costs ~1.5 steps)


@njit(cache=True, _nrt=False)  # no reference counts, as contact_forces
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
        oa, na, ob, nb = voff[a], voff[a + 1] - voff[a], voff[b], voff[b + 1] - voff[b]
        scale = 2.0 * min(radius[a], radius[b])
        # an overlap within pdepth + worst scale cannot be the worst, so its scan stops there (the
        # 10^4-block heap's check: 4.5 ms -> 3.3 ms); one that rounding would still rank is
        # scanned whole, so the result is the full scan's to the bit
        floor = pdepth[p] + worst * scale
        d = polygon_overlap(vcur, tcur, oa, na, ob, nb, floor)
        if d > pdepth[p] and (d - pdepth[p]) / scale > worst:
            if d <= floor:
                d = polygon_overlap(vcur, tcur, oa, na, ob, nb)
            rel = (d - pdepth[p]) / scale
            if d > pdepth[p] and rel > worst:
                worst, pair = rel, p
    return worst, pair


HISTORIES = ("edge", "anchor", "normal_force", "shear_force", "depth", "shear_gap", "tangential_force",
             "stored_energy")  # a slot's history arrays, in the stage's order (hedge ... henergy)


def slot_histories(n):
    """The 8 history arrays of n contact slots: the edge (-1: none), then anchor, normal and shear
    force, delta_n, elastic delta_s, tangential force and stored energy (0), from the spare
    arrays where a released stage left them (physics/stage.spare_array)."""
    return [spare_array(f"contacts/{name}", (n,), np.int64 if name == "edge" else np.float64,
                        -1 if name == "edge" else 0) for name in HISTORIES]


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
        self.nglobal = model.n_global
        plan = dom.pairs
        self.pa, self.pb = plan.a.astype(np.int64), plan.b.astype(np.int64)
        self.keys = dom.gid[self.pa] * self.nglobal + dom.gid[self.pb]
        self.nslot = np.diff(self.voff)[self.pa] + np.diff(self.voff)[self.pb]
        self.pslot = np.concatenate([[0], np.cumsum(self.nslot)]).astype(np.int64)
        # the ledger's history beside the slots' edge, anchor and forces: last delta_n, elastic
        # delta_s, tangential force and stored energy
        (self.hedge, self.hanchor, self.hforce, self.hshear, self.hdn, self.hds, self.htan,
         self.henergy) = slot_histories(int(self.pslot[-1]))
        self.contrib, self.csr_ptr, self.csr_slot = plan.contrib, plan.csr_ptr, plan.csr_slot
        self.bound = plan.bound
        self.pkn, self.pks, self.pmeff = pair_springs(self.pa, self.pb, self.mat, self.E, self.nu, self.hsize,
                                                      self.mcon, tab.joint, tab.kn, tab.ks, tab.penalty,
                                                      self.plane_strain)
        self.sq = contact_mass_scales(model, g)
        self.couple = np.zeros((2, 3, 3))
        self.nmax = np.zeros(6)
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
            t.tan_phi, t.cohesion, t.xi, self.thickness, ctx.dt_prev, self.eps, self.corner, self.contrib, self.bound, self.work,
            self.pdepth, self.sq, NEAR_STEPS * BOUND_EVERY * ctx.vertex_step + self.eps, self.couple, self.nmax,
            bound_due(ctx))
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

    def histories(self):
        """The slots' history arrays, in HISTORIES' order (the edge as this domain numbers it)."""
        return (self.hedge, self.hanchor, self.hforce, self.hshear, self.hdn, self.hds, self.htan, self.henergy)

    def release(self):
        """Leave the slot histories to the next stage (slot_histories): called once this stage's
        state is in its successor, when nothing reads them any more."""
        for name, a in zip(HISTORIES, self.histories()):
            give_back(f"contacts/{name}", a)
        self.hedge = self.hanchor = self.hforce = self.hshear = None
        self.hdn = self.hds = self.htan = self.henergy = None

    def pack(self):
        """Histories per vertex slot with edges relative to the edge's block (domain-independent)."""
        rel = relative_edges(self.hedge, self.pslot, self.pa, self.pb, self.voff)
        return State(pairs=PairState(self.keys, self.nslot, dict(zip(HISTORIES, (rel,) + self.histories()[1:]))))

    def unpack(self, state):
        """Histories of the pairs found in the state (pairs it lacks start untouched); its pairs
        may come as a list of PairStates (kept here, arrived from other ranks), disjoint."""
        parts = state.pairs if isinstance(state.pairs, list) else [state.pairs]
        for hist in parts:
            if hist is None or not hist.keys.size or not self.keys.size:
                continue
            same, src = self._matching(hist.keys)
            if not same.size:
                continue
            h = hist.slots
            copy_histories(same, hist.starts[src], self.nslot, self.pslot, self.pa, self.pb, self.voff,
                           h["edge"], h["anchor"], h["normal_force"], h["shear_force"], h["depth"], h["shear_gap"],
                           h["tangential_force"], h["stored_energy"], self.hedge, self.hanchor, self.hforce,
                           self.hshear, self.hdn, self.hds, self.htan, self.henergy)

    def _matching(self, keys):
        """(this stage's pair indices, indices into keys) of the pairs both hold; keys sorted.
        A part much smaller than this stage's pairs (the pairs that arrived with migrated blocks)
        is searched for in them, not they in it: each pass costs the searched array's size. A
        larger one is merged with them (common_keys) where they are in order, as a plan keeps
        them, else they are searched for in it."""
        # the plan holds pairs in key order; checking that costs a twentieth of a search
        ascending = bool((self.keys[1:] > self.keys[:-1]).all())
        if 8 * keys.size < self.keys.size:
            order = None if ascending else np.argsort(self.keys, kind="stable")
            pos = np.minimum(np.searchsorted(self.keys, keys, sorter=order), self.keys.size - 1)
            if order is not None:
                pos = order[pos]
            src = np.flatnonzero(self.keys[pos] == keys)
            return pos[src], src
        if ascending:
            return common_keys(self.keys, keys)
        pos = np.minimum(np.searchsorted(keys, self.keys), keys.size - 1)
        same = np.flatnonzero(keys[pos] == self.keys)
        return same, pos[same]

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

