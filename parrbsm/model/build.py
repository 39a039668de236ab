"""From a validated case to the global model: blocks, bonds, constraints, loads, initial state.

Every rank builds the same global model from the case (it is deterministic), then keeps only its
region (parallel/domain.py). Global ids are the order of blocks and bonds here.
"""

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import CaseError
from ..geometry.edges import block_edges, find_shared_edges
from ..geometry.generators import brick_blocks, disc_polygon, grid_blocks, voronoi_blocks
from ..geometry.meshes import read_mesh_blocks
from ..geometry.polygons import bounding_radius, check_blocks, check_polygons, polygon_properties
from ..physics.contact.parameters import contact_table
from ..physics.element import (compensated_elasticity, contact_inertia, largest_modulus, rotation_strain_mass,
                               second_moments)
from .bonds import Bonds, build_bonds, build_linear_bonds, linear_sites
from .functions import TimeFunction

DOF_INDEX = {"x": 0, "y": 1, "rz": 2}


@dataclass
class Loads:
    """Point loads at material points, each scaled by its time function."""
    block: np.ndarray    # (nl,) global block id
    force: np.ndarray    # (nl, 2) N
    moment: np.ndarray   # (nl,) N m
    arm: np.ndarray      # (nl, 2) application point relative to the centroid, reference config
    function: np.ndarray  # (nl,) index into Model.functions

    @property
    def count(self):
        return len(self.block)


