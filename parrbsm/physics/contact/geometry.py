"""Contact geometry (YADE's Ig2): where a vertex of one block meets an edge of another, and the
paper's delta_n, delta_s there (Cundall 1971, the paper's Figure 2).

Vertex m of block A against edge (b1, b2) of block B, t = (b2 - b1)/L_b, c the contact point on
the edge:
    delta_n = (y_m - y_c)(x_b2 - x_b1)/L_b - (x_m - x_c)(y_b2 - y_b1)/L_b   (> 0: penetration)
    delta_s = (x_m - x_c)(x_b2 - x_b1)/L_b + (y_m - y_c)(y_b2 - y_b1)/L_b
c is the anchor: the foot of m on the edge when the contact formed, carried with B, so delta_s is
the shear displacement since then (the contact's shear history; the law moves it when it slips).
The contact's length L_c is half the overlap of the vertex's adjacent edge with the contact edge:
an edge-to-edge contact is two vertex contacts, one at each end of the overlap, and carries
k t L_overlap. Where a vertex of each block sits at the same end (aligned faces), each is at the
end of the other's edge and the end taper gives each half.

Which edge (the rule that keeps vertex-to-vertex and near-parallel cases well defined, in place of
corner rounding): a contact keeps its edge while the vertex stays within eps of it and its foot
within r = 1% of the block size of the edge's ends, its stiffness tapering linearly from full at
r inside an end to zero at r outside (half at the end itself), so a vertex passing from an edge to
the next collinear one, or off a corner, hands its force over continuously; a new contact takes
the shallowest of the edges its foot lies on and along whose normal the two polygons overlap
least (so that pushing it out there frees the blocks), except that near a corner of B (several edges within 1%
of the block size of the shallowest) the edge most antiparallel to one of A's edges at the vertex
wins, so faces meet faces: two aligned blocks touching corner on corner press on their common face
and are never pushed apart through the edge they only graze. Two corners that pass beside each
other, neither inside the other block (mirror-image blocks closing a joint), each take the face
they have crossed (corner_entry).
"""

import math

import numpy as np
from numba import njit

from ..element import stretched_arm


@njit(cache=True)
def place_vertices(q, vrel, voff, elen, vcur, tcur, n):
    """Current vertices of the first n blocks, x = x_c + R(theta) X (x_c + R(theta)(I + E) X for
    linear elements), and the unit tangent of the edge leaving each vertex (a rigid block's edge
    lengths never change; a linear element's change by its strain, O(eps), which the edge
    lengths elen of the contact geometry leave out, except that where tcur has a third column it
    gets the stretch L / L_0, by which an anchor, kept in L_0 units, follows the material)."""
    linear = q.shape[0] == 6
    for b in range(n):
        c, s = math.cos(q[2, b]), math.sin(q[2, b])
        o, e = voff[b], voff[b + 1]
        for k in range(o, e):
            x, y = vrel[k, 0], vrel[k, 1]
            if linear:
                x, y = stretched_arm(q, b, x, y)
            vcur[k, 0] = q[0, b] + c * x - s * y
            vcur[k, 1] = q[1, b] + s * x + c * y
        for k in range(o, e):
            k1 = k + 1 if k + 1 < e else o
            L = elen[k]
            if linear:
                L = math.hypot(vcur[k1, 0] - vcur[k, 0], vcur[k1, 1] - vcur[k, 1])
            tcur[k, 0] = (vcur[k1, 0] - vcur[k, 0]) / L
            tcur[k, 1] = (vcur[k1, 1] - vcur[k, 1]) / L
            if tcur.shape[1] == 3:  # the edge's stretch L / L_0: anchors are kept in L_0 units
                tcur[k, 2] = L / elen[k]


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def depth(vcur, tcur, j, mx, my):
    """Distance of m inside the line of edge j (positive inside a CCW polygon): the paper's
    delta_n = (y_m - y_b1) t_x - (x_m - x_b1) t_y."""
    return tcur[j, 0] * (my - vcur[j, 1]) - tcur[j, 1] * (mx - vcur[j, 0])


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def overlap(vcur, tcur, elen, j, ax, ay, bx, by):
    """Length of the projection of segment a-b onto edge j."""
    ua = (ax - vcur[j, 0]) * tcur[j, 0] + (ay - vcur[j, 1]) * tcur[j, 1]
    ub = (bx - vcur[j, 0]) * tcur[j, 0] + (by - vcur[j, 1]) * tcur[j, 1]
    L = elen[j]
    return abs(min(max(ub, 0.0), L) - min(max(ua, 0.0), L))


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def tributary_length(vcur, tcur, elen, oA, nA, k, j):
    """Half the overlap, along B's edge j, of the edge of A at vertex k that lies along it (the
    vertex's share of an edge-to-edge contact; never below a tenth of the shorter of the two)."""
    kp = oA + (k - oA - 1) % nA
    kn = oA + (k - oA + 1) % nA
    tx, ty = tcur[j, 0], tcur[j, 1]
    # the edge ending at k runs along -t_prev, the one leaving k along t_k
    sp = abs(tcur[kp, 0] * ty - tcur[kp, 1] * tx)
    sn = abs(tcur[k, 0] * ty - tcur[k, 1] * tx)
    w, lw = (kp, elen[kp]) if sp <= sn else (kn, elen[k])
    ov = overlap(vcur, tcur, elen, j, vcur[k, 0], vcur[k, 1], vcur[w, 0], vcur[w, 1])
    return max(0.5 * ov, 0.1 * min(lw, elen[j]))


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def end_taper(u, length, corner):
    """Share f of a contact's stiffness at foot position u along an edge of this length: 1 from
    `corner` inside either end, falling linearly to 0 at `corner` outside (1/2 at the end). Returns
    (f, side): side is +1 (-1) where f is rising (falling) with u, 0 where it is flat, so
    d(L_c f)/du = side L_c / (2 corner)."""
    taper = 0.5 + min(u, length - u) / (2.0 * corner)
    side = 0.0
    if 0.0 < taper < 1.0:
        side = 1.0 if u < length - u else -1.0
    return min(1.0, max(0.0, taper)), side


