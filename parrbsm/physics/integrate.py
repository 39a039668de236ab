"""Integration stage: the paper's explicit update, element by element,
    Udd^{n+1} = M^{-1} P~^n,  Ud^{n+1} = Ud^n + Udd^{n+1} dt,  U^{n+1} = U^n + Ud^{n+1} dt
(symplectic Euler, i.e. leapfrog with Ud^{n+1} = v^{n+1/2}). The mass matrix of a rigid block is
diagonal (reference point at the centroid), so the update is per block and per DOF; a linear
element's (theta, eps) block is solved by its inverse 4x4 mass (physics/element.py). Where dt changes (at
a contact rebuild, run/dt.py) the kick spans the two half steps, h = (dt^{n-1} + dt^n) / 2 (the
variable-step leapfrog, still second order); with a constant dt, h = dt exactly.

Kinetic energy at t^n is taken as 1/2 v^{n-1/2} . M v^{n+1/2}: with the spring energy at t^n this
is the quantity leapfrog conserves exactly on a linear system.
"""

import numpy as np
from numba import njit

from .element import mass_times
from .stage import Stage, State


@njit(cache=True)
def integrate_free(q, v, f, mass, h, dt):
    """v^{n+1/2} = v^{n-1/2} + h M^{-1} F^n, q^{n+1} = q^n + dt v^{n+1/2}. Returns the kinetic
    energy 1/2 v^{n-1/2} M v^{n+1/2} and the plain 1/2 v^{n-1/2} M v^{n-1/2}."""
    ek = 0.0
    ekp = 0.0
    for i in range(f.shape[1]):
        for d in range(3):
            vo = v[d, i]
            vn = vo + h * f[d, i] / mass[d, i]
            ek += 0.5 * mass[d, i] * vo * vn
            ekp += 0.5 * mass[d, i] * vo * vo
            v[d, i] = vn
            q[d, i] += dt * vn
    return ek, ekp


@njit(cache=True)
def integrate_constrained(q, v, f, mass, free, vpres, rprev, h, dt, dt_prev, first):
    """As integrate_free, but constrained DOFs take their prescribed velocity; the reaction
    R = M (v^{n+1/2} - v^{n-1/2}) / h - F does work on the system (returned last; over the last
    step, (R^{n-1} + R^n) / 2 . dt^{n-1} v^{n-1/2})."""
    ek = 0.0
    ekp = 0.0
    dw = 0.0
    # integrate_linear repeats this loop for its translation: a helper called per DOF, inlined or
    # not, made this loop 3 to 6 times slower
    for i in range(f.shape[1]):
        for d in range(3):
            vo = v[d, i]
            if free[d, i]:
                vn = vo + h * f[d, i] / mass[d, i]
            else:
                vn = vpres[d, i]
                r = mass[d, i] * (vn - vo) / h - f[d, i]
                if not first:
                    dw += 0.5 * (rprev[d, i] + r) * dt_prev * vo
                rprev[d, i] = r
            ek += 0.5 * mass[d, i] * vo * vn
            ekp += 0.5 * mass[d, i] * vo * vo
            v[d, i] = vn
            q[d, i] += dt * vn
    return ek, ekp, dw


