"""A rank's store of blocks that move: the static rows of its own blocks and ghosts, which travel with them.

In a contact scene built by region (model/region.py: loose blocks, or bonded blocks whose bonds
break or open on joints), no rank holds the whole model. A block's static rows (its polygon,
area, centroid and mass in the reference configuration, its material and its supports) are
columns of one float64 array, `statics` (integers and flags are exact in float64). They ride
with the block wherever it goes: as the pseudo-stage STATICS of migration (parallel/migration.py:
a block that changes rank takes its columns along) and beside a ghost's kinematics in the
rebuild's neighbourhood exchange (parallel/rebuild.py). At every rebuild the rank's model is made
anew from the columns of the blocks it now holds, own and ghosts, in global id order
(store_model): the same rows, bit for bit, as the whole scene's model holds for them, so every
stage computes what it computes on one rank. What is the scene's and not a block's (materials,
contact table, gravity, time functions, the median block size, the counts and output ranges)
stays the set-up model's. Between rebuilds no rank keeps the columns: the store holds each block's
rows and OwnLists the own blocks' lists (their bonds' keys and states, their corner partners), and
at a rebuild columns_of_store makes the own blocks' columns again from both, the same numbers as
they arrived with (the store's rows are copies of them, exact).

Columns, per block (Layout): the vertex count n_v, then 2 v_max coordinates (x_0, y_0, x_1, ...,
padded with zeros; v_max the scene's largest vertex count), area, centroid (2), mass (m, m, I),
material, E, nu, free (3), prescribed group, prescribed velocity (3), support (3), for linear
elements their rows (ELEMENT: site (2), kappa, stiffness (9), the masses and inverses (16, 16, 9),
the contacts' inverse inertia), then in a scene with bonds the bonds of which the block is a
(the lower id: a bond belongs to the rank of its block a) and its corner partners, and last the
bounding radius.
  - A bond's columns (BOND_KEY): its global id, block b's id and whether it still holds. Its row
    (its normal, length, Gauss points' arms from both centroids, weight and springs,
    model/bonds.Bonds' rows, and its strength: tensile, cohesion, tan phi; G_I, G_II where bonds
    soften) is the pseudo-stage's bond array, which travels with block a by migration alone:
    only the owner of a bond computes its force, and a rank that holds block a as a ghost needs
    to know of the bond (its id, its blocks, whether it holds) and no more. A store's bonds
    are those its blocks carry whose b it holds too, and the retired ones of its blocks a
    (bonds_of_columns): every bond of an own block while it holds (its partner lies within the
    contact margin, so within the neighbourhood), in global (a, b) order, as the whole model
    orders them. When a bond retires, its owner marks it in its block a's columns at the next
    rebuild, and detaches it at the one after (retire_in_columns), as the whole scene's rebuilds
    do; the columns are what travels on, so a ghost's bonds arrive as its owner left them.
  - A block's corner partners: the blocks of higher id that share a reference vertex with it but
    no bond (physics/contact/broadphase.corner_pairs, found by the set-up around the own blocks).
    The broad phase keeps such a pair out of contact while a third block holds both by bonds, as
    the whole scene does (corners_of_columns).

A scene with point or edge loads has a second array, the loads' columns (load_columns): per block
its load count, then per load (up to the scene's most on one block) force (2), moment, arm (2)
and time function. They travel with migration only: a load acts on its block's owner, so a ghost
needs none.
"""

import dataclasses

import numpy as np
from numba import njit

from ..physics.stage import slot_ranges

STATICS = "statics"

_TAIL = 20  # columns after the vertices, a linear element's rows aside
ELEMENT = (("sites", (2,)), ("kappa", ()), ("stiffness", (3, 3)), ("m4", (4, 4)), ("minv4", (4, 4)),
           ("minv_ee", (3, 3)), ("contact_inv_inertia", ()))  # model/build.LinearElement's rows
_ELEMENT_WIDTH = sum(int(np.prod(shape)) for _, shape in ELEMENT)
# a bond in its block a's columns: its global id, block b's id, whether it holds (HOLDS, RETIRED
# at the last rebuild: no longer holding, but its blocks stay those of a bond until the next one,
# as on one rank, or DETACHED: domain.Domain's detached bond of a with itself); and its own row
# (bond_rows_of), which travels with block a by migration alone: model/bonds.Bonds' rows, then its
# strength (tensile, cohesion, tan phi, and for softening bonds G_I, G_II)
BOND_KEY = ("gid", "b", "holds")
BOND_ROW = (("normal", (2,)), ("length", ()), ("arm_a", (2, 2)), ("arm_b", (2, 2)), ("weight", ()), ("kn", ()),
            ("ks", ()))
