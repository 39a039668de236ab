"""Halo exchange on 3 ranks: ghost kinematics and reverse interface forces land where the
ownership rules (bond k belongs to owner[a_k]; its far block b is a ghost there) say, with values
set from the global ids (tests/data/halo_worker.py computes the expectations from the bonds and the
owner map alone, never from the plan the halo uses)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import DATA, ROOT

pytestmark = pytest.mark.mpi

MPIRUN = Path(sys.executable).parent / "mpirun"  # the launcher of the MPI mpi4py was built with
CHECKS = ("own_ok", "ghosts_ok", "forward_ghosts_ok", "forward_own_kept", "forward_velocity_ok",
          "bonds_ok", "received_ok", "own_rows_kept", "not_due_ok", "due_ok")


@pytest.fixture(scope="module")
def halo():
    if not MPIRUN.exists():
        pytest.skip(f"no mpirun beside {sys.executable}")
    r = subprocess.run([str(MPIRUN), "-n", "3", sys.executable, str(DATA / "halo_worker.py")], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert len(lines) == 1, r.stdout
    out = json.loads(lines[0])
    assert out["size"] == 3 and len(out["ranks"]) == 3
    return out


@pytest.mark.parametrize("owner", ["default", "scrambled"])
@pytest.mark.parametrize("check", CHECKS)
def test_halo_exchange(halo, owner, check):
    failed = [r for r, res in enumerate(halo["ranks"]) if not res[owner][check]]
    assert not failed, f"{check} fails on ranks {failed} ({owner} owner map)"


def test_the_exchanges_are_not_empty(halo):
    """Guards against a vacuous pass: both owner maps move ghosts and forces between ranks, the
    scrambled one from every rank to both others and with per-sender runs out of global order."""
    for owner in ("default", "scrambled"):
        res = [r[owner] for r in halo["ranks"]]
        assert sum(r["n_ghosts"] for r in res) > 0 and sum(r["n_received"] for r in res) > 0
    sc = [r["scrambled"] for r in halo["ranks"]]
    assert all(r["senders"] == sorted({0, 1, 2} - {k}) for k, r in enumerate(sc))
    assert all(r["n_ghosts"] > 0 for r in sc)
    assert not all(r["received_in_global_order"] for r in sc)


def test_a_retired_bond_whose_blocks_parted_needs_no_ghost():
    """A bond retired before the last rebuild may join blocks far apart, on ranks that know
    nothing of each other: it stays with its block a's rank as a bond of a with itself (no
    ghost, no halo), and its partner's rank leaves it out."""
    import numpy as np

    from parrbsm.model.build import build_model
    from parrbsm.model.case import load_case
    from parrbsm.parallel.domain import Domain

    model = build_model(load_case(DATA / "mpi_plate.toml"))
    k = 0
    a, b = int(model.bonds.a[k]), int(model.bonds.b[k])
    detached = np.zeros(model.bonds.count, bool)
    detached[k] = True
    for rank, mine in ((0, a), (1, b)):
        owner = np.full(model.nblocks, -1, np.int64)
        owner[mine] = rank  # each rank knows its own block only: the partner is far away
        near = np.flatnonzero((model.bonds.a == mine) | (model.bonds.b == mine))
        others = np.setdiff1d(np.concatenate([model.bonds.a[near], model.bonds.b[near]]), [a, b])
        owner[others] = 2  # the other bonds' partners: a third rank's, known as ghosts
        dom = Domain(model, rank, 3, owner=owner, detached=detached)
        assert (b if rank == 0 else a) not in dom.gid  # the retired bond's partner is no ghost
        assert set(dom.forward_recv) <= {2} and set(dom.reverse_send) <= {2} and set(dom.reverse_recv) <= {2}
        assert (k in dom.bond_gid) == (rank == 0)
        if rank == 0:
            i = int(np.flatnonzero(dom.bond_gid == k)[0])
            assert dom.gid[dom.bond_a[i]] == a and dom.gid[dom.bond_b[i]] == a
        with pytest.raises(RuntimeError, match="no known owner"):  # not detached: its partner must be known
            Domain(model, rank, 3, owner=owner)