@njit(cache=True)
def integrate_linear(q, v, f, mass, m4, minv4, minv_ee, free, vpres, rprev, h, dt, dt_prev, first):
    """The explicit update of linear elements (physics/element.py), block by block: translation as
    for rigid blocks (integrate_constrained's loop), (theta, eps) by the block's inverse 4x4 mass; where theta is held,
    eps'' = M_ee^-1 (f_e - M_e,theta theta''). Constrained DOFs take their prescribed velocity and book the reaction's
    work as integrate_constrained does. Returns (1/2 v^{n-1/2} M v^{n+1/2}, 1/2 v^{n-1/2} M v^{n-1/2},
    the supports' work)."""
    ek = 0.0
    ekp = 0.0
    dw = 0.0
    acc = np.empty(4)
    for i in range(f.shape[1]):
        for d in range(2):
            vo = v[d, i]
            if free[d, i]:
                vn = vo + h * f[d, i] / mass[d, i]
            else:
                vn = vpres[d, i]
                r = mass[d, i] * (vn - vo) / h - f[d, i]
                if not first:
                    dw += 0.5 * (rprev[d, i] + r) * dt_prev * vo
                rprev[d, i] = r
            ek += 0.5 * mass[d, i] * vo * vn
            ekp += 0.5 * mass[d, i] * vo * vo
            v[d, i] = vn
            q[d, i] += dt * vn
        if free[2, i]:
            for a in range(4):
                s = 0.0
                for b in range(4):
                    s += minv4[i, a, b] * f[2 + b, i]
                acc[a] = s
        else:
            acc[0] = (vpres[2, i] - v[2, i]) / h
            for a in range(3):
                s = 0.0
                for b in range(3):
                    s += minv_ee[i, a, b] * (f[3 + b, i] - m4[i, 1 + b, 0] * acc[0])
                acc[1 + a] = s
            r = -f[2, i]
            for b in range(4):
                r += m4[i, 0, b] * acc[b]
            if not first:
                dw += 0.5 * (rprev[2, i] + r) * dt_prev * v[2, i]
            rprev[2, i] = r
        for a in range(4):
            vo_a = v[2 + a, i]
            for b in range(4):
                vo_b = v[2 + b, i]
                ek += 0.5 * vo_a * m4[i, a, b] * (vo_b + h * acc[b])
                ekp += 0.5 * vo_a * m4[i, a, b] * vo_b
        for a in range(4):
            vn = v[2 + a, i] + h * acc[a]
            if a == 0 and not free[2, i]:
                vn = vpres[2, i]
            v[2 + a, i] = vn
            q[2 + a, i] += dt * vn
    return ek, ekp, dw


@njit(cache=True)
def support_reactions(q, v, rprev, dt, supported, group, out):
    """Sum of the reactions R^n (integrate_constrained's, in rprev) over each support group, DOF by
    DOF (a block's x may be held by one group and its y by another): out[g] = (sum R_x, sum R_y,
    sum of the moments about the origin, R_rz + x R_y - y R_x), each term counted to the group of
    its DOF, with the blocks at x^n = x^{n+1} - dt v^{n+1/2}."""
    out[:] = 0.0
    for j in range(supported.size):
        i = supported[j]
        rx, ry = rprev[0, i], rprev[1, i]
        x = q[0, i] - dt * v[0, i]
        y = q[1, i] - dt * v[1, i]
        gx, gy, gr = group[0, i], group[1, i], group[2, i]
        if gx >= 0:
            out[gx, 0] += rx
            out[gx, 2] -= y * rx
        if gy >= 0:
            out[gy, 1] += ry
            out[gy, 2] += x * ry
        if gr >= 0:
            out[gr, 2] += rprev[2, i]


@njit(cache=True)
def prescribed_velocities(vpres, base, group, mult):
    """v = f_g(t^{n+1/2}) v_base for each constrained block (group -1: fixed, v = 0)."""
    for i in range(group.size):
        s = mult[group[i]] if group[i] >= 0 else 0.0
        for d in range(3):
            vpres[d, i] = s * base[d, i]


