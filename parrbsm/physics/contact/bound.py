"""The time step's bound from the contacts that act (YADE's GlobalStiffnessTimeStepper, as a
bound): after the assembly, each own block's rows of a DOF-level Gershgorin bound on
M^-1/2 K M^-1/2 and on M^-1/2 C M^-1/2,
    lambda_max <= max_i sum_j |A_ij|,
from the terms the contact stage wrote into its bound rows, one beside each contribution
(contact/stage.py): the block's diagonal 3x3 block is summed over its pairs before the
absolute values are taken, and its pairs' off-diagonal row sums are added. The sums run in the
same global order as the forces, so their maxima are the same whatever the rank count. run/dt.py
sets the next step's dt from them.
"""

import numpy as np
from numba import njit

from ..stage import Stage
from .stage import bound_due


@njit(cache=True)
def acting_rows(bound, ptr, slot, out):
    """out = the largest Gershgorin row over own blocks, of K (out[0]) and of C (out[1])."""
    d = np.empty(9)
    for m in range(2):
        base = 9 * m
        best = 0.0
        for i in range(ptr.size - 1):
            d[:] = 0.0
            for k in range(ptr[i], ptr[i + 1]):
                s = slot[k]
                for c in range(9):
                    d[c] += bound[s, base + c]
            # diagonal block (xx, yy, tt, xy, xt, yt), then the off-diagonal row sums (x, y, t)
            rx = abs(d[0]) + abs(d[3]) + abs(d[4]) + d[6]
            ry = abs(d[3]) + abs(d[1]) + abs(d[5]) + d[7]
            rt = abs(d[4]) + abs(d[5]) + abs(d[2]) + d[8]
            best = max(best, rx, ry, rt)
        out[m] = best


class ContactBoundStage(Stage):
    name = "contact bound"

    def __init__(self, contact):
        self.contact = contact
        self.rows = np.zeros(2)

    def describe(self):
        return ("contact bound: Gershgorin rows of the acting contacts' springs and dashpots (and of the "
                "vertices about to touch), for the next step's dt")

    def __call__(self, ctx):
        if not bound_due(ctx):  # the last evaluation's rows stand (contact/stage.py, BOUND_EVERY)
            return
        c = self.contact
        acting_rows(c.bound, c.csr_ptr, c.csr_slot, self.rows)
        ctx.contact_rows[:2] = self.rows
        ctx.contact_rows[2] = 1.0
        ctx.bound_due = False
