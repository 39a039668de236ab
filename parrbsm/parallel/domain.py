"""A rank's region: its own blocks, the ghost blocks its bonds and contacts need, and the halo plan.

Ownership rules (same on every rank, so each rank derives the whole plan without talking):
  - block i belongs to rank owner[i] (recursive coordinate bisection, weighted by bond count);
  - bond k (blocks a < b) belongs to owner[a]; if owner[b] differs, b is a ghost there.
Local numbering: own blocks first (ascending global id), then ghosts (by owning rank, then id).
Force contributions of bond k live in contrib[2k] (on a) and contrib[2k+1] (on b); contributions
of bonds owned elsewhere arrive in contrib[2 nb_local:], one contiguous run per sending rank.
"""

import numpy as np

from ..physics.contact.stage import BOUND as CONTACT_BOUND
from ..physics.stage import give_back, slot_ranges, spare_array
from .partition import recursive_bisection


class InteractionPlan:
    """Pairwise interactions (bonds or contacts) between blocks a < b, owned by owner[a].

    The lists a, b hold (at least) every interaction with a block of this rank, in global order;
    interactions of other ranks' blocks only are ignored. Local interaction k writes its force on a
    to contrib[2k] and on b to contrib[2k+1]; interactions owned elsewhere whose b is ours arrive
    in contrib[2 n_local:], one contiguous run per sending rank, in the order of the lists (which
    both sides share: it is the global order). The CSR lists, per own block, the slots of its
    contributions sorted by `order` (global bond id, or partner id for contacts). Only the ranks
    that appear in the lists are visited, so the plan costs O(interactions here), not O(ranks).
    """

    def __init__(self, a, b, order_a, order_b, owner, rank, g2l, n_own, ndof=3, bound=0, spare=None):
        oa, ob = owner[a], owner[b]
        mine = np.flatnonzero(oa == rank)
        self.index = mine            # positions in the lists (ascending)
        self.count = len(mine)
        self.a, self.b = g2l[a[mine]], g2l[b[mine]]
        self.send = {}               # rank -> contrib slots we send it (b side of our interactions)
        self.recv = {}               # rank -> (first, count) rows of contrib it fills
        out = mine[ob[mine] != rank]
        for s in np.unique(ob[out]):
            self.send[int(s)] = 2 * np.searchsorted(mine, out[ob[out] == s]) + 1
        inc = np.flatnonzero((ob == rank) & (oa != rank))
        inc = inc[np.lexsort((inc, oa[inc]))]  # one run per sending rank, list order within it
        first = 2 * len(mine)
        for s, at, n in zip(*np.unique(oa[inc], return_index=True, return_counts=True)):
            self.recv[int(s)] = (first + int(at), int(n))
        # force, moment (and strain forces of linear elements); the contacts' time-step bound terms.
        # Spares are not filled: the contact kernel clears its rows before it sums into them, and
        # the reverse halo writes the arrived ones, before any reader (the bound's at the steps
        # that evaluate it, the first after a rebuild among them)
        self.spare = spare  # the name its arrays are given back under (release), or None: fresh ones
        rows = first + inc.size
        self.contrib = spare_array(f"{spare}/contrib", (rows, ndof), fill=None) if spare else np.zeros((rows, ndof))
        self.bound = spare_array(f"{spare}/bound", (rows, bound), fill=None) if spare else np.zeros((rows, bound))
        blk = np.concatenate([g2l[a[mine]], g2l[b[mine]], g2l[b[inc]]])
        key = np.concatenate([order_a[mine], order_b[mine], order_b[inc]])
        slot = np.concatenate([2 * np.arange(len(mine)), 2 * np.arange(len(mine)) + 1,
                               2 * len(mine) + np.arange(inc.size)])
        keep = (blk >= 0) & (blk < n_own)
        blk, key, slot = blk[keep], key[keep], slot[keep]
        o = np.lexsort((key, blk))
        self.csr_slot = slot[o].astype(np.int64)
        self.csr_ptr = np.concatenate([[0], np.cumsum(np.bincount(blk, minlength=n_own))]).astype(np.int64)

    def release(self):
        """Leave the contributions' arrays to the next plan of the same name (once nothing reads them)."""
        if self.spare:
            give_back(f"{self.spare}/contrib", self.contrib)
            give_back(f"{self.spare}/bound", self.bound)
            self.contrib = self.bound = None


def bonds_of_blocks(model, blocks):
    """Ids (sorted) of the bonds with a block among `blocks`: a per-block bond list (CSR), made
    once per model, so a domain's bonds cost O(its blocks), not O(all bonds)."""
    bonds = model.bonds
    csr = getattr(bonds, "by_block", None)
    if csr is None:
        ends = np.concatenate([bonds.a, bonds.b])
        order = np.argsort(ends, kind="stable")
        ptr = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=model.nblocks))]).astype(np.int64)
        csr = bonds.by_block = (ptr, np.tile(np.arange(bonds.count, dtype=np.int64), 2)[order])
    ptr, ids = csr
    blocks = np.asarray(blocks, np.int64)
    n = ptr[blocks + 1] - ptr[blocks]
    return np.unique(ids[np.repeat(ptr[blocks], n) + slot_ranges(n)])


