"""Damping stage: mass-proportional (Rayleigh alpha) and Cundall local damping.

Mass-proportional damping uses the central-difference form F_d = -alpha M (v^{n-1/2} + v^{n+1/2})/2
(M the full mass matrix of linear elements, whose (theta, eps) block couples),
solved for F_d before the update:
    F_d = -alpha (M v^{n-1/2} + h F / 2) / (1 + alpha h / 2)
(h the kick, physics/integrate.py; its work over the last step is (F_d^{n-1} + F_d^n) / 2 . dt^{n-1} v^{n-1/2})
(stable up to dt <= 2/omega_max (sqrt(1 + xi^2) - xi), xi = alpha / (2 omega_max)).
Cundall local damping adds F_L = -alpha_L |F| sign(v) per DOF (quasi-static runs).
A constrained DOF moves as prescribed, so it gets no damping: its support's reaction
(physics/integrate.py) is then the force the support applies against the rest of the scene,
M a - F, with no drag of a platen or a fixed block (before, the implicit solve gave a fixed block
a force -alpha h F / (2 + alpha h), and a damped plate's base reported 0.978 of its weight).
"""

import numpy as np
from numba import njit

from .stage import Stage, State


@njit(cache=True)
def damping_forces(f, v, mass, m4, free, alpha, alpha_local, h, dt_prev, fprev, first):
    """Adds the damping force to f; returns the damping work increment (negative). M v^{n-1/2} is
    mass * v per DOF, and for linear elements (f has six rows; m4 their (theta, eps) masses, unused
    otherwise) the 4x4 block's product, whose strain DOFs (rows 3-5) are always free."""
    dw = 0.0
    c = 1.0 / (1.0 + 0.5 * alpha * h)
    linear = f.shape[0] == 6
    for i in range(f.shape[1]):
        for d in range(f.shape[0]):
            F = f[d, i]
            fd = 0.0
            if d >= 3 or free[d, i]:  # a constrained DOF moves as prescribed: no damping (the docstring)
                if alpha_local > 0.0:
                    vv = v[d, i]
                    if vv > 0.0:
                        fd = -alpha_local * abs(F)
                    elif vv < 0.0:
                        fd = alpha_local * abs(F)
                if alpha > 0.0:
                    if linear and d >= 2:
                        mv = 0.0
                        for b in range(4):
                            mv += m4[i, d - 2, b] * v[2 + b, i]
                    else:
                        mv = mass[d, i] * v[d, i]
                    fd += -alpha * (mv + 0.5 * h * (F + fd)) * c
            if not first:
                dw += 0.5 * (fprev[d, i] + fd) * dt_prev * v[d, i]
            fprev[d, i] = fd
            f[d, i] = F + fd
    return dw


class DampingStage(Stage):
    name = "damping"

    def __init__(self, dom, alpha, alpha_local, reset=False):
        """reset: no earlier stage writes f this step (no loads, no interfaces)."""
        self.dom = dom
        self.alpha = alpha
        self.alpha_local = alpha_local
        self.fprev = np.zeros((dom.ndof, dom.n_own))
        self.m4 = dom.m4 if dom.ndof == 6 else np.zeros((0, 4, 4))
        self.reset = reset

    def describe(self):
        parts = []
        if self.alpha:
            parts.append(f"mass-proportional alpha = {self.alpha:g} 1/s")
        if self.alpha_local:
            parts.append(f"Cundall local alpha_L = {self.alpha_local:g}")
        return "damping: " + ", ".join(parts)

    def __call__(self, ctx):
        d = self.dom
        if self.reset:
            d.f.fill(0.0)
        ctx.work[1] += damping_forces(d.f, d.v, d.mass, self.m4, d.free, self.alpha, self.alpha_local,
                                      0.5 * (ctx.dt_prev + ctx.dt), ctx.dt_prev, self.fprev, ctx.step == ctx.first_step)

    def pack(self):  # the damping work's trapezoid rule needs last step's forces
        return State(blocks={"fprev": self.fprev})

    def unpack(self, state):
        self.fprev[:] = state.blocks["fprev"]
