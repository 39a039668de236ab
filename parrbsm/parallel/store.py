"""A rank's store of loose blocks: the static rows of its own blocks and ghosts, which travel with them.

In a contact scene of loose blocks built by region (model/region.py), no rank holds the whole
model. A block's static rows (its polygon, area, centroid and mass in the reference
configuration, its material and its supports) are columns of one float64 array, `statics`
(integers and flags are exact in float64). They ride with the block wherever it goes: as the
pseudo-stage STATICS of migration (parallel/migration.py: a block that changes rank takes its
columns along) and beside a ghost's kinematics in the rebuild's neighbourhood exchange
(parallel/rebuild.py). At every rebuild the rank's model is made anew from the columns of the
blocks it now holds, own and ghosts, in global id order (store_model): the same rows, bit for
bit, as the whole scene's model holds for them, so every stage computes what it computes on one
rank. What is the scene's and not a block's (materials, contact table, gravity, time functions,
the median block size, the counts and output ranges) stays the set-up model's.

Columns, per block: the vertex count n_v, then 2 v_max coordinates (x_0, y_0, x_1, ..., padded
with zeros; v_max the scene's largest vertex count), area, centroid (2), mass (m, m, I), material,
E, nu, free (3), prescribed group, prescribed velocity (3), support (3), for linear elements
their rows (ELEMENT: site (2), kappa, stiffness (9), the masses and inverses (16, 16, 9), the
contacts' inverse inertia), and last the bounding radius.

A scene with point or edge loads has a second array, the loads' columns (load_columns): per block
its load count, then per load (up to the scene's most on one block) force (2), moment, arm (2)
and time function. They travel with migration only: a load acts on its block's owner, so a ghost
needs none.
"""

import dataclasses

import numpy as np

from ..physics.stage import slot_ranges

STATICS = "statics"

_TAIL = 20  # columns after the vertices, a linear element's rows aside
ELEMENT = (("sites", (2,)), ("kappa", ()), ("stiffness", (3, 3)), ("m4", (4, 4)), ("minv4", (4, 4)),
           ("minv_ee", (3, 3)), ("contact_inv_inertia", ()))  # model/build.LinearElement's rows
_ELEMENT_WIDTH = sum(int(np.prod(shape)) for _, shape in ELEMENT)


def columns(vmax, linear=False):
    """The count of static columns of a scene whose blocks have at most vmax vertices (and are
    linear elements)."""
    return 1 + 2 * vmax + _TAIL + (_ELEMENT_WIDTH if linear else 0)


def statics_of(model, rows, vmax):
    """(columns(vmax, linear), len(rows)) static columns of the model's rows."""
    rows = np.asarray(rows, np.int64)
    n = rows.size
    out = np.zeros((columns(vmax, model.element is not None), n))
    counts = np.diff(model.offsets)[rows]
    if counts.size and counts.max() > vmax:
        raise RuntimeError(f"a block has {int(counts.max())} vertices, more than the scene's {vmax}")
    out[0] = counts
    take = np.repeat(model.offsets[rows], counts) + slot_ranges(counts)
    col = np.repeat(np.arange(n), counts)
    k = slot_ranges(counts)
    out[1 + 2 * k, col] = model.vertices[take, 0]
    out[2 + 2 * k, col] = model.vertices[take, 1]
    t = 1 + 2 * vmax
    out[t] = model.area[rows]
    out[t + 1:t + 3] = model.centroid[rows].T
    out[t + 3:t + 6] = model.mass[:, rows]
    out[t + 6] = model.material[rows]
    out[t + 7] = model.E[rows]
    out[t + 8] = model.nu[rows]
    out[t + 9:t + 12] = model.free[:, rows]
    out[t + 12] = model.prescribed_group[rows]
    out[t + 13:t + 16] = model.prescribed_velocity[:, rows]
    out[t + 16:t + 19] = model.support[:, rows]
    if model.element is not None:
        at = t + 19
        for name, shape in ELEMENT:
            k = int(np.prod(shape))
            out[at:at + k] = getattr(model.element, name)[rows].reshape(n, k).T
            at += k
    out[-1] = model.radius[rows]
    return out


LOAD_WIDTH = 6  # force (2), moment, arm (2), time function


def loads_per_block(model):
    """The most loads any one block of the model carries."""
    return int(np.bincount(model.loads.block).max()) if model.loads.count else 0


