"""The linearised dynamics of a running scene's contacts, by finite differences: the check of the
time step's contact bound (physics/timestep.contact_bounds) in tests/test_stability.py and
scripts/contact_bound_tightness.py.

Linearised about the current state (histories held), the contact forces are
F = -K dq - C dv, with K the tangent stiffness and C the dashpots' (the normal dashpot acts on
v^{n-1/2}, contact/law.py). Leapfrog with that lagged dashpot,
    v^{n+1/2} = v^{n-1/2} - dt M^-1 (K q^n + C v^{n-1/2}),   q^{n+1} = q^n + dt v^{n+1/2},
is stable while dt^2/4 K + dt/2 C <= M (energy argument; for one DOF it is the exact condition
(omega dt)^2 + 4 zeta omega dt <= 4). Above that dt a mode grows by up to |1 - dt lambda_C| per
step; the amplification matrix's spectral radius gives the exact limit."""

import math

import numpy as np

from ..physics.assembly import assemble_forces


class _Probe:
    """The contact stage evaluated at perturbed (q, v) with its histories and the ledger restored
    after each evaluation (a probe is not a step)."""

    def __init__(self, sim):
        self.sim, self.model, self.ctx, self.dom = sim, sim.model, sim.ctx, sim.dom
        self.contact = sim.pipeline.stage("contacts")
        c = self.contact
        self.history = (*c.histories(), self.ctx.work, self.ctx.ledger)
        self.saved = [a.copy() for a in self.history]
        self.q0, self.v0 = self.dom.q.copy(), self.dom.v.copy()
        self.free = np.flatnonzero(self.model.free.ravel())

    def force(self, q, v):
        n = self.model.nblocks
        self.dom.q[:], self.dom.v[:] = q, v
        for a, b in zip(self.history, self.saved):
            a[:] = b
        self.contact(self.ctx)
        f = np.zeros((3, n))
        assemble_forces(f, self.contact.contrib, self.contact.csr_ptr, self.contact.csr_slot)
        return f.ravel()

    def jacobian(self, of_velocity, h):
        """-dF/dq (or -dF/dv) over the free DOFs, central differences of step h."""
        free = self.free
        J = np.zeros((free.size, free.size))
        for col, j in enumerate(free):
            xp, xm = (self.v0 if of_velocity else self.q0).copy(), (self.v0 if of_velocity else self.q0).copy()
            xp.ravel()[j] += h
            xm.ravel()[j] -= h
            fp = self.force(self.q0, xp) if of_velocity else self.force(xp, self.v0)
            fm = self.force(self.q0, xm) if of_velocity else self.force(xm, self.v0)
            J[:, col] = -(fp - fm)[free] / (2 * h)
        return J

    def restore(self):
        self.force(self.q0, self.v0)
        self.dom.q[:], self.dom.v[:] = self.q0, self.v0
        for a, b in zip(self.history, self.saved):
            a[:] = b

    def scaled(self, J):
        """M^-1/2 sym(J) M^-1/2."""
        minv = 1.0 / np.sqrt(self.model.mass.ravel()[self.free])
        return minv[:, None] * 0.5 * (J + J.T) * minv[None, :]


def _stiffness(probe, h):
    """M^-1/2 K M^-1/2 at steps h and h/100, the one of the smaller highest eigenvalue: a contact
    that switches edge within a step shows as a spurious stiffness (the rock slope's reads
    1.557e9 at h = 1e-9 where it is 2.448e8 at 1e-11 and at 1e-9 a step before or after)."""
    best = None
    for step in (h, 0.01 * h):
        A = probe.scaled(probe.jacobian(False, step))
        lam = float(np.linalg.eigvalsh(A).max())
        if best is None or lam < best[0]:
            best = (lam, A)
    return best


def contact_tangent_eigenvalue(sim, h=1e-9):
    """Highest eigenvalue of M^-1/2 K M^-1/2 over the free DOFs, K = -dF/dq of the contact forces
    by central differences (_stiffness). Returns (eigenvalue, active contacts)."""
    probe = _Probe(sim)
    lam, _ = _stiffness(probe, h)
    probe.restore()
    return lam, probe.contact.count


def linear_critical_dt(sim, h=1e-9, hv=1e-7):
    """The largest dt at which leapfrog with the lagged dashpot is stable for the contacts as they
    are (module docstring): dt^2/4 lambda(K) + dt/2 lambda(C) <= 1 at the highest eigenvalues of
    M^-1/2 K M^-1/2 and M^-1/2 C M^-1/2, refined by bisection on the spectral radius of the
    amplification matrix (exact; it can only be larger: the eigenvalue condition is sufficient).
    Returns (dt_crit, lambda_K, lambda_C)."""
    probe = _Probe(sim)
    lam_k, A = _stiffness(probe, h)
    D = probe.scaled(probe.jacobian(True, hv))
    probe.restore()
    lam_k = max(lam_k, 0.0)
    lam_c = max(float(np.linalg.eigvalsh(D).max()), 0.0)
    if lam_k <= 0.0:
        return (2.0 / lam_c if lam_c > 0.0 else math.inf), lam_k, lam_c
    sufficient = (math.sqrt(lam_c * lam_c / 4.0 + lam_k) - lam_c / 2.0) / (lam_k / 2.0)
    eye = np.eye(A.shape[0])

    def stable(dt):
        vq, vv = -dt * A, eye - dt * D
        T = np.block([[eye + dt * vq, dt * vv], [vq, vv]])
        return np.abs(np.linalg.eigvals(T)).max() <= 1.0 + 1e-7

    if not stable(sufficient):  # a sliding or free direction reads as radius 1 + round-off
        return sufficient, lam_k, lam_c
    lo, hi = sufficient, 2.0 * sufficient
    while stable(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 64.0 * sufficient:
            return lo, lam_k, lam_c
    for _ in range(14):  # to 1e-4 of dt
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo, lam_k, lam_c