_BOND_ROW_WIDTH = sum(int(np.prod(shape)) for _, shape in BOND_ROW)
HOLDS, RETIRED, DETACHED = 1.0, 0.5, 0.0


@dataclasses.dataclass(frozen=True)
class Layout:
    """The static columns of a scene's blocks: at most vmax vertices; linear elements or not; at
    most bmax bonds of which the block is a (the lower id, the bond's owner side), with `strength`
    strength numbers in each bond's row (0: bonds never break, 3: brittle, 5: softening); at most
    cmax corner partners of higher id (blocks that share a reference vertex and no bond)."""
    vmax: int
    linear: bool = False
    bmax: int = 0
    strength: int = 0
    cmax: int = 0

    @property
    def bond_width(self):
        """Columns per bond in block a's columns (BOND_KEY)."""
        return len(BOND_KEY)

    @property
    def row_width(self):
        """A bond's row (bond_rows_of)."""
        return _BOND_ROW_WIDTH + self.strength

    @property
    def bonds_at(self):
        return 2 * self.vmax + _TAIL + (_ELEMENT_WIDTH if self.linear else 0)  # _TAIL counts the radius, last

    @property
    def corners_at(self):
        return self.bonds_at + ((1 + self.bmax * self.bond_width) if self.bmax else 0)

    @property
    def rows(self):
        return self.corners_at + ((1 + self.cmax) if self.cmax else 0) + 1


def bonds_of_rows(model, rows):
    """The model's bonds (rows, ascending) of which one of `rows` is block a: those they carry."""
    return np.flatnonzero(np.isin(model.bonds.a, rows))


def bonds_per_block(model, rows):
    """The most bonds of which one of the model's rows is block a."""
    if not model.bonds.count or not len(rows):
        return 0
    return int(np.bincount(model.bonds.a, minlength=model.nblocks)[rows].max())


def corners_per_block(model, rows, corner_keys):
    """The most corner partners of higher id (corner_keys: lo * N + hi, global ids) of one row."""
    if not corner_keys.size or not len(rows):
        return 0
    lo = corner_keys // model.n_global
    gids = model.ids_of(np.asarray(rows, np.int64))
    return int((np.searchsorted(lo, gids, side="right") - np.searchsorted(lo, gids, side="left")).max())


def _write_lists(out, at0, width, sorted_keys, wanted, most, what):
    """A list per column of `out` (one per key `wanted`): the entries of `sorted_keys` equal to its
    key, as a count in row at0, then `width` rows per entry, at most `most` of them (else
    RuntimeError naming `what`). Returns (the entries' positions in sorted_keys, their columns,
    their first rows), for the caller to fill in."""
    start, end = np.searchsorted(sorted_keys, wanted, side="left"), np.searchsorted(sorted_keys, wanted, side="right")
    counts = end - start
    if counts.size and counts.max() > most:
        raise RuntimeError(f"a block has {int(counts.max())} {what}, more than the scene's {most}")
    out[at0] = counts
    take = np.repeat(start, counts) + slot_ranges(counts)
    return take, *_entries(out, at0, width)


def _entries(cols, at0, width):
    """The entries of the per-block lists that start at row at0 of static columns (a count, then
    `width` rows per entry): each entry's column and first row."""
    counts = cols[at0].astype(np.int64)
    return np.repeat(np.arange(cols.shape[1]), counts), at0 + 1 + width * slot_ranges(counts)


def statics_of(model, rows, layout, holds=None, corner_keys=None):
    """(layout.rows, len(rows)) static columns of the model's rows (a Layout, or vmax for loose
    rigid blocks). With layout.bmax: the keys of each row's bonds of which it is block a (BOND_KEY),
    in the model's (a, b) order, and whether they hold (holds: per model bond, True or DETACHED; default all); with
    layout.cmax: its corner partners of higher id from corner_keys (global lo * N + hi, sorted)."""
    if not isinstance(layout, Layout):
        layout = Layout(int(layout), model.element is not None)
    rows = np.asarray(rows, np.int64)
    out = _block_columns(model, rows, layout)
    if layout.bmax:
        _bond_columns(model, rows, layout, holds, out)
    if layout.cmax:
        _corner_columns(model, rows, layout, corner_keys, out)
    return out