@njit(cache=True, inline="always")
def foot_on(vcur, tcur, elen, j, mx, my, corner):
    """Whether the foot of m on edge j lies within `corner` of the edge (what keeps_edge keeps)."""
    u = (mx - vcur[j, 0]) * tcur[j, 0] + (my - vcur[j, 1]) * tcur[j, 1]
    return not (u < -corner or u > elen[j] + corner)


@njit(cache=True, inline="always")
def _axis_overlap(vcur, tcur, j, oA, nA, oB, nB):
    """Overlap of the projections of A and B on edge j's normal n_j = (t_y, -t_x): how far one
    must move along n_j to free the other."""
    nx, ny = tcur[j, 1], -tcur[j, 0]
    amin, amax, bmin, bmax = np.inf, -np.inf, np.inf, -np.inf
    for k in range(oA, oA + nA):
        s = vcur[k, 0] * nx + vcur[k, 1] * ny
        amin, amax = min(amin, s), max(amax, s)
    for k in range(oB, oB + nB):
        s = vcur[k, 0] * nx + vcur[k, 1] * ny
        bmin, bmax = min(bmin, s), max(bmax, s)
    return min(amax, bmax) - max(amin, bmin)


@njit(cache=True, inline="always")
def _sieve1(vcur, tcur, elen, j, mx, my, corner, on_any):
    """Edge j passes entry_edge's first sieve: the vertex's foot is on it (or on none of B's)."""
    return foot_on(vcur, tcur, elen, j, mx, my, corner) or not on_any


@njit(cache=True, inline="always")
def _sieve2(vcur, tcur, elen, j, mx, my, corner, on_any, bound, omin, oA, nA, oB, nB):
    """Edge j passes entry_edge's second sieve too: no deeper than `bound` for the vertex, and
    the polygons' overlap along its normal within `corner` of the least, omin."""
    return (_sieve1(vcur, tcur, elen, j, mx, my, corner, on_any) and depth(vcur, tcur, j, mx, my) <= bound
            and _axis_overlap(vcur, tcur, j, oA, nA, oB, nB) <= omin + corner)