@dataclass
class Model:
    case: dict
    vertices: np.ndarray
    offsets: np.ndarray
    area: np.ndarray
    centroid: np.ndarray
    mass: np.ndarray        # (3, nb): m, m, I
    material: np.ndarray    # (nb,) index into material_names
    material_names: list
    E: np.ndarray
    nu: np.ndarray
    groups: dict            # name -> block ids, ascending (a region's: of its own blocks only)
    bonds: Bonds
    boundary: object
    free: np.ndarray        # (3, nb) bool: False where the DOF is fixed or prescribed
    prescribed_group: np.ndarray  # (nb,) -1 or index of the prescribed_velocity entry
    prescribed_velocity: np.ndarray  # (3, nb) velocity before its time function
    support: np.ndarray     # (3, nb) per DOF: -1 or its support group ([[fixed]] entries, then [[prescribed_velocity]])
    support_names: list     # the groups' names, in that order
    gravity: object         # None or (2,) array
    gravity_function: int   # index into functions of gravity's multiplier, -1: constant
    loads: Loads
    functions: list = field(default_factory=list)
    velocity0: np.ndarray = None  # (3, nb)
    part: np.ndarray = None       # (nb,) 0 generated part, k the k-th [[block]]
    strength: object = None       # None, or per-bond (tensile, cohesion, tan phi, G_I, G_II)
    contacts: object = None       # None (no loose blocks: no contact stage), or ContactTable
    element: object = None        # None (rigid blocks), or LinearElement
    gid: np.ndarray = None        # a rank's region (model/region.py): each row's global block id, ascending;
                                  # None: the whole scene, row = id
    scene: dict = None            # a region: the whole scene's counts ("blocks", "bonds", "vertices") and the
                                  # ranks' ranges of ids ("block_bounds", "bond_bounds", "vertex_bounds")

    @property
    def n_global(self):
        """Blocks in the whole scene."""
        return self.nblocks if self.scene is None else self.scene["blocks"]

    @property
    def nbonds_global(self):
        return self.bonds.count if self.scene is None else self.scene["bonds"]

    @property
    def nvertices_global(self):
        return len(self.vertices) if self.scene is None else self.scene["vertices"]

    @property
    def any_loads(self):
        """Whether the scene has point or edge loads (on any rank: the pipelines must agree)."""
        return self.loads.count > 0 if self.scene is None else self.scene["loads"] > 0

    @property
    def any_constrained(self):
        return not self.free.all() if self.scene is None else self.scene["constrained"]

    @property
    def any_moving(self):
        return bool((self.prescribed_group >= 0).any()) if self.scene is None else self.scene["moving"]

    def ids_of(self, rows):
        """Global block ids of model rows."""
        return rows if self.gid is None else self.gid[rows]

    def share_rows(self, rank):
        """The rows of the blocks in rank's share of the ids: a region's own blocks, without the
        bond partners around them (all rows of the whole scene)."""
        if self.scene is None:
            return np.arange(self.nblocks)
        b = self.scene["block_bounds"]
        return np.flatnonzero((self.gid >= b[rank]) & (self.gid < b[rank + 1]))

    def forget_derived(self):
        """Let go of the cached arrays derived from the blocks (their relative vertices and edge
        lengths, the bonds' per-block lists): a region's set-up model, once the store holds the
        blocks the time loop reads. Asked for again, they are computed again."""
        for name in ("relative_vertices", "edge_length"):
            self.__dict__.pop(name, None)
        if getattr(self.bonds, "by_block", None) is not None:
            self.bonds.by_block = None

    @property
    def ndof(self):
        """DOFs per block: 3 (rigid: x, y, theta) or 6 (linear: and eps_xx, eps_yy, gamma_xy)."""
        return 3 if self.element is None else 6

    def reference_state(self):
        """(q, v), each (ndof, nb): the centroids unrotated and unstrained, the initial velocities."""
        q = np.zeros((self.ndof, self.nblocks))
        q[0], q[1] = self.centroid[:, 0], self.centroid[:, 1]
        v = np.zeros((self.ndof, self.nblocks))
        v[:3] = self.velocity0
        return q, v

    @property
    def nblocks(self):
        return len(self.area)

    @cached_property
    def size(self):
        """The median block size, sqrt of the median area."""
        return float(np.sqrt(np.median(self.area)))

    @cached_property
    def relative_vertices(self):
        """(nv, 2) vertices relative to their block's centroid, reference configuration."""
        owner = np.repeat(np.arange(self.nblocks), np.diff(self.offsets))
        return np.ascontiguousarray(self.vertices - self.centroid[owner])

    @cached_property
    def radius(self):
        """(nb,) bounding radius of each block about its centroid."""
        return bounding_radius(self.relative_vertices, self.offsets)

    @cached_property
    def edge_length(self):
        """(nv,) length of the edge leaving each vertex (from the centroid-relative vertices,
        which the contact geometry works with)."""
        rel = self.relative_vertices
        _, _, nxt = block_edges(rel, self.offsets)
        return np.hypot(*(rel[nxt] - rel).T)

    @cached_property
    def contact_margin(self):
        """The broad phase's margin: [contact] margin, or 0.2 of the median block size."""
        m = self.contacts.margin if self.contacts is not None else None
        return m if m is not None else 0.2 * self.size

    @property
    def gravity_peak(self):
        """max |f(t)| of gravity's multiplier (1 for constant gravity)."""
        return self.functions[self.gravity_function].peak if self.gravity_function >= 0 else 1.0


@dataclass
class LinearElement:
    """Per-block data of linear elements (physics/element.py), global numbering."""
    sites: np.ndarray      # (nb, 2) the points the interfaces' heights are measured from
    kappa: np.ndarray      # (nb,) interface penalty modulus p max eig(D), Pa
    stiffness: np.ndarray  # (nb, 3, 3) A t D' (compensated), N m
    m4: np.ndarray         # (nb, 4, 4) mass of (theta, eps_xx, eps_yy, gamma)
    minv4: np.ndarray      # (nb, 4, 4) its inverse
    minv_ee: np.ndarray    # (nb, 3, 3) inverse of its strain block (theta held)
    contact_inv_inertia: np.ndarray  # (nb,) the contacts' bound of a point force's reach (element.contact_inertia)


