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
    """out = the largest Gershgorin row over own blocks, of K (out[0]) and of C (out[1]).
    One pass over each block's rows for both (each row is read once), and no slice per block
    (a slice's reference count is atomic)."""
    d = np.empty(bound.shape[1])  # K's nine columns, then C's
    out[0] = out[1] = 0.0
    for i in range(ptr.size - 1):
        for c in range(d.size):
            d[c] = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            s = slot[k]
            for c in range(d.size):
                d[c] += bound[s, c]
        for m in range(2):
            b = 9 * m
            # diagonal block (xx, yy, tt, xy, xt, yt), then the off-diagonal row sums (x, y, t)
            rx = abs(d[b]) + abs(d[b + 3]) + abs(d[b + 4]) + d[b + 6]
            ry = abs(d[b + 3]) + abs(d[b + 1]) + abs(d[b + 5]) + d[b + 7]
            rt = abs(d[b + 4]) + abs(d[b + 5]) + abs(d[b + 2]) + d[b + 8]
            out[m] = max(out[m], rx, ry, rt)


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