class Domain:
    def __init__(self, model, rank, size, owner=None, state=None, pairs=None, ids=None, detached=None):
        """owner: block -> rank, -1 where this rank does not know (it must know its own blocks and
        the partners of their bonds and pairs; default: recursive bisection weighted by bond
        count); state: current (q, v), each (ndof, nblocks), or (ndof, len(ids)) for the sorted
        block ids `ids` (default: the reference state); pairs: contact candidate pairs (a, b) in
        global ids, a < b, sorted by key, at least every pair with an own block (default: none
        yet: the first contact rebuild finds them); detached: bool per bond, True for the bonds
        retired before the last rebuild. Their blocks may lie far apart, and their forces are
        zeros (physics/fracture.retire_released), so a detached bond stays with the rank of its
        block a, as a bond of a with itself: no ghost, no halo, and a zero added to a's force,
        which leaves every sum as it was."""
        self.rank, self.size = rank, size
        nb = model.nblocks
        bonds = model.bonds
        if owner is None and model.gid is not None:  # a region (model/region.py): its id range
            owner = np.searchsorted(model.scene["block_bounds"], model.gid, side="right") - 1
        elif owner is None:
            weight = 1.0 + np.bincount(bonds.a, minlength=nb) + np.bincount(bonds.b, minlength=nb)
            owner = recursive_bisection(model.centroid, weight, size) if size > 1 else np.zeros(nb, np.int64)
        self.owner = owner
        own = np.flatnonzero(owner == rank)
        pa, pb = pairs if pairs is not None else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        near = bonds_of_blocks(model, own)  # every bond with an own block, in global order
        ba, bb = bonds.a[near], bonds.b[near]
        if detached is not None:
            det = detached[near]
            mine = ~det | (owner[ba] == rank)
            near, ba, bb, det = near[mine], ba[mine], bb[mine], det[mine]
            bb = np.where(det, ba, bb)
        if (owner[ba] < 0).any() or (owner[bb] < 0).any() or (owner[pa] < 0).any() or (owner[pb] < 0).any():
            raise RuntimeError(f"rank {rank}: a bond or pair partner of an own block has no known owner")
        ghosts = np.unique(np.concatenate([ghosts_of(ba, bb, owner, rank), ghosts_of(pa, pb, owner, rank)]))
        ghosts = ghosts[np.lexsort((ghosts, owner[ghosts]))]
        self.rows = np.concatenate([own, ghosts]).astype(np.int64)  # the model's rows (a region's: not ids)
        self.gid = model.ids_of(self.rows)
        self.n_own, self.n_local = len(own), len(own) + len(ghosts)
        g2l = np.full(nb, -1, dtype=np.int64)
        g2l[self.rows] = np.arange(self.n_local)
        self.g2l = g2l  # the model's rows -> local indices
        self._row_ids = model.gid  # the model's rows' global ids (None: row = id)

        # state, structure of arrays: row 0 x, row 1 y, row 2 rotation (rows 3-5 the strains of
        # linear elements); ghosts after own blocks
        q, v = model.reference_state() if state is None else state
        cols = self.rows if ids is None else np.searchsorted(ids, self.gid)
        if ids is not None and not np.array_equal(ids[np.minimum(cols, len(ids) - 1)], self.gid):
            raise RuntimeError(f"rank {rank}: the state given lacks blocks of the domain")
        self.ndof = model.ndof
        self.q = np.ascontiguousarray(q[:, cols])
        self.v = np.ascontiguousarray(v[:, cols])  # ghost velocities serve contact damping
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
        plan = InteractionPlan(ba, bb, near, near, owner, rank, g2l, self.n_own, self.ndof)
        lbonds = near[plan.index]
        self.bond_rows = lbonds
        self.bond_gid = lbonds if bonds.gid is None else bonds.gid[lbonds]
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
        # beside its contributions, the time step's bound terms, row for row (contact/stage.py)
        self.pairs = InteractionPlan(pa, pb, pb, pa, owner, rank, g2l, self.n_own, self.ndof, CONTACT_BOUND,
                                     spare="pairs")

        # loads on own blocks, in global (block, case order) order
        L = model.loads
        mine = np.flatnonzero(owner[L.block] == rank) if L.count else np.zeros(0, np.int64)
        self.load_block = g2l[L.block[mine]]
        self.load_force = np.ascontiguousarray(L.force[mine])
        self.load_moment = L.moment[mine].copy()
        self.load_arm = np.ascontiguousarray(L.arm[mine])
        self.load_fn = L.function[mine].copy()

        # forward halo: ghost kinematics from their owners; to each rank, the own blocks that are
        # the far (b) side of the interactions it owns (bonds and pairs with an own block: all known here)
        self.forward_recv = {int(s): g2l[ghosts[owner[ghosts] == s]] for s in np.unique(owner[ghosts])}
        far = np.concatenate([bb, pb])
        holder = np.concatenate([owner[ba], owner[pa]])
        wanted = (owner[far] == rank) & (holder != rank)
        far, holder = far[wanted], holder[wanted]
        self.forward_send = {int(s): g2l[np.unique(far[holder == s])] for s in np.unique(holder)}


    def local_of(self, gids):
        """Local indices of blocks by global id (-1 where the model has no such row here)."""
        gids = np.asarray(gids, np.int64)
        if self._row_ids is None:
            return self.g2l[gids]
        rows = np.minimum(np.searchsorted(self._row_ids, gids), self._row_ids.size - 1)
        return np.where(self._row_ids[rows] == gids, self.g2l[rows], -1)


def ghosts_of(a, b, owner, rank):
    """Far blocks of the interactions this rank owns."""
    mine = owner[a] == rank
    far = b[mine]
    return far[owner[far] != rank]
