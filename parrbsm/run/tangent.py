"""The tangent stiffness of a running scene's contacts, by finite differences: the check of the
time step's contact bound (physics/timestep.contact_omega2) in tests/test_stability.py and
scripts/contact_bound_tightness.py."""

import numpy as np

from ..physics.assembly import assemble_forces


def contact_tangent_eigenvalue(sim, h=1e-9):
    """Highest eigenvalue of M^-1/2 K M^-1/2 over the free DOFs, K = -dF/dq of the contact forces
    by central differences of step h, the contacts' histories and the ledger held as they are (the
    probe is not a step). Returns (eigenvalue, active contacts). A contact that switches edge
    within h shows as a spurious stiffness."""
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
