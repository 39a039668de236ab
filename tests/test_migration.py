"""Migration's merge of the kept and arrived blocks' state columns (parallel/migration.py): the
columns must land where the sorted ids put them, whatever the runs."""

import numpy as np
import pytest

from parrbsm.parallel.migration import RUNS_AT_MOST, _merged_columns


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


@pytest.mark.parametrize("ours, theirs, ascending", [(5000, 40, True), (5000, 40, False), (300, 300, True),
                                                     (300, 2000, False), (1, 1, True)])
def test_history_matching_is_the_intersection(ours, theirs, ascending):
    """The pairs a stage takes histories for (ContactStage._matching): exactly the keys both hold,
    each with its index on either side, whichever side is searched (a small arrived part is
    searched in the stage's pairs, a large one the other way) and in whatever order the stage holds
    its keys."""
    from types import SimpleNamespace

    from parrbsm.physics.contact.stage import ContactStage
    rng = np.random.default_rng(ours + theirs)
    pool = rng.choice(10 * (ours + theirs), ours + theirs, replace=False)
    keys = pool[:ours] if ascending is False else np.sort(pool[:ours])
    part = np.sort(np.concatenate([rng.choice(keys, min(theirs // 2, ours), replace=False), pool[ours:][:theirs // 2]]))
    stage = SimpleNamespace(keys=keys, _key_order=None)
    same, src = ContactStage._matching(stage, part)
    both, i_ours, i_part = np.intersect1d(keys, part, return_indices=True)
    order = np.argsort(same)
    assert np.array_equal(same[order], np.sort(i_ours)) and same.size == both.size
    assert np.array_equal(keys[same], part[src])