def linear_element(case, vertices, offsets, centroid, E, nu, rho, area, part, sites, bonds, site=None):
    """Mass, compensated elasticity and sites (model/bonds.linear_sites) of linear elements;
    bonds: the (a, b, p, q) of the bonded edges; site: the sites where they are known already
    (a region's: model/region.py)."""
    t = case["model"]["thickness"]
    form = case["model"]["formulation"]
    nb = len(area)
    kappa = interface_modulus(case, E, nu)
    if site is None:
        site = linear_sites(vertices, offsets, centroid, part, sites, *bonds, kappa)
    owner = np.repeat(np.arange(nb), np.diff(offsets))
    moments = second_moments(vertices - centroid[owner], offsets)
    m4 = rotation_strain_mass(moments, rho * t)
    D = compensated_elasticity(E, nu, form, kappa)
    minv4 = np.linalg.inv(m4)
    return LinearElement(sites=site, kappa=kappa, stiffness=(area * t)[:, None, None] * D, m4=m4,
                         minv4=minv4, minv_ee=np.linalg.inv(m4[:, 1:, 1:]),
                         contact_inv_inertia=contact_inertia(minv4))


def interface_modulus(case, E, nu):
    """kappa = p max eig(D) per block, the interface penalty modulus of linear elements."""
    return case["model"]["penalty"] * largest_modulus(E, nu, case["model"]["formulation"])


def block_geometry(case):
    """All blocks: the generated or meshed part first, then the explicit [[block]] polygons.
    Returns vertices, offsets, groups, the part of each block (0: generated, k: block k-1) and the
    Voronoi generators of the generated part (None where it is not a tessellation)."""
    v, o, groups, sites = _generated_part(case)
    if case["deletes"]:
        v, o, groups, sites = _deleted(case, v, o, groups, sites)
    n0 = len(o) - 1
    extra = case["blocks"]
    if extra:
        ev = [np.asarray(b["vertices"], float) for b in extra]
        v = np.concatenate([v] + ev)
        o = np.concatenate([o, o[-1] + np.cumsum([len(e) for e in ev])]).astype(np.int64)
    part = np.concatenate([np.zeros(n0, np.int64), 1 + np.arange(len(extra), dtype=np.int64)])
    return np.ascontiguousarray(v, dtype=float), o, groups, part, sites


def _generated_part(case):
    g = case["geometry"]
    src = case["source"]
    groups = {}
    sites = None
    if g["kind"] is None:
        return np.zeros((0, 2)), np.zeros(1, np.int64), groups, sites
    try:
        if g["kind"] == "grid":
            v, o = grid_blocks(g["origin"], g["size"], g["cells"])
        elif g["kind"] == "voronoi":
            v, o, sites = voronoi_blocks(g["origin"], g["size"], g["blocks"], g["seed"], g["relax"], sites=True)
        elif g["kind"] == "voronoi_disc":
            # sides: about three per boundary cell, so the rim is round on the cells' scale
            # (a multiple of 4: vertices at the top, bottom and sides, where platens load a disc)
            sides = g["sides"] or 4 * max(4, int(round(1.5 * np.sqrt(np.pi * g["blocks"]))))
            v, o, sites = voronoi_blocks(None, None, g["blocks"], g["seed"], g["relax"],
                                         domain=disc_polygon(g["center"], g["radius"], sides), sites=True)
        elif g["kind"] == "bricks":
            v, o = brick_blocks(g["origin"], g["brick"], g["courses"], g["bricks_per_course"])
        else:
            v, o, groups = read_mesh_blocks(g["file"], g["scale"], source=src)
    except RuntimeError as exc:
        raise CaseError(src, "geometry", str(exc)) from None
    return np.ascontiguousarray(v, dtype=float), o.astype(np.int64), groups, sites


