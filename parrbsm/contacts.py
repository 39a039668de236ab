"""Contact stage: loose blocks touch through vertex-to-edge contacts (Cundall 1971, the paper's
Figure 2), Coulomb friction, optional normal damping from a restitution coefficient.

Vertex m of block A against edge (b1, b2) of block B, t = (b2 - b1)/L_b, c the contact point on
the edge (the paper's delta_n, delta_s):
    delta_n = (y_m - y_c)(x_b2 - x_b1)/L_b - (x_m - x_c)(y_b2 - y_b1)/L_b   (> 0: penetration)
    delta_s = (x_m - x_c)(x_b2 - x_b1)/L_b + (y_m - y_c)(y_b2 - y_b1)/L_b
c is the anchor: the foot of m on the edge when the contact formed, carried with B, so delta_s is
the shear displacement since then (the shear history of the contact). Forces at m:
    F_n = K_n delta_n - c_n v_n >= 0 (no tension; the pair's dashpots add up to
          c = 2 xi sqrt(m_eff K_pair), xi = -ln e / sqrt(pi^2 + ln^2 e) for restitution e),   F_s = K_s delta_s, |F_s| <= tan(phi) F_n + c L_c t
and when the cap is reached the anchor slides so that K_s delta_s equals it (Coulomb slip).
K = k t L_c with k per unit area (Pa/m) and L_c half the overlap of the vertex's adjacent edge
with the contact edge: an edge-to-edge contact is two vertex contacts, one at each end of the
overlap, and carries k t L_overlap. Where a vertex of each block sits at the same end (aligned
faces), each is at the end of the other's edge and the end taper (below) gives each half.

Which edge (the rule that keeps vertex-to-vertex and near-parallel cases well defined, in place of
corner rounding): a contact keeps its edge while the vertex stays within eps of it and its foot
within r = 1% of the block size of the edge's ends, its stiffness tapering linearly from full at
r inside an end to zero at r outside (half at the end itself), so a vertex passing from an edge to
the next collinear one, or off a corner, hands its force over continuously; a new contact takes the shallowest edge, except that near a corner of B (several edges
within 1% of the block size of the shallowest) the edge most antiparallel to one of A's edges at
the vertex wins, so faces meet faces: two aligned blocks touching corner on corner press on
their common face and are never pushed apart through the edge they only graze.
"""

import math
import time

import numpy as np
from numba import njit

from .interfaces import block_edges


