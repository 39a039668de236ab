"""Migration's merge of the kept and arrived blocks' state columns (parallel/migration.py): the
columns must land where the sorted ids put them, whatever the runs."""

import numpy as np
import pytest

from parrbsm.parallel.migration import RUNS_AT_MOST, _arrays, _merge, _merged_columns
from parrbsm.physics.stage import State


@pytest.mark.parametrize("leave, arrive", [(0, 0), (1, 0), (0, 3), (5, 7), (3 * RUNS_AT_MOST, 2 * RUNS_AT_MOST)])
def test_merged_columns_are_the_sorted_union(leave, arrive):
    """Against the definition: concatenate kept and arrived columns, sort by id. Covers the slices
    (few runs) and the one gather (a re-balancing's many)."""
    rng = np.random.default_rng(leave * 1000 + arrive)
    n_own = 4000
    own = np.sort(rng.choice(10 * n_own, n_own, replace=False))
    a = rng.standard_normal((3, n_own))
    keep = np.sort(rng.choice(n_own, n_own - leave, replace=False))
    pool = np.setdiff1d(np.arange(10 * n_own), own)
    new_ids = rng.choice(pool, arrive, replace=False)  # arrivals, in the order they came
    cols = rng.standard_normal((3, arrive))
    ids = np.concatenate([own[keep], new_ids])
    order = np.argsort(ids, kind="stable")
    where = np.empty(ids.size, np.int64)
    where[order] = np.arange(ids.size)
    got = _merged_columns(a, keep, cols, ids.size, where[:keep.size], where[keep.size:])
    expected = np.concatenate([a[:, keep], cols], axis=1)[:, order]
    assert got.dtype == a.dtype and got.flags.c_contiguous
    assert np.array_equal(got, expected)  # bit for bit: values are moved, never computed


@pytest.mark.parametrize("leave, arrive", [(0, 0), (2, 0), (0, 5), (9, 4), (3 * RUNS_AT_MOST, 2 * RUNS_AT_MOST)])
@pytest.mark.parametrize("shape", [(), (2, 2)])
def test_merged_bond_rows_are_the_sorted_union(leave, arrive, shape):
    """The same merge along axis 0, as a bond state's rows travel (a bond's arms are (2, 2) a
    row): against concatenating kept and arrived rows and sorting them by bond id, which is what
    it replaced."""
    rng = np.random.default_rng(7 * leave + arrive + len(shape))
    n_own = 3000
    own = np.sort(rng.choice(10 * n_own, n_own, replace=False))
    a = rng.standard_normal((n_own,) + shape)
    keep = np.sort(rng.choice(n_own, n_own - leave, replace=False))
    new_ids = rng.choice(np.setdiff1d(np.arange(10 * n_own), own), arrive, replace=False)
    rows = rng.standard_normal((arrive,) + shape)
    ids = np.concatenate([own[keep], new_ids])
    order = np.argsort(ids, kind="stable")
    where = np.empty(ids.size, np.int64)
    where[order] = np.arange(ids.size)
    got = _merged_columns(a, keep, rows, ids.size, where[:keep.size], where[keep.size:], axis=0)
    expected = np.concatenate([a[keep], rows])[order]
    assert got.dtype == a.dtype and got.flags.c_contiguous
    assert np.array_equal(got, expected)


