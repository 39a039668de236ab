"""External-force stage: gravity (body force m g f_g(t)) and point/edge loads scaled by time
functions.

Work of the external forces is accumulated with the trapezoid rule on the leapfrog step,
    W^n = W^{n-1} + 1/2 (F^{n-1} + F^n) . (u^n - u^{n-1}),
which makes the discrete energy balance exact for constant loads on a linear system.
"""

import numpy as np
from numba import njit

from .element import stretched_arm
from .stage import Stage, State


@njit(cache=True)
def external_forces(f, q, v, mass, gravity, has_gravity, gscale, lblock, lforce, lmoment, larm, lfn, mult,
                    fprev, dt_prev, first):
    """f = m g f_g(t) + sum_l f_l(t) F_l (moment r_l x F_l about the centroid, r_l rotated with
    the block; for linear elements the strain forces F . R dE r as well, physics/element.py);
    returns the external work over the last step, (F^{n-1} + F^n) / 2 . dt^{n-1} v^{n-1/2}."""
    n = f.shape[1]
    for i in range(n):
        if has_gravity:
            f[0, i] = mass[0, i] * gravity[0] * gscale
            f[1, i] = mass[1, i] * gravity[1] * gscale
        else:
            f[0, i] = 0.0
            f[1, i] = 0.0
        for d in range(2, f.shape[0]):
            f[d, i] = 0.0
    for l in range(lblock.size):
        b = lblock[l]
        s = mult[lfn[l]]
        c, sn = np.cos(q[2, b]), np.sin(q[2, b])
        ax, ay = larm[l, 0], larm[l, 1]
        if f.shape[0] == 6:  # a linear element: the load's material point moves with the strain
            ax, ay = stretched_arm(q, b, ax, ay)
        rx = c * ax - sn * ay
        ry = sn * ax + c * ay
        fx = s * lforce[l, 0]
        fy = s * lforce[l, 1]
        f[0, b] += fx
        f[1, b] += fy
        f[2, b] += rx * fy - ry * fx + s * lmoment[l]
        if f.shape[0] == 6:
            bx = c * fx + sn * fy
            by = -sn * fx + c * fy
            f[3, b] += bx * larm[l, 0]
            f[4, b] += by * larm[l, 1]
            f[5, b] += 0.5 * (bx * larm[l, 1] + by * larm[l, 0])
    dw = 0.0
    for i in range(n):
        for d in range(f.shape[0]):
            if not first:
                dw += 0.5 * (fprev[d, i] + f[d, i]) * dt_prev * v[d, i]
            fprev[d, i] = f[d, i]
    return dw


class ExternalForceStage(Stage):
    name = "external"

    def __init__(self, dom, gravity, functions, gravity_function=-1):
        """gravity_function: index into functions of gravity's multiplier (-1: constant)."""
        self.dom = dom
        self.gravity = np.zeros(2) if gravity is None else np.asarray(gravity, float)
        self.has_gravity = gravity is not None
        self.gravity_function = gravity_function
        self.functions = functions
        self.fprev = np.zeros((dom.ndof, dom.n_own))
        self.mult = np.ones(max(len(functions), 1))

    def describe(self):
        parts = []
        if self.has_gravity:
            scaled = f" x {self.functions[self.gravity_function]!r}" if self.gravity_function >= 0 else ""
            parts.append(f"gravity g = ({self.gravity[0]:g}, {self.gravity[1]:g}){scaled}")
        if self.dom.load_block.size:
            parts.append(f"{self.dom.load_block.size} point/edge loads")
        return "external: " + ", ".join(parts)

    def __call__(self, ctx):
        d = self.dom
        for k, fn in enumerate(self.functions):
            self.mult[k] = fn(ctx.time)
        gscale = self.mult[self.gravity_function] if self.gravity_function >= 0 else 1.0
        ctx.work[0] += external_forces(d.f, d.q, d.v, d.mass, self.gravity, self.has_gravity, gscale, d.load_block,
                                       d.load_force, d.load_moment, d.load_arm, d.load_fn, self.mult,
                                       self.fprev, ctx.dt_prev, ctx.step == ctx.first_step)

    def pack(self):  # the trapezoid rule needs last step's forces
        return State(blocks={"fprev": self.fprev})

    def unpack(self, state):
        self.fprev[:] = state.blocks["fprev"]