def load_columns(model, rows, lmax):
    """(1 + 6 lmax, len(rows)) load columns of the model's rows: the count, then each load's
    force, moment, arm and function, in the model's order (by block, then case order)."""
    rows = np.asarray(rows, np.int64)
    L = model.loads
    start, end = np.searchsorted(L.block, rows, side="left"), np.searchsorted(L.block, rows, side="right")
    counts = end - start
    if counts.size and counts.max() > lmax:
        raise RuntimeError(f"a block carries {int(counts.max())} loads, more than the scene's {lmax}")
    out = np.zeros((1 + LOAD_WIDTH * lmax, rows.size))
    out[0] = counts
    take = np.repeat(start, counts) + slot_ranges(counts)
    col, at = np.repeat(np.arange(rows.size), counts), 1 + LOAD_WIDTH * slot_ranges(counts)
    for j, x in enumerate((L.force[take, 0], L.force[take, 1], L.moment[take], L.arm[take, 0], L.arm[take, 1],
                           L.function[take])):
        out[at + j, col] = x
    return out


def _loads_of(loads, rows, cols):
    """The Loads of the store's rows `rows` (ascending) from their load columns."""
    counts = cols[0].astype(np.int64)
    col, at = np.repeat(np.arange(counts.size), counts), 1 + LOAD_WIDTH * slot_ranges(counts)
    return dataclasses.replace(
        loads, block=np.asarray(rows, np.int64)[col], force=np.stack([cols[at, col], cols[at + 1, col]], axis=1),
        moment=cols[at + 2, col], arm=np.stack([cols[at + 3, col], cols[at + 4, col]], axis=1),
        function=cols[at + 5, col].astype(np.int64))


def store_model(scene, ids, cols, loads=None):
    """The model of blocks `ids` (ascending global ids) from their static columns: the set-up
    model `scene` (a region's) with its per-block rows replaced, and loads = (rows, load columns)
    the loads of the own blocks at those rows; no bonds, groups, free edges or initial
    velocities (the time loop reads none of them: the kinematics travel as the blocks' state),
    its scene-wide values (size, contact margin, counts) kept."""
    ids = np.asarray(ids, np.int64)
    n = ids.size
    vmax = (cols.shape[0] - 1 - _TAIL - (_ELEMENT_WIDTH if scene.element is not None else 0)) // 2
    counts = cols[0].astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    col = np.repeat(np.arange(n), counts)
    k = slot_ranges(counts)
    vertices = np.empty((int(offsets[-1]), 2))
    vertices[:, 0] = cols[1 + 2 * k, col]
    vertices[:, 1] = cols[2 + 2 * k, col]
    t = 1 + 2 * vmax
    bonds = scene.bonds
    empty = dataclasses.replace(bonds, **{f.name: getattr(bonds, f.name)[:0] for f in dataclasses.fields(bonds)
                                          if isinstance(getattr(bonds, f.name), np.ndarray)})
    edges = scene.boundary
    model = dataclasses.replace(
        scene, vertices=vertices, offsets=offsets, area=cols[t].copy(),
        centroid=np.ascontiguousarray(cols[t + 1:t + 3].T), mass=np.ascontiguousarray(cols[t + 3:t + 6]),
        material=cols[t + 6].astype(np.int64), E=cols[t + 7].copy(), nu=cols[t + 8].copy(),
        free=cols[t + 9:t + 12] != 0, prescribed_group=cols[t + 12].astype(np.int64),
        prescribed_velocity=np.ascontiguousarray(cols[t + 13:t + 16]), support=cols[t + 16:t + 19].astype(np.int64),
        velocity0=np.zeros((3, n)), part=np.zeros(n, np.int64), groups={}, bonds=empty,
        boundary=type(edges)(edges.block[:0], edges.p[:0], edges.q[:0]),
        loads=_loads_of(scene.loads, *loads) if loads is not None else _loads_of(scene.loads, [], np.zeros((1, 0))),
        gid=ids)
    for name in ("size", "contact_margin"):  # the scene's (cached on the set-up model), not this store's
        model.__dict__[name] = getattr(scene, name)
    model.__dict__["radius"] = cols[-1].copy()  # the set-up's bounding_radius, bit for bit
    if scene.element is not None:
        rows, at = {}, t + 19
        for name, shape in ELEMENT:
            k = int(np.prod(shape))
            rows[name] = np.ascontiguousarray(cols[at:at + k].T).reshape((n,) + shape)
            at += k
        model.element = dataclasses.replace(scene.element, **rows)
    return model


def radius_of(cols):
    """The bounding radii in static columns."""
    return cols[-1]