@pytest.mark.parametrize("leave, arrive", [(0, 0), (3, 2), (40, 25)])
def test_merge_puts_kept_and_arrived_bonds_in_id_order(leave, arrive):
    """_merge's wiring, in one process: two stages' block columns and bond rows (the bonds' kept
    rows come from the states, not from the kept part, _arrays(blocks=None)) against the
    definition, kept then arrived sorted by id; the bonds leave and arrive apart from the
    blocks, as a bond goes with its block a."""
    rng = np.random.default_rng(leave + 3 * arrive)
    n_own, nb = 500, 1200
    own = np.sort(rng.choice(5000, n_own, replace=False))
    bgid = np.sort(rng.choice(20000, nb, replace=False))
    states = {"a": State(blocks={"x": rng.standard_normal((2, n_own))},
                         bonds={"r": rng.standard_normal((nb, 2, 2)), "d": rng.integers(0, 9, nb).astype(np.int8)}),
              "b": State(blocks={"y": rng.standard_normal((3, n_own)), "z": rng.integers(0, 5, (1, n_own))},
                         bonds={"e": rng.standard_normal(nb)})}
    keep = np.sort(rng.choice(n_own, n_own - leave, replace=False))
    keep_bonds = np.sort(rng.choice(nb, nb - 2 * leave, replace=False))
    new_ids = rng.choice(np.setdiff1d(np.arange(5000), own), arrive, replace=False)
    new_bonds = rng.choice(np.setdiff1d(np.arange(20000), bgid), 2 * arrive, replace=False)
    arrived = [rng.standard_normal((2, arrive)), rng.standard_normal((2 * arrive, 2, 2)),
               rng.integers(0, 9, 2 * arrive).astype(np.int8),
               rng.standard_normal((3, arrive)), rng.integers(0, 5, (1, arrive)), rng.standard_normal(2 * arrive)]
    kept = _arrays(states, 5000, None, keep_bonds, {})
    assert all(x is None for x in kept)
    ids, bids, merged = _merge(states, [kept, arrived], [own[keep], new_ids], [bgid[keep_bonds], new_bonds],
                               keep, keep_bonds)
    order = np.argsort(np.concatenate([own[keep], new_ids]), kind="stable")
    korder = np.argsort(np.concatenate([bgid[keep_bonds], new_bonds]), kind="stable")
    assert np.array_equal(ids, np.sort(np.concatenate([own[keep], new_ids])))
    assert np.array_equal(bids, np.sort(np.concatenate([bgid[keep_bonds], new_bonds])))
    at = 0
    for name, st in states.items():
        for f, a in st.blocks.items():
            assert np.array_equal(merged[name].blocks[f], np.concatenate([a[:, keep], arrived[at]], axis=1)[:, order])
            at += 1
        for f, a in st.bonds.items():
            got = merged[name].bonds[f]
            assert got.dtype == a.dtype
            assert np.array_equal(got, np.concatenate([a[keep_bonds], arrived[at]])[korder])
            at += 1


def _matching(keys, part):
    from types import SimpleNamespace

    from parrbsm.physics.contact.stage import ContactStage
    return ContactStage._matching(SimpleNamespace(keys=np.asarray(keys, np.int64)), np.asarray(part, np.int64))


def _check_matching(keys, part):
    same, src = _matching(keys, part)
    both, i_keys, i_part = np.intersect1d(keys, part, return_indices=True)
    assert same.size == src.size == both.size
    order = np.argsort(same)
    assert np.array_equal(same[order], np.sort(i_keys))
    assert np.array_equal(np.asarray(keys)[same], np.asarray(part)[src])


@pytest.mark.parametrize("ours, shared, foreign, ascending", [(5000, 20, 20, True), (5000, 20, 20, False),
                                                              (300, 150, 150, True), (300, 300, 1700, False)])
def test_history_matching_is_the_intersection(ours, shared, foreign, ascending):
    """The pairs a stage takes histories for (ContactStage._matching): exactly the keys both hold,
    each with its index on either side, whichever side is searched (a part under 1/8 of the stage's
    pairs, as arrives with migrated blocks, is searched in the stage's keys; a larger one the other
    way) and in whatever order the stage holds its keys. The part: `shared` of the stage's keys and
    `foreign` others."""
    rng = np.random.default_rng(ours + shared + foreign)
    pool = rng.choice(10 * (ours + foreign), ours + foreign, replace=False)
    keys = np.sort(pool[:ours]) if ascending else pool[:ours]
    part = np.sort(np.concatenate([rng.choice(keys, shared, replace=False), pool[ours:]]))
    _check_matching(keys, part)


@pytest.mark.parametrize("ascending", [True, False])
def test_history_matching_at_the_ends(ascending):
    """The keys at and beyond either end of the stage's, on the small-part search, and the last
    key shared on the large-part one: where a clamp or a bound off by one would lose a pair."""
    keys = np.arange(10, 1010, 10)  # 100 keys, 10 ... 1000
    if not ascending:
        keys = np.random.default_rng(1).permutation(keys)
    _check_matching(keys, [10, 1000])                    # both ends, small part
    _check_matching(keys, [1, 5, 10, 1000, 1001, 2000])  # beyond either end too
    _check_matching(keys, [1001])                        # only beyond the end: none
    _check_matching(keys, [1])                           # only below the start: none
    _check_matching(keys, np.arange(0, 1001, 5))         # a large part whose last key is the last
    _check_matching(keys, np.arange(0, 1000, 5))         # a large part ending below it
    _check_matching([70], [70])                          # one pair, found
    _check_matching([70], [71])                          # one pair, not found
    _check_matching([70], [69])


