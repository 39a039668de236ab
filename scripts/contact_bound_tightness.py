#!/usr/bin/env python
"""How tight the contacts' time-step bound is on a scene: after N steps, the highest eigenvalue of
M^-1/2 K M^-1/2 with K the tangent stiffness of the contact forces (central finite differences
of the contact stage, its histories held fixed, over the free DOFs) against the bound of the last
rebuild (physics/timestep.contact_omega2). Contacts that switch edge within the finite-difference
step show as spurious stiffness: read a ratio far below 1 as that, not as a bound exceeded.

    python scripts/contact_bound_tightness.py cases/block_stack.toml 2000
"""

import argparse
import math

import numpy as np

from parrbsm.model.case import load_case
from parrbsm.physics.assembly import assemble_forces
from parrbsm.run.simulation import RunOptions, Simulation


def tangent_eigenvalue(sim, h=1e-9):
    model, ctx = sim.model, sim.ctx
    n = model.nblocks
    free = np.flatnonzero(model.free.ravel())
    dom, contact = sim.dom, sim.pipeline.stage("contacts")
    history = (contact.hedge, contact.hanchor, contact.hforce, contact.hshear, contact.hdn, contact.hds,
               contact.htan, contact.henergy, ctx.work, ctx.ledger)
    saved = [a.copy() for a in history]
    q0 = dom.q.copy()

    def force(q):
        dom.q[:] = q
        for a, b in zip(history, saved):
            a[:] = b
        contact(ctx)
        f = np.zeros((3, n))
        assemble_forces(f, contact.contrib, contact.csr_ptr, contact.csr_slot)
        return f.ravel()

    K = np.zeros((free.size, free.size))
    for col, j in enumerate(free):
        qp, qm = q0.copy(), q0.copy()
        qp.ravel()[j] += h
        qm.ravel()[j] -= h
        K[:, col] = -(force(qp) - force(qm))[free] / (2 * h)
    force(q0)
    dom.q[:] = q0
    for a, b in zip(history, saved):
        a[:] = b
    minv = 1.0 / np.sqrt(model.mass.ravel()[free])
    return float(np.linalg.eigvalsh(minv[:, None] * 0.5 * (K + K.T) * minv[None, :]).max()), contact.count


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case")
    ap.add_argument("steps", type=int)
    args = ap.parse_args()
    sim = Simulation(load_case(args.case), options=RunOptions(out=False))
    for s in range(args.steps):
        sim.step(s)
    lam, active = tangent_eigenvalue(sim)
    bound = sim._contact_omega2()
    print(f"{args.case} after {args.steps} steps: {active} active contacts; highest eigenvalue {lam:.4g} "
          f"(critical dt {2 / math.sqrt(lam):.4g} s), bound {bound:.4g}: {bound / lam:.3g} times it; dt {sim.dt:.4g} s")


if __name__ == "__main__":
    main()
