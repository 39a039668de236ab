"""The linear static solution of a bonded scene about its reference state: K u = F.

    K = -dF_int/dq at q_0, by central differences of the scene's own bond and element stages,
    F = the external loads (gravity, point and edge loads, scaled by their time functions at `time`),
        with the constrained DOFs held at zero,

solved once with a sparse factorisation (scipy). It is the check of the explicit runs' end state
that needs no damping, and the way to converge a static reference on fine meshes, where running
to rest costs a dynamic relaxation of the slowest mode. K is found column group by column group:
the blocks are coloured so that no two blocks of a colour share a neighbour (a distance-2
colouring of the bond graph), and every block of a colour is perturbed at once, each in one DOF,
so a block's force change comes from one perturbed block only. The forces of the finite rotations
are smooth, so the differences are exact to O(h^2) in the (vanishing) third derivatives, with the
round-off of positions of order one (1e-16) over h.
"""

import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import MatrixRankWarning, spsolve

from ..parallel.domain import Domain
from .pipeline import build_pipeline


def _colouring(model):
    """Colour per block, no two blocks within two bonds of each other alike (greedy, by id)."""
    nb = model.nblocks
    a, b = model.bonds.a, model.bonds.b
    adj = sp.coo_matrix((np.ones(2 * a.size), (np.r_[a, b], np.r_[b, a])), shape=(nb, nb)).tocsr()
    adj = (adj + sp.identity(nb, format="csr")).astype(bool).astype(np.int8)
    two = (adj @ adj).tocsr()
    colour = np.full(nb, -1, np.int64)
    for i in range(nb):
        taken = colour[two.indices[two.indptr[i]:two.indptr[i + 1]]]
        c = 0
        used = set(taken[taken >= 0].tolist())
        while c in used:
            c += 1
        colour[i] = c
    return colour, adj


def static_solution(model, time=0.0, h=1e-5):
    """(q, v=0) of the linear static solution (ndof, nb) for the loads at `time`; raises
    ValueError where the constraints leave a rigid-body motion free (K singular)."""
    q0, v0 = model.reference_state()
    dom = Domain(model, 0, 1, state=(q0, np.zeros_like(v0)))
    stages = [s for s in build_pipeline(model, dom, None) if s.name not in ("integrate", "damping")]
    external = [s for s in stages if s.name == "external"]
    internal = [s for s in stages if s.name != "external"]
    from .simulation import Context
    ctx = Context(dt=1.0, dt_prev=1.0, reactions=np.zeros((len(model.support_names), 3)), time=time)

    def force(q, which):
        dom.q[:] = q
        dom.f.fill(0.0)
        for s in which:
            s(ctx)
        return dom.f.copy()

    f_ext = force(q0, external) if external else np.zeros_like(q0)
    for s in internal:  # the internal stages assemble onto f: they must not reset it
        if hasattr(s, "reset"):
            s.reset = False
    ndof, nb = q0.shape
    colour, adj = _colouring(model)
    scale = np.ones(ndof)
    scale[:2] = h * model.size
    scale[2:] = h
    rows, cols, vals = [], [], []
    for c in range(colour.max() + 1):
        blocks = np.flatnonzero(colour == c)
        near = adj[blocks]  # the blocks each perturbed block's force reaches (itself included)
        for d in range(ndof):
            qp, qm = q0.copy(), q0.copy()
            qp[d, blocks] += scale[d]
            qm[d, blocks] -= scale[d]
            df = -(force(qp, internal) - force(qm, internal)) / (2.0 * scale[d])
            for k, j in enumerate(blocks):
                i = near[k].indices
                for r in range(ndof):
                    rows.append(r * nb + i)
                    cols.append(np.full(i.size, d * nb + j))
                    vals.append(df[r, i])
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(ndof * nb,) * 2)
    K = 0.5 * (K + K.T)
    free = np.ones((ndof, nb), bool)
    free[:3] = model.free
    f = free.ravel()
    u = np.zeros(ndof * nb)
    Kf, rhs = K[f][:, f].tocsc(), f_ext.ravel()[f]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", MatrixRankWarning)
        u[f] = spsolve(Kf, rhs)
    # a singular K (a rigid-body motion left free) shows as a solution that does not solve
    if not np.isfinite(u).all() or np.linalg.norm(Kf @ u[f] - rhs) > 1e-6 * max(np.linalg.norm(rhs), 1e-300):
        raise ValueError("the stiffness is singular: the supports leave a rigid-body motion free")
    return q0 + u.reshape(ndof, nb), np.zeros_like(v0)
