"""Integration stage: the paper's explicit update, element by element,
    Udd^{n+1} = M^{-1} P~^n,  Ud^{n+1} = Ud^n + Udd^{n+1} dt,  U^{n+1} = U^n + Ud^{n+1} dt
(symplectic Euler, i.e. leapfrog with Ud^{n+1} = v^{n+1/2}). The mass matrix is diagonal
(reference point at the centroid), so the update is per block and per DOF.

Kinetic energy at t^n is taken as 1/2 v^{n-1/2} . M v^{n+1/2}: with the spring energy at t^n this
is the quantity leapfrog conserves exactly on a linear system.
"""

import numpy as np
from numba import njit

from .stage import Stage, State


@njit(cache=True)
def integrate_free(q, v, f, mass, dt):
    """Returns the kinetic energy 1/2 v^{n-1/2} M v^{n+1/2} and the plain 1/2 v^{n-1/2} M v^{n-1/2}."""
    ek = 0.0
    ekp = 0.0
    for i in range(f.shape[1]):
        for d in range(3):
            vo = v[d, i]
            vn = vo + dt * f[d, i] / mass[d, i]
            ek += 0.5 * mass[d, i] * vo * vn
            ekp += 0.5 * mass[d, i] * vo * vo
            v[d, i] = vn
            q[d, i] += dt * vn
    return ek, ekp


@njit(cache=True)
def integrate_constrained(q, v, f, mass, free, vpres, rprev, dt, first):
    """As integrate_free, but constrained DOFs take their prescribed velocity; the reaction
    R = M (v^{n+1/2} - v^{n-1/2}) / dt - F does work on the system (returned last)."""
    ek = 0.0
    ekp = 0.0
    dw = 0.0
    for i in range(f.shape[1]):
        for d in range(3):
            vo = v[d, i]
            if free[d, i]:
                vn = vo + dt * f[d, i] / mass[d, i]
            else:
                vn = vpres[d, i]
                r = mass[d, i] * (vn - vo) / dt - f[d, i]
                if not first:
                    dw += 0.5 * (rprev[d, i] + r) * dt * vo
                rprev[d, i] = r
            ek += 0.5 * mass[d, i] * vo * vn
            ekp += 0.5 * mass[d, i] * vo * vo
            v[d, i] = vn
            q[d, i] += dt * vn
    return ek, ekp, dw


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

    def pack(self):  # the supports' work needs last step's reactions
        return State(blocks={"rprev": self.rprev}) if self.constrained else None

    def unpack(self, state):
        self.rprev[:] = state.blocks["rprev"]

    def describe(self):
        extra = ""
        if self.constrained:
            nfix = int((~self.dom.free).any(axis=0).sum())
            extra = f", {nfix} constrained blocks here" + (" (prescribed velocity)" if self.moving else "")
        return f"integrate: symplectic Euler (paper's explicit update){extra}"

    def __call__(self, ctx):
        d = self.dom
        if not self.constrained:
            ctx.ledger[0], ctx.ledger[2] = integrate_free(d.q, d.v, d.f, d.mass, ctx.dt)
            return
        if self.moving:
            t_half = ctx.time + 0.5 * ctx.dt
            for k, fn in enumerate(self.functions):
                self.mult[k] = fn(t_half)
            prescribed_velocities(self.vpres, d.prescribed_base, d.prescribed_group, self.mult)
        ek, ekp, dw = integrate_constrained(d.q, d.v, d.f, d.mass, d.free, self.vpres, self.rprev, ctx.dt,
                                            ctx.step == ctx.first_step)
        ctx.ledger[0], ctx.ledger[2] = ek, ekp
        ctx.work[2] += dw