def _deleted(case, v, o, groups, sites):
    """The generated part without the blocks that the [[delete]] entries select (by their
    centroids or groups); the groups renumbered. Its polygons are checked first (their
    centroids must exist), so a bad one is named by its id before the removal."""
    check_polygons(v, o, case["source"], "geometry")
    _, centroid, _ = polygon_properties(v, o)
    gone = np.zeros(len(o) - 1, dtype=bool)
    for i, d in enumerate(case["deletes"]):
        gone[select_blocks(d["select"], centroid, groups, case["source"], f"delete[{i}].select", (v, o))] = True
    if gone.all():
        raise CaseError(case["source"], "delete", "removes every block of the geometry")
    counts = np.diff(o)[~gone]
    keep_v = np.repeat(~gone, np.diff(o))
    new_id = np.cumsum(~gone) - 1
    groups = {k: new_id[ids[~gone[ids]]] for k, ids in groups.items()}
    sites = sites[~gone] if sites is not None else None
    return v[keep_v], np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), groups, sites


def select_blocks(sel, centroid, groups, source, key, polygons):
    """The ids a `select` table names: all, by centroid in a box, by id, by mesh group, or the
    blocks that contain any of the given points (boundary included: a point on a shared corner
    or edge takes every block that touches it, whatever the block size)."""
    n = len(centroid)
    if "all" in sel:
        ids = np.arange(n)
    elif "points" in sel:
        found = [_point_in_block(*polygons, p) for p in sel["points"]]
        for p, f in zip(sel["points"], found):
            if f.size == 0:
                raise CaseError(source, f"{key}.points", f"point {p} lies in no block")
        ids = np.unique(np.concatenate(found))
    elif "box" in sel:
        ids = in_box(sel["box"], centroid)
    elif "ids" in sel:
        ids = np.unique(np.asarray(sel["ids"], dtype=np.int64))
        if ids.max() >= n:
            raise CaseError(source, f"{key}.ids", f"block id {int(ids.max())} does not exist "
                            f"(the scene has blocks 0..{n - 1})")
    else:
        name = sel["group"]
        if name not in groups:
            known = ", ".join(sorted(groups)) or "none (only mesh files define groups)"
            raise CaseError(source, f"{key}.group", f"unknown group {name!r}; groups: {known}")
        ids = np.asarray(groups[name], dtype=np.int64)
    if ids.size == 0:
        raise CaseError(source, key, f"selects no block ({sel})")
    return ids


def in_box(box, points):
    """Indices of the points in the box (x0, y0, x1, y1), its sides included."""
    x0, y0, x1, y1 = box
    return np.flatnonzero((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1))


def _point_in_block(vertices, offsets, point):
    """Blocks whose polygon contains the point (boundary included): on the inner side of every
    edge, e x (p - v) >= -tol |e|. tol is 1e-12 of the edge plus 64 rounding units of the
    coordinates' magnitude, since p - v rounds at the size of p and v, not of the block (a point
    on a shared edge 1e6 m from the origin would otherwise fall in one block or none)."""
    owner, _, nxt = block_edges(vertices, offsets)
    point = np.asarray(point, dtype=float)
    e = vertices[nxt] - vertices
    r = point - vertices
    cross = e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
    length = np.hypot(e[:, 0], e[:, 1])
    size = np.abs(point).max() + np.abs(vertices).max(axis=1)
    tol = 1e-12 * length + 64.0 * np.finfo(float).eps * size
    outside = np.zeros(len(offsets) - 1, dtype=bool)
    np.logical_or.at(outside, owner, cross < -tol * length)
    return np.flatnonzero(~outside)


