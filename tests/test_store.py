"""Loose blocks built by region (model/region.py) with their static rows travelling with them
(parallel/store.py): on more than one rank no rank holds the scene, yet a run gives the 1-rank
run's output bit for bit (frames, contacts, static data, block stresses; the energies and
reactions are rank sums, equal to round-off), while blocks cross the regions and migrate."""

import shutil

import h5py
import numpy as np
import pytest

from conftest import DATA, run_mpi
from test_region import datasets, same_output

pytestmark = pytest.mark.mpi


def _migrations(stdout):
    """The block migrations the summary line counts (0 where it names none)."""
    line = [ln for ln in stdout.splitlines() if ln.startswith("parrbsm ")][-1]
    return int(line.split(" block migrations")[0].rsplit(", ", 1)[-1]) if " block migrations" in line else 0


def _runs(tmp_path, case, ranks=(1, 2, 3)):
    """The case run on `ranks`: their outputs and block migrations, by rank count."""
    outs, moves = {}, {}
    for n in ranks:
        r = run_mpi(n, DATA / case, "--out", tmp_path / f"r{n}.h5", "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        outs[n], moves[n] = tmp_path / f"r{n}.h5", _migrations(r.stdout)
    return outs, moves


def _restarted(tmp_path, case, n):
    """The run cut.h5 (its checkpoint cut.ckpt.h5) restarted on n ranks into a copy: its datasets."""
    out = tmp_path / f"cut{n}.h5"
    shutil.copy(tmp_path / "cut.h5", out)
    r = run_mpi(n, case, "--out", out, "--restart", tmp_path / "cut.ckpt.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    return datasets(out)


@pytest.mark.parametrize("case, rho", [("region_slump.toml", 2600.0), ("region_loose_wall.toml", 1800.0),
                                       ("region_loose_linear.toml", 2600.0)])
def test_loose_blocks_built_by_region_give_the_one_rank_results(tmp_path, case, rho):
    outs, moves = _runs(tmp_path, case)
    a, _ = datasets(outs[1])
    moved = np.hypot(*(a["frames/position"][-1] - a["frames/position"][0]).T)
    size = np.sqrt(np.median(a["blocks/mass"][:, 0]) / rho)  # m = rho A t, t = 1 m
    assert moved.max() > 0.5 * size  # blocks travel (the migrations below say they cross the regions)
    assert a["contacts/offset"][-1] > 0 and np.abs(a["frames/block_stress"][-1]).max() > 0
    for n in (2, 3):
        assert same_output(outs[1], outs[n]) == ("whole on every rank", "by region")
        assert moves[n] > 0, "no block changed rank: the test would show nothing"


def test_a_loose_region_s_checkpoint_restarts_on_another_rank_count_bit_for_bit(tmp_path):
    """Cut at step 600 on 2 ranks (built by region), restarted on 3 and on 2 (by region: each
    rank reads its share's states and pairs, which move with its blocks to their regions) and
    on 1 (whole): the frames and contacts of the uncut 1-rank run. The cut falls between two
    rebuilds, so the restart's pairs are the checkpoint's and their histories go on."""
    case = DATA / "region_slump.toml"
    assert run_mpi(1, case, "--out", tmp_path / "full.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(2, case, "--out", tmp_path / "cut.h5", "--checkpoint-every", "600", "--steps", "700", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert _migrations(r.stdout) > 0
    a, _ = datasets(tmp_path / "full.h5")
    for n in (3, 2, 1):
        b, _ = _restarted(tmp_path, case, n)
        for k in ("frames/step", "frames/position", "frames/rotation", "frames/velocity", "frames/block_stress",
                  "contacts/offset", "contacts/blocks", "contacts/point", "contacts/normal_force",
                  "contacts/shear_force"):
            assert np.array_equal(a[k], b[k]), (n, k)


# the 20,000-cell tessellation on 1 and 3 ranks only (the other two scenes cover 2 ranks): it is
# the suite's longest region run
@pytest.mark.parametrize("case, migrates, ranks", [("region_fracture.toml", True, (1, 2, 3)),
                                                   ("region_joint_wall.toml", True, (1, 2, 3)),
                                                   ("region_voronoi_fracture.toml", False, (1, 3))])
def test_bonded_blocks_that_break_built_by_region_give_the_one_rank_results(tmp_path, case, migrates, ranks):
    """Bonds that break (softening on a grid and on Voronoi tiles, brittle mortar in a wall) and
    joints, built by region: each bond rides with its block a, whether it holds with it, and the
    corner pairs with their lower-id block; a run on 2 and 3 ranks gives the 1-rank output bit
    for bit (frames, damage, breaks, contacts, static data, block stresses and damage)."""
    outs, moves = _runs(tmp_path, case, ranks)
    a, _ = datasets(outs[1])
    retired = int((a["frames/intact"][-1] == 0).sum())
    assert retired > 50 and a["fracture/bond"].size > retired  # bonds broke and handed over to contacts
    assert a["contacts/offset"][-1] > 0 and a["frames/block_damage"][-1].max() > 0.5
    for n in ranks[1:]:
        assert same_output(outs[1], outs[n]) == ("whole on every rank", "by region")
    if migrates:
        assert all(moves[n] > 0 for n in ranks[1:]), "no block changed rank: the test would show nothing"


def test_a_region_refuses_the_bond_the_whole_build_refuses(tmp_path):
    """A softening bond whose fracture energy is below what its spring holds at its strength is
    refused (exit 2) with the same line on 1, 2 and 3 ranks: the worst bond over all ranks (a
    weaker material in the upper ranks' range), not each rank's own."""
    text = (DATA / "region_fracture.toml").read_text().replace("fracture_energy = 60.0", "fracture_energy = 14.0")
    text += ('\n[materials.weak]\nE = 30.0e9\nnu = 0.2\nrho = 2400.0\ntensile_strength = 3.0e6\ncohesion = 6.0e6\n'
             'fracture_energy = 13.0\nshear_fracture_energy = 600.0\n\n[[material_region]]\nmaterial = "weak"\n'
             'select = { box = [3.0, 0.5, 3.5, 0.8] }\n')
    case = tmp_path / "weak.toml"
    case.write_text(text)
    lines = set()
    for n in (1, 2, 3):
        r = run_mpi(n, case, "--out", tmp_path / f"w{n}.h5", "-q", cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        lines.add([ln for ln in r.stderr.splitlines() if ln.startswith("parrbsm: error:")][0])
    assert len(lines) == 1 and "materials.weak.fracture_energy" in lines.pop()


def same_states(one, other, case):
    """Two checkpoints' states (their parts joined) equal bit for bit: every stage's block, bond
    and pair arrays (the pairs' slots in contact); the bonds that still hold among them."""
    from parrbsm.io.checkpoint import read_checkpoint
    from parrbsm.model.case import parse_case
    c = parse_case(case.read_text(), source=str(case))
    with h5py.File(one.with_name(one.name.replace(".ckpt.h5", ".h5"))) as f:
        nb, ni = f["frames/position"].shape[1], f["frames/traction"].shape[1]
    a, b = (read_checkpoint(p, c, nb, ni)[0] for p in (one, other))
    assert sorted(a) == sorted(b) and "holds" in a["rebuild"].bonds and not a["rebuild"].bonds["holds"].all()
    bits = lambda x: np.ascontiguousarray(x).view(np.uint8)  # noqa: E731
    for name in a:
        for kind in ("blocks", "bonds"):
            x, y = getattr(a[name], kind), getattr(b[name], kind)
            assert sorted(x) == sorted(y), (name, kind)
            for f in x:
                assert x[f].shape == y[f].shape and np.array_equal(bits(x[f]), bits(y[f])), (name, kind, f)
        if a[name].pairs is not None:  # a slot out of contact (edge -1) keeps what it last held: unread
            p, q = a[name].pairs, b[name].pairs
            assert np.array_equal(p.keys, q.keys) and np.array_equal(p.nslot, q.nslot), name
            on = p.slots["edge"] >= 0
            assert np.array_equal(p.slots["edge"], q.slots["edge"]) and on.any(), name
            for f in p.slots:
                assert np.array_equal(bits(p.slots[f][on]), bits(q.slots[f][on])), (name, f)


def test_a_region_that_breaks_restarts_on_another_rank_count_bit_for_bit(tmp_path):
    """The cracking beam cut at step 2000 on 2 ranks (built by region: each rank's checkpoint part
    holds the bonds of its range's blocks a, with whether they hold), restarted on 3 and 2 (by
    region) and on 1: the frames, breaks and contacts of the uncut 1-rank run. Bonds had retired
    before the cut, so the restart must carry that they no longer hold."""
    case = DATA / "region_fracture.toml"
    assert run_mpi(1, case, "--out", tmp_path / "full.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(2, case, "--out", tmp_path / "cut.h5", "--checkpoint-every", "2000", "--steps", "2100", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    parts = list((tmp_path / "cut.h5.parts").iterdir())  # the set-up models on disk (model/on_disk.py) are gone
    assert len(parts) == 1 and (parts[0] / "rank-0001.h5").exists() and not list(parts[0].glob("model-rank-*"))
    a, _ = datasets(tmp_path / "full.h5")
    cut = int(np.searchsorted(a["frames/step"], 2000))
    assert (a["frames/intact"][cut - 1] == 0).sum() > 20  # retired before the cut
    # one step on: the restart's states (every stage's, which bonds hold among them, before a
    # rebuild would derive them again) are the uncut run's
    for n, args in ((1, ()), (3, ("--restart", tmp_path / "cut.ckpt.h5"))):
        out = tmp_path / f"next{n}.h5"
        if args:
            shutil.copy(tmp_path / "cut.h5", out)
        r = run_mpi(n, case, "--out", out, *args, "--steps", "2002", "--checkpoint-every", "2001", "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    same_states(tmp_path / "next1.ckpt.h5", tmp_path / "next3.ckpt.h5", case)
    for n in (3, 2, 1):
        b, built = _restarted(tmp_path, case, n)
        assert built == ("by region" if n > 1 else "whole on every rank")
        for k in a:
            if k.startswith(("frames/", "contacts/", "fracture/")) and k != "frames/rank":
                x, y = np.asarray(a[k]), np.asarray(b[k])
                assert x.shape == y.shape and np.array_equal(x.view(np.uint8), y.view(np.uint8)), (n, k)


def test_a_store_s_rows_are_the_models_bit_for_bit():
    """The static columns of a model's blocks (parallel/store.py) make a model whose rows are the
    model's bit for bit, derived rows included (relative vertices, bounding radii, edge
    lengths), on Voronoi cells of 3 to 10 vertices with supports and material regions; and so
    are its own blocks' loads, from their load columns."""
    from parrbsm.model.build import build_model
    from parrbsm.model.case import parse_case
    from parrbsm.parallel.store import load_columns, loads_per_block, statics_of, store_model
    case = parse_case("""
[geometry]
kind = "voronoi"
size = [1.0, 0.5]
blocks = 400
seed = 2
bonded = false
material = "rock"
[materials.rock]
E = 30.0e9
nu = 0.2
rho = 2600.0
[materials.soft]
E = 1.0e9
nu = 0.3
rho = 2000.0
[[material_region]]
material = "soft"
select = { box = [0.5, 0.0, 1.0, 0.5] }
[[fixed]]
select = { box = [-1.0, -1.0, 2.0, 0.05] }
dofs = ["x", "y"]
[[prescribed_velocity]]
select = { box = [-1.0, 0.45, 2.0, 1.0] }
velocity = [0.1, 0.0]
[[point_load]]
at = [0.5, 0.25]
force = [1.0e3, -2.0e3]
moment = 30.0
[[point_load]]
at = [0.502, 0.251]
force = [-5.0e2, 1.0e2]
function = { kind = "ramp", duration = 0.1 }
[[edge_load]]
select = { box = [0.95, 0.0, 1.5, 0.5] }
traction = [-1.0e5, 2.0e4]
[time]
steps = 1
""")
    m = build_model(case)
    counts = np.diff(m.offsets)
    assert counts.min() <= 4 and counts.max() >= 8
    rows = np.array([3, 4, 17, 200, 201, 399])
    vmax = int(counts.max())
    s = store_model(m, rows, statics_of(m, rows, vmax))
    take = np.concatenate([np.arange(m.offsets[r], m.offsets[r + 1]) for r in rows])
    same = lambda x, y: np.array_equal(np.ascontiguousarray(x).view(np.uint8), np.ascontiguousarray(y).view(np.uint8))  # noqa: E731
    assert np.array_equal(s.gid, rows) and np.array_equal(np.diff(s.offsets), counts[rows])
    for name in ("area", "centroid", "material", "E", "nu", "radius", "prescribed_group"):
        assert same(getattr(s, name), getattr(m, name)[rows]), name
    for name in ("mass", "free", "support", "prescribed_velocity"):
        assert same(getattr(s, name), getattr(m, name)[:, rows]), name
    for name in ("vertices", "relative_vertices", "edge_length"):
        assert same(getattr(s, name), getattr(m, name)[take]), name
    assert s.size == m.size and s.contact_margin == m.contact_margin
    assert s.bonds.count == 0 and s.loads.count == 0
    # the loads of own blocks among them (point loads and tractions on the right edge), and blocks without
    lmax = loads_per_block(m)
    own = np.unique(np.concatenate([m.loads.block[m.loads.function == 1], m.loads.block[m.loads.function == 3][:4],
                                    [5, 6]]))
    rows = np.unique(np.concatenate([rows, own]))
    s = store_model(m, rows, statics_of(m, rows, vmax), (np.searchsorted(rows, own), load_columns(m, own, lmax)))
    mine = np.isin(m.loads.block, own)
    assert lmax == 2 and mine.sum() >= 6 and (np.bincount(m.loads.block[mine]) == 2).any()
    assert np.array_equal(rows[s.loads.block], m.loads.block[mine])
    for name in ("force", "moment", "arm", "function"):
        assert same(getattr(s.loads, name), getattr(m.loads, name)[mine]), name


def test_a_store_s_linear_elements_are_the_models_bit_for_bit():
    """A loose linear element's rows (sites, kappa, stiffness, masses and their inverses, the
    contacts' inverse inertia) come back from its static columns bit for bit."""
    from parrbsm.model.build import build_model
    from parrbsm.model.case import parse_case
    from parrbsm.parallel.store import ELEMENT, statics_of, store_model
    m = build_model(parse_case((DATA / "region_loose_linear.toml").read_text()))
    rows = np.array([0, 7, 100, 101, m.nblocks - 1])
    s = store_model(m, rows, statics_of(m, rows, int(np.diff(m.offsets).max())))
    for name, _ in ELEMENT:
        a, b = getattr(s.element, name), np.ascontiguousarray(getattr(m.element, name)[rows])
        assert a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8)), name
    assert np.array_equal(s.mass.view(np.uint8), np.ascontiguousarray(m.mass[:, rows]).view(np.uint8))


def test_a_store_s_bonds_and_corners_are_the_models_bit_for_bit():
    """The bonds of a store's blocks come back from their static columns (each carried by its
    block a) bit for bit, with whether they hold: those with both blocks in the store, and those
    of a retired bond whose block b is not; a holding bond whose b is missing is reported lost.
    The bonds of own blocks a get their rows (geometry, springs, strengths) bit for bit. The corner pairs (a shared vertex, no bond) of the store's blocks
    are the whole model's among them."""
    from parrbsm.model.build import build_model
    from parrbsm.model.case import parse_case
    from parrbsm.physics.contact.broadphase import corner_pairs
    from parrbsm.parallel.store import (Layout, bond_rows_of, bonds_of_columns, bonds_per_block, corners_of_columns,
                                        corners_per_block, retire_in_columns, statics_of, store_model)
    text = (DATA / "region_fracture.toml").read_text()
    m = build_model(parse_case(text))
    assert m.strength is not None and m.strength[3] is not None
    n = m.nblocks
    keys = np.sort(m.bonds.a * n + m.bonds.b)
    corners = corner_pairs(m.vertices, m.offsets, keys)
    assert corners.size > 100
    rows = np.concatenate([np.arange(0, 40), np.arange(57, 130), [n - 1]])
    holds = np.ones(m.bonds.count, bool)
    holds[::7] = False
    layout = Layout(int(np.diff(m.offsets).max()), False, bonds_per_block(m, np.arange(n)), 5,
                    corners_per_block(m, np.arange(n), corners))
    cols = statics_of(m, rows, layout, holds, corners)
    mine = np.flatnonzero(np.isin(m.bonds.a, rows[rows % 3 > 0]))  # the bonds of the blocks a owned here
    sb = bonds_of_columns(m, rows, cols, layout, (mine, bond_rows_of(m, mine, layout)))
    s = store_model(m, rows, cols, layout=layout, bonds=sb)
    same = lambda x, y: np.array_equal(np.ascontiguousarray(x).view(np.uint8), np.ascontiguousarray(y).view(np.uint8))  # noqa: E731
    inside = np.isin(m.bonds.a, rows) & np.isin(m.bonds.b, rows)
    gone = np.isin(m.bonds.a, rows) & ~np.isin(m.bonds.b, rows)
    want = np.flatnonzero(inside | (gone & ~holds))
    assert np.array_equal(s.bonds.gid, want) and (gone & ~holds).any() and (gone & holds).any()
    assert np.array_equal(rows[s.bonds.a], m.bonds.a[want])
    assert np.array_equal(rows[s.bonds.b], np.where(inside[want], m.bonds.b[want], m.bonds.a[want]))
    own = np.isin(want, mine)  # their rows came with them; the others' no stage here reads
    assert own.any() and not own.all()
    for name in ("normal", "length", "arm_a", "arm_b", "weight", "kn", "ks"):
        assert same(getattr(s.bonds, name)[own], getattr(m.bonds, name)[want[own]]), name
        assert np.isnan(getattr(s.bonds, name)[~own]).all(), name
    for x, y in zip(s.strength, m.strength):
        assert same(x[own], y[want[own]]) and np.isnan(x[~own]).all()
    assert np.array_equal(sb.holds, holds[want])
    assert np.array_equal(np.sort(rows[sb.lost]), np.sort(m.bonds.a[gone & holds]))
    # a bond retired since the last rebuild keeps its blocks until the next one (as on one rank,
    # where a rebuild detaches the bonds retired before it): still lost if b is missing
    lone = m.bonds.a[gone & holds][:1]  # a block a with a holding bond whose b is not here
    newly = np.flatnonzero(gone & holds & (m.bonds.a == lone[0]))[:1]
    retire_in_columns(cols, layout, newly)
    sb2 = bonds_of_columns(m, rows, cols, layout)
    assert newly[0] not in sb2.bonds.gid and np.isin(lone, rows[sb2.lost]).all()
    assert np.array_equal(sb2.detached, ~holds[sb2.bonds.gid]) and not sb2.holds[np.isin(sb2.bonds.gid, newly)].any()
    retire_in_columns(cols, layout, np.zeros(0, np.int64))  # the next rebuild: detached now
    sb3 = bonds_of_columns(m, rows, cols, layout)
    at = np.searchsorted(sb3.bonds.gid, newly)
    assert np.array_equal(sb3.bonds.gid[at], newly) and sb3.detached[at].all() and sb3.bonds.b[at] == sb3.bonds.a[at]
    got = corners_of_columns(rows, cols, layout)
    lo, hi = got // rows.size, got % rows.size
    expect = corners[np.isin(corners // n, rows) & np.isin(corners % n, rows)]
    assert np.array_equal(rows[lo] * n + rows[hi], expect) and expect.size > 10


@pytest.mark.parametrize("scene", ["region_fracture.toml", "region_linear.toml", "region_loose_linear.toml"])
def test_own_columns_made_again_from_the_store(scene):
    """Between rebuilds no rank keeps the static columns: columns_of_store makes the own blocks'
    columns again from the store (its rows came from them) and their lists (OwnLists: the bonds'
    keys and states, the corner partners), and gets every column bit for bit, in any order of the
    rows: a bonded fracture scene with corner partners (detached and retired bonds included), a
    bonded plate and loose blocks of linear elements (their element rows). Nothing of the store
    is a view of the columns, which a rebuild lets go of."""
    from parrbsm.model.build import build_model
    from parrbsm.model.case import parse_case
    from parrbsm.physics.contact.broadphase import corner_pairs
    from parrbsm.parallel.store import (Layout, bond_rows_of, bonds_of_columns, bonds_per_block, columns_of_store,
                                        corners_per_block, lists_of_columns, retire_in_columns, statics_of,
                                        store_model)
    m = build_model(parse_case((DATA / scene).read_text()))
    n = m.nblocks
    bonded = m.bonds.count > 0
    corners = corner_pairs(m.vertices, m.offsets, np.sort(m.bonds.a * n + m.bonds.b)) if bonded \
        else np.zeros(0, np.int64)
    rows = np.concatenate([np.arange(0, 40), np.arange(57, min(130, n - 1)), [n - 1]])
    holds = np.ones(m.bonds.count, bool)
    holds[::7] = False
    strength = 0 if m.strength is None else (3 if m.strength[3] is None else 5)
    layout = Layout(int(np.diff(m.offsets).max()), m.element is not None, bonds_per_block(m, np.arange(n)), strength,
                    corners_per_block(m, np.arange(n), corners))
    assert (layout.linear, bool(layout.bmax), bool(layout.cmax)) == {
        "region_fracture.toml": (False, True, True), "region_linear.toml": (True, True, True),
        "region_loose_linear.toml": (True, False, False)}[scene]
    cols = statics_of(m, rows, layout, holds, corners)
    retire_in_columns(cols, layout, np.flatnonzero(np.isin(m.bonds.a, rows) & holds)[1::5])  # all three states
    own = rows % 3 > 0
    mine = np.flatnonzero(np.isin(m.bonds.a, rows[own]))
    s = store_model(m, rows, cols, layout=layout, bonds=bonds_of_columns(m, rows, cols, layout,
                                                                         (mine, bond_rows_of(m, mine, layout))))
    lists = lists_of_columns(rows, cols, layout, own)
    kept = cols.copy()
    cols[:] = np.nan  # nothing of the store is a view of them: they are let go after a rebuild
    same = lambda x, y: np.array_equal(np.ascontiguousarray(x).view(np.uint8), np.ascontiguousarray(y).view(np.uint8))  # noqa: E731,E501
    at = np.flatnonzero(own)
    if layout.bmax:
        assert set(np.unique(lists.bond_keys[:, 2])) == {0.0, 0.5, 1.0}
    assert (lists.corner_keys.size > 10) == bool(layout.cmax)
    assert same(columns_of_store(s, at, layout, lists), kept[:, at])
    perm = np.random.default_rng(3).permutation(at)
    assert same(columns_of_store(s, perm, layout, lists), kept[:, perm])
    with pytest.raises(RuntimeError, match="no lists"):
        columns_of_store(s, np.flatnonzero(~own)[:1], layout, lists)
