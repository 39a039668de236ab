"""Contact rebuilds: new candidate pairs, and the blocks' migration and re-balancing with them.

One code path on any rank count (on one rank nothing is exchanged and no block moves), and no
array of the model's size travels: at a rebuild step (decided collectively: a vertex may have
moved half the margin since the last broad phase, or a bond retired)
  - the bonds retired since the last rebuild are made known to all ranks (their ids only);
  - a block belongs to the rank whose region holds its centroid: blocks that left their region
    move to the rank that holds them now, point to point, with all their stage state
    (parallel/migration.py; their counts too, between neighbours, unless the regions were cut
    again or a block went past the neighbours). When the largest rank holds more than (1 + imbalance) times the
    mean, the regions are cut again first (partition.bisection_regions: histograms reduced over
    the ranks) and blocks move to their new ranks the same way;
  - each rank sends its neighbours (the ranks whose regions come within two radii and two
    margins of its own) the blocks near their regions, and runs the broad phase over its own
    and these blocks (physics/contact/broadphase.py): O(N/P). A pair belongs to the rank of its
    lower-id block, which keeps its history and sends the far block's force back;
  - the domain and its pipeline are built anew (each rank and its neighbours checking that their
    halo plans match: _agreed), and every stage takes its state back.
A pair's test reads its two blocks only, and each own row of the time step's contact bound sums
the same pairs in the same order on any rank count, so the run continues as if nothing happened:
results do not depend on the rank count.
"""

import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from ..errors import InstabilityError
from ..physics.contact.broadphase import bond_graph, contact_pairs, corner_pairs, max_drift, max_step
from ..physics.stage import State, pairs_of
from ..physics.timestep import contact_bounds, polygons_of
from .domain import Domain, bonds_of_blocks
from .migration import migrate, unmoved
from .partition import bisection_regions, box_distance, near_box, region_of
from .state import DOMAIN, RECEIVED, allgather_flat, restore, stage_states
from .store import (STATICS, Layout, bond_rows_of, bonds_of_columns, bonds_of_rows, bonds_per_block, columns_of_store,
                    corners_of_columns, lists_of_columns,
                    corners_per_block, interleave_columns, load_columns, loads_per_block, radius_of, retire_in_columns,
                    statics_of, store_model)

NEAR_TAG, PAIRS_TAG, AGREE_TAG = 31, 32, 33
FAR_PARTNERS = "bond or pair partners lie farther from their blocks than the contact margin at a rebuild"
FAR_ADVICE = "a bond opened that wide, or blocks jumped; a larger [contact] margin or a smaller dt"


@dataclass
class Watch:
    """What the per-step reduction found (maxima over the ranks)."""
    drift: float        # largest vertex move since the last broad phase
    step: float         # largest vertex move in one step
    requested: bool     # a bond retired last step
    deepest: float      # deepest contact penetration of last step / the smaller block's size
    unresisted: float   # largest overlap of two polygons no contact resists / the smaller block's size
    contacts: tuple     # last step's acting contacts' bound (omega^2, lambda_C, computed) (physics/contact/bound.py)

    def due(self, margin):
        return self.drift > 0.5 * margin or self.requested


