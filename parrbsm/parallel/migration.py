"""Migration: the blocks that leave a rank's region move to the rank that owns them now, with
everything the stages carry for them (the stage-state protocol, physics/stage.py), point to point.

What travels with block i: its columns of every stage's block state, the rows of the bonds it
owns (a bond belongs to the rank of its block a, the lower id) and the slots of the pairs it owns
(a pair belongs to the rank of its lower-id block). Values stay where they are: each rank keeps
its partial sums and maxima, which is what a rank count-independent total needs. One message per
destination: a header of counts (int64), then the arrays' bytes in the order of the stages and
their fields, which every rank knows from its own packed states (the same stages everywhere), so
nothing is pickled. Who sends to whom comes from one Alltoall of the block counts (an array of
the rank count, not of the blocks), or, where every block goes to a neighbouring rank (a contact
rebuild that did not re-cut the regions), from the neighbours' counts alone.
"""

import numpy as np
from mpi4py import MPI

from ..physics.stage import PairState, State

HEADER_TAG, PAYLOAD_TAG, COUNT_TAG = 21, 22, 23


def _pair_names(states):
    return [name for name, s in states.items() if s.pairs is not None]


def _arrays(states, nglobal, blocks, bonds, pairs):
    """The per-item arrays of the given own blocks (columns), bonds (rows) and, per stage with
    pairs, pairs (indices), in the fixed order both sides use. blocks=None: the kept part, a None
    in place of each block and bond array, which _merge takes from the states."""
    out = []
    for name, s in states.items():
        out += [None if blocks is None else np.ascontiguousarray(a[:, blocks]) for a in s.blocks.values()]
        out += [None if blocks is None else np.ascontiguousarray(a[bonds]) for a in s.bonds.values()]
        if s.pairs is not None:
            sub = s.pairs.subset(pairs[name])
            out += [sub.keys, sub.nslot] + list(sub.slots.values())
    return out


def _layout(states, nblk, nbond, npairs):
    """(dtype, shape) of each array of a message with these counts, in _arrays' order."""
    out = []
    for name, s in states.items():
        out += [(a.dtype, (a.shape[0], nblk)) for a in s.blocks.values()]
        out += [(a.dtype, (nbond,) + a.shape[1:]) for a in s.bonds.values()]
        if s.pairs is not None:
            n, slots = npairs[name]
            out += [(np.dtype(np.int64), (n,)), (np.dtype(np.int64), (n,))]
            out += [(a.dtype, (slots,) + a.shape[1:]) for a in s.pairs.slots.values()]
    return out


def _decode(buf, layout):
    out, at = [], 0
    for dtype, shape in layout:
        size = int(np.prod(shape)) * dtype.itemsize
        out.append(np.frombuffer(buf, dtype=dtype, count=int(np.prod(shape)), offset=at).reshape(shape))
        at += size
    return out


RUNS_AT_MOST = 256  # kept runs copied as slices; more (a re-balancing): one gather


def _merged_columns(a, keep, arrived, n_new, pos_keep, pos_arrived, axis=1):
    """The array of n_new items along `axis` (1: a block state's columns; 0: a bond state's rows)
    whose items pos_keep (ascending) are a's items keep (ascending) and whose items pos_arrived
    are those of `arrived`. When a few blocks move, the kept items are a few long runs, copied as
    slices: one pass over the state, where selecting, concatenating and sorting took three."""
    shape = list(a.shape)
    shape[axis] = n_new
    out = np.empty(shape, a.dtype)
    o, src = np.moveaxis(out, axis, 0), np.moveaxis(a, axis, 0)  # views: items first
    if keep.size:
        cut = np.flatnonzero((np.diff(keep) != 1) | (np.diff(pos_keep) != 1)) + 1
        if cut.size < RUNS_AT_MOST:
            starts = np.concatenate([[0], cut])
            ends = np.concatenate([cut, [keep.size]])
            for s0, s1 in zip(starts.tolist(), ends.tolist()):
                n = s1 - s0
                o[pos_keep[s0]:pos_keep[s0] + n] = src[keep[s0]:keep[s0] + n]
        else:
            o[pos_keep] = src[keep]
    if pos_arrived.size:
        o[pos_arrived] = np.moveaxis(arrived, axis, 0)
    return out


