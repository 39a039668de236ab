"""MPI worker of tests/test_halo.py: run under mpirun with 3 ranks; rank 0 prints one JSON line.

On a bonded 6 x 2 grid, for the default partition and for a scrambled owner map (every rank then
sends to and receives from both others, and bonds run from higher to lower ranks too):
  forward: own columns of q (and v) set to a formula of the global id, one HaloForward, every
           ghost column must hold its id's formula; the ghost set must be the far blocks of the
           bonds this rank owns (bond k belongs to owner[a_k]) that another rank owns;
  reverse: rows 2k, 2k+1 of contrib of own bond k set to formulas of its global id, one
           HaloReverse, the rows after 2 n_bonds_local must hold the b-side rows of the cross-rank
           bonds whose b this rank owns, per sending rank (ascending), in global bond order.
The expectations are computed here from model.bonds.a, .b and the owner map alone.
"""

import json
import sys

import numpy as np
from mpi4py import MPI

from parrbsm.model.build import build_model
from parrbsm.model.case import parse_case
from parrbsm.parallel.domain import Domain
from parrbsm.parallel.halo import SENT, HaloForward, HaloReverse

GRID = """
[geometry]
kind = "grid"
size = [3.0, 1.0]
cells = [6, 2]
[materials.rock]
E = 1.0e9
nu = 0.2
rho = 2500.0
[time]
steps = 1
"""
# every rank receives from both others, and on two ranks the per-sender runs are not in plain
# global bond order (rank 0 gets bonds 3, 4, 5 from rank 1, then bond 1 from rank 2)
SCRAMBLED = np.array([2, 1, 1, 0, 0, 0, 0, 0, 0, 2, 1, 2], np.int64)


def q_of(g):
    return np.stack([g * 1.0 + 0.1, g * 10.0 + 0.2, g * 100.0 + 0.3])


def v_of(g):
    return np.stack([g * 1.0 + 0.4, g * 10.0 + 0.5, g * 100.0 + 0.6])


def b_row(k):  # contribution on b of bond k
    return np.stack([k + 0.5, 10.0 * k + 0.5, 100.0 * k + 0.5], axis=-1)


def a_row(k):  # contribution on a of bond k (never sent)
    return -np.stack([k + 1.0, 10.0 * k + 1.0, 100.0 * k + 1.0], axis=-1)


def check(comm, model, owner):
    rank, size = comm.rank, comm.size
    dom = Domain(model, rank, size, owner=owner)
    owner = dom.owner
    a, b = model.bonds.a, model.bonds.b
    out = {}

    # ghost set, independently: far blocks b of bonds with owner[a] == rank != owner[b]
    mine = owner[a] == rank
    expect_ghosts = sorted(set(b[mine & (owner[b] != rank)].tolist()))
    own = dom.gid[:dom.n_own]
    ghosts = dom.gid[dom.n_own:]
    out["own_ok"] = own.tolist() == np.flatnonzero(owner == rank).tolist()
    out["ghosts_ok"] = sorted(ghosts.tolist()) == expect_ghosts and len(set(ghosts.tolist())) == len(ghosts)
    out["n_ghosts"] = int(ghosts.size)

    # forward, positions only and then with velocities
    dom.q[:, :dom.n_own] = q_of(own)
    dom.q[:, dom.n_own:] = np.nan
    fwd = HaloForward(comm, dom)
    fwd(None)
    fwd.close()
    out["forward_ghosts_ok"] = bool(np.array_equal(dom.q[:, dom.n_own:], q_of(ghosts)))
    out["forward_own_kept"] = bool(np.array_equal(dom.q[:, :dom.n_own], q_of(own)))
    dom.q[:, dom.n_own:] = np.nan
    dom.v[:, :dom.n_own] = v_of(own)
    dom.v[:, dom.n_own:] = np.nan
    fwd = HaloForward(comm, dom, with_velocity=True)
    fwd(None)
    fwd.close()
    out["forward_velocity_ok"] = bool(np.array_equal(dom.q[:, dom.n_own:], q_of(ghosts))
                                      and np.array_equal(dom.v[:, dom.n_own:], v_of(ghosts)))

    # reverse
    nb = dom.bonds_local
    expect_bonds = np.flatnonzero(mine)
    out["bonds_ok"] = dom.bond_gid.tolist() == expect_bonds.tolist()
    c = dom.contrib
    c[0:2 * nb:2] = a_row(dom.bond_gid)
    c[1:2 * nb:2] = b_row(dom.bond_gid)
    c[2 * nb:] = np.nan
    rev = HaloReverse(comm, dom.reverse_send, dom.reverse_recv, dom.contrib)
    rev(None)
    rev.close()
    incoming = [k for s in range(size) if s != rank
                for k in np.flatnonzero((owner[a] == s) & (owner[b] == rank)).tolist()]
    got = c[2 * nb:]
    out["n_received"] = int(got.shape[0])
    want = b_row(np.array(incoming, float)).reshape(-1, 3)
    out["received_ok"] = got.shape == want.shape and bool(np.array_equal(got, want))
    out["received_in_global_order"] = incoming == sorted(incoming)
    out["own_rows_kept"] = bool(np.array_equal(c[0:2 * nb:2], a_row(dom.bond_gid))
                                and np.array_equal(c[1:2 * nb:2], b_row(dom.bond_gid)))
    out["senders"] = sorted(int(s) for s in dom.reverse_recv)

    # reverse, only when due (the contacts' time-step bound terms, read only at the steps that
    # evaluate the bound): a step that is not due sends nothing and leaves the rows as they are
    rev = HaloReverse(comm, dom.reverse_send, dom.reverse_recv, c, when=lambda ctx: ctx)
    c[2 * nb:] = -7.0
    sent0 = SENT.copy()
    rev(False)
    out["not_due_ok"] = bool((c[2 * nb:] == -7.0).all() and (SENT == sent0).all())
    rev(True)
    rev.close()
    out["due_ok"] = bool(np.array_equal(c[2 * nb:], want) and (SENT[0] > sent0[0] or not rev.sends))
    return out


def main():
    comm = MPI.COMM_WORLD
    model = build_model(parse_case(GRID, "grid.toml"))
    res = {"default": check(comm, model, None), "scrambled": check(comm, model, SCRAMBLED)}
    allres = comm.gather(res, root=0)
    if comm.rank == 0:
        print(json.dumps({"size": comm.size, "nbonds": int(model.bonds.count), "ranks": allres}))
        sys.stdout.flush()


if __name__ == "__main__":
    main()
