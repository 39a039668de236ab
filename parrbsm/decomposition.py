"""Moving blocks under MPI: migration, re-balancing and the contact pairs across ranks.

At every contact rebuild step (decided collectively: a block drifted half the margin, or a bond
retired), the ranks gather the global state (block kinematics and per-block stage state, bond
damage, contact histories) with Allgatherv over numpy buffers, and each rank derives the same new
decomposition from it:
  - a block belongs to the rank whose region holds its centroid (blocks that left migrate);
  - when the largest rank holds more than (1 + imbalance) times the mean, the regions are cut
    again by recursive coordinate bisection (re-balancing);
  - contact candidate pairs come from one broad phase over all blocks; a pair belongs to the rank
    of its lower-id block, which keeps its history and sends the far block's force back.
The domain and its pipeline are then rebuilt and the state restored, so the run continues as if
nothing happened, which is what keeps results independent of the rank count. The gather is
O(N) per rebuild: fine for workstations and small clusters, not for thousands of ranks.
"""

import numpy as np

from .contacts import (boxes_overlap, bond_graph, candidate_pairs, held_by_a_common_neighbour, max_drift,
                       max_step)
from .domain import Domain
from .partition import recursive_bisection, region_of


def allgather_columns(comm, local, gid, n):
    """(k, n_own) arrays of every rank -> (k, n) in global order on every rank."""
    k = local.shape[0]
    counts = np.array(comm.allgather(local.shape[1]))
    send = np.ascontiguousarray(local.T)
    recv = np.empty((counts.sum(), k))
    comm.Allgatherv(send, [recv, counts * k])
    gids = np.empty(counts.sum(), dtype=np.int64)
    comm.Allgatherv(np.ascontiguousarray(gid, dtype=np.int64), [gids, counts])
    out = np.zeros((k, n))
    out[:, gids] = recv.T
    return out


def allgather_flat(comm, arr, dtype):
    arr = np.ascontiguousarray(arr, dtype=dtype)
    counts = np.array(comm.allgather(arr.size))
    out = np.empty(counts.sum(), dtype=dtype)
    comm.Allgatherv(arr, [out, counts])
    return out


def gather_global(comm, model, dom, stages):
    """The global state on every rank (Allgatherv of numpy buffers): kinematics q, v (3, nb);
    per-block stage state {(stage, attr): (3, nb)}; bond damage (broken, slip) or None; contact
    histories (keys, slot starts, edge within its block, anchor, normal force, shear force) in
    key order, or None."""
    n = model.nblocks
    own = dom.gid[:dom.n_own]
    blocks = [dom.q[:, :dom.n_own], dom.v[:, :dom.n_own]]
    names = []
    for st in stages:
        for attr in getattr(st, "block_state", ()):
            blocks.append(getattr(st, attr))
            names.append((st.name, attr))
    stacked = allgather_columns(comm, np.concatenate(blocks), own, n)
    q, v = stacked[0:3], stacked[3:6]
    per_block = {key: stacked[6 + 3 * i:9 + 3 * i] for i, key in enumerate(names)}
    bonds = None
    frac = next((st for st in stages if hasattr(st, "broken")), None)
    if frac is not None:
        nb = model.bonds.count
        gid = allgather_flat(comm, dom.bond_gid, np.int64)
        broken = np.zeros((nb, 2), np.int8)
        slip = np.zeros((nb, 2))
        broken[gid] = allgather_flat(comm, frac.broken.ravel(), np.int8).reshape(-1, 2)
        slip[gid] = allgather_flat(comm, frac.slip.ravel(), np.float64).reshape(-1, 2)
        bonds = (broken, slip)
    history = None
    contact = next((st for st in stages if st.name == "contacts"), None)
    if contact is not None:
        hist = contact.history() if contact.rebuilds else (np.zeros(0, np.int64),) * 2 + (np.zeros(0, np.int64),) \
            + (np.zeros(0),) * 3
        keys = allgather_flat(comm, hist[0], np.int64)
        nslot = allgather_flat(comm, hist[1], np.int64)
        order = np.argsort(keys, kind="stable")
        starts = np.concatenate([[0], np.cumsum(nslot)])[:-1]
        slots = [allgather_flat(comm, hist[2], np.int64)] + [allgather_flat(comm, h, np.float64) for h in hist[3:]]
        # re-pack the per-slot arrays in key order
        from .contacts import _ranges
        src = np.repeat(starts[order], nslot[order]) + _ranges(nslot[order])
        history = (keys[order], np.concatenate([[0], np.cumsum(nslot[order])])[:-1]) + tuple(x[src] for x in slots)
    return q, v, per_block, bonds, history