def supports_and_loads(case, centroid, boundary, select, locate, count=int, mean_of=None, name_of=None):
    """Constraints, prescribed and initial motion and loads of the blocks (rows of centroid):
    select(sel, key) -> the rows a `select` table names; locate(point, key) -> the row of the
    block that carries a point load (None: another rank's); count(n) the whole scene's count of
    n; mean_of(centroid, rows) the mean centroid of the selection; name_of(rows) the block ids.
    Returns free, support, prescribed group, prescribed velocity, time functions, loads, initial
    velocity."""
    src = case["source"]
    nb = len(centroid)
    t = case["model"]["thickness"]
    mean_of = mean_of or (lambda c, ids: c[ids].mean(axis=0))
    name_of = name_of or (lambda ids: ids)
    free = np.ones((3, nb), dtype=bool)
    pgroup = np.full(nb, -1, dtype=np.int64)
    pvel = np.zeros((3, nb))
    functions = []
    support = np.full((3, nb), -1, dtype=np.int64)  # per DOF: the support group its reaction counts to
    for i, f in enumerate(case["fixed"]):
        ids = select(f["select"], f"fixed[{i}].select")
        for d in f["dofs"]:
            free[DOF_INDEX[d], ids] = False
            support[DOF_INDEX[d], ids] = i
    held = np.zeros((3, nb), dtype=bool)  # DOFs that an earlier [[prescribed_velocity]] moves
    for i, pv in enumerate(case["prescribed_velocity"]):
        ids = select(pv["select"], f"prescribed_velocity[{i}].select")
        rows = [DOF_INDEX[d] for d in pv["dofs"]]
        own = np.zeros(3, dtype=bool)
        own[rows] = True
        # a block has one time function: a later entry must take over all that an earlier one moves
        clash = name_of(ids[(held[:, ids] & ~own[:, None]).any(axis=0)])
        if clash.size:
            raise CaseError(src, f"prescribed_velocity[{i}].select", f"block {int(clash[0])} is moved in other "
                            f"DOFs by an earlier [[prescribed_velocity]]: one entry must hold all of a block's "
                            f"prescribed DOFs")
        value = np.array([pv["velocity"][0], pv["velocity"][1], pv["angular"]])
        held[:, ids] = own[:, None]
        for r in rows:
            free[r, ids] = False
            support[r, ids] = len(case["fixed"]) + i
        pvel[:, ids] = np.where(own, value, 0.0)[:, None]
        pgroup[ids] = len(functions)
        functions.append(TimeFunction(pv["function"]))

    lb, lf, lm, la, lfn = [], [], [], [], []
    for i, pl in enumerate(case["point_loads"]):
        blk = locate(pl["at"], f"point_load[{i}].at")
        if blk is not None:
            lb.append([blk]); lf.append([pl["force"]]); lm.append([pl["moment"]])
            la.append([np.asarray(pl["at"]) - centroid[blk]]); lfn.append([len(functions)])
        functions.append(TimeFunction(pl["function"]))
    for i, el in enumerate(case["edge_loads"]):
        mid = 0.5 * (boundary.p + boundary.q)
        hit = in_box(el["select"]["box"], mid)
        if count(hit.size) == 0:
            raise CaseError(src, f"edge_load[{i}].select", f"no boundary edge has its midpoint in box "
                            f"{el['select']['box']}")
        L = np.hypot(*(boundary.q[hit] - boundary.p[hit]).T)
        blk = boundary.block[hit]
        lb.append(blk); lf.append(np.outer(L * t, el["traction"])); lm.append(np.zeros(hit.size))
        la.append(mid[hit] - centroid[blk]); lfn.append(np.full(hit.size, len(functions)))
        functions.append(TimeFunction(el["function"]))
    if lb:
        blk = np.concatenate([np.asarray(x, dtype=np.int64) for x in lb])
        order = np.argsort(blk, kind="stable")  # per block, loads in case-file order
        loads = Loads(blk[order], np.concatenate([np.asarray(x, float).reshape(-1, 2) for x in lf])[order],
                      np.concatenate([np.asarray(x, float).ravel() for x in lm])[order],
                      np.concatenate([np.asarray(x, float).reshape(-1, 2) for x in la])[order],
                      np.concatenate([np.asarray(x, np.int64).ravel() for x in lfn])[order])
    else:
        loads = Loads(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)),
                      np.zeros(0, np.int64))

    v0 = np.zeros((3, nb))
    for i, iv in enumerate(case["initial_velocity"]):
        ids = select(iv["select"], f"initial_velocity[{i}].select")
        w = iv["angular"]
        c = np.asarray(iv["center"]) if iv["center"] is not None else mean_of(centroid, ids)
        r = centroid[ids] - c
        v0[0, ids] = iv["velocity"][0] - w * r[:, 1]
        v0[1, ids] = iv["velocity"][1] + w * r[:, 0]
        v0[2, ids] = w
    v0[~free] = 0.0

    return free, support, pgroup, pvel, functions, loads, v0


