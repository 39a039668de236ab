"""Block stresses from the surface forces on each block's boundary: the paper's stress of an
element "obtained from the surface forces on its boundary".

A block in equilibrium has the average stress (the divergence theorem, body forces left out)

    sigma_b = 1 / (A_b t) sum over the forces f on b's boundary of sym((x - x_b) (x) f),

x the point where f acts and x_b the block's centroid, both current. The forces are the bond
springs at their Gauss points, f = w (sigma n + tau t) on a and -f on b (physics/bonds.py, w =
t L / 2), the contacts at their vertices (normal force along the edge's outward normal on the
vertex's block, the shear force along the edge, the opposite on the edge's block), and the point
and edge loads at their application points. A contact within its taper at an edge's end also
pushes along the edge by the taper's own force, which the output's shear force leaves out. A
support's reaction acts at its block's centroid, so it adds nothing: the average of a supported
block lacks it. A uniform body force (the weight) adds nothing either, its first moment about
the centroid being zero; the inertia of a turning block is left out (the tensor is the
symmetric part).
Components (xx, yy, xy), tension positive.
"""

import numpy as np
from numba import njit

from .element import stretched_arm


@njit(cache=True)
def add_sym(out, i, rx, ry, fx, fy):
    out[i, 0] += rx * fx
    out[i, 1] += ry * fy
    out[i, 2] += 0.5 * (rx * fy + ry * fx)


@njit(cache=True)
def bond_stress_sums(q, la, lb, normal, arm_a, arm_b, weight, traction, out):
    """out[b] += sum over b's bonds and their Gauss points of sym(r (x) f), in bond order."""
    for k in range(la.size):
        a, b = la[k], lb[k]
        ca, sa = np.cos(q[2, a]), np.sin(q[2, a])
        cb, sb = np.cos(q[2, b]), np.sin(q[2, b])
        phi = 0.5 * (q[2, a] + q[2, b])
        cp, sp = np.cos(phi), np.sin(phi)
        nx = cp * normal[k, 0] - sp * normal[k, 1]
        ny = sp * normal[k, 0] + cp * normal[k, 1]
        tx, ty = -ny, nx
        w = weight[k]
        for g in range(2):
            sig, tau = traction[k, g, 0], traction[k, g, 1]
            if not (np.isfinite(sig) and np.isfinite(tau)):
                continue
            fx = w * (sig * nx + tau * tx)
            fy = w * (sig * ny + tau * ty)
            sax, say = arm_a[k, g, 0], arm_a[k, g, 1]
            sbx, sby = arm_b[k, g, 0], arm_b[k, g, 1]
            if q.shape[0] == 6:  # linear elements: the Gauss point moved with the strain
                sax, say = stretched_arm(q, a, sax, say)
                sbx, sby = stretched_arm(q, b, sbx, sby)
            rax = ca * sax - sa * say
            ray = sa * sax + ca * say
            rbx = cb * sbx - sb * sby
            rby = sb * sbx + cb * sby
            add_sym(out, a, rax, ray, fx, fy)
            add_sym(out, b, rbx, rby, -fx, -fy)


@njit(cache=True)
def point_stress_sums(q, block, point, force, out):
    """out[block[j]] += sym((point[j] - x_block) (x) force[j]), in the given order (block[j] < 0: a
    block not in this model, a region's: skipped)."""
    for j in range(block.size):
        i = block[j]
        if i < 0:
            continue
        add_sym(out, i, point[j, 0] - q[0, i], point[j, 1] - q[1, i], force[j, 0], force[j, 1])


def block_stress(model, q, traction=None, contacts=None, load_scale=None):
    """(nb, 3) average stress of every block (see the module's docstring) from a frame: q (3, nb)
    positions and rotations (6 rows with the strains of linear elements), traction (ni, 2, 2) of
    the bonds or None, contacts {blocks, point, normal, normal_force, shear_force} or None,
    load_scale (nl,) the time functions' values of the point and edge loads at the frame, or None
    for no loads."""
    out = np.zeros((model.nblocks, 3))
    q = np.ascontiguousarray(q, dtype=float)
    b = model.bonds
    if traction is not None and b.count:
        bond_stress_sums(q, b.a, b.b, b.normal, b.arm_a, b.arm_b, b.weight, np.ascontiguousarray(traction), out)
    if contacts is not None and len(contacts["blocks"]):
        n = np.asarray(contacts["normal"], float)
        t = np.stack([-n[:, 1], n[:, 0]], axis=1)  # the edge's direction (physics/contact/stage.py)
        f = contacts["normal_force"][:, None] * n - contacts["shear_force"][:, None] * t
        blk = np.asarray(contacts["blocks"], np.int64)
        pts = np.ascontiguousarray(contacts["point"], dtype=float)
        point_stress_sums(q, np.ascontiguousarray(blk[:, 0]), pts, np.ascontiguousarray(f), out)
        point_stress_sums(q, np.ascontiguousarray(blk[:, 1]), pts, np.ascontiguousarray(-f), out)
    L = model.loads
    if load_scale is not None and L.block.size:
        th = q[2, L.block]
        c, s = np.cos(th), np.sin(th)
        ax, ay = L.arm[:, 0], L.arm[:, 1]
        if q.shape[0] == 6:
            e = q[3:, L.block]
            ax, ay = ax + e[0] * ax + 0.5 * e[2] * ay, ay + 0.5 * e[2] * ax + e[1] * ay
        arm = np.stack([c * ax - s * ay, s * ax + c * ay], axis=1)
        pts = np.ascontiguousarray(q[:2, L.block].T + arm)
        point_stress_sums(q, L.block, pts, np.ascontiguousarray(load_scale[:, None] * L.force), out)
    return out / (model.area * model.case["model"]["thickness"])[:, None]


def element_stress(model, q):
    """(nb, 3) the stress D' eps of linear elements (their own strain DOFs q[3:6], in each block's
    rotated frame), which equals the boundary average (block_stress) at equilibrium, to O(eps)."""
    el = model.element
    return np.einsum("bij,jb->bi", el.stiffness, q[3:6]) / (model.area * model.case["model"]["thickness"])[:, None]


def principal_stresses(s):
    """(n, 2) principal stresses sigma_1 >= sigma_2 of (n, 3) (xx, yy, xy)."""
    c = 0.5 * (s[:, 0] + s[:, 1])
    r = np.hypot(0.5 * (s[:, 0] - s[:, 1]), s[:, 2])
    return np.stack([c + r, c - r], axis=1)
