"""A rank's region: its own blocks, the ghost blocks its bonds and contacts need, and the halo plan.

Ownership rules (same on every rank, so each rank derives the whole plan without talking):
  - block i belongs to rank owner[i] (recursive coordinate bisection, weighted by bond count);
  - bond k (blocks a < b) belongs to owner[a]; if owner[b] differs, b is a ghost there.
Local numbering: own blocks first (ascending global id), then ghosts (by owning rank, then id).
Force contributions of bond k live in contrib[2k] (on a) and contrib[2k+1] (on b); contributions
of bonds owned elsewhere arrive in contrib[2 nb_local:], one contiguous run per sending rank.
"""

import numpy as np

from .partition import recursive_bisection


class InteractionPlan:
    """Pairwise interactions (bonds or contacts) between blocks a < b, owned by owner[a].

    Local interaction k writes its force on a to contrib[2k] and on b to contrib[2k+1];
    interactions owned elsewhere whose b is ours arrive in contrib[2 n_local:], one contiguous run
    per sending rank, in the order of the global list. The CSR lists, per own block, the slots of
    its contributions sorted by `order` (global bond id, or partner id for contacts).
    """

    def __init__(self, a, b, order_a, order_b, owner, rank, size, g2l, n_own, ndof=3):
        mine = np.flatnonzero(owner[a] == rank)
        self.index = mine            # positions in the global list (ascending)
        self.count = len(mine)
        self.a, self.b = g2l[a[mine]], g2l[b[mine]]
        self.send = {}               # rank -> contrib slots we send it (b side of our interactions)
        self.recv = {}               # rank -> (first, count) rows of contrib it fills
        cross = np.flatnonzero(owner[a] != owner[b])
        co, cb = owner[a[cross]], owner[b[cross]]
        for s in range(size):
            out = cross[(co == rank) & (cb == s)] if s != rank else np.zeros(0, np.int64)
            if out.size:
                self.send[s] = 2 * np.searchsorted(mine, out) + 1
        remote = []
        first = 2 * len(mine)
        for s in range(size):
            inc = cross[(co == s) & (cb == rank)] if s != rank else np.zeros(0, np.int64)
            if inc.size:
                self.recv[s] = (first, inc.size)
                remote.append(inc)
                first += inc.size
        remote = np.concatenate(remote) if remote else np.zeros(0, np.int64)
        self.contrib = np.zeros((first, ndof))  # force, moment (and strain forces of linear elements)
        blk = np.concatenate([g2l[a[mine]], g2l[b[mine]], g2l[b[remote]]])
        key = np.concatenate([order_a[mine], order_b[mine], order_b[remote]])
        slot = np.concatenate([2 * np.arange(len(mine)), 2 * np.arange(len(mine)) + 1,
                               2 * len(mine) + np.arange(len(remote))])
        keep = (blk >= 0) & (blk < n_own)
        blk, key, slot = blk[keep], key[keep], slot[keep]
        o = np.lexsort((key, blk))
        self.csr_slot = slot[o].astype(np.int64)
        self.csr_ptr = np.concatenate([[0], np.cumsum(np.bincount(blk, minlength=n_own))]).astype(np.int64)


def ghosts_of(a, b, owner, rank):
    """Far blocks of the interactions this rank owns."""
    mine = owner[a] == rank
    far = b[mine]
    return far[owner[far] != rank]