def _block_columns(model, rows, layout):
    """The static columns of the model's rows without their lists (bonds, corner partners: zero
    counts): the polygon, the rows of the block and its element, the bounding radius."""
    n = rows.size
    vmax = layout.vmax
    out = np.zeros((layout.rows, n))
    counts = np.diff(model.offsets)[rows]
    if counts.size and counts.max() > vmax:
        raise RuntimeError(f"a block has {int(counts.max())} vertices, more than the scene's {vmax}")
    fill_block_columns(rows, model.offsets.astype(np.int64, copy=False), np.ascontiguousarray(model.vertices),
                       model.area, np.ascontiguousarray(model.centroid), np.ascontiguousarray(model.mass),
                       model.material.astype(np.int64, copy=False), model.E, model.nu,
                       np.ascontiguousarray(model.free, dtype=bool), model.prescribed_group.astype(np.int64, copy=False),
                       np.ascontiguousarray(model.prescribed_velocity), np.ascontiguousarray(model.support, dtype=np.int64),
                       np.ascontiguousarray(model.radius), vmax, out)
    t = 1 + 2 * vmax
    if layout.linear:
        at = t + 19
        for name, shape in ELEMENT:
            k = int(np.prod(shape))
            out[at:at + k] = getattr(model.element, name)[rows].reshape(n, k).T
            at += k
    return out


@njit(cache=True)
def fill_block_columns(rows, offsets, vertices, area, centroid, mass, material, E, nu, free, pgroup, pvel, support,
                       radius, vmax, out):
    """The block's part of the static columns of rows `rows` into `out` (zeros), one column a
    row in one pass (a rebuild makes them for every own block): n_v, the vertices padded to vmax,
    area, centroid, mass, material, E, nu, free, prescribed group and velocity, support; the
    bounding radius last. Integers and flags are exact in float64."""
    t = 1 + 2 * vmax
    last = out.shape[0] - 1
    for i in range(rows.size):
        r = rows[i]
        o, m = offsets[r], offsets[r + 1] - offsets[r]
        out[0, i] = m
        for k in range(m):
            out[1 + 2 * k, i] = vertices[o + k, 0]
            out[2 + 2 * k, i] = vertices[o + k, 1]
        out[t, i] = area[r]
        out[t + 1, i], out[t + 2, i] = centroid[r, 0], centroid[r, 1]
        for d in range(3):
            out[t + 3 + d, i] = mass[d, r]
            out[t + 9 + d, i] = 1.0 if free[d, r] else 0.0
            out[t + 13 + d, i] = pvel[d, r]
            out[t + 16 + d, i] = support[d, r]
        out[t + 6, i] = material[r]
        out[t + 7, i] = E[r]
        out[t + 8, i] = nu[r]
        out[t + 12, i] = pgroup[r]
        out[last, i] = radius[r]


@dataclasses.dataclass
class OwnLists:
    """The lists in the own blocks' static columns (the bonds of which each is block a, BOND_KEY
    per entry, and its corner partners), kept between rebuilds in place of the columns: the rest
    of a block's columns is in the store, bit for bit (columns_of_store). Per list, the entries,
    one row each, block after block in slot order, and each entry's block (ascending)."""
    gid: np.ndarray        # (n_own,) the own blocks' ids, ascending
    bond_owner: np.ndarray
    bond_keys: np.ndarray  # (entries, len(BOND_KEY))
    corner_owner: np.ndarray
    corner_keys: np.ndarray  # (entries, 1): the partner's id


def lists_of_columns(ids, cols, layout, own):
    """The OwnLists of the columns `own` (a mask) of a store's columns (blocks `ids`, ascending)."""
    lists = [ids[own]]
    for at0, width, most in ((layout.bonds_at, layout.bond_width, layout.bmax), (layout.corners_at, 1, layout.cmax)):
        col, at = _entries(cols, at0, width) if most else (np.zeros(0, np.int64),) * 2
        sel = own[col]
        col, at = col[sel], at[sel]
        lists += [ids[col], np.stack([cols[at + j, col] for j in range(width)], axis=1).reshape(-1, width)]
    return OwnLists(*lists)


