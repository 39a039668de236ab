"""Halo exchange between neighbouring ranks, LAMMPS style, over a plan built once.

forward: owners send the kinematics (x, y, theta, the strains of linear elements, and in contact
         scenes the velocities the contact dashpots need) of their blocks to the ranks that hold
         them as ghosts, before the bonds and contacts are evaluated;
reverse: owners of cross-rank bonds (and, in a second stage, of cross-rank contact pairs) send the
         interface force lambda on the far block back to that block's owner, before forces are
         assembled.
Buffers are numpy arrays bound to persistent MPI requests (upper-case mpi4py, no pickling).
"""

import numpy as np
from numba import njit

from ..physics.stage import Stage

FORWARD_TAG, REVERSE_TAG = 11, 12

# bytes and messages this rank has sent in halo exchanges (scripts/weak_scaling.py reads them)
SENT = np.zeros(2)


@njit(cache=True)
def pack_columns(src, idx, buf):
    for k in range(idx.size):
        for d in range(src.shape[0]):
            buf[k, d] = src[d, idx[k]]


@njit(cache=True)
def unpack_columns(buf, idx, dst):
    for k in range(idx.size):
        for d in range(dst.shape[0]):
            dst[d, idx[k]] = buf[k, d]


@njit(cache=True)
def pack_rows(src, idx, buf):
    """buf = src[idx, :buf.shape[1]] (the leading columns only, where buf is narrower)."""
    for k in range(idx.size):
        for d in range(buf.shape[1]):
            buf[k, d] = src[idx[k], d]


class HaloForward(Stage):
    name = "halo-forward"

    def __init__(self, comm, dom, with_velocity=False):
        self.dom = dom
        self.with_velocity = with_velocity  # contacts damp on the relative velocity: ghosts need v
        self.ndof = dom.q.shape[0]  # 3, or 6 with the strains of linear elements
        w = 2 * self.ndof if with_velocity else self.ndof
        self.sends = [(idx, np.zeros((idx.size, w))) for _, idx in sorted(dom.forward_send.items())]
        self.recvs = [(idx, np.zeros((idx.size, w))) for _, idx in sorted(dom.forward_recv.items())]
        self.requests = ([comm.Recv_init(buf, source=r, tag=FORWARD_TAG)
                          for (r, _), (_, buf) in zip(sorted(dom.forward_recv.items()), self.recvs)]
                         + [comm.Send_init(buf, dest=r, tag=FORWARD_TAG)
                            for (r, _), (_, buf) in zip(sorted(dom.forward_send.items()), self.sends)])
        self.sent = np.array([sum(b.nbytes for _, b in self.sends), len(self.sends)], float)

    def close(self):
        for r in self.requests:
            r.Free()
        self.requests = []

    def describe(self):
        n = sum(i.size for i, _ in self.recvs)
        what = "positions and velocities" if self.with_velocity else "positions"
        return (f"halo-forward: ghost {what} from {len(self.recvs)} ranks ({n} ghosts), "
                f"to {len(self.sends)} ranks")

    def __call__(self, ctx):
        from mpi4py import MPI
        q, v = self.dom.q, self.dom.v
        k = self.ndof
        for idx, buf in self.sends:
            pack_columns(q, idx, buf[:, :k])
            if self.with_velocity:
                pack_columns(v, idx, buf[:, k:])
        MPI.Prequest.Startall(self.requests)
        MPI.Request.Waitall(self.requests)
        SENT[:] += self.sent
        for idx, buf in self.recvs:
            unpack_columns(buf[:, :k], idx, q)
            if self.with_velocity:
                unpack_columns(buf[:, k:], idx, v)


class HaloReverse(Stage):
    name = "halo-reverse"

    def __init__(self, comm, send, recv, contrib, what="interface forces of", tag=REVERSE_TAG, when=None):
        """when(ctx): exchange only at the steps where it holds (the contacts' time-step bound
        terms are read only at the steps that evaluate the bound, physics/contact/bound.py);
        every rank decides alike."""
        self.send_plan, self.recv_plan, self.contrib, self.what = send, recv, contrib, what
        self.when = when
        self.sends = [(slots, np.zeros((slots.size, contrib.shape[1]))) for _, slots in sorted(send.items())]
        # received contributions land straight in their rows of contrib
        self.requests = [comm.Recv_init(contrib[first:first + n], source=r, tag=tag)
                         for r, (first, n) in sorted(recv.items())]
        self.requests += [comm.Send_init(buf, dest=r, tag=tag)
                          for (r, _), (_, buf) in zip(sorted(send.items()), self.sends)]
        self.sent = np.array([sum(b.nbytes for _, b in self.sends), len(self.sends)], float)

    close = HaloForward.close

    def describe(self):
        n = sum(c for _, c in self.recv_plan.values())
        due = ", at the steps that evaluate the time step's bound" if self.when is not None else ""
        return (f"halo-reverse: {self.what} {n} cross-rank interactions from "
                f"{len(self.recv_plan)} ranks, to {len(self.sends)} ranks{due}")

    def __call__(self, ctx):
        from mpi4py import MPI
        if self.when is not None and not self.when(ctx):
            return
        c = self.contrib
        for slots, buf in self.sends:
            pack_rows(c, slots, buf)
        MPI.Prequest.Startall(self.requests)
        MPI.Request.Waitall(self.requests)
        SENT[:] += self.sent
