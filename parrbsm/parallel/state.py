"""The stages' state (physics/stage.py) in global order, and back to one rank's domain.

gather_states collects every stateful stage's State from all ranks onto every rank, in global
order (Allgatherv of numpy buffers; per-block columns by global block id, per-bond rows by global
bond id, pairs by key, values combined as each declares); local_states cuts the global states
down to a (new) domain. Migration, re-balancing and checkpoints use these two and nothing else,
so they move any stage's state without knowing what it is. The domain's own state, the
kinematics q and v, travels as the pseudo-stage "domain".
"""

import numpy as np
from mpi4py import MPI

from ..physics.stage import PairState, State, slot_ranges

DOMAIN = "domain"

# bytes this rank has received from the others in the gathers below (the rebuilds' cost in
# messages: scripts/bench_flow.py prints it per rebuild)
RECEIVED = np.zeros(1)


def allgather_columns(comm, local, gid, n):
    """(k, n_own) arrays of every rank -> (k, n) in global order on every rank."""
    k = local.shape[0]
    counts = np.array(comm.allgather(local.shape[1]))
    send = np.ascontiguousarray(local.T)
    recv = np.empty((counts.sum(), k))
    comm.Allgatherv(send, [recv, counts * k])
    gids = np.empty(counts.sum(), dtype=np.int64)
    comm.Allgatherv(np.ascontiguousarray(gid, dtype=np.int64), [gids, counts])
    RECEIVED[0] += (counts.sum() - local.shape[1]) * (8 * k + 8)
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


def gather_states(comm, model, dom, stages):
    """{name: State} in global order on every rank: blocks (k, nblocks), bonds (nbonds, ...),
    pairs sorted by key, values combined over the ranks."""
    local = stage_states(dom, stages)
    own = dom.gid[:dom.n_own]
    names = [(name, f) for name, s in local.items() for f in s.blocks]
    widths = [local[name].blocks[f].shape[0] for name, f in names]
    stacked = allgather_columns(comm, np.concatenate([local[name].blocks[f] for name, f in names]), own,
                                model.nblocks)
    bond_ids = allgather_flat(comm, dom.bond_gid, np.int64) if any(s.bonds for s in local.values()) else None
    out = {}
    at = 0
    for name, s in local.items():
        g = State()
        for f in s.blocks:
            w = widths[names.index((name, f))]
            g.blocks[f] = stacked[at:at + w]
            at += w
        for f, arr in s.bonds.items():
            tail = arr.shape[1:]
            glob = np.zeros((model.bonds.count,) + tail, dtype=arr.dtype)
            glob[bond_ids] = allgather_flat(comm, arr, arr.dtype).reshape((-1,) + tail)
            g.bonds[f] = glob
        if s.pairs is not None:
            g.pairs = _gather_pairs(comm, s.pairs)
        for f, (arr, how) in s.values.items():
            g.values[f] = (_combine(comm, np.asarray(arr), how), how)
        out[name] = g
    return out


def _gather_pairs(comm, pairs):
    keys = allgather_flat(comm, pairs.keys, np.int64)
    nslot = allgather_flat(comm, pairs.nslot, np.int64)
    slots = {f: allgather_flat(comm, a, a.dtype) for f, a in pairs.slots.items()}
    order = np.argsort(keys, kind="stable")
    starts = np.concatenate([[0], np.cumsum(nslot)])[:-1]
    src = np.repeat(starts[order], nslot[order]) + slot_ranges(nslot[order])
    return PairState(keys[order], nslot[order], {f: a[src] for f, a in slots.items()})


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


def local_states(glob, dom, rank):
    """The global states cut down to the domain dom of this rank: own-block columns, the bonds it
    owns; pairs stay global (each stage takes its own by key); "sum" and "rows" values go to
    rank 0 only."""
    own = dom.gid[:dom.n_own]
    out = {}
    for name, g in glob.items():
        s = State(blocks={f: np.ascontiguousarray(a[:, own]) for f, a in g.blocks.items()},
                  bonds={f: a[dom.bond_gid] for f, a in g.bonds.items()}, pairs=g.pairs)
        for f, (arr, how) in g.values.items():
            if how in ("sum", "rows") and rank != 0:
                arr = np.zeros_like(arr) if how == "sum" else arr[:0]
            s.values[f] = arr
        out[name] = s
    return out


def kept_states(states):
    """This rank's own packed states in the form restore() takes (for a domain with the same own
    blocks and bonds: each rank keeps its values, whatever their combination)."""
    return {name: State(blocks=s.blocks, bonds=s.bonds, pairs=s.pairs, values={f: a for f, (a, _) in s.values.items()})
            for name, s in states.items()}


def restore(stages, states):
    """Unpack each stateful stage's state (a stage without one in states keeps its fresh state)."""
    for st in stages:
        if st.name in states:
            st.unpack(states[st.name])
