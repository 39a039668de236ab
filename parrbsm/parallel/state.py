"""The stages' state (physics/stage.py) on a rank, and the few collectives that move it.

stage_states collects this rank's packed states (with the domain's kinematics q and v as the
pseudo-stage "domain"); parallel/migration.py moves them point to point when blocks change rank
and to the ranks of the blocks' id ranges before a checkpoint; combined_values reduces their
small values over the ranks for the checkpoint's master; local_states cuts a checkpoint's global
states down to a restart's domain. They move any stage's state without knowing what it is.
"""

import numpy as np
from mpi4py import MPI

from ..physics.stage import State

DOMAIN = "domain"

# bytes this rank has received from the others in the gathers below (a rebuild adds them to
# the bytes it received: scripts/bench_flow.py prints them per rebuild)
RECEIVED = np.zeros(1)


def gather_columns(comm, local, gid, n, root=0):
    """(k, n_own) arrays of every rank -> (k, n) in global order on rank `root` (None on the
    others, which hold no array of the scene's size)."""
    k = local.shape[0]
    counts = np.array(comm.allgather(local.shape[1]))
    mine = comm.rank == root
    recv = np.empty((counts.sum(), k)) if mine else None
    comm.Gatherv(np.ascontiguousarray(local.T), [recv, counts * k] if mine else None, root=root)
    gids = np.empty(counts.sum(), dtype=np.int64) if mine else None
    comm.Gatherv(np.ascontiguousarray(gid, dtype=np.int64), [gids, counts] if mine else None, root=root)
    if not mine:
        return None
    out = np.zeros((k, n))
    out[:, gids] = recv.T
    return out


def allgather_flat(comm, arr, dtype):
    """Every rank's 1-D array, concatenated in rank order, on every rank."""
    arr = np.ascontiguousarray(arr, dtype=dtype).ravel()
    counts = np.array(comm.allgather(arr.size))
    out = np.empty(counts.sum(), dtype=dtype)
    comm.Allgatherv(arr, [out, counts])
    RECEIVED[0] += (counts.sum() - arr.size) * out.itemsize
    return out


def stage_states(dom, stages):
    """{name: State} of the stateful stages, with the domain's kinematics as DOMAIN."""
    out = {DOMAIN: State(blocks={"q": dom.q[:, :dom.n_own], "v": dom.v[:, :dom.n_own]})}
    for st in stages:
        s = st.pack()
        if s is not None:
            if st.name in out:
                raise RuntimeError(f"two stateful stages are called {st.name!r}")
            out[st.name] = s
    return out


def combined_values(comm, states):
    """{name: {field: (array, how)}}: every state's values combined over the ranks as each
    declares (small arrays: maxima and sums reduced, rows gathered)."""
    return {name: {f: (_combine(comm, np.asarray(a), how), how) for f, (a, how) in s.values.items()}
            for name, s in states.items()}


def _combine(comm, arr, how):
    if how == "same" or comm.size == 1:
        return arr
    if how in ("max", "sum"):
        out = np.empty_like(arr)
        comm.Allreduce(np.ascontiguousarray(arr), out, op=MPI.MAX if how == "max" else MPI.SUM)
        return out
    if how == "rows":
        tail = arr.shape[1:]
        return allgather_flat(comm, arr, arr.dtype).reshape((-1,) + tail)
    raise ValueError(f"unknown combination {how!r}")


def local_states(glob, dom, rank, ids=None, bond_ids=None):
    """The global states cut down to the domain dom of this rank: own-block columns, the bonds it
    owns; pairs stay global (each stage takes its own by key); "sum" and "rows" values go to
    rank 0 only. ids, bond_ids: the blocks and bonds the states hold, where not all (a region's,
    io/checkpoint.read_checkpoint)."""
    own = dom.gid[:dom.n_own] if ids is None else np.searchsorted(ids, dom.gid[:dom.n_own])
    bonds = dom.bond_gid if bond_ids is None else np.searchsorted(bond_ids, dom.bond_gid)
    out = {}
    for name, g in glob.items():
        s = State(blocks={f: np.ascontiguousarray(a[:, own]) for f, a in g.blocks.items()},
                  bonds={f: a[bonds] for f, a in g.bonds.items()}, pairs=g.pairs)
        s.values = {f: arr for f, (arr, _) in rank_values(g.values, rank).items()}
        out[name] = s
    return out


def rank_values(values, rank):
    """A checkpoint's values ({field: (array, how)}) as rank `rank` restores them: "sum" and
    "rows" values on rank 0 only (zero, or no rows, elsewhere), the others on every rank."""
    out = {}
    for f, (arr, how) in values.items():
        if how in ("sum", "rows") and rank != 0:
            arr = np.zeros_like(arr) if how == "sum" else arr[:0]
        out[f] = (arr, how)
    return out


def restore(stages, states):
    """Unpack each stateful stage's state (a stage without one in states keeps its fresh state)."""
    for st in stages:
        if st.name in states:
            st.unpack(states[st.name])