class Domain:
    def __init__(self, model, rank, size, owner=None, state=None, pairs=None):
        """owner: block -> rank (default: recursive bisection weighted by bond count); state:
        current global (q, v), each (3, nblocks) (default: the reference state); pairs: contact
        candidate pairs (a, b) in global ids, a < b, sorted (default: none yet: the first contact
        rebuild finds them)."""
        self.rank, self.size = rank, size
        nb = model.nblocks
        bonds = model.bonds
        if owner is None:
            weight = 1.0 + np.bincount(bonds.a, minlength=nb) + np.bincount(bonds.b, minlength=nb)
            owner = recursive_bisection(model.centroid, weight, size) if size > 1 else np.zeros(nb, np.int64)
        self.owner = owner
        own = np.flatnonzero(owner == rank)
        pa, pb = pairs if pairs is not None else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        ghosts = np.unique(np.concatenate([ghosts_of(bonds.a, bonds.b, owner, rank),
                                           ghosts_of(pa, pb, owner, rank)]))
        ghosts = ghosts[np.lexsort((ghosts, owner[ghosts]))]
        self.gid = np.concatenate([own, ghosts]).astype(np.int64)
        self.n_own, self.n_local = len(own), len(own) + len(ghosts)
        g2l = np.full(nb, -1, dtype=np.int64)
        g2l[self.gid] = np.arange(self.n_local)
        self.g2l = g2l

        # state, structure of arrays: row 0 x, row 1 y, row 2 rotation (rows 3-5 the strains of
        # linear elements); ghosts after own blocks
        q, v = model.reference_state() if state is None else state
        self.ndof = model.ndof
        self.q = np.ascontiguousarray(q[:, self.gid])
        self.v = np.ascontiguousarray(v[:, self.gid])  # ghost velocities serve contact damping
        self.f = np.zeros((self.ndof, self.n_own))
        self.mass = np.ascontiguousarray(model.mass[:, own])
        self.free = np.ascontiguousarray(model.free[:, own])
        el = model.element
        if el is not None:
            self.element_stiffness = np.ascontiguousarray(el.stiffness[own])
            self.m4 = np.ascontiguousarray(el.m4[own])
            self.minv4 = np.ascontiguousarray(el.minv4[own])
            self.minv_ee = np.ascontiguousarray(el.minv_ee[own])
        self.prescribed_group = model.prescribed_group[own].copy()
        self.support = np.ascontiguousarray(model.support[:, own])
        self.prescribed_base = np.ascontiguousarray(model.prescribed_velocity[:, own])

        # bonds owned here
        plan = InteractionPlan(bonds.a, bonds.b, np.arange(bonds.count), np.arange(bonds.count), owner, rank,
                               size, g2l, self.n_own, self.ndof)
        lbonds = plan.index
        self.bond_gid = lbonds
        self.bonds_local = len(lbonds)
        self.bond_a, self.bond_b = plan.a, plan.b
        self.bond_normal = np.ascontiguousarray(bonds.normal[lbonds])
        self.bond_arm_a = np.ascontiguousarray(bonds.arm_a[lbonds])
        self.bond_arm_b = np.ascontiguousarray(bonds.arm_b[lbonds])
        self.bond_weight = bonds.weight[lbonds].copy()
        self.bond_kn = bonds.kn[lbonds].copy()
        self.bond_ks = bonds.ks[lbonds].copy()
        self.traction = np.zeros((len(lbonds), 2, 2))
        self.contrib, self.csr_ptr, self.csr_slot = plan.contrib, plan.csr_ptr, plan.csr_slot
        self.reverse_send, self.reverse_recv = plan.send, plan.recv

        # contact pairs owned here: a pair belongs to the rank of its lower-id block
        self.pairs = InteractionPlan(pa, pb, pb, pa, owner, rank, size, g2l, self.n_own, self.ndof)

        # loads on own blocks, in global (block, case order) order
        L = model.loads
        mine = np.flatnonzero(owner[L.block] == rank) if L.count else np.zeros(0, np.int64)
        self.load_block = g2l[L.block[mine]]
        self.load_force = np.ascontiguousarray(L.force[mine])
        self.load_moment = L.moment[mine].copy()
        self.load_arm = np.ascontiguousarray(L.arm[mine])
        self.load_fn = L.function[mine].copy()

        # forward halo: ghost kinematics from their owners, own blocks to the ranks that need them
        self.forward_recv = {}
        self.forward_send = {}
        needed_by = [(bonds.a, bonds.b), (pa, pb)]
        for s in range(size):
            if s == rank:
                continue
            gh = ghosts[owner[ghosts] == s]
            if gh.size:
                self.forward_recv[s] = g2l[gh]
            need = np.unique(np.concatenate([ghosts_of(x, y, owner, s) for x, y in needed_by]))
            need = need[owner[need] == rank]
            if need.size:
                self.forward_send[s] = g2l[need]