@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact/stage.contact_forces: allocates nothing
def entry_edge(vcur, tcur, elen, oA, nA, k, oB, nB, corner):
    """Edge of B for a new contact of vertex k of A (inside B), in three sieves:
    1. the edges the vertex's foot lies on (else keeps_edge would let go at once, and no force
       would ever act on a vertex deep inside);
    2. of those, the edges along whose normal the two polygons overlap least (_axis_overlap),
       within `corner`: pushing the vertex out there frees the blocks. A vertex deep across one
       face but just under the next edge (the crown hinge of an arch) goes out through the face,
       not through the edge it sits under, since the blocks overlap along that edge's normal by
       the whole block;
    3. of those, the shallowest for the vertex, except that among edges within `corner` of it the
       one that faces an edge of A at the vertex (antiparallel, weighted by how much of that edge
       of A lies along it) wins: a vertex at B's corner is never pushed out through the
       neighbouring edge it only grazes.
    A sieve that would leave nothing is skipped."""
    mx, my = vcur[k, 0], vcur[k, 1]
    kp = oA + (k - oA - 1) % nA
    kn = oA + (k - oA + 1) % nA
    on_any = False
    for j in range(oB, oB + nB):
        on_any = on_any or foot_on(vcur, tcur, elen, j, mx, my, corner)
    # sieve 2 without projecting the polygons on every edge: the overlap along n_j is at least the
    # vertex's depth there, so only edges no deeper than the shallowest edge's overlap can win
    j0, d0 = -1, np.inf
    for j in range(oB, oB + nB):
        if _sieve1(vcur, tcur, elen, j, mx, my, corner, on_any):
            d = depth(vcur, tcur, j, mx, my)
            if d < d0:
                j0, d0 = j, d
    bound = _axis_overlap(vcur, tcur, j0, oA, nA, oB, nB) + corner
    omin = np.inf
    for j in range(oB, oB + nB):
        if _sieve1(vcur, tcur, elen, j, mx, my, corner, on_any) and depth(vcur, tcur, j, mx, my) <= bound:
            omin = min(omin, _axis_overlap(vcur, tcur, j, oA, nA, oB, nB))
    dmin = np.inf
    for j in range(oB, oB + nB):
        if _sieve2(vcur, tcur, elen, j, mx, my, corner, on_any, bound, omin, oA, nA, oB, nB):
            dmin = min(dmin, depth(vcur, tcur, j, mx, my))
    best, score, bestd = -1, -np.inf, np.inf
    for j in range(oB, oB + nB):
        if not _sieve2(vcur, tcur, elen, j, mx, my, corner, on_any, bound, omin, oA, nA, oB, nB):
            continue
        d = depth(vcur, tcur, j, mx, my)
        if d > dmin + corner:
            continue
        tx, ty = tcur[j, 0], tcur[j, 1]
        # facing: A's edge into k runs along t_kp, B's edge must run against it (and so for k's own)
        sc = 0.0
        anti = -(tcur[kp, 0] * tx + tcur[kp, 1] * ty)
        if anti > 0.0:
            sc = max(sc, anti * overlap(vcur, tcur, elen, j, mx, my, vcur[kp, 0], vcur[kp, 1]))
        anti = -(tcur[k, 0] * tx + tcur[k, 1] * ty)
        if anti > 0.0:
            sc = max(sc, anti * overlap(vcur, tcur, elen, j, mx, my, vcur[kn, 0], vcur[kn, 1]))
        if sc > score * (1.0 + 1e-9) + 1e-300 or (abs(sc - score) <= 1e-9 * abs(score) + 1e-300 and d < bestd):
            best, score, bestd = j, sc, d
    return best


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def keeps_edge(vcur, tcur, elen, e, mx, my, eps, corner):
    """Whether vertex m (mx, my) stays in contact with edge e: within eps of the edge's line on the
    inside, and its foot within `corner` of the edge's ends."""
    # written out, not as depth(...) > -eps and foot_on(...): that form costs the contact kernel
    # 80% more (measured on the 1e4-block heap of bench_contacts.py, numba 0.68)
    d = depth(vcur, tcur, e, mx, my)
    u = (mx - vcur[e, 0]) * tcur[e, 0] + (my - vcur[e, 1]) * tcur[e, 1]
    return not (d <= -eps or u < -corner or u > elen[e] + corner)