class Redecomposition:
    name = "decomposition"

    def __init__(self, model, comm, imbalance=0.2):
        self.model = model
        self.comm = comm
        self.imbalance = imbalance
        n = model.nblocks
        owner = np.repeat(np.arange(n), np.diff(model.offsets))
        rel = model.vertices - model.centroid[owner]
        self.radius = np.zeros(n)
        np.maximum.at(self.radius, owner, np.hypot(rel[:, 0], rel[:, 1]))
        self.active = model.free.all(axis=0)
        self.vrel = np.ascontiguousarray(rel)
        self.voff = model.offsets.astype(np.int64)
        self.regions = None
        self.count = 0
        self.rebalances = 0
        self.migrations = 0  # blocks that changed rank
        self.time = 0.0      # wall time spent re-decomposing
        self.owner = None

    def due(self, dom, contact, ctx):
        """Collective: rebuild now? Raises (on every rank) when a block outruns the margin."""
        from mpi4py import MPI
        local = np.array([max_drift(dom.q, contact.qref, contact.radius, dom.n_own) if contact.rebuilds else np.inf,
                          max_step(dom.v, contact.radius, dom.n_own, ctx.dt), float(contact.need_rebuild),
                          contact.deepest])
        glob = np.empty(4)
        self.comm.Allreduce(local, glob, op=MPI.MAX)
        if glob[1] > 0.5 * contact.margin:
            raise contact.too_fast(glob[1], ctx)
        if glob[3] > contact.penetration_limit:  # last step's forces; the deepest pair's rank names it
            pairs = self.comm.allgather(contact.deep_pair if contact.deepest == glob[3] else None)
            raise contact.too_deep(glob[3], next((p for p in pairs if p), None), ctx)
        return glob[0] > 0.5 * contact.margin or glob[2] > 0

    def gather(self, dom, stages):
        """The global state every rank needs to rebuild (see gather_global), and the contact stage."""
        q, v, per_block, bonds, history = gather_global(self.comm, self.model, dom, stages)
        return q, v, per_block, bonds, history, next(st for st in stages if st.name == "contacts")

    def decompose(self, q):
        """New owner of every block (migration, and re-balancing when needed)."""
        comm, model = self.comm, self.model
        cen = np.ascontiguousarray(q[:2].T)
        weight = 1.0 + np.bincount(model.bonds.a, minlength=model.nblocks) \
            + np.bincount(model.bonds.b, minlength=model.nblocks)
        if self.regions is not None:
            owner = region_of(cen, self.regions)
            counts = np.bincount(owner, weights=weight, minlength=comm.size)
            if counts.max() <= (1.0 + self.imbalance) * counts.mean() and (owner >= 0).all():
                return owner
            self.rebalances += 1
        owner, self.regions = recursive_bisection(cen, weight, comm.size, boxes=True)
        return owner

    def pairs(self, q, contact, bonded_keys, bonded_count):
        """Global contact candidate pairs (a < b), sorted, without bonded or corner-held pairs."""
        n = self.model.nblocks
        q = np.ascontiguousarray(q)
        pairs = candidate_pairs(q, self.radius, contact.margin, self.active, n)
        pairs = pairs[boxes_overlap(q, self.vrel, self.voff, pairs, contact.margin)]
        lo, hi = pairs.min(axis=1), pairs.max(axis=1)
        keys = lo * n + hi
        keep = np.ones(len(keys), dtype=bool)
        if bonded_keys.size:
            pos = np.minimum(np.searchsorted(bonded_keys, keys), bonded_keys.size - 1)
            keep &= bonded_keys[pos] != keys
        ck = contact.corner_keys
        if ck.size:
            pos = np.minimum(np.searchsorted(ck, keys), ck.size - 1)
            corner = np.flatnonzero(ck[pos] == keys)
            keep[corner[held_by_a_common_neighbour(bonded_count, lo[corner], hi[corner])]] = False
        order = np.argsort(keys[keep], kind="stable")
        return lo[keep][order], hi[keep][order]

    def rebuild(self, dom, stages, build):
        """Gather, decompose, and build the new domain and stages; returns (dom, stages)."""
        import time
        t0 = time.perf_counter()
        try:
            return self._rebuild(dom, stages, build)
        finally:
            self.time += time.perf_counter() - t0

    def _rebuild(self, dom, stages, build):
        q, v, per_block, bonds, history, old_contact = self.gather(dom, stages)
        owner = self.decompose(q)
        if self.owner is not None:
            self.migrations += int((owner != self.owner).sum())
        self.owner = owner
        model = self.model
        if bonds is not None:
            intact = bonds[0][:, 0] < 2
        else:
            intact = np.ones(model.bonds.count, dtype=bool)
        a, b = model.bonds.a[intact], model.bonds.b[intact]
        bonded_keys = np.sort(a * model.nblocks + b)
        bonded_count = bond_graph(a, b, model.nblocks)
        pa, pb = self.pairs(q, old_contact, bonded_keys, bonded_count)
        new = Domain(model, self.comm.rank, self.comm.size, owner=owner, state=(q, v), pairs=(pa, pb))
        new_stages = build(new)
        for st in new_stages:
            for attr in getattr(st, "block_state", ()):
                getattr(st, attr)[:] = per_block[(st.name, attr)][:, new.gid[:new.n_own]]
            if hasattr(st, "broken") and bonds is not None:
                st.broken[:] = bonds[0][new.bond_gid]
                st.slip[:] = bonds[1][new.bond_gid]
                st.breaks = next(o for o in stages if hasattr(o, "broken")).breaks
            if st.name == "contacts":
                st.corner_keys = old_contact.corner_keys
                st.bonded_keys, st.bonded_count = bonded_keys, bonded_count
                st.time_detect, st.time_forces = old_contact.time_detect, old_contact.time_forces
                st.install(history, old_contact.rebuilds + 1)
        self.count += 1
        return new, new_stages