@njit(cache=True)
def candidate_pairs(q, radius, margin, active, n):
    """Pairs (i < j) of the first n blocks whose bounding circles come within margin (cell grid,
    O(n)); `active[i]` false excludes pairs of two inactive (fixed) blocks."""
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    rmax = 0.0
    xmin, ymin, xmax, ymax = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        rmax = max(rmax, radius[i])
        xmin, xmax = min(xmin, q[0, i]), max(xmax, q[0, i])
        ymin, ymax = min(ymin, q[1, i]), max(ymax, q[1, i])
    cell = 2.0 * rmax + margin
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    while nx * ny > 4 * n + 16:  # sparse scenes: fewer, larger cells
        cell *= 2.0
        nx = int((xmax - xmin) / cell) + 1
        ny = int((ymax - ymin) / cell) + 1
    cid = np.empty(n, dtype=np.int64)
    count = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        cx = int((q[0, i] - xmin) / cell)
        cy = int((q[1, i] - ymin) / cell)
        cid[i] = cy * nx + cx
        count[cid[i] + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    order = np.empty(n, dtype=np.int64)
    fill = count[:-1].copy()
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    out = np.empty((16 * n, 2), dtype=np.int64)
    k = 0
    for i in range(n):
        cx, cy = cid[i] % nx, cid[i] // nx
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                x, y = cx + dx, cy + dy
                if x < 0 or y < 0 or x >= nx or y >= ny:
                    continue
                c = y * nx + x
                for kk in range(count[c], count[c + 1]):
                    j = order[kk]
                    if j <= i or not (active[i] or active[j]):
                        continue
                    d = math.hypot(q[0, j] - q[0, i], q[1, j] - q[1, i])
                    if d < radius[i] + radius[j] + margin:
                        if k == out.shape[0]:
                            grown = np.empty((2 * out.shape[0], 2), dtype=np.int64)
                            grown[:k] = out[:k]
                            out = grown
                        out[k, 0] = i
                        out[k, 1] = j
                        k += 1
    return out[:k]


@njit(cache=True)
def place_vertices(q, vrel, voff, elen, vcur, tcur, n):
    """Current vertices of the first n blocks, x = x_c + R(theta) X, and the unit tangent of the
    edge leaving each vertex (edge lengths never change: the blocks are rigid)."""
    for b in range(n):
        c, s = math.cos(q[2, b]), math.sin(q[2, b])
        o, e = voff[b], voff[b + 1]
        for k in range(o, e):
            x, y = vrel[k, 0], vrel[k, 1]
            vcur[k, 0] = q[0, b] + c * x - s * y
            vcur[k, 1] = q[1, b] + s * x + c * y
        for k in range(o, e):
            k1 = k + 1 if k + 1 < e else o
            tcur[k, 0] = (vcur[k1, 0] - vcur[k, 0]) / elen[k]
            tcur[k, 1] = (vcur[k1, 1] - vcur[k, 1]) / elen[k]


@njit(cache=True)
def _depth(vcur, tcur, j, mx, my):
    """Distance of m inside the line of edge j (positive inside a CCW polygon): the paper's
    delta_n = (y_m - y_b1) t_x - (x_m - x_b1) t_y."""
    return tcur[j, 0] * (my - vcur[j, 1]) - tcur[j, 1] * (mx - vcur[j, 0])


@njit(cache=True)
def _overlap(vcur, tcur, elen, j, ax, ay, bx, by):
    """Length of the projection of segment a-b onto edge j."""
    ua = (ax - vcur[j, 0]) * tcur[j, 0] + (ay - vcur[j, 1]) * tcur[j, 1]
    ub = (bx - vcur[j, 0]) * tcur[j, 0] + (by - vcur[j, 1]) * tcur[j, 1]
    L = elen[j]
    return abs(min(max(ub, 0.0), L) - min(max(ua, 0.0), L))


@njit(cache=True)
def _tributary_length(vcur, tcur, elen, oA, nA, k, j):
    """Half the overlap, along B's edge j, of the edge of A at vertex k that lies along it (the
    vertex's share of an edge-to-edge contact; never below a tenth of the shorter of the two)."""
    kp = oA + (k - oA - 1) % nA
    kn = oA + (k - oA + 1) % nA
    tx, ty = tcur[j, 0], tcur[j, 1]
    # the edge ending at k runs along -t_prev, the one leaving k along t_k
    sp = abs(tcur[kp, 0] * ty - tcur[kp, 1] * tx)
    sn = abs(tcur[k, 0] * ty - tcur[k, 1] * tx)
    w, lw = (kp, elen[kp]) if sp <= sn else (kn, elen[k])
    ov = _overlap(vcur, tcur, elen, j, vcur[k, 0], vcur[k, 1], vcur[w, 0], vcur[w, 1])
    return max(0.5 * ov, 0.1 * min(lw, elen[j]))


@njit(cache=True)
def _stored_shear(vcur, tcur, elen, oA, nA, k, e, fs, ks, thickness, corner):
    """Elastic energy fs^2 / (2 K_s) of vertex k's shear spring on edge e (tapered as in contact_forces)."""
    Lc = _tributary_length(vcur, tcur, elen, oA, nA, k, e)
    u = (vcur[k, 0] - vcur[e, 0]) * tcur[e, 0] + (vcur[k, 1] - vcur[e, 1]) * tcur[e, 1]
    f = min(1.0, max(0.0, 0.5 + min(u, elen[e] - u) / (2.0 * corner)))
    Ks = ks * thickness * Lc * f
    return 0.5 * fs * fs / Ks if Ks > 0.0 else 0.0


@njit(cache=True)
def _entry_edge(vcur, tcur, elen, oA, nA, k, oB, nB, corner):
    """Edge of B for a new contact of vertex k of A (inside B): the shallowest edge, except that
    among edges within `corner` of the shallowest the one that faces an edge of A at the vertex
    (antiparallel, weighted by how much of that edge of A lies along it) wins. A vertex at B's
    corner is thus never pushed out through the neighbouring edge it only grazes."""
    mx, my = vcur[k, 0], vcur[k, 1]
    kp = oA + (k - oA - 1) % nA
    kn = oA + (k - oA + 1) % nA
    dmin = np.inf
    for j in range(oB, oB + nB):
        dmin = min(dmin, _depth(vcur, tcur, j, mx, my))
    best, score, bestd = -1, -np.inf, np.inf
    for j in range(oB, oB + nB):
        d = _depth(vcur, tcur, j, mx, my)
        if d > dmin + corner:
            continue
        tx, ty = tcur[j, 0], tcur[j, 1]
        # facing: A's edge into k runs along t_kp, B's edge must run against it (and so for k's own)
        sc = 0.0
        anti = -(tcur[kp, 0] * tx + tcur[kp, 1] * ty)
        if anti > 0.0:
            sc = max(sc, anti * _overlap(vcur, tcur, elen, j, mx, my, vcur[kp, 0], vcur[kp, 1]))
        anti = -(tcur[k, 0] * tx + tcur[k, 1] * ty)
        if anti > 0.0:
            sc = max(sc, anti * _overlap(vcur, tcur, elen, j, mx, my, vcur[kn, 0], vcur[kn, 1]))
        if sc > score * (1.0 + 1e-9) + 1e-300 or (abs(sc - score) <= 1e-9 * abs(score) + 1e-300 and d < bestd):
            best, score, bestd = j, sc, d
    return best


@njit(cache=True)
def pair_springs(pa, pb, mat, E, nu, hsize, mcon, joint, kn_t, ks_t, pen, plane_strain):
    """Spring constants per unit area (Pa/m) and effective mass of each candidate pair: the joint's
    k_n, k_s, or Kawai's constants from the two blocks' E, nu and h = h_a + h_b (h = half the
    square root of the block's area), times the penalty factor; a fixed block has infinite mass."""
    n = pa.size
    kn_out, ks_out, meff = np.empty(n), np.empty(n), np.empty(n)
    for p in range(n):
        a, b = pa[p], pb[p]
        ma, mb = mat[a], mat[b]
        if joint[ma, mb]:
            kn = kn_t[ma, mb]
            ks = ks_t[ma, mb]
        else:
            h = hsize[a] + hsize[b]
            Eab = (E[a] * hsize[a] + E[b] * hsize[b]) / h
            nab = (nu[a] * hsize[a] + nu[b] * hsize[b]) / h
            if plane_strain:
                kn = (1.0 - nab) * Eab / ((1.0 + nab) * (1.0 - 2.0 * nab) * h)
            else:
                kn = Eab / ((1.0 - nab * nab) * h)
            ks = Eab / ((1.0 + nab) * h)
        kn_out[p] = kn * pen[ma, mb]
        ks_out[p] = ks * pen[ma, mb]
        meff[p] = 1.0 / (1.0 / mcon[a] + 1.0 / mcon[b])
    return kn_out, ks_out, meff


@njit(cache=True)
def contact_forces(q, v, vcur, tcur, elen, voff, radius, pa, pb, pslot, hedge, hanchor, hforce, hshear,
                   mat, pkn, pks, pmeff, tan_phi, coh, xi, thickness, dt, eps, corner, contrib, work):
    """Vertex-to-edge contact forces of every candidate pair into contrib[2p] (on a) and
    contrib[2p + 1] (on b); updates the history (edge, anchor) per vertex slot. Edge indices in
    the history are global vertex indices of the edge's first vertex.
    Returns (elastic energy, dissipated energy this step, number of active contacts, deepest
    penetration delta_n / (2 R) of the smaller block of its pair, that pair's index)."""
    energy = 0.0
    lost = 0.0
    active = 0
    deepest = 0.0
    deep_pair = -1
    for p in range(pa.size):
        a, b = pa[p], pb[p]
        ma, mb = mat[a], mat[b]
        kn, ks, meff = pkn[p], pks[p], pmeff[p]
        for r in range(6):
            contrib[2 * p + r // 3, r % 3] = 0.0
        slot = pslot[p]
        nc = 0
        ktot = 0.0
        for side in range(2):
            A, B = (a, b) if side == 0 else (b, a)
            oA, nA = voff[A], voff[A + 1] - voff[A]
            oB, nB = voff[B], voff[B + 1] - voff[B]
            reach2 = (radius[B] + eps) ** 2
            qbx, qby = q[0, B], q[1, B]
            for k in range(oA, oA + nA):
                s = slot
                slot += 1
                mx, my = vcur[k, 0], vcur[k, 1]
                e = hedge[s]
                was = e
                if e >= 0:
                    d = _depth(vcur, tcur, e, mx, my)
                    u = (mx - vcur[e, 0]) * tcur[e, 0] + (my - vcur[e, 1]) * tcur[e, 1]
                    if d <= -eps or u < -corner or u > elen[e] + corner:
                        e = -1
                elif (mx - qbx) ** 2 + (my - qby) ** 2 < reach2:
                    # test the edge that separated them last time first (hedge = -2 - its index)
                    first = -e - 2 if e <= -2 else 0
                    if first >= nB:
                        first = 0
                    inside = True
                    for jj in range(nB):
                        j = oB + (first + jj) % nB
                        if _depth(vcur, tcur, j, mx, my) <= -eps:
                            inside = False
                            e = -2 - (j - oB)
                            break
                    if inside:
                        e = _entry_edge(vcur, tcur, elen, oA, nA, k, oB, nB, corner)
                        e = e if e >= 0 else -1
                        if e >= 0:
                            hanchor[s] = (mx - vcur[e, 0]) * tcur[e, 0] + (my - vcur[e, 1]) * tcur[e, 1]
                if e != was:  # stores only on change: most slots are far apart and stay so
                    hedge[s] = e  # >= 0: the contact edge; <= -2: the edge that separated them
                if e < 0:
                    if was >= 0:
                        if hshear[s] != 0.0:
                            # a cohesive contact that opens loses its shear spring's energy: to the
                            # dissipated work, as a bond that breaks (friction alone leaves none)
                            lost += _stored_shear(vcur, tcur, elen, oA, nA, k, was, hshear[s], ks, thickness, corner)
                        hforce[s] = 0.0
                        hshear[s] = 0.0
                    continue
                tx, ty = tcur[e, 0], tcur[e, 1]
                if coh[ma, mb] == 0.0:
                    # touching without overlap carries no force: the anchor just follows the vertex
                    cx, cy = vcur[e, 0] + hanchor[s] * tx, vcur[e, 1] + hanchor[s] * ty
                    if (my - cy) * tx - (mx - cx) * ty <= 0.0:
                        hanchor[s] += (mx - cx) * tx + (my - cy) * ty
                        if was >= 0:
                            hforce[s] = 0.0
                            hshear[s] = 0.0
                        continue
                # relative velocity of the material points of A and B at m (v^{n-1/2})
                rvx = (v[0, A] - v[2, A] * (my - q[1, A])) - (v[0, B] - v[2, B] * (my - q[1, B]))
                rvy = (v[1, A] + v[2, A] * (mx - q[0, A])) - (v[1, B] + v[2, B] * (mx - q[0, B]))
                Lc = _tributary_length(vcur, tcur, elen, oA, nA, k, e)
                w = work[nc]
                w[0], w[1], w[2], w[3] = mx, my, tx, ty
                w[5] = rvx * ty - rvy * tx  # relative velocity along the outward normal: separating > 0
                w[6] = side
                w[7] = s
                # taper over +-corner at the edge's ends: a vertex passing from one edge to the
                # next (or off a corner) hands over its stiffness continuously, as a rounded corner would
                u = (mx - vcur[e, 0]) * tx + (my - vcur[e, 1]) * ty
                near = min(u, elen[e] - u)
                taper = 0.5 + near / (2.0 * corner)
                w[4] = Lc * min(1.0, max(0.0, taper))
                # d(L_c f)/du inside the taper: the tapered spring's energy is a potential too
                w[8] = 0.0
                if 0.0 < taper < 1.0:
                    w[8] = Lc / (2.0 * corner) if u < elen[e] - u else -Lc / (2.0 * corner)
                ktot += kn * thickness * w[4]
                nc += 1
        # the pair's dashpots share c = 2 xi sqrt(m_eff K_pair) in proportion to their stiffness
        cfac = 2.0 * xi[ma, mb] * math.sqrt(meff / ktot) if (ktot > 0.0 and xi[ma, mb] > 0.0) else 0.0
        for c in range(nc):
            w = work[c]
            mx, my, tx, ty, Lc, vn = w[0], w[1], w[2], w[3], w[4], w[5]
            side, s = int(w[6]), int(w[7])
            A, B = (a, b) if side == 0 else (b, a)
            e = hedge[s]
            cx, cy = vcur[e, 0] + hanchor[s] * tx, vcur[e, 1] + hanchor[s] * ty
            dn = (my - cy) * tx - (mx - cx) * ty
            ds = (mx - cx) * tx + (my - cy) * ty
            Kn = kn * thickness * Lc
            Ks = ks * thickness * Lc
            if Kn <= 0.0:
                hforce[s] = 0.0
                hshear[s] = 0.0
                continue
            fel = Kn * dn if dn > 0.0 else 0.0
            fn = fel - cfac * Kn * vn
            if dn <= 0.0 or fn < 0.0:
                fn = max(fn, 0.0) if dn > 0.0 else 0.0
            fs = Ks * ds
            cap = tan_phi[ma, mb] * fn + coh[ma, mb] * thickness * Lc
            if abs(fs) > cap:
                fs_new = cap if fs > 0.0 else -cap
                ds_new = fs_new / Ks if Ks > 0.0 else 0.0
                lost += abs(fs_new * (ds - ds_new))  # friction work over the slip
                hanchor[s] += ds - ds_new
                fs, ds = fs_new, ds_new
            lost -= (fn - fel) * vn * dt  # viscous power -c_n v_n^2 < 0
            if dn > 0.0:
                energy += 0.5 * Kn * dn * dn
                rel = dn / (2.0 * min(radius[a], radius[b]))
                if rel > deepest:
                    deepest, deep_pair = rel, p
            energy += 0.5 * Ks * ds * ds
            hforce[s] = fn
            hshear[s] = fs
            active += 1
            # the taper's own force along the edge, -dW/du: W = (k_n dn^2 + k_s ds^2) t L_c f / 2
            ft = -0.5 * thickness * (kn * (dn * dn if dn > 0.0 else 0.0) + ks * ds * ds) * w[8]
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
    return energy, lost, active, deepest, deep_pair


@njit(cache=True)
def max_drift(q, qref, radius, n):
    """Largest vertex displacement since the last rebuild, bounded by |dx_c| + R |d theta|."""
    best = 0.0
    for i in range(n):
        best = max(best, math.hypot(q[0, i] - qref[0, i], q[1, i] - qref[1, i])
                   + radius[i] * abs(q[2, i] - qref[2, i]))
    return best


@njit(cache=True)
def boxes_overlap(q, vrel, voff, pairs, margin):
    """Keep the circle pairs whose axis-aligned boxes (current vertices) come within margin."""
    n = voff.size - 1
    box = np.empty((n, 4))
    for b in range(n):
        c, s = math.cos(q[2, b]), math.sin(q[2, b])
        x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
        for k in range(voff[b], voff[b + 1]):
            x = q[0, b] + c * vrel[k, 0] - s * vrel[k, 1]
            y = q[1, b] + s * vrel[k, 0] + c * vrel[k, 1]
            x0, x1 = min(x0, x), max(x1, x)
            y0, y1 = min(y0, y), max(y1, y)
        box[b, 0], box[b, 1], box[b, 2], box[b, 3] = x0, y0, x1, y1
    keep = np.zeros(pairs.shape[0], dtype=np.bool_)
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        keep[p] = (box[i, 0] <= box[j, 2] + margin and box[j, 0] <= box[i, 2] + margin
                   and box[i, 1] <= box[j, 3] + margin and box[j, 1] <= box[i, 3] + margin)
    return keep


@njit(cache=True)
def max_step(v, radius, n, dt):
    """Largest distance a vertex moves in one step: (|v| + |omega| R) dt."""
    best = 0.0
    for i in range(n):
        best = max(best, (math.hypot(v[0, i], v[1, i]) + abs(v[2, i]) * radius[i]) * dt)
    return best


class ContactStage:
    """Broad phase at rebuild steps (a vertex moved more than margin/2, or a bond broke through),
    narrow phase and forces every step."""
    name = "contacts"
    assembly_name = "contact"

    def __init__(self, model, dom, dt):
        self.dom = dom
        tab = model.contacts
        n = dom.n_local
        g = dom.gid
        owner = np.repeat(np.arange(model.nblocks), np.diff(model.offsets))
        rel = model.vertices - model.centroid[owner]
        counts = np.diff(model.offsets)[g]
        self.voff = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        take = np.repeat(model.offsets[g], counts) + _ranges(counts)
        self.vrel = np.ascontiguousarray(rel[take]) if n else np.zeros((0, 2))
        r = np.hypot(self.vrel[:, 0], self.vrel[:, 1]) if n else np.zeros(0)
        self.radius = np.maximum.reduceat(r, self.voff[:-1]) if n else np.zeros(0)
        _, _, nxt = block_edges(self.vrel, self.voff)
        self.elen = np.hypot(*(self.vrel[nxt] - self.vrel).T) if n else np.zeros(0)
        self.vcur = np.zeros_like(self.vrel)
        self.tcur = np.zeros_like(self.vrel)
        self.mat = model.material[g].copy()
        self.E, self.nu = model.E[g].copy(), model.nu[g].copy()
        self.hsize = 0.5 * np.sqrt(model.area[g])
        constrained = (~model.free[:, g]).any(axis=0)
        self.mcon = np.where(constrained, np.inf, model.mass[0, g])
        self.active = ~constrained
        self.tab = tab
        self.plane_strain = model.case["model"]["formulation"] == "plane_strain"
        self.thickness = model.case["model"]["thickness"]
        self.size = model.size
        self.margin = tab.margin if tab.margin is not None else 0.2 * self.size
        self.eps = 1e-9 * self.size
        self.corner = 0.01 * self.size  # "near a corner": within 1% of the block size of two edges
        self.dt = dt
        self.work = np.zeros((2 * int(counts.max()) if n else 1, 9))
        self.bonded_keys = np.zeros(0, np.int64)
        self.corner_keys = np.zeros(0, np.int64)
        self.nglobal = model.nblocks
        self.pairs = np.zeros((0, 2), np.int64)
        self.keys = np.zeros(0, np.int64)
        self.pslot = np.zeros(1, np.int64)
        self.hedge = np.zeros(0, np.int64)
        self.hanchor = np.zeros(0)
        self.hforce = np.zeros(0)
        self.hshear = np.zeros(0)
        self.contrib = np.zeros((0, 3))
        self.csr_ptr = np.zeros(dom.n_own + 1, np.int64)
        self.csr_slot = np.zeros(0, np.int64)
        self.qref = dom.q[:3].copy()
        self.rebuilds = 0
        self.count = 0
        self.need_rebuild = True
        self.rebuild_next = False  # a bond retired this step: new pairs from the next step on
        self.distributed = dom.pairs is not None  # pairs come from the decomposition (MPI)
        self.deepest = 0.0  # this step's deepest penetration / (2 R) of the smaller block
        self.deep = -1      # and the index of its pair
        self.penetration_limit = model.case["checks"]["penetration"]
        self.time_detect = 0.0   # wall time in the broad phase (rebuilds)
        self.time_forces = 0.0   # wall time in the narrow phase and forces

    def set_bonded(self, a_gid, b_gid):
        """Pairs held by intact bonds: no contact between them, nor between two blocks that only
        share a corner while a third block is bonded to both (diagonal neighbours in a lattice)."""
        self.bonded_keys = np.sort(a_gid * self.nglobal + b_gid)
        self.bonded_count = bond_graph(a_gid, b_gid, self.nglobal)
        if self.rebuilds:
            self.rebuild_next = True  # during a step: takes effect at the next step, on any rank count
        else:
            self.need_rebuild = True

    def set_corner_pairs(self, model):
        """Pairs of blocks that share a reference vertex but no bond (gid keys, sorted)."""
        _, vid = np.unique(model.vertices, axis=0, return_inverse=True)
        vid = vid.ravel()
        owner = np.repeat(np.arange(model.nblocks), np.diff(model.offsets))
        order = np.lexsort((owner, vid))
        v, o = vid[order], owner[order]
        starts = np.flatnonzero(np.r_[True, v[1:] != v[:-1]])
        sizes = np.diff(np.r_[starts, len(v)])
        keys = []
        for size in range(2, int(sizes.max(initial=1)) + 1):
            sel = starts[sizes == size]
            for i in range(size):
                for j in range(i + 1, size):
                    x, y = o[sel + i], o[sel + j]
                    keys.append(np.minimum(x, y) * self.nglobal + np.maximum(x, y))
        keys = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
        self.corner_keys = keys[np.isin(keys, self.bonded_keys, invert=True)]

    def strongest(self, gids, n=2):
        """(force, label) of the n strongest contacts touching the blocks gids (instability reports)."""
        d = self.dom
        out = []
        want = set(int(g) for g in gids)
        for p in range(self.pa.size):
            a, b = int(d.gid[self.pa[p]]), int(d.gid[self.pb[p]])
            if a in want or b in want:
                s0, s1 = self.pslot[p], self.pslot[p + 1]
                f = float(np.abs(self.hforce[s0:s1]).max()) if s1 > s0 else 0.0
                if f > 0 or not np.isfinite(f):
                    out.append((f if np.isfinite(f) else np.inf, f"contact {a}-{b} (F_n {f:.3g} N)"))
        return sorted(out, key=lambda x: -x[0])[:n]

    def describe(self):
        return (f"contacts: vertex-to-edge, Coulomb friction, broad phase on a cell grid "
                f"(margin {self.margin:.3g} m, rebuilt when a vertex moves margin/2)")

    def rebuild(self):
        d = self.dom
        pairs = candidate_pairs(d.q, self.radius, self.margin, self.active, d.n_local)
        pairs = pairs[boxes_overlap(d.q, self.vrel, self.voff, pairs, self.margin)]
        g = d.gid
        lo, hi = np.minimum(g[pairs[:, 0]], g[pairs[:, 1]]), np.maximum(g[pairs[:, 0]], g[pairs[:, 1]])
        keys = lo * self.nglobal + hi
        if self.bonded_keys.size:
            pos = np.minimum(np.searchsorted(self.bonded_keys, keys), self.bonded_keys.size - 1)
            keep = self.bonded_keys[pos] != keys
            if self.corner_keys.size:
                pos = np.minimum(np.searchsorted(self.corner_keys, keys), self.corner_keys.size - 1)
                corner = np.flatnonzero(self.corner_keys[pos] == keys)
                hi = keys[corner] % self.nglobal
                keep[corner[held_by_a_common_neighbour(self.bonded_count, lo[corner], hi)]] = False
            pairs, keys, lo = pairs[keep], keys[keep], lo[keep]
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        # a = the block of lower global id
        first_is_lo = g[pairs[order, 0]] == lo[order]
        pa = np.where(first_is_lo, pairs[order, 0], pairs[order, 1])
        pb = np.where(first_is_lo, pairs[order, 1], pairs[order, 0])
        nslot = np.diff(self.voff)[pa] + np.diff(self.voff)[pb]
        pslot = np.concatenate([[0], np.cumsum(nslot)]).astype(np.int64)
        hedge = np.full(pslot[-1], -1, np.int64)
        hanchor = np.zeros(pslot[-1])
        hforce = np.zeros(pslot[-1])
        old_shear, self.hshear = self.hshear, np.zeros(pslot[-1])
        if self.keys.size and keys.size:
            pos = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
            same = np.flatnonzero(self.keys[pos] == keys)
            if same.size:
                old = pos[same]
                lens = nslot[same]
                src = np.repeat(self.pslot[old], lens) + _ranges(lens)
                dst = np.repeat(pslot[same], lens) + _ranges(lens)
                hedge[dst], hanchor[dst], hforce[dst] = self.hedge[src], self.hanchor[src], self.hforce[src]
                self.hshear[dst] = old_shear[src]
        self.pa, self.pb, self.keys, self.pslot = pa.astype(np.int64), pb.astype(np.int64), keys, pslot
        self.hedge, self.hanchor, self.hforce = hedge, hanchor, hforce
        self._layout()
        self._springs()
        self.qref = d.q[:3].copy()
        self.rebuilds += 1
        self.need_rebuild = False

    def _layout(self):
        """Force slots of the pairs, and per own block its pairs ordered by the partner's global
        id (keys are sorted), for the assembly in global order."""
        d, g = self.dom, self.dom.gid
        self.contrib = np.zeros((2 * len(self.pa), 3))
        blk = np.concatenate([self.pa, self.pb])
        slot = np.concatenate([2 * np.arange(len(self.pa)), 2 * np.arange(len(self.pa)) + 1])
        partner = np.concatenate([g[self.pb], g[self.pa]])
        own = blk < d.n_own
        blk, slot, partner = blk[own], slot[own], partner[own]
        o = np.lexsort((partner, blk))
        self.csr_slot = slot[o].astype(np.int64)
        self.csr_ptr = np.concatenate([[0], np.cumsum(np.bincount(blk, minlength=d.n_own))]).astype(np.int64)

    def restore_pairs(self, keys, history, rebuilds):
        """One rank's restart: the pairs of a checkpoint (sorted global keys) and their histories."""
        d = self.dom
        self.pa = d.g2l[keys // self.nglobal].astype(np.int64)
        self.pb = d.g2l[keys % self.nglobal].astype(np.int64)
        self.keys = keys.astype(np.int64)
        nslot = np.diff(self.voff)[self.pa] + np.diff(self.voff)[self.pb]
        self.pslot = np.concatenate([[0], np.cumsum(nslot)]).astype(np.int64)
        self._fill_history(history, nslot)
        self._layout()
        self._springs()
        self.rebuilds = rebuilds

    def _springs(self):
        t = self.tab
        self.pkn, self.pks, self.pmeff = pair_springs(self.pa, self.pb, self.mat, self.E, self.nu, self.hsize,
                                                      self.mcon, t.joint, t.kn, t.ks, t.penalty, self.plane_strain)

    def too_fast(self, step, ctx):
        from .errors import InstabilityError
        return InstabilityError(f"a block moves {step:.3g} m in one step at t = {ctx.time:.6g} s, more than "
                                f"half the contact margin {self.margin:.3g} m: dt is too large for the "
                                "velocity (lower dt or raise [contact] margin)", step=ctx.step)

    @property
    def deep_pair(self):
        """Global ids of the pair with this step's deepest penetration (None without one)."""
        g = self.dom.gid
        return (int(g[self.pa[self.deep]]), int(g[self.pb[self.deep]])) if self.deep >= 0 else None

    def too_deep(self, depth, pair, ctx):
        from .errors import InstabilityError
        where = f"blocks {pair[0]} and {pair[1]}" if pair else "a contact"
        return InstabilityError(
            f"instability at step {ctx.step} (t = {ctx.time:.6g} s): a contact between {where} penetrates "
            f"{depth:.3g} of the smaller block's size, beyond the limit {self.penetration_limit:g} "
            "([checks] penetration): the contact is too soft for this impact or load (raise [contact] kn or "
            "penalty, or the blocks' E)", step=ctx.step, blocks=pair or ())

    def due(self):
        """Rebuild now? (a bond retired last step, or a block drifted margin/2 since the last)."""
        d = self.dom
        return self.need_rebuild or max_drift(d.q, self.qref, self.radius, d.n_own if self.distributed else d.n_local) \
            > 0.5 * self.margin

    def __call__(self, ctx):
        d = self.dom
        t0 = time.perf_counter()
        if not self.distributed:  # under MPI the decomposition checks and rebuilds, collectively
            step = max_step(d.v, self.radius, d.n_own, ctx.dt)
            if step > 0.5 * self.margin:
                raise self.too_fast(step, ctx)
            if self.due():
                self.rebuild()
        t1 = time.perf_counter()
        t = self.tab
        place_vertices(d.q, self.vrel, self.voff, self.elen, self.vcur, self.tcur, d.n_local)
        e, lost, n, self.deepest, deep = contact_forces(d.q, d.v, self.vcur, self.tcur, self.elen, self.voff, self.radius, self.pa,
                                    self.pb, self.pslot, self.hedge, self.hanchor, self.hforce, self.hshear,
                                    self.mat, self.pkn, self.pks, self.pmeff, t.tan_phi, t.cohesion, t.xi,
                                    self.thickness, ctx.dt, self.eps, self.corner, self.contrib, self.work)
        ctx.ledger[1] += e
        ctx.work[1] -= lost
        self.count = n
        if self.deepest > ctx.penetration:
            ctx.penetration = self.deepest
        self.deep = deep
        if not self.distributed and self.deepest > self.penetration_limit:
            raise self.too_deep(self.deepest, self.deep_pair, ctx)
        self.time_detect += t1 - t0
        self.time_forces += time.perf_counter() - t1
        if self.rebuild_next:
            self.need_rebuild, self.rebuild_next = True, False

    # -- under MPI: the pairs and their histories move with the decomposition --------------------

    def install(self, history, rebuilds):
        """Take the pairs of the domain (dom.pairs) and their histories from the global
        history (keys, nslot, edge within block, anchor, normal force, shear force)."""
        d = self.dom
        plan = d.pairs
        self.pa, self.pb = plan.a.astype(np.int64), plan.b.astype(np.int64)
        g = d.gid
        self.keys = g[self.pa] * self.nglobal + g[self.pb]
        nslot = np.diff(self.voff)[self.pa] + np.diff(self.voff)[self.pb]
        self.pslot = np.concatenate([[0], np.cumsum(nslot)]).astype(np.int64)
        self._fill_history(history, nslot)
        self.contrib = plan.contrib
        self.csr_ptr, self.csr_slot = plan.csr_ptr, plan.csr_slot
        self._springs()
        self.qref = d.q[:3].copy()
        self.rebuilds = rebuilds
        self.need_rebuild = False

    def _fill_history(self, history, nslot):
        """Slot histories of this rank's pairs from a global history (keys, slot start, edge within
        its block, anchor, normal force, shear force); pairs not in it start untouched."""
        n = self.pslot[-1]
        self.hedge = np.full(n, -1, np.int64)
        self.hanchor, self.hforce, self.hshear = np.zeros(n), np.zeros(n), np.zeros(n)
        keys, hslot, hedge, hanchor, hforce, hshear = history
        if keys.size and self.keys.size:
            pos = np.minimum(np.searchsorted(keys, self.keys), keys.size - 1)
            same = np.flatnonzero(keys[pos] == self.keys)
            if same.size:
                old = pos[same]
                lens = nslot[same]
                src = np.repeat(hslot[old], lens) + _ranges(lens)
                dst = np.repeat(self.pslot[same], lens) + _ranges(lens)
                rel = hedge[src]
                # an edge is kept as its index within the block it belongs to
                na = np.diff(self.voff)[self.pa[same]]
                k = _ranges(lens)
                edge_block = np.where(k < np.repeat(na, lens), np.repeat(self.pb[same], lens),
                                      np.repeat(self.pa[same], lens))
                self.hedge[dst] = np.where(rel >= 0, self.voff[edge_block] + rel, -1)
                self.hanchor[dst], self.hforce[dst], self.hshear[dst] = hanchor[src], hforce[src], hshear[src]

    def history(self):
        """This rank's pair histories in the form install() takes (edges relative to blocks)."""
        nslot = np.diff(self.pslot)
        na = np.diff(self.voff)[self.pa]
        k = _ranges(nslot)
        edge_block = np.where(k < np.repeat(na, nslot), np.repeat(self.pb, nslot), np.repeat(self.pa, nslot))
        rel = np.where(self.hedge >= 0, self.hedge - self.voff[edge_block], -1)
        return (self.keys, nslot, rel, self.hanchor, self.hforce, self.hshear)

    def snapshot(self):
        """Active contacts of own pairs: (blocks gid (n, 2), point, outward normal on the vertex's
        block, normal force, shear force); the vertex belongs to blocks[:, 0]."""
        d = self.dom
        if not self.rebuilds:
            z = np.zeros((0, 2))
            return np.zeros((0, 2), np.int64), z, z, np.zeros(0), np.zeros(0)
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


def bond_graph(a, b, n):
    """Sparse adjacency of the intact bonds (symmetric, n x n)."""
    from scipy.sparse import csr_matrix
    ones = np.ones(2 * len(a))
    return csr_matrix((ones, (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))


def held_by_a_common_neighbour(graph, lo, hi):
    """Corner-sharing pairs that a third block holds together by bonds to both (diagonal
    neighbours inside a bonded lattice): they stay out of contact. Across a joint no block is
    bonded to both sides, so corner contacts there count."""
    if len(lo) == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(graph[lo].multiply(graph[hi]).sum(axis=1)).ravel() > 0


def _ranges(lens):
    """Concatenated aranges 0..len-1 for each length."""
    if lens.size == 0:
        return np.zeros(0, np.int64)
    starts = np.cumsum(lens) - lens
    return np.arange(lens.sum()) - np.repeat(starts, lens)