def columns_of_store(store, rows, layout, lists):
    """(layout.rows, len(rows)) static columns of the store's own rows `rows`: the block's from the
    store (store_model made them from such columns, exactly), the lists from `lists` (OwnLists):
    the columns the blocks brought at the last rebuild, with the bond states they have now."""
    rows = np.asarray(rows, np.int64)
    out = _block_columns(store, rows, layout)
    gid = store.gid[rows]
    pos = np.minimum(np.searchsorted(lists.gid, gid), max(lists.gid.size - 1, 0))
    if gid.size and not np.array_equal(lists.gid[pos], gid):
        raise RuntimeError("an own block of the store has no lists of its own")
    for at0, width, most, owner, entries, what in (
            (layout.bonds_at, layout.bond_width, layout.bmax, lists.bond_owner, lists.bond_keys,
             "bonds of which it is block a"),
            (layout.corners_at, 1, layout.cmax, lists.corner_owner, lists.corner_keys, "corner partners")):
        if most:
            take, col, at = _write_lists(out, at0, width, owner, gid, most, what)
            for j in range(width):
                out[at + j, col] = entries[take, j]
    return out


def _bond_columns(model, rows, layout, holds, out):
    bd = model.bonds
    take, col, at = _write_lists(out, layout.bonds_at, layout.bond_width, bd.a, rows, layout.bmax,
                                 "bonds of which it is block a")
    out[at, col] = take if bd.gid is None else bd.gid[take]
    out[at + 1, col] = model.ids_of(bd.b[take])
    out[at + 2, col] = HOLDS if holds is None else np.where(holds[take], HOLDS, DETACHED)


def bond_rows_of(model, bonds, layout):
    """(len(bonds), layout.row_width) rows of the model's bonds `bonds`: BOND_ROW, then strength."""
    bd = model.bonds
    out = np.empty((len(bonds), layout.row_width))
    j = 0
    for name, shape in BOND_ROW:
        k = int(np.prod(shape))
        out[:, j:j + k] = getattr(bd, name)[bonds].reshape(len(bonds), k)
        j += k
    for x in model.strength[:layout.strength] if layout.strength else ():
        out[:, j] = x[bonds]
        j += 1
    return out


def _corner_columns(model, rows, layout, keys, out):
    n = model.n_global
    take, col, at = _write_lists(out, layout.corners_at, 1, keys // n, model.ids_of(rows), layout.cmax,
                                 "corner partners")
    out[at, col] = keys[take] % n


_HOLDS = BOND_KEY.index("holds")


def retire_in_columns(cols, layout, gone):
    """At a rebuild, in the columns that carry them: the bonds retired at the last rebuild are
    detached now, and the bonds `gone` (sorted global ids, retired since) retired."""
    if not layout.bmax:
        return
    col, at = _entries(cols, layout.bonds_at, layout.bond_width)
    state = cols[at + _HOLDS, col]
    was = state == RETIRED
    cols[at[was] + _HOLDS, col[was]] = DETACHED
    if len(gone):
        hit = np.isin(cols[at, col].astype(np.int64), gone)
        cols[at[hit] + _HOLDS, col[hit]] = RETIRED


@dataclasses.dataclass
class StoreBonds:
    """The bonds of a store's blocks (parallel/store.bonds_of_columns), in global (a, b) order."""
    bonds: object        # model/bonds.Bonds over the store's rows, gid set
    strength: object     # the strength tuple per bond, or None
    holds: np.ndarray    # (nb,) bool: the bond still holds
    detached: np.ndarray  # (nb,) bool: retired before the last rebuild (domain.Domain's detached)
    lost: np.ndarray     # the store rows a of bonds not detached whose block b is not in the store