def test_relative_edges_are_the_slots_edges_on_their_blocks():
    """ContactStage.pack's edges (contact/stage.relative_edges) against the definition: slot k of
    pair p is a's vertex k, its edge on b, for k < n_a, else b's vertex, its edge on a; the edge
    is stored relative to that block's first vertex, and a slot out of contact (any edge < 0:
    -1, or the separating edge's -2 - e) packs as -1."""
    from parrbsm.physics.contact.stage import relative_edges
    from parrbsm.physics.stage import slot_ranges

    rng = np.random.default_rng(7)
    counts = rng.integers(3, 9, 200)
    voff = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    pa = np.sort(rng.integers(0, 199, 500))
    pb = pa + rng.integers(1, 200 - pa)
    nslot = counts[pa] + counts[pb]
    pslot = np.concatenate([[0], np.cumsum(nslot)]).astype(np.int64)
    k = slot_ranges(nslot)
    on = np.where(k < np.repeat(counts[pa], nslot), np.repeat(pb, nslot), np.repeat(pa, nslot))
    rel = (rng.random(k.size) * counts[on]).astype(np.int64)
    state = rng.integers(0, 3, k.size)  # in contact, out (-1), out with a separating edge (<= -2)
    hedge = np.where(state == 0, voff[on] + rel, np.where(state == 1, -1, -2 - rel))
    got = relative_edges(hedge, pslot, pa, pb, voff)
    assert np.array_equal(got, np.where(state == 0, rel, -1))


@pytest.mark.mpi
def test_migration_counts_between_neighbours_give_the_alltoalls_bits(tmp_path):
    """A 2,000-block slump on 6 ranks: migrations whose blocks all go to neighbouring regions
    exchange their counts with the neighbours alone (parallel/rebuild.ContactRebuild.route),
    with sets smaller than the other ranks; the output is the one of the same run with every
    count through the Alltoall, bit for bit."""
    import json
    import subprocess
    import sys

    import h5py

    from conftest import DATA, MPIRUN
    if not MPIRUN.exists():
        pytest.skip(f"no mpirun beside {sys.executable}")
    seen = {}
    for mode in ("neighbours", "all"):
        r = subprocess.run([str(MPIRUN), "-n", "6", sys.executable, str(DATA / "route_worker.py"), mode,
                            str(tmp_path / f"{mode}.h5")], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        seen[mode] = json.loads(r.stdout.strip().splitlines()[-1])
    assert all(s["neighbours"] == 0 for s in seen["all"])
    assert sum(s["neighbours"] for s in seen["neighbours"]) > 0
    assert min(min(s["sizes"], default=5) for s in seen["neighbours"]) < 5  # not every rank a neighbour
    with h5py.File(tmp_path / "neighbours.h5") as a, h5py.File(tmp_path / "all.h5") as b:
        for k in ("frames/position", "frames/rotation", "frames/velocity", "contacts/normal_force", "energy/kinetic"):
            assert np.array_equal(a[k][()].view(np.uint8), b[k][()].view(np.uint8)), k


@pytest.mark.mpi
@pytest.mark.parametrize("mode", ["pairs", "ghosts", "bonds"])
def test_ranks_that_disagree_on_their_halo_stop_with_a_message_instead_of_waiting(tmp_path, mode):
    """Rank 1 of 2 loses one pair it shares with rank 0 at its first broad phase, or expects one
    ghost fewer from rank 0 than rank 0 sends (mutants in tests/data/disagree_worker.py): the halo
    plans no longer match, which would leave a rank waiting forever in the first exchange. Both
    ranks find it when the domain is built (parallel/rebuild.ContactRebuild._agreed: each checks
    what the other sends and expects) and stop, each with the message. In the cracking beam built
    by region, rank 1 lacks the ghost block a of a bond whose b it owns (`bonds`): both ranks stop
    with the instability a bond partner beyond the contact margin is, as built whole they would."""
    import json
    import subprocess
    import sys

    from conftest import DATA, MPIRUN
    if not MPIRUN.exists():
        pytest.skip(f"no mpirun beside {sys.executable}")
    r = subprocess.run([str(MPIRUN), "-n", "2", sys.executable, str(DATA / "disagree_worker.py"), mode],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    for rank, stopped in enumerate(got):
        if mode == "bonds":  # the instability a bond partner too far is, on both ranks
            assert stopped["type"] == "InstabilityError", (rank, stopped)
            assert "partners lie farther from their blocks than the contact margin" in stopped["message"], stopped
            assert f"(ranks {rank} and [{1 - rank}])" in stopped["message"], stopped
            continue
        assert stopped["type"] == "RuntimeError", (rank, stopped)
        assert "halo exchanges of a rebuild would not match" in stopped["message"], stopped
        assert f"ranks [{1 - rank}]" in stopped["message"], stopped