def _merge(states, parts, own_ids, bond_ids, keep, keep_bonds, kept_pairs=None):
    """The states made of the kept part and the arrived ones (each a list in _arrays' order),
    sorted as a domain wants them: blocks and bonds by global id, pairs by key. keep, keep_bonds:
    the kept own blocks and bonds (their columns and rows in the states), whose arrays the kept
    part leaves out (_arrays(blocks=None)); they are merged in place (_merged_columns). With kept_pairs (the
    rank's own PairStates before the move, by stage), a stage's pairs are a list: those, whole (a
    superset: unpack takes its pairs by key), then each arrived part's; nothing is sorted or
    copied slot by slot."""
    ids = np.concatenate(own_ids)
    border = np.argsort(ids, kind="stable")
    where = np.empty(ids.size, np.int64)
    where[border] = np.arange(ids.size)  # each block's column in the merged state
    nkeep = own_ids[0].size
    pos_keep, pos_arrived = where[:nkeep], where[nkeep:]
    bids = np.concatenate(bond_ids)
    korder = np.argsort(bids, kind="stable")
    bwhere = np.empty(bids.size, np.int64)
    bwhere[korder] = np.arange(bids.size)  # each bond's row in the merged state
    nkeep_b = bond_ids[0].size
    bpos_keep, bpos_arrived = bwhere[:nkeep_b], bwhere[nkeep_b:]
    merged = {}
    at = 0
    for name, s in states.items():
        m = State(values={f: a for f, (a, _) in s.values.items()})
        for f, a in s.blocks.items():  # the kept part's columns straight from the state
            arrived = [p[at] for p in parts[1:]]
            cols = np.concatenate(arrived, axis=1) if arrived else np.zeros((a.shape[0], 0), a.dtype)
            m.blocks[f] = _merged_columns(a, keep, cols, ids.size, pos_keep, pos_arrived)
            at += 1
        for f, a in s.bonds.items():  # the kept part's rows straight from the state, as the columns
            arrived = [p[at] for p in parts[1:]]
            rows = np.concatenate(arrived) if arrived else np.zeros((0,) + a.shape[1:], a.dtype)
            m.bonds[f] = _merged_columns(a, keep_bonds, rows, bids.size, bpos_keep, bpos_arrived, axis=0)
            at += 1
        if s.pairs is not None and kept_pairs is not None:
            n = 2 + len(s.pairs.slots)
            m.pairs = [kept_pairs[name]] + [PairState(p[at], p[at + 1], dict(zip(s.pairs.slots, p[at + 2:at + n])))
                                            for p in parts[1:]]
            at += n
        elif s.pairs is not None:
            n = 2 + len(s.pairs.slots)
            joined = PairState.joined([PairState(p[at], p[at + 1], dict(zip(s.pairs.slots, p[at + 2:at + n])))
                                       for p in parts])
            at += n
            m.pairs = joined.subset(np.argsort(joined.keys, kind="stable"))
        merged[name] = m
    return ids[border], bids[korder], merged


def unmoved(dom, states):
    """migrate()'s answer where no block leaves or arrives: the own blocks and bonds and the
    states as they are (no message; a rebuild that knows nothing moved anywhere skips migrate)."""
    return dom.gid[:dom.n_own], dom.bond_gid, {name: State(blocks=s.blocks, bonds=s.bonds, pairs=s.pairs,
                                                           values={f: a for f, (a, _) in s.values.items()})
                                               for name, s in states.items()}, 0