class ContactRebuild:
    """The rebuilds of one run. Its own state (the own blocks' positions at the last broad phase,
    the rebuild count) follows the stage-state protocol, so checkpoints carry it."""
    name = "rebuild"

    def __init__(self, model, comm, imbalance=0.2):
        self.model = model   # the set-up's: the whole scene, or a region's (parallel/store.py)
        self.store = model   # the blocks this rank holds now: the whole scene's, or its own and ghosts' store
        self.lists = None    # the own blocks' lists of their static columns (parallel/store.OwnLists)
        self.load_columns = None  # and its own blocks' load columns (a scene with loads)
        self.comm = comm
        self.imbalance = imbalance
        self.regional = model.gid is not None  # built by region: the blocks' static rows (and bonds) travel
        bonds = model.bonds
        if self.regional:  # every block weighs 1 in the bisection
            self.share = model.share_rows(comm.rank)  # the set-up's own rows (not the bond partners)
            keys = model.scene.get("corner_keys", np.zeros(0, np.int64))
            mx = lambda x: comm.allreduce(int(x), op=MPI.MAX)  # noqa: E731
            st = model.strength
            self.layout = Layout(mx(np.diff(model.offsets).max() if model.nblocks else 0), model.element is not None,
                                 mx(bonds_per_block(model, self.share)), 0 if st is None else (3 if st[3] is None else 5),
                                 mx(corners_per_block(model, self.share, keys)))
            self.lmax = comm.allreduce(loads_per_block(model), op=MPI.MAX)  # 0: no loads, no load columns
            self.rmax = comm.allreduce(float(model.radius.max()) if model.nblocks else 0.0, op=MPI.MAX)
            self.corner_keys = np.zeros(0, np.int64)  # the store's (its rows), from the columns (domain())
            self.holds = np.zeros(0, bool)  # per store bond (domain()), from the columns that carry them
        else:
            self.active = model.free.all(axis=0)
            self.weight = (1 + np.bincount(bonds.a, minlength=model.nblocks)
                           + np.bincount(bonds.b, minlength=model.nblocks)).astype(np.int64)
            self.rmax = float(model.radius.max()) if model.nblocks else 0.0
            self.corner_keys = corner_pairs(model.vertices, model.offsets, np.sort(bonds.a * model.nblocks + bonds.b)) \
                if bonds.count else np.zeros(0, np.int64)
            self.holds = np.ones(bonds.count, dtype=bool)  # bonds that still hold (retirements are shared)
        self.regions = None
        self.count = 0
        self.rebalances = 0
        self.migrations = 0   # blocks that changed rank
        self.moved = 0        # of which at the last rebuild (on every rank: 0 means no own set changed)
        self.route = None     # the ranks migration exchanges counts with (None: all, an Alltoall)
        self.time = 0.0       # wall time spent rebuilding
        self.time_broad = 0.0  # of which in the broad phase
        self.received = 0.0    # bytes this rank received in the rebuilds' messages
        self._local = np.zeros(8)
        self._glob = np.zeros(8)
        self._bonded = (None, None)  # (bonded keys, bond graph) of the bonds that hold
        self.qref = None      # (3, n_own) positions of own blocks at the last broad phase
        self.radius = None    # (n_own,) their bounding radii
        self.bond_gid = None  # the domain's own bonds
        self.bond_rows = None  # and their rows in the store
        self.near = None      # (ids, q, own rows, lo, hi) of the last broad phase (contact_bounds)
        self.carried = None   # a region's restart: the checkpoint's states that came to this rank

    def pack(self):
        """The drift's reference positions, the count, and which own bonds still hold (a restart
        needs the bonds retired before it: domain())."""
        return State(blocks={"qref": self.qref}, bonds={"holds": self.holds[self.bond_rows if self.regional else self.bond_gid]},
                     values={"count": (np.array([self.count], np.int64), "max")})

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
        loc[5:8] = ctx.contact_rows
        if self.comm.size > 1:
            self.comm.Allreduce(loc, self._glob, op=MPI.MAX)
            g = self._glob
        else:
            g = loc
        return Watch(float(g[0]), float(g[1]), bool(g[2] > 0), float(g[3]), float(g[4]), (float(g[5]), float(g[6]), float(g[7])))

    # -- set-up ----------------------------------------------------------------------------------

    def start(self, q, v, pairs_from=None, holds=None, carried=None):
        """The first domain, from the model-wide kinematics q, v of the set-up (the reference
        state, or a checkpoint's, with its pairs (lo, hi), which must go on, and which bonds
        held at its last rebuild): regions by bisection, then the same neighbourhood and broad
        phase as every rebuild. Built by region: q, v of the set-up model's rows, and at a
        restart carried, the checkpoint's states of its share's blocks, of the bonds and of the
        pairs they own (_start_region)."""
        comm, n = self.comm, self.model.nblocks
        if holds is not None:
            self.holds = np.asarray(holds, bool).copy()
        if self.regional:
            return self._start_region(q, v, carried)
        if comm.size > 1:
            lo, hi = (comm.rank * n) // comm.size, ((comm.rank + 1) * n) // comm.size  # a fixed share of ids
            self.regions = bisection_regions(comm, q[:2, lo:hi].T, self.weight[lo:hi], comm.size)
            own = np.flatnonzero(region_of(np.ascontiguousarray(q[:2].T), self.regions) == comm.rank)
        else:
            own = np.arange(n)
        return self.domain(own, q[:, own], v[:, own], pairs_from, detached=~self.holds)

    def _start_region(self, q, v, carried=None):
        """start() of a scene built by region (its share of the ids, and in a bonded scene the
        bond partners around them): regions by bisection of the share, then each of its blocks,
        with its static columns and the rows of the bonds of which it is block a, to the rank of
        its region. A restart's carried states (the share's blocks, bonds and the pairs they own,
        values as this rank restores them; which bonds held go into the columns) go with them,
        and their pairs go on (domain(): pairs_from); the states that arrived wait in
        self.carried for the stages (run/simulation.py)."""
        comm, model = self.comm, self.model
        rows = self.share
        if q.shape[1] != rows.size:  # the model's rows: keep the share's (a bonded region has its partners too)
            q, v = q[:, rows], v[:, rows]
        cen = np.ascontiguousarray(q[:2].T)
        # cut where the id shares already lie, where either axis would do (home): few blocks move
        self.regions = bisection_regions(comm, cen, np.ones(rows.size, np.int64), comm.size,
                                         home=np.full(rows.size, comm.rank))
        dest = region_of(cen, self.regions)
        bad = comm.allreduce(int((dest < 0).sum()), op=MPI.SUM)  # every rank stops together
        if bad:
            raise InstabilityError(f"{bad} block centroids are not finite at the set-up")
        states = dict(carried or {})
        states[DOMAIN] = State(blocks={"q": q, "v": v})
        holds = None
        if self.name in states and "holds" in states[self.name].bonds:  # a restart's: of the share's bonds (block a)
            holds = np.ones(model.bonds.count, bool)
            holds[bonds_of_rows(model, rows)] = states[self.name].bonds["holds"]
        held = _Holding(model, rows)
        states[STATICS] = self._statics(statics_of(model, rows, self.layout, holds, model.scene.get("corner_keys")),
                                        lambda: load_columns(model, rows, self.lmax),
                                        lambda: bond_rows_of(model, held.bond_rows, self.layout))
        # a restart's pairs stay lists (kept whole, then arrived), as at a rebuild: no slot is sorted
        ids, bond_ids, states, nbytes = migrate(comm, model, held, states, dest, merge_pairs=False)
        self.received += nbytes
        kin = states[DOMAIN].blocks
        statics = self._arrived(states.pop(STATICS), bond_ids)  # domain() lets go of each part once read
        pairs = None
        if carried is not None:
            self.carried = states
            pairs = pairs_of(states, model.n_global, own=ids) or (np.zeros(0, np.int64), np.zeros(0, np.int64))
        return self.domain(ids, kin["q"], kin["v"], pairs_from=pairs, statics=statics)

    def _statics(self, columns, loads, bonds):
        """The STATICS pseudo-stage of the own blocks: their static columns, their load columns
        and the rows of the bonds of which they are block a (loads(), bonds(): computed only
        where the scene has loads, bonds)."""
        return State(blocks={"columns": columns, **({"loads": loads()} if self.lmax else {})},
                     bonds={"rows": bonds()} if self.layout.bmax else {})

    @staticmethod
    def _arrived(statics, bond_ids):
        """What domain() takes of the STATICS pseudo-stage that migration brought (its block
        arrays, and its bonds' rows with their ids)."""
        return {**statics.blocks, "bonds": (bond_ids, statics.bonds.get("rows"))}

    def _rows(self, gids):
        """The store's rows of blocks gids (all of them held here)."""
        return np.searchsorted(self.store.gid, gids) if self.regional else gids

    def _weights(self, own):
        """The bisection weights of own blocks (global ids): 1 + their bond count."""
        return np.ones(len(own), np.int64) if self.regional else self.weight[own]

    # -- the pieces of a rebuild ---------------------------------------------------------------------

    def _slack(self, margins=1.0):
        """The neighbourhood's reach beyond two radii: `margins` contact margins (and a little)."""
        return margins * self.model.contact_margin + 1e-9 * self.model.size

    def neighbours(self, slack):
        """Ranks whose regions come within two of the largest radii and `slack` of this rank's."""
        if self.comm.size == 1:
            return np.zeros(0, np.int64)
        d = box_distance(self.regions[self.comm.rank], self.regions)
        d[self.comm.rank] = np.inf
        return np.flatnonzero(d <= 2.0 * self.rmax + slack)

    def neighbourhood(self, own, q, v, slack, statics=None):
        """Own blocks and the neighbours' blocks near this rank's region: sorted ids, their owners,
        q and v (and the static columns, where given for the own blocks: they travel with the
        ghosts). A block goes to a neighbour whose region its circle comes within rmax + slack
        of. Two blocks closer than r_i + r_j + slack therefore reach the ranks that own either:
        with slack = margin (and a little) every pair the broad phase can find, and every bond
        that holds (its blocks touch, open by less than the margin; domain() checks it)."""
        comm, rank = self.comm, self.comm.rank
        ndof = q.shape[0]
        nbrs = self.neighbours(slack)
        if not nbrs.size:
            return own, np.full(own.size, rank, np.int64), q, v, statics
        cen = np.ascontiguousarray(q[:2].T)
        rad = self.model.radius[own] if statics is None else radius_of(statics)
        reach = self.rmax + slack
        width = 1 + 2 * ndof + (0 if statics is None else statics.shape[0])
        out = {}
        for s in nbrs:
            sel = near_box(cen, rad + reach, self.regions[s])
            cols = [own[sel][None].astype(float), q[:, sel], v[:, sel]] + ([] if statics is None else [statics[:, sel]])
            out[int(s)] = np.ascontiguousarray(np.concatenate(cols).T)
        # one round: each message's length is read from its envelope (a probe), not sent first
        reqs = [comm.Isend(buf, dest=s, tag=NEAR_TAG) for s, buf in out.items()]
        got = {}
        status = MPI.Status()
        for s in nbrs:
            comm.Probe(source=int(s), tag=NEAR_TAG, status=status)
            buf = np.empty((status.Get_count(MPI.DOUBLE) // width, width))
            comm.Recv(buf, source=int(s), tag=NEAR_TAG)
            got[int(s)] = buf
        MPI.Request.Waitall(reqs)
        self.received += sum(b.nbytes for b in got.values())
        # merge the few arrived rows into the own ones (both sorted, disjoint): one pass over them
        g = np.concatenate(list(got.values()))
        gids = g[:, 0].astype(np.int64)
        order = np.argsort(gids, kind="stable")
        g, gids = g[order], gids[order]
        gown = np.concatenate([np.full(len(b), s, np.int64) for s, b in got.items()])[order]
        at_own = np.arange(own.size) + np.searchsorted(gids, own)
        at_got = np.searchsorted(own, gids) + np.arange(gids.size)
        n = own.size + gids.size
        ids = np.empty(n, np.int64)
        ids[at_own], ids[at_got] = own, gids
        owners = np.full(n, rank, np.int64)
        owners[at_got] = gown
        qn = interleave_columns(q, at_own, g, at_got, 1)
        vn = interleave_columns(v, at_own, g, at_got, 1 + ndof)
        cols = None if statics is None else interleave_columns(statics, at_own, g, at_got, 1 + 2 * ndof)
        return ids, owners, qn, vn, cols

    def retire(self, dom, stages, columns=None):
        """The bonds that stopped holding since the last rebuild. Built whole: collective, known to
        all ranks (their ids only); returns the bonds retired before it (domain(): detached). By
        region: marked in `columns`, the own blocks' static columns, which are block a of them (no
        message; returns None: the columns say which are detached)."""
        before = ~self.holds
        if not self.model.nbonds_global:  # loose blocks: nothing to retire, and no message
            return before
        at = dom.bond_rows if self.regional else dom.bond_gid
        gone = [dom.bond_gid[~st.holding() & self.holds[at]] for st in stages if hasattr(st, "holding")]
        gone = np.concatenate(gone) if gone else np.zeros(0, np.int64)
        if self.regional:  # in the own blocks' columns, which go on to the ranks that hold them (no message)
            retire_in_columns(columns, self.layout, np.sort(gone))
            return None
        if self.comm.size > 1:
            gone = allgather_flat(self.comm, gone, np.int64)
        if gone.size:
            self.holds[gone] = False
            self._bonded = (None, None)
        return before

    def bonded(self):
        """Sorted keys and graph of the bonds that hold (computed again only when bonds retired)."""
        keys, graph = self._bonded
        if keys is None:
            m = self.store
            a, b = m.bonds.a[self.holds], m.bonds.b[self.holds]
            keys, graph = np.sort(a * m.nblocks + b), bond_graph(a, b, m.nblocks)
            self._bonded = (keys, graph)
        return keys, graph

    def destinations(self, own, cen):
        """Collective: the rank each own block belongs to now (its region's; the regions are cut
        again when the ranks' loads drift apart), and the count of blocks that change rank; and
        whether every block that moves goes to a neighbouring region (then migration exchanges
        its counts with the neighbours alone: self.route)."""
        comm, size = self.comm, self.comm.size
        if size == 1:
            self.moved = 0
            return np.zeros(own.size, np.int64)
        dest = region_of(cen, self.regions)
        nbrs = self.neighbours(self._slack())
        tally = np.zeros(size + 3, np.int64)
        tally[:size] = np.bincount(np.maximum(dest, 0), weights=self._weights(own), minlength=size)
        tally[size] = int((dest != comm.rank).sum())
        tally[size + 1] = int((dest < 0).sum())  # a centroid in no region: not a finite number
        tally[size + 2] = int(((dest != comm.rank) & ~np.isin(dest, nbrs)).sum())  # beyond the neighbours
        total = np.empty_like(tally)
        comm.Allreduce(tally, total, op=MPI.SUM)
        if total[size + 1]:
            raise InstabilityError(f"{int(total[size + 1])} block centroids are not finite at a contact rebuild")
        self.route = nbrs if not total[size + 2] else None  # migration's counts: the neighbours' (or all)
        load = total[:size]
        if load.max() > (1.0 + self.imbalance) * load.mean():
            self.rebalances += 1
            self.regions = bisection_regions(comm, cen, self._weights(own), size,
                                             home=np.full(own.size, comm.rank))
            dest = region_of(cen, self.regions)
            total[size] = comm.allreduce(int((dest != comm.rank).sum()), op=MPI.SUM)
            self.route = None  # the new regions send blocks anywhere
        self.moved = int(total[size])
        self.migrations += self.moved
        return dest

    def domain(self, own, q, v, pairs_from=None, detached=None, statics=None):
        """Collective: the domain of the own blocks `own` (sorted ids) at kinematics q, v (their
        columns): the neighbourhood, then the broad phase over it, or the given pairs (lo, hi), a
        checkpoint's, cut down to the pairs of own blocks. Those were found up to a margin/2 of
        drift and a step before the checkpoint, margin/2 at most, and the regions are new: their
        neighbourhood reaches 3.5 margins. detached: bonds retired before the last rebuild
        (domain.Domain; built by region, the columns say it). statics: what the own blocks
        brought (built by region: their columns, their load columns where the scene has loads,
        and (ids, rows) of the bonds of which they are block a; _statics, _arrived): the store is
        made anew from them and the ghosts' (parallel/store.py)."""
        rank, margin = self.comm.rank, self.model.contact_margin
        slack = self._slack(3.5 if pairs_from is not None else 1.0)
        # the arrived parts are let go of as soon as they are read: a rebuild's peak memory is here
        ids, owners, qn, vn, cols = self.neighbourhood(own, q, v, slack,
                                                       None if statics is None else statics.pop("columns"))
        lost = 0
        is_own = owners == rank
        if self.regional:
            self.load_columns = statics.get("loads")
            loads = None if self.load_columns is None else (np.searchsorted(ids, own), self.load_columns)
            carried = bonds_of_columns(self.model, ids, cols, self.layout, statics.pop("bonds"))
            self.store = store_model(self.model, ids, cols, loads, self.layout, carried)
            self.lists = lists_of_columns(ids, cols, self.layout, is_own)  # the columns themselves go
            self.holds, detached = carried.holds, carried.detached
            self.corner_keys = corners_of_columns(ids, cols, self.layout)
            self._bonded = (None, None)
            lost = int(is_own[carried.lost].sum())  # own blocks' bonds, not detached, whose partner is not here
            del cols, carried
        store = self.store
        rows = self._rows(ids)
        owner = np.full(store.nblocks, -1, np.int64)
        owner[rows] = owners
        polygons = polygons_of(store, rows)  # for the broad phase
        t0 = time.perf_counter()
        if pairs_from is None:
            keys, graph = self.bonded()
            voff, vrel, _ = polygons
            if self.regional:  # the store's rows are the neighbourhood's, in id order: its pairs' rows
                lo, hi = contact_pairs(qn, store.radius, vrel, voff, store.free.all(axis=0), margin, keys, graph,
                                       self.corner_keys, own=is_own)
            else:
                lo, hi = contact_pairs(qn, store.radius[rows], vrel, voff, self.active[ids], margin, keys,
                                       graph, self.corner_keys, ids=ids, own=is_own, nglobal=self.model.n_global)
        else:
            lo, hi = (np.asarray(x, np.int64) for x in pairs_from)
            if self.regional:  # its own pairs (lower id own); those of its blocks of higher id are the neighbours'
                lo, hi = self._shared_pairs(lo, hi, ids, owners, slack)
                lo, hi, unheld = self._held_pairs(lo, hi)
                lost += unheld
            lo, hi = self._rows(lo), self._rows(hi)
            mine = (owner[lo] == rank) | (owner[hi] == rank)
            lo, hi = lo[mine], hi[mine]
        self.time_broad += time.perf_counter() - t0
        self._known(owner, own, lo, hi, detached, lost)
        self.near = (rows, qn, np.flatnonzero(is_own), lo, hi)
        dom = Domain(store, rank, self.comm.size, owner=owner, state=(qn, vn), ids=ids, pairs=(lo, hi),
                     detached=detached)
        self._agreed(dom, owner, lo, hi, slack)
        self.follow(dom)
        return dom

    def _agreed(self, dom, owner, lo, hi, slack):
        """Point to point with the neighbours (neighbours(slack), the neighbourhood's, a symmetric
        relation): each pair of ranks agrees on what its halo exchanges will carry, or both stop
        with a message where one would otherwise wait forever for a message never sent. Each rank
        sends each neighbour s the counts of ghost states, bond forces and pair forces it will
        send s and those it expects from s, and a hash of the keys of the pairs it shares with s
        (one block own, the other s's); s checks both directions against its own, so both ranks
        of a mismatch see it. Seven integers a neighbour, then one reduction, so that every rank
        stops together: where the bond forces' counts differ, a rank holds a bond whose partner's
        rank does not know it (built by region, only the ranks that hold block a know a bond: its
        b's rank lacks a when the bond opened wider than the neighbourhood's reach), which is the
        instability _known reports; any other mismatch is an internal inconsistency."""
        comm, rank = self.comm, self.comm.rank
        if comm.size == 1:
            return
        nbrs = [int(s) for s in self.neighbours(slack)]
        planned = (set(dom.forward_send) | set(dom.forward_recv) | set(dom.reverse_send) | set(dom.reverse_recv)
                   | set(dom.pairs.send) | set(dom.pairs.recv))
        beyond = sorted(planned - set(nbrs))  # ghosts come from neighbours only: not on a correct path
        other = np.where(owner[lo] == rank, owner[hi], owner[lo])  # lo, hi: the store's rows
        shared = np.flatnonzero(other != rank)
        gid = self.store.gid
        glo, ghi = (lo[shared], hi[shared]) if gid is None else (gid[lo[shared]], gid[hi[shared]])
        digest = _pair_digest(glo * self.model.n_global + ghi, other[shared])

        def sends(s):
            return [dom.forward_send[s].size if s in dom.forward_send else 0,
                    dom.reverse_send[s].size if s in dom.reverse_send else 0,
                    dom.pairs.send[s].size if s in dom.pairs.send else 0]

        def expects(s):
            return [dom.forward_recv[s].size if s in dom.forward_recv else 0,
                    dom.reverse_recv[s][1] if s in dom.reverse_recv else 0,
                    dom.pairs.recv[s][1] if s in dom.pairs.recv else 0]

        out = {s: np.array(sends(s) + expects(s) + [digest.get(s, 0)], np.int64) for s in nbrs}
        reqs = [comm.Isend(buf, dest=s, tag=AGREE_TAG) for s, buf in out.items()]
        disagree = []
        flags = np.zeros(2, np.int64)  # bond forces' counts differ; something else differs
        got = np.empty(7, np.int64)
        for s in nbrs:
            comm.Recv(got, source=s, tag=AGREE_TAG)
            if list(got) != expects(s) + sends(s) + [digest.get(s, 0)]:
                disagree.append(s)
                flags[0 if (got[1], got[4]) != (expects(s)[1], sends(s)[1]) else 1] = 1
        MPI.Request.Waitall(reqs)
        flags[1] |= bool(beyond)
        comm.Allreduce(MPI.IN_PLACE, flags, op=MPI.MAX)
        if flags[0]:
            raise InstabilityError(f"{FAR_PARTNERS}{f' (ranks {rank} and {disagree})' if disagree else ''}: "
                                   f"{FAR_ADVICE}")
        if flags[1]:
            raise RuntimeError(f"rank {rank}: the halo exchanges of a rebuild would not match: ranks "
                               f"{beyond + disagree} hold other ghosts or pairs of the blocks this rank "
                               "shares with them (an internal inconsistency; please report it)")

    def _shared_pairs(self, lo, hi, ids, owners, slack):
        """Collective, a region's restart: the pairs (lo, hi: global ids) of blocks own here, from
        its own pairs (lo own) and those the neighbours own whose block hi is own here, sorted by
        key; each rank sends each neighbour (neighbours(slack), as the neighbourhood's) the keys
        of its pairs whose hi that neighbour owns."""
        comm, rank, n = self.comm, self.comm.rank, self.model.n_global
        keys = lo * n + hi
        at = np.minimum(np.searchsorted(ids, hi), max(ids.size - 1, 0))
        far = np.where(ids[at] == hi, owners[at], rank) if ids.size else np.full(hi.size, rank)
        nbrs = self.neighbours(slack)
        if not nbrs.size:
            return lo, hi
        reqs = [comm.Isend(np.ascontiguousarray(keys[far == s]), dest=int(s), tag=PAIRS_TAG) for s in nbrs]
        got = [keys]
        status = MPI.Status()
        for s in nbrs:
            comm.Probe(source=int(s), tag=PAIRS_TAG, status=status)
            buf = np.empty(status.Get_count(MPI.INT64_T), np.int64)
            comm.Recv(buf, source=int(s), tag=PAIRS_TAG)
            got.append(buf)
            self.received += buf.nbytes
        MPI.Request.Waitall(reqs)
        keys = np.sort(np.concatenate(got))
        return keys // n, keys % n

    def _held_pairs(self, lo, hi):
        """The pairs (global ids) both of whose blocks the store holds, and the count of the
        others (partners beyond the neighbourhood: _known stops the run)."""
        gid = self.store.gid
        held = np.ones(lo.size, bool)
        for x in (lo, hi):
            at = np.minimum(np.searchsorted(gid, x), gid.size - 1)
            held &= gid[at] == x
        return lo[held], hi[held], int((~held).sum())

    def _known(self, owner, own, lo, hi, detached, lost=0):
        """Collective: stop every rank together where a rank lacks the partner of one of its
        pairs (lo, hi: the store's rows; lost: pairs whose partner is not in the store) or
        holding bonds (a bond opened wider than the margin)."""
        bonds = self.store.bonds
        near = bonds_of_blocks(self.store, self._rows(own)) if bonds.count else np.zeros(0, np.int64)
        if detached is not None:
            near = near[~detached[near]]
        missing = int((owner[bonds.a[near]] < 0).sum() + (owner[bonds.b[near]] < 0).sum()
                      + (owner[lo] < 0).sum() + (owner[hi] < 0).sum()) + lost
        if self.comm.size > 1:
            missing = self.comm.allreduce(missing, op=MPI.SUM)
        if missing:
            raise InstabilityError(f"{missing} {FAR_PARTNERS}: {FAR_ADVICE}")

    def contact_bounds(self):
        """Collective: the contacts' (omega_max^2, lambda_C) bounds of the last broad phase's pairs
        (run/dt.py), the largest own rows over the ranks. Their polygons are made again from the
        store (the first dt and the tests ask for it; kept, they held 60 MB a rank at 10^6 blocks
        on 2 ranks through the run)."""
        ids, q, rows, lo, hi = self.near  # ids, lo, hi: the store's rows
        polygons = polygons_of(self.store, ids)
        local = np.array(contact_bounds(self.store, q, lo, hi, ids=ids, rows=rows, polygons=polygons))
        if self.comm.size > 1:
            out = np.empty(2)
            self.comm.Allreduce(local, out, op=MPI.MAX)
            local = out
        return float(local[0]), float(local[1])

    def follow(self, dom):
        """Reference positions for the drift: the domain's own blocks as they are now."""
        self.qref = dom.q[:, :dom.n_own].copy()
        self.radius = np.ascontiguousarray(self.store.radius[dom.rows])
        self.bond_gid = dom.bond_gid
        self.bond_rows = dom.bond_rows

    def rebuild(self, dom, stages, build):
        """Retire, migrate, find the pairs, build the new domain and stages (build(dom) gives the
        stage list; self.moved already says whether any own set changed) and restore their state;
        returns (dom, stages). Where no block changes rank on any rank (the destinations' sum
        says so), migration sends nothing and is skipped."""
        t0 = time.perf_counter()
        received0 = RECEIVED[0]
        # the own blocks' columns, made again from the store (none are kept between rebuilds)
        cols = columns_of_store(self.store, dom.rows[:dom.n_own], self.layout, self.lists) if self.regional else None
        detached = self.retire(dom, stages, cols)
        own = dom.gid[:dom.n_own]
        dest = self.destinations(own, np.ascontiguousarray(dom.q[:2, :dom.n_own].T))
        states = stage_states(dom, stages)
        if self.regional:  # the own blocks' columns of the store (they made it), and their bonds' rows
            states[STATICS] = self._statics(cols, lambda: self.load_columns,
                                            lambda: bond_rows_of(self.store, dom.bond_rows, self.layout))
            del cols  # the states hold them, until migration has sent them
        ids, bond_ids, states, nbytes = (migrate(self.comm, self.store, dom, states, dest, merge_pairs=False,
                                                 neighbours=self.route) if self.moved else unmoved(dom, states))
        self.received += nbytes
        kin = states[DOMAIN].blocks
        statics = self._arrived(states.pop(STATICS), bond_ids) if self.regional else None
        new = self.domain(ids, kin["q"], kin["v"], detached=detached, statics=statics)
        if any(len(a) != new.bonds_local for s in states.values() for a in s.bonds.values()):
            raise RuntimeError(f"rank {self.comm.rank}: the bonds that arrived are not those the new domain owns")
        new_stages = build(new)
        restore(new_stages, states)
        for st in stages:  # their state is in the new stages now: nothing reads their arrays
            if hasattr(st, "release"):
                st.release()
        dom.pairs.release()
        self.count += 1
        self.time += time.perf_counter() - t0
        self.received += RECEIVED[0] - received0
        return new, new_stages


def _pair_digest(keys, other):
    """Per rank s of `other` (the rank of each pair's block that is not own): a hash of the pairs'
    keys, the same for any order (a sum of splitmix64 mixes, wrapping in 64 bits)."""
    x = keys.astype(np.uint64)
    with np.errstate(over="ignore"):
        x = x + np.uint64(0x9E3779B97F4A7C15)
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    out = {}
    for s in np.unique(other):
        out[int(s)] = int(np.sum(x[other == s], dtype=np.uint64).view(np.int64))
    return out


class _Holding:
    """What migration reads of a domain, for blocks held before the first one: the set-up model's
    rows `rows` (its share, ascending), the bonds of which they are block a, no pairs."""

    def __init__(self, model, rows):
        self.gid = model.gid[rows]
        self.n_own = self.gid.size
        self.g2l = np.full(model.nblocks, -1, np.int64)
        self.g2l[rows] = np.arange(rows.size)
        self.bond_rows = bonds_of_rows(model, rows)
        self.bonds_local = self.bond_rows.size
        self.bond_gid = model.bonds.gid[self.bond_rows] if self.bonds_local else np.zeros(0, np.int64)

    def local_of(self, gids):
        """Own indices of blocks by global id (a carried pair's lower-id block is own here)."""
        return np.searchsorted(self.gid, np.asarray(gids, np.int64))
