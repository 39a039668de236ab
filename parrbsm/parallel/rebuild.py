"""Contact rebuilds: new candidate pairs, and the blocks' migration and re-balancing with them.

One code path on any rank count (on one rank nothing is exchanged and no block moves). At a
rebuild step (decided collectively: a vertex may have moved half the margin since the last broad
phase, or a bond retired), the ranks gather the global kinematics and each derives the same new
decomposition from it:
  - a block belongs to the rank whose region holds its centroid (blocks that left migrate);
  - when the largest rank holds more than (1 + imbalance) times the mean, the regions are cut
    again by recursive coordinate bisection (re-balancing);
  - the candidate pairs come from one broad phase over all blocks (physics/contact/broadphase.py);
    a pair belongs to the rank of its lower-id block, which keeps its history and sends the far
    block's force back.
The domain and its pipeline are then built anew and every stage gets its state back: its own
packed state where no block changed rank, else the states of all ranks gathered to global order
and cut down to the new domain (parallel/state.py). So the run
continues as if nothing happened, which is what keeps results independent of the rank count.
The gather is O(N) per rebuild: right for workstations and small clusters.
"""

import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from ..physics.contact.broadphase import bond_graph, contact_pairs, corner_pairs, max_drift, max_step
from ..physics.stage import State
from .domain import Domain
from .partition import recursive_bisection, region_of
from .state import (RECEIVED, allgather_columns, allgather_flat, gather_states, kept_states, local_states, restore,
                    stage_states)


@dataclass
class Watch:
    """What the per-step reduction found (maxima over the ranks)."""
    drift: float        # largest vertex move since the last broad phase
    step: float         # largest vertex move in one step
    requested: bool     # a bond retired last step
    deepest: float      # deepest contact penetration of last step / the smaller block's size
    unresisted: float   # largest overlap of two polygons no contact resists / the smaller block's size

    def due(self, margin):
        return self.drift > 0.5 * margin or self.requested


