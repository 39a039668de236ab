"""Halo exchange between neighbouring ranks, LAMMPS style, over a plan built once.

forward: owners send the kinematics (x, y, theta) of their blocks to the ranks that hold them as
         ghosts, before the bonds are evaluated;
reverse: owners of cross-rank bonds send the interface force lambda on the far block back to that
         block's owner, before forces are assembled.
Buffers are numpy arrays bound to persistent MPI requests (upper-case mpi4py, no pickling).
"""

import numpy as np
from numba import njit

FORWARD_TAG, REVERSE_TAG = 11, 12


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
    for k in range(idx.size):
        for d in range(src.shape[1]):
            buf[k, d] = src[idx[k], d]


class HaloForward:
    name = "halo-forward"

    def __init__(self, comm, dom):
        self.dom = dom
        self.sends = [(idx, np.zeros((idx.size, 3))) for _, idx in sorted(dom.forward_send.items())]
        self.recvs = [(idx, np.zeros((idx.size, 3))) for _, idx in sorted(dom.forward_recv.items())]
        self.requests = ([comm.Recv_init(buf, source=r, tag=FORWARD_TAG)
                          for (r, _), (_, buf) in zip(sorted(dom.forward_recv.items()), self.recvs)]
                         + [comm.Send_init(buf, dest=r, tag=FORWARD_TAG)
                            for (r, _), (_, buf) in zip(sorted(dom.forward_send.items()), self.sends)])

    def close(self):
        for r in self.requests:
            r.Free()
        self.requests = []

    def describe(self):
        n = sum(i.size for i, _ in self.recvs)
        return (f"halo-forward: ghost kinematics from {len(self.recvs)} ranks ({n} ghosts), "
                f"to {len(self.sends)} ranks")

    def __call__(self, ctx):
        from mpi4py import MPI
        q = self.dom.q
        for idx, buf in self.sends:
            pack_columns(q, idx, buf)
        MPI.Prequest.Startall(self.requests)
        MPI.Request.Waitall(self.requests)
        for idx, buf in self.recvs:
            unpack_columns(buf, idx, q)


class HaloReverse:
    name = "halo-reverse"

    def __init__(self, comm, dom):
        self.dom = dom
        self.sends = [(slots, np.zeros((slots.size, 3))) for _, slots in sorted(dom.reverse_send.items())]
        # received contributions land straight in their rows of contrib
        self.requests = [comm.Recv_init(dom.contrib[first:first + n], source=r, tag=REVERSE_TAG)
                         for r, (first, n) in sorted(dom.reverse_recv.items())]
        self.requests += [comm.Send_init(buf, dest=r, tag=REVERSE_TAG)
                          for (r, _), (_, buf) in zip(sorted(dom.reverse_send.items()), self.sends)]

    close = HaloForward.close

    def describe(self):
        n = sum(c for _, c in self.dom.reverse_recv.values())
        return (f"halo-reverse: interface forces of {n} cross-rank bonds from "
                f"{len(self.dom.reverse_recv)} ranks, to {len(self.sends)} ranks")

    def __call__(self, ctx):
        from mpi4py import MPI
        c = self.dom.contrib
        for slots, buf in self.sends:
            pack_rows(c, slots, buf)
        MPI.Prequest.Startall(self.requests)
        MPI.Request.Waitall(self.requests)