def gravity_of(case, functions):
    """(g or None, the index of its time function in `functions` or -1); appends that function."""
    gravity = np.asarray(case["gravity"], dtype=float) if case["gravity"] is not None else None
    if gravity is not None and not gravity.any():
        gravity = None
    gravity_function = -1
    if gravity is not None and case["gravity_function"] is not None:
        gravity_function = len(functions)
        functions.append(TimeFunction(case["gravity_function"]))
    return gravity, gravity_function


def _first_block_at(polygons, point, source, key):
    inside = _point_in_block(*polygons, point)
    if inside.size == 0:
        raise CaseError(source, key, f"point {point} lies in no block")
    return int(inside[0])


def build_model(case):
    src = case["source"]
    vertices, offsets, groups, part, sites = block_geometry(case)
    check_blocks(vertices, offsets, src, "geometry" if not case["blocks"] else "geometry/block")
    area, centroid, polar = polygon_properties(vertices, offsets)
    nb = len(area)

    names = list(case["materials"])
    material = np.full(nb, names.index(case["geometry"]["material"]), dtype=np.int64)
    for k, blk in enumerate(case["blocks"]):  # an explicit [[block]] keeps its own material
        material[part == k + 1] = names.index(blk["material"])
    for i, reg in enumerate(case["material_regions"]):
        ids = select_blocks(reg["select"], centroid, groups, src, f"material_region[{i}].select", (vertices, offsets))
        material[ids] = names.index(reg["material"])
    E = np.array([case["materials"][m]["E"] for m in names])[material]
    nu = np.array([case["materials"][m]["nu"] for m in names])[material]
    rho = np.array([case["materials"][m]["rho"] for m in names])[material]
    t = case["model"]["thickness"]
    mass = np.stack([rho * t * area, rho * t * area, rho * t * polar])
    # products of two masses must stay representable (the stability bound divides by sqrt(m_i m_j))
    if not (np.isfinite(mass).all() and (mass > 1e-150).all() and (mass < 1e150).all()):
        raise CaseError(src, "materials.rho", f"with [model] thickness = {t:g} m the block masses and inertias "
                        f"rho t A, rho t J fall outside 1e-150 .. 1e150 (rho from {rho.min():g} to {rho.max():g} "
                        "kg/m^3): use physical values")

    a, b, p, q, boundary = find_shared_edges(vertices, offsets, src)
    # bonds join blocks of the generated part only, and not across joints
    keep = (part[a] == 0) & (part[b] == 0) & bool(case["geometry"]["bonded"])
    keep &= ~joint_cut(case, groups, a, b, p, q, np.sqrt(np.median(area)), centroid)
    a, b, p, q = a[keep], b[keep], p[keep], q[keep]
    linear = case["model"]["element"] == "linear"
    element = None
    if linear:
        element = linear_element(case, vertices, offsets, centroid, E, nu, rho, area, part, sites, (a, b, p, q))
        mass[2] = element.m4[:, 0, 0]
        bonds = build_linear_bonds(a, b, p, q, centroid, element.sites, element.kappa, t, src)
    else:
        bonds = build_bonds(a, b, p, q, centroid, E, nu, case["model"]["formulation"],
                            case["model"]["penalty"], t, src)
    springs = np.concatenate([bonds.kn, bonds.ks, bonds.weight * bonds.kn])
    if not np.isfinite(springs).all():
        raise CaseError(src, "model.penalty", f"the bond springs overflow (penalty = {case['model']['penalty']:g}, "
                        f"thickness = {t:g}, E up to {E.max() if len(E) else 0:g} Pa): use physical values")
    strength = bond_strength(case, names, material, bonds)
    loose = (len(part) > 0 and (part.max() > 0 or not case["geometry"]["bonded"])) or bool(case["joints"]) \
        or strength is not None

    vertices_ = (vertices, offsets)
    free, support, pgroup, pvel, functions, loads, v0 = supports_and_loads(
        case, centroid, boundary, lambda sel, key: select_blocks(sel, centroid, groups, src, key, vertices_),
        lambda point, key: _first_block_at(vertices_, point, src, key))

    gravity, gravity_function = gravity_of(case, functions)
    return Model(case=case, vertices=vertices, offsets=offsets, area=area, centroid=centroid, mass=mass,
                 material=material, material_names=names, E=E, nu=nu, groups=groups, bonds=bonds,
                 boundary=boundary, free=free, prescribed_group=pgroup, prescribed_velocity=pvel,
                 support=support, support_names=[e["name"] for e in case["fixed"] + case["prescribed_velocity"]],
                 gravity=gravity, gravity_function=gravity_function, loads=loads, functions=functions, velocity0=v0, part=part,
                 strength=strength, element=element, contacts=contact_table(names, case["contact"], case["contact_pairs"], case["contact"]["margin"]) if loose
                 else None)