@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact/stage.contact_forces: allocates nothing
def find_edge(vcur, tcur, elen, oA, nA, k, oB, nB, e, mx, my, eps, corner):
    """The edge of B (first vertex oB, nB edges) that vertex k of A (first vertex oA, nA) enters,
    for a vertex within reach of B and not in contact (e: -1, or -2 - the edge that separated them
    last time, which is tested first). Returns that edge (>= 0: a new contact), or -2 - the local
    index of an edge the vertex is outside of (no contact), or -1. A vertex just outside one face
    may still take a contact, where it passes beside B's corner (corner_entry)."""
    first = -e - 2 if e <= -2 else 0
    if first >= nB:
        first = 0
    for jj in range(nB):
        j = oB + (first + jj) % nB
        d = depth(vcur, tcur, j, mx, my)
        if d <= -eps:
            if d > -corner and beside_a_corner(vcur, tcur, elen, oB, nB, j, mx, my, eps, corner):
                c = corner_entry(vcur, tcur, elen, oA, nA, k, oB, nB, j, mx, my, eps, corner)
                if c >= 0:
                    return c
            return -2 - (j - oB)
    e = entry_edge(vcur, tcur, elen, oA, nA, k, oB, nB, corner)
    return e if e >= 0 else -1


@njit(cache=True, inline="always")
def _crosses_near(vcur, tcur, elen, j, mx, my, ox, oy, cx, cy, reach, eps):
    """Whether the segment from m (outside edge j's line) to o enters B across edge j itself, at a
    point within `reach` of the corner c."""
    do = depth(vcur, tcur, j, ox, oy)
    if do <= eps:
        return False
    dm = depth(vcur, tcur, j, mx, my)
    s = dm / (dm - do)
    px, py = mx + s * (ox - mx), my + s * (oy - my)
    u = (px - vcur[j, 0]) * tcur[j, 0] + (py - vcur[j, 1]) * tcur[j, 1]
    return 0.0 <= u <= elen[j] and (px - cx) ** 2 + (py - cy) ** 2 <= reach * reach


@njit(cache=True, inline="always")
def _outside_an_edge(vcur, tcur, o, n, x, y, eps, skip):
    """Whether the point lies eps or more outside any edge of the polygon (first vertex o, n
    edges) other than `skip`."""
    for i in range(o, o + n):
        if i != skip and depth(vcur, tcur, i, x, y) <= -eps:
            return True
    return False


@njit(cache=True, inline="always")  # per vertex slot outside a face: inlined into find_edge
def beside_a_corner(vcur, tcur, elen, oB, nB, j, mx, my, eps, corner):
    """corner_entry's first two tests, cheap enough for every vertex just outside B's edge j:
    within `corner` of an end c of j, and inside the other edge at c."""
    j1 = j + 1 if j + 1 < oB + nB else oB
    jp = j - 1 if j > oB else oB + nB - 1
    r2 = corner * corner
    return (((mx - vcur[j, 0]) ** 2 + (my - vcur[j, 1]) ** 2 <= r2 and depth(vcur, tcur, jp, mx, my) > eps) or
            ((mx - vcur[j1, 0]) ** 2 + (my - vcur[j1, 1]) ** 2 <= r2 and depth(vcur, tcur, j1, mx, my) > eps))