class ContactRebuild:
    """The rebuilds of one run. Its own state (the own blocks' positions at the last broad phase,
    the rebuild count) follows the stage-state protocol, so checkpoints carry it."""
    name = "rebuild"

    def __init__(self, model, comm, imbalance=0.2):
        self.model = model
        self.comm = comm
        self.imbalance = imbalance
        bonds = model.bonds
        self.all_bonded = np.sort(bonds.a * model.nblocks + bonds.b)
        self.corner_keys = corner_pairs(model.vertices, model.offsets, self.all_bonded) if bonds.count \
            else np.zeros(0, np.int64)
        self.active = model.free.all(axis=0)
        self.weight = 1.0 + np.bincount(bonds.a, minlength=model.nblocks) + np.bincount(bonds.b, minlength=model.nblocks)
        self.regions = None
        self.owner = None
        self.count = 0
        self.rebalances = 0
        self.migrations = 0   # blocks that changed rank
        self.time = 0.0       # wall time spent rebuilding
        self.time_broad = 0.0  # of which in the broad phase
        self.received = 0.0    # bytes this rank received in the rebuilds' gathers
        self._local = np.zeros(5)
        self._glob = np.zeros(5)
        self._bonded = (None, None, None)  # (holding mask, bonded keys, bond graph) of the last rebuild
        self.qref = None      # (3, n_own) positions of own blocks at the last broad phase
        self.radius = None    # (n_own,) their bounding radii
        self.q = self.pairs = None  # global positions and (lo, hi) pairs of the last broad phase

    def pack(self):
        return State(blocks={"qref": self.qref}, values={"count": (np.array([self.count], np.int64), "max")})

    def unpack(self, state):
        self.qref = state.blocks["qref"].copy()
        self.count = int(state.values["count"][0])

    def watch(self, dom, ctx):
        """Collective (one Allreduce): the maxima the rebuild decision and the run's contact
        checks need, from this rank's own blocks."""
        loc = self._local
        loc[0] = max_drift(dom.q, self.qref, self.radius, dom.n_own) if self.count else np.inf
        loc[1] = max_step(dom.v, self.radius, dom.n_own, ctx.dt)
        loc[2] = float(ctx.rebuild_requested)
        loc[3] = ctx.deepest
        loc[4] = ctx.unresisted
        if self.comm.size > 1:
            self.comm.Allreduce(loc, self._glob, op=MPI.MAX)
            g = self._glob
        else:
            g = loc
        return Watch(float(g[0]), float(g[1]), bool(g[2] > 0), float(g[3]), float(g[4]))

    def decompose(self, q):
        """New owner of every block (migration, and re-balancing when needed)."""
        size = self.comm.size
        if size == 1:
            return np.zeros(self.model.nblocks, np.int64)
        cen = np.ascontiguousarray(q[:2].T)
        if self.regions is not None:
            owner = region_of(cen, self.regions)
            counts = np.bincount(owner, weights=self.weight, minlength=size)
            if counts.max() <= (1.0 + self.imbalance) * counts.mean() and (owner >= 0).all():
                return owner
            self.rebalances += 1
        owner, self.regions = recursive_bisection(cen, self.weight, size, boxes=True)
        return owner

    def domain(self, q, v, holding, pairs_from=None):
        """The domain of this rank for global kinematics q, v: its owner map, and the candidate
        pairs from the broad phase (or the given (lo, hi) pairs, e.g. a checkpoint's)."""
        owner = self.decompose(q)
        if self.owner is not None:
            self.migrations += int((owner != self.owner).sum())
        self.owner = owner
        if pairs_from is None:
            t0 = time.perf_counter()
            model = self.model
            keys, graph = self.bonded(holding)
            pairs_from = contact_pairs(q, model.radius, model.relative_vertices, model.offsets, self.active,
                                       model.contact_margin, keys, graph, self.corner_keys)
            self.time_broad += time.perf_counter() - t0
        self.q, self.pairs = q, pairs_from  # global: the time step's contact bound reads them (run/dt.py)
        dom = Domain(self.model, self.comm.rank, self.comm.size, owner=owner, state=(q, v), pairs=pairs_from)
        self.follow(dom)
        return dom

    def follow(self, dom):
        """Reference positions for the drift: the domain's own blocks as they are now."""
        self.qref = dom.q[:, :dom.n_own].copy()
        self.radius = np.ascontiguousarray(self.model.radius[dom.gid])

    def bonded(self, holding):
        """Sorted keys and graph of the bonds that hold (computed again only when bonds retired)."""
        mask, keys, graph = self._bonded
        if mask is None or not np.array_equal(mask, holding):
            m = self.model
            a, b = m.bonds.a[holding], m.bonds.b[holding]
            keys, graph = np.sort(a * m.nblocks + b), bond_graph(a, b, m.nblocks)
            self._bonded = (holding.copy(), keys, graph)
        return keys, graph

    def holding(self, dom, stages):
        """Global bool per bond: True where a stage says the bond still holds its blocks."""
        mask = np.ones(self.model.bonds.count, dtype=bool)
        for st in stages:
            if hasattr(st, "holding"):
                ids = allgather_flat(self.comm, dom.bond_gid, np.int64)
                mask[ids] &= allgather_flat(self.comm, st.holding(), np.bool_)
        return mask

    def rebuild(self, dom, stages, build):
        """Decompose, find the pairs, build the new domain and stages (build(dom) gives the stage
        list) and restore their state; returns (dom, stages). Where no block changes rank (always
        on one rank) each stage takes back its own packed state; otherwise the states are gathered
        and cut down to the new domains."""
        t0 = time.perf_counter()
        received0 = RECEIVED[0]
        own = dom.gid[:dom.n_own]
        kin = allgather_columns(self.comm, np.concatenate([dom.q[:, :dom.n_own], dom.v[:, :dom.n_own]]), own,
                                self.model.nblocks)
        before = self.owner
        new = self.domain(kin[:dom.ndof], kin[dom.ndof:], self.holding(dom, stages))
        if before is not None and np.array_equal(before, self.owner):
            states = kept_states(stage_states(dom, stages))  # same own blocks and bonds, in the same order
        else:
            states = local_states(gather_states(self.comm, self.model, dom, stages), new, self.comm.rank)
        new_stages = build(new)
        restore(new_stages, states)
        self.count += 1
        self.time += time.perf_counter() - t0
        self.received += RECEIVED[0] - received0
        return new, new_stages
