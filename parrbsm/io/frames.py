"""Output ranges: each rank writes a fixed, contiguous range of global block ids (and of bond
ids) to its own part file, whatever blocks it owns; an Alltoallv of numpy buffers moves each
owned block's frame data to the rank whose range holds it. No rank ever holds all blocks, and the
parts join in global order (the master file's virtual datasets), so the output is the same for
any rank count. The message plan is built once per decomposition.
"""

import copy

import numpy as np
from mpi4py import MPI


def ranges(n, size):
    """Bounds (size + 1,) of the contiguous output ranges of n items over size ranks."""
    return (np.arange(size + 1, dtype=np.int64) * n) // size


def block_ranges(model, size):
    """The ranks' output ranges of blocks: equal shares, or in a region's model (model/region.py)
    each rank's own blocks (equal shares of the generated ids, less the [[delete]]d ones)."""
    return model.scene["block_bounds"] if model.scene is not None else ranges(model.n_global, size)


def bond_ranges(model, size):
    """The ranks' output ranges of bonds: equal shares, or in a region's model (model/region.py)
    the bonds of each rank's own blocks a, which are contiguous there."""
    return model.scene["bond_bounds"] if model.scene is not None else ranges(model.nbonds_global, size)


class _Exchange:
    """The plan that sends items (rows) from their owners to the rank whose range holds them."""

    def __init__(self, comm, own_ids, n, bounds=None):
        self.comm = comm
        size = comm.size
        self.bounds = ranges(n, size) if bounds is None else np.asarray(bounds, np.int64)
        self.lo, self.hi = int(self.bounds[comm.rank]), int(self.bounds[comm.rank + 1])
        own_ids = np.asarray(own_ids, np.int64)
        if size == 1:
            self.send_order = np.argsort(own_ids, kind="stable")
            self.serial = True
            return
        self.serial = False
        dest = np.searchsorted(self.bounds, own_ids, side="right") - 1
        self.send_order = np.lexsort((own_ids, dest))
        self.send_counts = np.bincount(dest, minlength=size).astype(np.int64)
        # who sends what: the counts (an array of the rank count), then the ids themselves, so
        # each rank learns where its range's items come from without any rank seeing all of them
        self.recv_counts = np.zeros(size, np.int64)
        comm.Alltoall(self.send_counts, self.recv_counts)
        arrived = np.empty(self.recv_counts.sum(), np.int64)
        sd = np.concatenate([[0], np.cumsum(self.send_counts)[:-1]])
        rd = np.concatenate([[0], np.cumsum(self.recv_counts)[:-1]])
        comm.Alltoallv([np.ascontiguousarray(own_ids[self.send_order]), (self.send_counts, sd), MPI.INT64_T],
                       [arrived, (self.recv_counts, rd), MPI.INT64_T])
        if arrived.size != self.hi - self.lo:
            raise RuntimeError(f"rank {comm.rank}: {arrived.size} items arrived for an output range of "
                               f"{self.hi - self.lo}")
        self.recv_place = arrived - self.lo  # arrival order -> position in the range

    def __call__(self, rows):
        """rows (n_own, k) in own order -> (range length, k) in global order."""
        rows = np.asarray(rows, dtype=np.float64)
        k = rows.shape[1] if rows.ndim > 1 else 1
        send = np.ascontiguousarray(rows.reshape(len(rows), k)[self.send_order])
        if self.serial:
            return send
        recv = np.empty((self.hi - self.lo, k))
        sd = np.concatenate([[0], np.cumsum(self.send_counts)[:-1]]) * k
        rd = np.concatenate([[0], np.cumsum(self.recv_counts)[:-1]]) * k
        self.comm.Alltoallv([send, (self.send_counts * k, sd), MPI.DOUBLE],
                            [recv, (self.recv_counts * k, rd), MPI.DOUBLE])
        out = np.empty_like(recv)
        out[self.recv_place] = recv
        return out


class FramePlan:
    """The exchanges of one decomposition: blocks (q, v) and bonds (tractions, intact points)."""

    def __init__(self, comm, dom, model):
        self.comm, self.dom, self.model = comm, dom, model
        self.blocks = _Exchange(comm, dom.gid[:dom.n_own], model.n_global, block_ranges(model, comm.size))
        self.bonds = _Exchange(comm, dom.bond_gid, model.nbonds_global, bond_ranges(model, comm.size))

    def bound_to(self, dom):
        """This plan for a new domain with the same own blocks and bonds on every rank (a rebuild
        where no block changed rank): its messages are the same, so they are not planned again."""
        if not (np.array_equal(dom.gid[:dom.n_own], self.dom.gid[:self.dom.n_own])
                and np.array_equal(dom.bond_gid, self.dom.bond_gid)):
            raise RuntimeError(f"rank {self.comm.rank}: a frame plan kept for a domain whose own blocks changed")
        plan = copy.copy(self)
        plan.dom = dom
        return plan

    def kinematics(self, arr):
        """(3, n_own) -> (3, range) of this rank's output range of blocks."""
        return self.blocks(arr[:, :self.dom.n_own].T).T

    def owners(self):
        """(range,) the rank owning each block of this rank's output range."""
        own = np.full((self.dom.n_own, 1), float(self.comm.rank))
        return self.blocks(own)[:, 0]

    def bond_rows(self, arr):
        """(n_bonds_local, ...) -> (range, ...) of this rank's output range of bonds."""
        arr = np.asarray(arr)
        tail = arr.shape[1:]
        k = int(np.prod(tail)) if tail else 1
        return self.bonds(arr.reshape(len(arr), k)).reshape((-1,) + tail)


def contact_order(blocks, point):
    """The order of contacts by blocks, then point (stable): the order of every rank's snapshot
    and of the master's merge, so that contacts read (and block stresses sum) the same for any
    rank count."""
    return np.lexsort((point[:, 1], point[:, 0], blocks[:, 1], blocks[:, 0])) if len(blocks) \
        else np.zeros(0, np.int64)


def sorted_contacts(snap):
    """A rank's contact snapshot (blocks, point, normal, fn, fs) in contact_order."""
    blocks, point, normal, fn, fs = snap
    o = contact_order(blocks, point)
    return blocks[o], point[o], normal[o], fn[o], fs[o]