def bonds_of_columns(scene, ids, cols, layout, own_bonds=None):
    """The bonds carried by the store's blocks `ids` (ascending) in their static columns: every
    bond whose blocks are both in the store, and every detached one (its b may have gone: it then
    reads b = a, as domain.Domain treats a detached bond). own_bonds = (global ids,
    rows): the rows (bond_rows_of) of the bonds whose block a is own here, which give those
    bonds their geometry, springs and strength; the others' (which no stage of this rank reads)
    are NaN."""
    col, at = _entries(cols, layout.bonds_at, layout.bond_width) if layout.bmax else (np.zeros(0, np.int64),) * 2
    gid, b_gid, state = cols[at, col].astype(np.int64), cols[at + 1, col].astype(np.int64), cols[at + _HOLDS, col]
    pos = np.minimum(np.searchsorted(ids, b_gid), max(ids.size - 1, 0))
    present = ids[pos] == b_gid if ids.size else np.zeros(0, bool)
    detached = state == DETACHED
    keep = present | detached
    lost, lost_gid = col[~keep], gid[~keep]
    gid, a, b = gid[keep], col[keep].astype(np.int64), np.where(present, pos, col)[keep].astype(np.int64)
    holds, detached = state[keep] == HOLDS, detached[keep]
    at, hit, orows = np.zeros(0, np.int64), np.zeros(0, bool), np.zeros((0, layout.row_width))
    if own_bonds is not None and len(own_bonds[0]):
        og, orows = own_bonds
        at = np.minimum(np.searchsorted(gid, og), max(gid.size - 1, 0))
        hit = gid[at] == og if gid.size else np.zeros(og.size, bool)
        if not np.isin(og[~hit], lost_gid).all():  # a lost bond's row has no place: the rebuild stops on it
            raise RuntimeError("an own bond's row arrived without its block a's columns")
    to, src = at[hit], np.flatnonzero(hit)

    def column(j, k):  # the rows' columns j..j+k, one field (no whole copy of the rows: memory)
        out = np.full((gid.size, k), np.nan)
        out[to] = orows[src, j:j + k]
        return out

    fields, j = {}, 0
    for name, shape in BOND_ROW:
        k = int(np.prod(shape))
        fields[name] = column(j, k).reshape((gid.size,) + shape)
        j += k
    bonds = dataclasses.replace(scene.bonds, a=a, b=b, gid=gid, **fields)
    st = None
    if layout.strength:
        st = tuple(column(j + c, 1)[:, 0] for c in range(layout.strength)) + ((None, None) if layout.strength == 3 else ())
    return StoreBonds(bonds, st, holds, detached, lost)


def corners_of_columns(ids, cols, layout):
    """Sorted keys (rows: lo * n + hi, n the store's blocks) of the corner pairs whose blocks are
    both in the store."""
    if not layout.cmax:
        return np.zeros(0, np.int64)
    col, at = _entries(cols, layout.corners_at, 1)
    hi = cols[at, col].astype(np.int64)
    pos = np.minimum(np.searchsorted(ids, hi), max(ids.size - 1, 0))
    hit = ids[pos] == hi
    return col[hit] * ids.size + pos[hit]


LOAD_WIDTH = 6  # force (2), moment, arm (2), time function


def loads_per_block(model):
    """The most loads any one block of the model carries."""
    return int(np.bincount(model.loads.block).max()) if model.loads.count else 0


def load_columns(model, rows, lmax):
    """(1 + 6 lmax, len(rows)) load columns of the model's rows: the count, then each load's
    force, moment, arm and function, in the model's order (by block, then case order)."""
    rows = np.asarray(rows, np.int64)
    L = model.loads
    out = np.zeros((1 + LOAD_WIDTH * lmax, rows.size))
    take, col, at = _write_lists(out, 0, LOAD_WIDTH, L.block, rows, lmax, "loads")
    for j, x in enumerate((L.force[take, 0], L.force[take, 1], L.moment[take], L.arm[take, 0], L.arm[take, 1],
                           L.function[take])):
        out[at + j, col] = x
    return out


def _loads_of(loads, rows, cols):
    """The Loads of the store's rows `rows` (ascending) from their load columns."""
    col, at = _entries(cols, 0, LOAD_WIDTH)
    return dataclasses.replace(
        loads, block=np.asarray(rows, np.int64)[col], force=np.stack([cols[at, col], cols[at + 1, col]], axis=1),
        moment=cols[at + 2, col], arm=np.stack([cols[at + 3, col], cols[at + 4, col]], axis=1),
        function=cols[at + 5, col].astype(np.int64))