def migrate(comm, model, dom, states, dest, merge_pairs=True, neighbours=None):
    """Move the own blocks whose new rank dest (n_own,) is another one there, with their state.
    states: this rank's packed states ({name: State}, stage_states). Collective (an Alltoall of
    the block counts; with `neighbours`, the ranks every rank's blocks go to and come from, the
    same relation on every rank, the counts go to and come from those alone).
    Returns (the new own block ids, sorted; the ids of the bonds they own (block a), sorted; the
    states of the new own blocks, bonds and pairs in the form restore() takes; the bytes
    received). merge_pairs=False leaves each stage's pairs a list (kept, then arrived; _merge),
    which is all a domain's stages need and spares copying every slot at every migration."""
    rank, size = comm.rank, comm.size
    n_own = dom.n_own
    own = dom.gid[:n_own]
    names = _pair_names(states)
    nglobal = model.n_global
    bond_dest = dest[dom.g2l[model.bonds.a[dom.bond_rows]]] if dom.bonds_local else np.zeros(0, np.int64)
    pair_dest = {name: dest[dom.local_of(states[name].pairs.keys // nglobal)] for name in names}

    def select(r):
        return (np.flatnonzero(dest == r), np.flatnonzero(bond_dest == r),
                {name: np.flatnonzero(pair_dest[name] == r) for name in names})

    send_counts = np.bincount(dest, minlength=size).astype(np.int64)
    send_counts[rank] = 0
    recv_counts = np.zeros(size, np.int64)
    if neighbours is None:
        comm.Alltoall(send_counts, recv_counts)
    else:  # point to point: one count to and from each neighbour
        reqs = [comm.Irecv(recv_counts[int(r):int(r) + 1], source=int(r), tag=COUNT_TAG) for r in neighbours]
        reqs += [comm.Isend(send_counts[int(r):int(r) + 1], dest=int(r), tag=COUNT_TAG) for r in neighbours]
        MPI.Request.Waitall(reqs)
    if not send_counts.any() and not recv_counts.any():
        return unmoved(dom, states)
    b, k, p = select(rank)
    if not merge_pairs:  # the kept pairs go whole: select none of them here
        p = {name: np.zeros(0, np.int64) for name in names}
    kept = _arrays(states, nglobal, None, k, p)  # the kept blocks' columns and bonds' rows: merged from the states
    keep, keep_bonds = b, k  # b, k are reused for each destination below
    parts, own_ids, bond_ids = [kept], [own[b]], [dom.bond_gid[k]]

    # headers: block, bond, then per stage with pairs its pair and slot counts
    width = 2 + 2 * len(names)
    sources = np.flatnonzero(recv_counts)
    targets = np.flatnonzero(send_counts)
    headers = {int(r): np.zeros(width, np.int64) for r in sources}
    reqs = [comm.Irecv(headers[int(r)], source=int(r), tag=HEADER_TAG) for r in sources]
    payloads = {}
    for r in targets:
        b, k, p = select(r)
        arrays = [np.asarray(own[b], np.int64), np.asarray(dom.bond_gid[k], np.int64)] \
            + _arrays(states, nglobal, b, k, p)
        h = [b.size, k.size]
        for name in names:
            ns = states[name].pairs.nslot[p[name]]
            h += [p[name].size, int(ns.sum())]
        head = np.array(h, np.int64)
        payloads[int(r)] = (head, np.concatenate([a.reshape(-1).view(np.uint8) for a in arrays])
                            if arrays else np.zeros(0, np.uint8))
        reqs.append(comm.Isend(head, dest=int(r), tag=HEADER_TAG))
    MPI.Request.Waitall(reqs)
    bufs, layouts = {}, {}
    reqs = []
    for r in sources:
        h = headers[int(r)]
        npairs = {name: (int(h[2 + 2 * i]), int(h[3 + 2 * i])) for i, name in enumerate(names)}
        layouts[int(r)] = [(np.dtype(np.int64), (int(h[0]),)), (np.dtype(np.int64), (int(h[1]),))] \
            + _layout(states, int(h[0]), int(h[1]), npairs)
        nbytes = sum(int(np.prod(shape)) * dt.itemsize for dt, shape in layouts[int(r)])
        bufs[int(r)] = np.empty(nbytes, np.uint8)
        reqs.append(comm.Irecv(bufs[int(r)], source=int(r), tag=PAYLOAD_TAG))
    for r, (_, data) in payloads.items():
        reqs.append(comm.Isend(data, dest=r, tag=PAYLOAD_TAG))
    MPI.Request.Waitall(reqs)
    received = 0
    for r in sources:
        arrays = _decode(bufs[int(r)], layouts[int(r)])
        own_ids.append(arrays[0])
        bond_ids.append(arrays[1])
        parts.append(arrays[2:])
        received += bufs[int(r)].size + headers[int(r)].nbytes
    kept_pairs = None if merge_pairs else {name: states[name].pairs for name in names}
    return (*_merge(states, parts, own_ids, bond_ids, keep, keep_bonds, kept_pairs), received)
