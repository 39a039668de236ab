"""A rank's region: its own blocks, the ghost blocks its bonds need, and the halo message plan.

Ownership rules (same on every rank, so each rank derives the whole plan without talking):
  - block i belongs to rank owner[i] (recursive coordinate bisection, weighted by bond count);
  - bond k (blocks a < b) belongs to owner[a]; if owner[b] differs, b is a ghost there.
Local numbering: own blocks first (ascending global id), then ghosts (by owning rank, then id).
Force contributions of bond k live in contrib[2k] (on a) and contrib[2k+1] (on b); contributions
of bonds owned elsewhere arrive in contrib[2 nb_local:], one contiguous run per sending rank.
"""

import numpy as np

from .partition import recursive_bisection


class Domain:
    def __init__(self, model, rank, size):
        self.rank, self.size = rank, size
        nb = model.nblocks
        bonds = model.bonds
        weight = 1.0 + np.bincount(bonds.a, minlength=nb) + np.bincount(bonds.b, minlength=nb)
        owner = recursive_bisection(model.centroid, weight, size) if size > 1 else np.zeros(nb, np.int64)
        self.owner = owner
        own = np.flatnonzero(owner == rank)
        bond_owner = owner[bonds.a]
        lbonds = np.flatnonzero(bond_owner == rank)
        ends = np.concatenate([bonds.a[lbonds], bonds.b[lbonds]])
        ghosts = np.unique(ends[owner[ends] != rank])
        ghosts = ghosts[np.lexsort((ghosts, owner[ghosts]))]
        self.gid = np.concatenate([own, ghosts])
        self.n_own, self.n_local = len(own), len(own) + len(ghosts)
        g2l = np.full(nb, -1, dtype=np.int64)
        g2l[self.gid] = np.arange(self.n_local)

        # state, structure of arrays: row 0 x, row 1 y, row 2 rotation
        self.q = np.ascontiguousarray(np.stack([model.centroid[self.gid, 0], model.centroid[self.gid, 1],
                                                np.zeros(self.n_local)]))
        self.q0 = self.q[:, :self.n_own].copy()
        self.v = np.ascontiguousarray(model.velocity0[:, own])
        self.f = np.zeros((3, self.n_own))
        self.mass = np.ascontiguousarray(model.mass[:, own])
        self.free = np.ascontiguousarray(model.free[:, own])
        self.prescribed_group = model.prescribed_group[own].copy()
        self.prescribed_base = np.ascontiguousarray(model.prescribed_velocity[:, own])

        # bonds owned here
        self.bond_gid = lbonds
        self.bonds_local = len(lbonds)
        self.bond_a = g2l[bonds.a[lbonds]]
        self.bond_b = g2l[bonds.b[lbonds]]
        self.bond_normal = np.ascontiguousarray(bonds.normal[lbonds])
        self.bond_arm_a = np.ascontiguousarray(bonds.arm_a[lbonds])
        self.bond_arm_b = np.ascontiguousarray(bonds.arm_b[lbonds])
        self.bond_weight = bonds.weight[lbonds].copy()
        self.bond_kn = bonds.kn[lbonds].copy()
        self.bond_ks = bonds.ks[lbonds].copy()
        self.traction = np.zeros((len(lbonds), 2, 2))

        # loads on own blocks, in global (block, case order) order
        L = model.loads
        mine = np.flatnonzero(owner[L.block] == rank) if L.count else np.zeros(0, np.int64)
        self.load_block = g2l[L.block[mine]]
        self.load_force = np.ascontiguousarray(L.force[mine])
        self.load_moment = L.moment[mine].copy()
        self.load_arm = np.ascontiguousarray(L.arm[mine])
        self.load_fn = L.function[mine].copy()

        # halo plan: forward (ghost kinematics) and reverse (bond forces on the other side)
        self.forward_recv = {}   # rank -> local indices of ghosts it sends us
        self.forward_send = {}   # rank -> local indices of own blocks it needs
        self.reverse_send = {}   # rank -> contrib slots we send it
        self.reverse_recv = {}   # rank -> (first, count) rows of contrib it fills
        cross = np.flatnonzero(owner[bonds.a] != owner[bonds.b])
        cb_owner, cb_other = owner[bonds.a[cross]], owner[bonds.b[cross]]
        for s in range(size):
            if s == rank:
                continue
            gh = ghosts[owner[ghosts] == s]
            if gh.size:
                self.forward_recv[s] = g2l[gh]
            need = np.unique(bonds.b[cross[(cb_owner == s) & (cb_other == rank)]])
            if need.size:
                self.forward_send[s] = g2l[need]
            out = cross[(cb_owner == rank) & (cb_other == s)]  # ascending global bond id
            if out.size:
                self.reverse_send[s] = 2 * np.searchsorted(lbonds, out) + 1
        remote = []
        first = 2 * len(lbonds)
        for s in range(size):
            inc = cross[(cb_owner == s) & (cb_other == rank)]
            if s != rank and inc.size:
                self.reverse_recv[s] = (first, inc.size)
                remote.append(inc)
                first += inc.size
        remote = np.concatenate(remote) if remote else np.zeros(0, np.int64)
        self.contrib = np.zeros((first, 3))

        # per own block: its interface contributions, sorted by global bond id
        blk = np.concatenate([g2l[bonds.a[lbonds]], g2l[bonds.b[lbonds]], g2l[bonds.b[remote]]])
        bid = np.concatenate([lbonds, lbonds, remote])
        slot = np.concatenate([2 * np.arange(len(lbonds)), 2 * np.arange(len(lbonds)) + 1,
                               2 * len(lbonds) + np.arange(len(remote))])
        keep = blk < self.n_own
        blk, bid, slot = blk[keep], bid[keep], slot[keep]
        order = np.lexsort((bid, blk))
        self.csr_slot = slot[order].astype(np.int64)
        self.csr_ptr = np.concatenate([[0], np.cumsum(np.bincount(blk, minlength=self.n_own))]).astype(np.int64)

    @property
    def neighbours(self):
        return sorted(set(self.forward_recv) | set(self.forward_send)
                      | set(self.reverse_send) | set(self.reverse_recv))