def store_model(scene, ids, cols, loads=None, layout=None, bonds=None):
    """The model of blocks `ids` (ascending global ids) from their static columns (a Layout;
    default: loose blocks of the scene's element kind): the set-up model `scene` (a region's) with
    its per-block rows replaced, and loads = (rows, load columns) the loads of the own blocks at
    those rows; its bonds those the columns carry (bonds: bonds_of_columns' answer, if the caller
    has it), no groups, free edges or initial velocities (the time loop reads none of them: the
    kinematics travel as the blocks' state), its scene-wide values (size, contact margin,
    counts) kept."""
    ids = np.asarray(ids, np.int64)
    n = ids.size
    if layout is None:
        linear = scene.element is not None
        layout = Layout((cols.shape[0] - 1 - _TAIL - (_ELEMENT_WIDTH if linear else 0)) // 2, linear)
    vmax = layout.vmax
    counts = cols[0].astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    t = 1 + 2 * vmax
    vertices, relative, edge_length = polygons_of_columns(cols, offsets, t + 1)
    if bonds is None:
        bonds = bonds_of_columns(scene, ids, cols, layout)
    edges = scene.boundary
    model = dataclasses.replace(
        scene, vertices=vertices, offsets=offsets, area=cols[t].copy(),
        centroid=cols[t + 1:t + 3].T.copy(), mass=cols[t + 3:t + 6].copy(),
        material=cols[t + 6].astype(np.int64), E=cols[t + 7].copy(), nu=cols[t + 8].copy(),
        free=cols[t + 9:t + 12] != 0, prescribed_group=cols[t + 12].astype(np.int64),
        prescribed_velocity=cols[t + 13:t + 16].copy(), support=cols[t + 16:t + 19].astype(np.int64),
        velocity0=np.zeros((3, n)), part=np.zeros(n, np.int64), groups={}, bonds=bonds.bonds,
        strength=bonds.strength, boundary=type(edges)(edges.block[:0].copy(), edges.p[:0].copy(), edges.q[:0].copy()),
        loads=_loads_of(scene.loads, *loads) if loads is not None else _loads_of(scene.loads, [], np.zeros((1, 0))),
        gid=ids)
    for name in ("size", "contact_margin"):  # the scene's (cached on the set-up model), not this store's
        model.__dict__[name] = getattr(scene, name)
    model.__dict__["radius"] = cols[-1].copy()  # the set-up's bounding_radius, bit for bit
    model.__dict__["relative_vertices"], model.__dict__["edge_length"] = relative, edge_length
    if layout.linear:
        rows, at = {}, t + 19
        for name, shape in ELEMENT:
            k = int(np.prod(shape))
            rows[name] = cols[at:at + k].T.copy().reshape((n,) + shape)  # copies: the columns go
            at += k
        model.element = dataclasses.replace(scene.element, **rows)
    return model


@njit(cache=True)
def polygons_of_columns(cols, offsets, at_centroid):
    """The vertices of static columns' blocks, block after block (offsets), in one pass: x_k,
    x_k - c (relative to the centroid c, rows at_centroid and at_centroid + 1) and the length of
    the edge leaving x_k, |(x_k+1 - c) - (x_k - c)| (wrapping at the polygon's end); the set-up
    model's vertices, relative_vertices and edge_length bit for bit (model/build.py), without
    the temporaries numpy's forms make at every rebuild."""
    nv = offsets[-1]
    vertices, relative, length = np.empty((nv, 2)), np.empty((nv, 2)), np.empty(nv)
    for i in range(offsets.size - 1):
        o, m = offsets[i], offsets[i + 1] - offsets[i]
        cx, cy = cols[at_centroid, i], cols[at_centroid + 1, i]
        for k in range(m):
            x, y = cols[1 + 2 * k, i], cols[2 + 2 * k, i]
            vertices[o + k, 0], vertices[o + k, 1] = x, y
            relative[o + k, 0], relative[o + k, 1] = x - cx, y - cy
        for k in range(m):
            j = o + k + 1 if k + 1 < m else o
            length[o + k] = np.hypot(relative[j, 0] - relative[o + k, 0], relative[j, 1] - relative[o + k, 1])
    return vertices, relative, length


@njit(cache=True)
def interleave_columns(own, at_own, got, at_got, first):
    """The columns of two disjoint sets of blocks in one array: own's columns at at_own, and the
    arrived rows got[:, first:first + len(own)] (one row a block, as they travel) as columns at
    at_got (a rebuild's neighbourhood: own blocks and ghosts, in id order)."""
    out = np.empty((own.shape[0], at_own.size + at_got.size))
    for r in range(own.shape[0]):
        for j in range(at_own.size):
            out[r, at_own[j]] = own[r, j]
        for j in range(at_got.size):
            out[r, at_got[j]] = got[j, first + r]
    return out


def radius_of(cols):
    """The bounding radii in static columns."""
    return cols[-1]