class IntegrationStage(Stage):
    name = "integrate"

    def __init__(self, dom, functions, constrained, moving):
        """constrained / moving: whether any block of the scene is constrained / has a prescribed
        velocity (scene-wide, so every rank runs the same kernels and carries the same state)."""
        self.dom = dom
        self.constrained = constrained
        self.functions = functions
        if self.constrained:
            self.vpres = np.zeros((3, dom.n_own))
            self.rprev = np.zeros((3, dom.n_own))
            self.mult = np.ones(max(len(functions), 1))
            self.moving = moving
            self.supported = np.flatnonzero((dom.support[:, :dom.n_own] >= 0).any(axis=0))
        elif dom.ndof == 6:  # the linear kernel serves free scenes too (nothing is prescribed)
            self.vpres = np.zeros((3, dom.n_own))
            self.rprev = np.zeros((3, dom.n_own))

    def pack(self):  # the supports' work needs last step's reactions
        return State(blocks={"rprev": self.rprev}) if self.constrained else None

    def unpack(self, state):
        self.rprev[:] = state.blocks["rprev"]

    def describe(self):
        extra = ""
        if self.constrained:
            nfix = int((~self.dom.free).any(axis=0).sum())
            extra = f", {nfix} constrained blocks here" + (" (prescribed velocity)" if self.moving else "")
        if self.dom.ndof == 6:
            extra += ", (theta, eps) of each linear element by its inverse 4x4 mass"
        return f"integrate: symplectic Euler (paper's explicit update){extra}"

    def __call__(self, ctx):
        d = self.dom
        if ctx.dt_carry:
            ctx.work[5] += ctx.dt_carry
            ctx.dt_carry = 0.0
        changed = ctx.dt != ctx.dt_prev and ctx.step != ctx.first_step
        if changed:
            v_old = d.v[:, :d.n_own].copy()
        self._update(ctx)
        if changed:
            self._book_step_change(ctx, v_old)

    def _book_step_change(self, ctx, v_old):
        """Where dt changes at step n the discrete energy 1/2 v^{n-1/2} M v^{n+1/2} + U is no
        longer exactly balanced by the trapezoid works: by the variable-step identity it moves by
        (h - dt^{n-1})/2 F^n . v^{n-1/2} over the last step and (h - dt^n)/2 F^n . v^{n+1/2} over
        the next (h the kick). Both are booked as the step work (the energy's step_work column),
        the second at the next step."""
        d = self.dom
        h = 0.5 * (ctx.dt_prev + ctx.dt)
        v_new = d.v[:, :d.n_own]
        if d.ndof == 6:
            total = np.empty_like(v_old)
            mass_times(d.m4, d.mass, (v_new - v_old) / h, total)
        else:
            total = d.mass * (v_new - v_old) / h  # F on free DOFs, F + R on constrained ones
        fv_old = float((total * v_old).sum())
        fv_new = float((total * v_new).sum())
        ctx.work[5] += 0.5 * (h - ctx.dt_prev) * fv_old
        ctx.dt_carry = 0.5 * (h - ctx.dt) * fv_new

    def _update(self, ctx):
        d = self.dom
        if d.ndof == 6:
            self._update_linear(ctx)
            return
        if not self.constrained:
            ctx.ledger[0], ctx.ledger[2] = integrate_free(d.q, d.v, d.f, d.mass, 0.5 * (ctx.dt_prev + ctx.dt), ctx.dt)
            return
        if self.moving:
            t_half = ctx.time + 0.5 * ctx.dt
            for k, fn in enumerate(self.functions):
                self.mult[k] = fn(t_half)
            prescribed_velocities(self.vpres, d.prescribed_base, d.prescribed_group, self.mult)
        ek, ekp, dw = integrate_constrained(d.q, d.v, d.f, d.mass, d.free, self.vpres, self.rprev,
                                            0.5 * (ctx.dt_prev + ctx.dt), ctx.dt, ctx.dt_prev,
                                            ctx.step == ctx.first_step)
        ctx.ledger[0], ctx.ledger[2] = ek, ekp
        ctx.work[2] += dw
        support_reactions(d.q, d.v, self.rprev, ctx.dt, self.supported, d.support, ctx.reactions)

    def _update_linear(self, ctx):
        """Linear elements: one kernel for free and constrained blocks (physics/element.py)."""
        d = self.dom
        if self.constrained and self.moving:
            t_half = ctx.time + 0.5 * ctx.dt
            for k, fn in enumerate(self.functions):
                self.mult[k] = fn(t_half)
            prescribed_velocities(self.vpres, d.prescribed_base, d.prescribed_group, self.mult)
        ek, ekp, dw = integrate_linear(d.q, d.v, d.f, d.mass, d.m4, d.minv4, d.minv_ee, d.free, self.vpres,
                                       self.rprev, 0.5 * (ctx.dt_prev + ctx.dt), ctx.dt, ctx.dt_prev,
                                       ctx.step == ctx.first_step)
        ctx.ledger[0], ctx.ledger[2] = ek, ekp
        if self.constrained:
            ctx.work[2] += dw
            support_reactions(d.q, d.v, self.rprev, ctx.dt, self.supported, d.support, ctx.reactions)