def _on_polyline(pts, poly, tol):
    """True where points lie within tol of the polyline."""
    pts = np.asarray(pts)
    best = np.full(len(pts), np.inf)
    for s0, s1 in zip(poly[:-1], poly[1:]):
        d = s1 - s0
        L2 = max(d @ d, 1e-300)
        u = np.clip(((pts - s0) @ d) / L2, 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(pts - (s0 + u[:, None] * d)).T))
    return best <= tol


def _crosses_polyline(p0, p1, poly):
    """True where segment p0-p1 properly crosses the polyline (end points strictly on either side)."""
    def side(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    hit = np.zeros(len(p0), dtype=bool)
    for s0, s1 in zip(poly[:-1], poly[1:]):
        d1, d2 = side(s0, s1, p0), side(s0, s1, p1)
        d3, d4 = side(p0, p1, s0[None]), side(p0, p1, s1[None])
        hit |= (d1 * d2 < 0) & (d3 * d4 < 0)
    return hit


def joint_cut(case, groups, a, b, p, q, size, centroid=None, count=None):
    """Bonds across a joint: a line or polyline that separates the two blocks' centroids and runs
    through their shared edge, or that the shared edge lies on (within the joint's tolerance,
    default 1e-6 of the block size): on a Voronoi tessellation the joint follows the cells'
    edges nearest to it, as a rough joint would; or the boundary of a group of blocks. count
    (a region's, model/region.py): count(cut) the scene's count of the bonds `cut` selects
    (each counted once over the ranks), so every rank refuses a joint that cuts none."""
    if count is None:
        count = lambda sel: int(sel.sum())  # noqa: E731
    cut = np.zeros(len(a), dtype=bool)
    for i, j in enumerate(case["joints"]):
        before = cut.copy()
        if "group" in j:
            name = j["group"]
            if name not in groups:
                known = ", ".join(sorted(groups)) or "none (only mesh files define groups)"
                raise CaseError(case["source"], f"joint[{i}].group", f"unknown group {name!r}; groups: {known}")
            inside = np.zeros(int(max(a.max(initial=0), b.max(initial=0))) + 1, dtype=bool)
            g = np.asarray(groups[name])
            inside[g[g < len(inside)]] = True
            cut |= inside[a] != inside[b]
        else:
            poly = np.asarray(j["polyline"])
            tol = j["tolerance"] or 1e-6 * size
            cut |= _on_polyline(p, poly, tol) & _on_polyline(q, poly, tol)
            if centroid is not None:
                cut |= _crosses_polyline(centroid[a], centroid[b], poly)
        if count(np.ones(len(a), bool)) and not count(cut & ~before):
            # a joint that misses the blocks would still switch on the contact stage, silently
            raise CaseError(case["source"], f"joint[{i}]", "cuts no bond: it runs through no shared edge "
                            "of the geometry (check its coordinates, or its tolerance)")
    return cut


def has_strength(case):
    """Whether a material gives bonds a strength (they break)."""
    return any(m["tensile_strength"] is not None or m["cohesion"] is not None for m in case["materials"].values())


def bond_strength(case, names, material, bonds, ids=None, mine=None, reduce=None):
    """(tensile strength, cohesion, tan(friction), G_I, G_II) per bond, the weaker material of
    the two governing; the fracture energies are None where no material gives one (brittle
    bonds), 0 for a bond whose governing material gives none; None when no material has a
    strength (bonds never break). Softening needs delta_nc = 2 G_I / f_t above the opening at
    the strength f_t / k_n (and the same in shear): the interface is refused otherwise. A
    region's (model/region.py): ids, the global ids of the bonds' block rows; mine, the bonds it
    checks (those of its own blocks a); reduce(worst), the worst of every rank's (None where a
    rank has none), so that every rank refuses the bond the whole build refuses."""
    mats = [case["materials"][m] for m in names]
    if not has_strength(case):
        return None
    name = (lambda r: int(r)) if ids is None else (lambda r: int(ids[r]))  # a block's id in messages
    ft = np.array([m["tensile_strength"] if m["tensile_strength"] is not None else np.inf for m in mats])
    co = np.array([m["cohesion"] if m["cohesion"] is not None else np.inf for m in mats])
    tp = np.tan(np.radians([m["friction"] for m in mats]))
    ma, mb = material[bonds.a], material[bonds.b]
    ft_b, co_b = np.minimum(ft[ma], ft[mb]), np.minimum(co[ma], co[mb])
    if all(m["fracture_energy"] is None for m in mats):
        return (ft_b, co_b, np.minimum(tp[ma], tp[mb]), None, None)
    # the governing material's energies (the one whose strength is lower; brittle = 0)
    gI = np.array([m["fracture_energy"] or 0.0 for m in mats])
    gII = np.array([m["shear_fracture_energy"] or 0.0 for m in mats])
    # where both strengths are equal, the smaller energy (not the one of whichever block is a)
    a_weak = ft[ma] <= ft[mb]
    gI_b = np.where(ft[ma] < ft[mb], gI[ma], np.where(ft[ma] > ft[mb], gI[mb], np.minimum(gI[ma], gI[mb])))
    s_weak = co[ma] <= co[mb]
    gII_b = np.where(co[ma] < co[mb], gII[ma], np.where(co[ma] > co[mb], gII[mb], np.minimum(gII[ma], gII[mb])))
    for g, s, k, key, what in ((gI_b, ft_b, bonds.kn, "fracture_energy", "tensile_strength"),
                               (gII_b, co_b, bonds.ks, "shear_fracture_energy", "cohesion")):
        with np.errstate(invalid="ignore", divide="ignore"):
            need = np.where(np.isfinite(s) & (g > 0), s * s / (2.0 * k), 0.0)
        bad = np.flatnonzero(g < need * (1.0 + 1e-12))
        bad = bad[(g[bad] > 0) & (True if mine is None else mine[bad])]
        worst = None  # the bond that misses most (the lowest (a, b) of equals): (ratio, a, b, G, need, material)
        if bad.size:
            i = int(bad[np.argmax(need[bad] / g[bad])])
            mat = names[material[bonds.a[i]] if (a_weak if key == "fracture_energy" else s_weak)[i]
                        else material[bonds.b[i]]]
            worst = (float(need[i] / g[i]), name(bonds.a[i]), name(bonds.b[i]), float(g[i]), float(need[i]), mat)
        if reduce is not None:
            worst = reduce(worst)
        if worst is not None:
            _, ba, bb, gi, ni, mat = worst
            raise CaseError(case["source"], f"materials.{mat}.{key}",
                            f"{gi:g} J/m^2 is below what the bond of blocks {ba}-{bb} holds "
                            f"elastically at its {what} ({ni:g} J/m^2 = {what}^2 / (2 k)): its crack "
                            f"would snap back. Use smaller blocks (k grows as 1/h), a larger {key} or a "
                            f"lower {what}")
    return (ft_b, co_b, np.minimum(tp[ma], tp[mb]), gI_b, gII_b)