@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact/stage.contact_forces: allocates nothing
def corner_entry(vcur, tcur, elen, oA, nA, k, oB, nB, j, mx, my, eps, corner):
    """The edge of B for vertex k of A where the two blocks meet corner on corner and pass beside
    each other: m is outside B across edge j alone, within `corner` of a corner c of j, inside the
    edge e that meets j at c by d; an edge of A at m enters B across j within 2 `corner` of c; c
    is not inside A; and the polygons overlap along e's normal by no more than d + `corner`
    (pushing m out across e frees the blocks). Then the polygons overlap (their edges cross by the
    corners) while neither corner is inside the other, which a vertex-inside test never sees: two
    mirror-image blocks turning into a hinge (a symmetric crack closing at its top, an arch's
    crown joint on its axis) pass their corners over each other's faces exactly. The contact
    takes e, the face m has crossed (so it pushes the blocks apart across the joint), and
    keeps_edge keeps it while its foot stays within `corner` of e's end. Returns e, or -1.
    Tested cheapest first: in a settling tessellation most vertices not in contact sit at a
    neighbour's corner, just outside a face (rock_slope at step 30000: 266 of 410 searched;
    beside_a_corner lets 99 through to here, where their corner is inside A for 42)."""
    best, bestd = -1, np.inf
    for end in range(2):
        # the corner at j's start is where the previous edge ends; at its end the next one starts
        if end == 0:
            c = j
            e = j - 1 if j > oB else oB + nB - 1
        else:
            c = j + 1 if j + 1 < oB + nB else oB
            e = c
        cx, cy = vcur[c, 0], vcur[c, 1]
        if (mx - cx) ** 2 + (my - cy) ** 2 > corner * corner:
            continue
        d = depth(vcur, tcur, e, mx, my)
        if d <= eps or d >= bestd:
            continue  # not across e
        kp = k - 1 if k > oA else oA + nA - 1
        kn = k + 1 if k + 1 < oA + nA else oA
        if not (_crosses_near(vcur, tcur, elen, j, mx, my, vcur[kn, 0], vcur[kn, 1], cx, cy, 2.0 * corner, eps) or
                _crosses_near(vcur, tcur, elen, j, mx, my, vcur[kp, 0], vcur[kp, 1], cx, cy, 2.0 * corner, eps)):
            continue
        if _outside_an_edge(vcur, tcur, oB, nB, mx, my, eps, j):
            return -1  # outside B across another edge too: beyond B's corner, not beside it
        if not _outside_an_edge(vcur, tcur, oA, nA, cx, cy, eps, -1):
            continue  # c inside A: c's own contact will carry the overlap
        if _axis_overlap(vcur, tcur, e, oA, nA, oB, nB) > d + corner:
            continue  # m is not what overlaps along e's normal: it is only beside e's end, not across e
        best, bestd = e, d
    return best


@njit(cache=True, inline="always")  # per vertex slot: inlined into the contact kernel
def gap(vcur, e, anchor, tx, ty, mx, my):
    """(delta_n, delta_s) of vertex m against edge e from its anchor c = b1 + anchor t."""
    cx, cy = vcur[e, 0] + anchor * tx, vcur[e, 1] + anchor * ty
    return (my - cy) * tx - (mx - cx) * ty, (mx - cx) * tx + (my - cy) * ty



@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact/stage.contact_forces: allocates nothing
def polygon_overlap(vcur, tcur, oA, nA, oB, nB, floor=0.0):
    """Depth of overlap of two convex polygons from their vertices alone (separating axis theorem):
    the smallest overlap of their projections on any edge normal of either, the distance one must
    move to free the other. <= 0: they are apart. Independent of the contacts' edge choices and
    histories: the check that a contact was not missed. The scan stops at the first axis whose
    overlap is <= floor (>= 0), returning that overlap: the depth is known to be no more."""
    d = np.inf
    for j in range(oA, oA + nA):
        d = min(d, _axis_overlap(vcur, tcur, j, oA, nA, oB, nB))
        if d <= floor:
            return d
    for j in range(oB, oB + nB):
        d = min(d, _axis_overlap(vcur, tcur, j, oA, nA, oB, nB))
        if d <= floor:
            return d
    return d



@njit(cache=True, _nrt=False)  # no reference counts, as its caller contact/stage.contact_forces: allocates nothing
def within(vcur, tcur, elen, oB, nB, mx, my, reach):
    """Whether the point m lies inside the convex polygon B (CCW edges oB .. oB + nB - 1) or
    within `reach` of it."""
    r2 = reach * reach
    outside = False
    for j in range(oB, oB + nB):
        dx, dy = mx - vcur[j, 0], my - vcur[j, 1]
        u = min(max(dx * tcur[j, 0] + dy * tcur[j, 1], 0.0), elen[j])
        if (dx - u * tcur[j, 0]) ** 2 + (dy - u * tcur[j, 1]) ** 2 <= r2:
            return True
        if tcur[j, 0] * dy - tcur[j, 1] * dx < 0.0:  # right of a CCW edge: outside
            outside = True
    return not outside


@njit(cache=True, inline="always")
def longest_edge(elen, first, end):
    """The longest of the edges first .. end - 1."""
    longest = 0.0
    for j in range(first, end):
        longest = max(longest, elen[j])
    return longest
