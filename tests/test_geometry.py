"""Block geometry: exact polygon properties, generators, mesh files and their groups."""

import meshio
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from parrbsm.model.case import parse_case
from parrbsm.errors import CaseError
from parrbsm.geometry.generators import brick_blocks, disc_polygon, grid_blocks, voronoi_blocks
from parrbsm.geometry.edges import find_shared_edges
from parrbsm.geometry.polygons import polygon_defects, polygon_properties
from parrbsm.model.build import build_model
from conftest import BASE, DATA


def _props(poly):
    v = np.asarray(poly, float)
    return polygon_properties(v, np.array([0, len(v)], dtype=np.int64))


def test_rectangle_is_exact():
    a, b = 3.0, 0.7
    area, cen, J = _props([[1, 2], [1 + a, 2], [1 + a, 2 + b], [1, 2 + b]])
    assert area[0] == pytest.approx(a * b, rel=1e-14)
    assert cen[0] == pytest.approx([1 + a / 2, 2 + b / 2], rel=1e-14)
    assert J[0] == pytest.approx(a * b * (a * a + b * b) / 12, rel=1e-13)


def test_triangle_is_exact():
    # right triangle legs a, b: J_c = a b (a^2 + b^2) / 36
    a, b = 2.0, 1.0
    area, cen, J = _props([[0, 0], [a, 0], [0, b]])
    assert area[0] == pytest.approx(a * b / 2)
    assert cen[0] == pytest.approx([a / 3, b / 3])
    assert J[0] == pytest.approx(a * b * (a * a + b * b) / 36, rel=1e-13)


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 12), st.integers(0, 10 ** 6), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_random_convex_polygon_against_triangle_fan(n, seed, ox, oy):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    if np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]])).max() > np.pi - 1e-3 or np.diff(ang).min() < 1e-3:
        return
    r = rng.uniform(0.5, 2.0)
    pts = np.stack([ox + r * np.cos(ang), oy + r * np.sin(ang)], axis=1)
    area, cen, J = _props(pts)
    # independent: triangle fan from the first vertex, each triangle with its own formulas
    A = C = 0.0
    Cx = np.zeros(2)
    parts = []
    for k in range(1, n - 1):
        p0, p1, p2 = pts[0], pts[k], pts[k + 1]
        d1, d2 = p1 - p0, p2 - p0
        a = 0.5 * (d1[0] * d2[1] - d1[1] * d2[0])
        c = (p0 + p1 + p2) / 3
        # polar moment of a triangle about its centroid: A/18 (|e1|^2 + |e2|^2 + |e3|^2) / 2
        e = [p1 - p0, p2 - p1, p0 - p2]
        jc = a * sum(x @ x for x in e) / 36
        parts.append((a, c, jc))
        A += a
        Cx += a * c
    Cx /= A
    Jc = sum(jc + a * np.sum((c - Cx) ** 2) for a, c, jc in parts)
    assert area[0] == pytest.approx(A, rel=1e-10)
    assert cen[0] == pytest.approx(Cx, rel=1e-9, abs=1e-9 * r)
    assert J[0] == pytest.approx(Jc, rel=1e-8)
    assert polygon_defects(pts, np.array([0, n], dtype=np.int64), 1e-9)[0] == 0


def test_voronoi_is_reproducible_and_tiles_the_rectangle():
    v1, o1 = voronoi_blocks([0, 0], [2.0, 1.0], 500, seed=11)
    v2, o2 = voronoi_blocks([0, 0], [2.0, 1.0], 500, seed=11)
    v3, _ = voronoi_blocks([0, 0], [2.0, 1.0], 500, seed=12)
    assert np.array_equal(v1, v2) and np.array_equal(o1, o2)
    assert not (v1.shape == v3.shape and np.array_equal(v1, v3))
    area, _, _ = polygon_properties(v1, o1)
    assert area.sum() == pytest.approx(2.0, rel=1e-12)
    assert (polygon_defects(v1, o1, 1e-9) == 0).all()
    assert v1[:, 0].min() == 0.0 and v1[:, 0].max() == 2.0 and v1[:, 1].max() == 1.0
    a, b, p, q, boundary = find_shared_edges(v1, o1)
    # every block's perimeter is shared or on the rectangle's boundary, which is 6 m long
    bl = np.hypot(*(boundary.q - boundary.p).T).sum()
    assert bl == pytest.approx(6.0, rel=1e-12)


@pytest.mark.parametrize("sides", [8, 60, 212])
def test_voronoi_of_a_disc_tiles_its_polygon(sides):
    """The cells of a disc (a regular polygon of `sides` sides, radius 0.05) cover it exactly:
    their areas sum to the polygon's (R^2 sides sin(2 pi / sides) / 2), their free edges to its
    perimeter, every cell is convex and lies inside."""
    R = 0.05
    v, o = voronoi_blocks(None, None, 400, seed=3, relax=1, domain=disc_polygon([0.2, -0.1], R, sides))
    area, _, _ = polygon_properties(v, o)
    assert len(o) - 1 == 400 and (polygon_defects(v, o, 1e-9) == 0).all()
    assert area.sum() == pytest.approx(0.5 * R * R * sides * np.sin(2 * np.pi / sides), rel=1e-12)
    assert np.hypot(v[:, 0] - 0.2, v[:, 1] + 0.1).max() <= R * (1 + 1e-12)
    _, _, _, _, boundary = find_shared_edges(v, o)
    perimeter = 2 * R * sides * np.sin(np.pi / sides)
    assert np.hypot(*(boundary.q - boundary.p).T).sum() == pytest.approx(perimeter, rel=1e-12)


def test_deleted_blocks_leave_a_gap_with_no_bond_across_it():
    """[[delete]] removes the generated blocks whose centroids it selects: a row of a grid
    leaves two parts, with no bond between them and their groups renumbered."""
    text = BASE.replace("cells = [4, 2]", "cells = [4, 3]").replace("size = [1.0, 0.5]", "size = [1.0, 0.75]")
    m = build_model(parse_case(text + "\n[[delete]]\nselect = { box = [0.0, 0.3, 1.0, 0.45] }\n"))
    assert m.nblocks == 8
    assert not (np.abs(m.centroid[:, 1] - 0.375) < 0.01).any()
    above = m.centroid[:, 1] > 0.375
    assert not (above[m.bonds.a] != above[m.bonds.b]).any() and m.bonds.count == 6  # 3 per row
    with pytest.raises(CaseError, match="removes every block"):
        build_model(parse_case(BASE + "\n[[delete]]\nselect = { all = true }\n"))


def test_grid_and_brick_interfaces():
    v, o = grid_blocks([0, 0], [4, 2], [4, 2])
    a, b, *_ = find_shared_edges(v, o)
    assert len(a) == 3 * 2 + 4 * 1
    v, o = brick_blocks([0, 0], [0.4, 0.2], 3, 5)
    a, b, p, q, _ = find_shared_edges(v, o)
    L = np.hypot(*(q - p).T)
    # head joints: 4 per even course, 5 per odd course; bed joints: 2 x full wall width
    head = L[np.isclose(p[:, 0], q[:, 0])].sum()
    bed = L[np.isclose(p[:, 1], q[:, 1])].sum()
    assert head == pytest.approx((4 + 5 + 4) * 0.2)
    assert bed == pytest.approx(2 * 2.0)
    assert (polygon_defects(v, o, 1e-9) == 0).all()


def _mesh_text(name):
    return BASE.replace('kind = "grid"\nsize = [1.0, 0.5]\ncells = [4, 2]', f'kind = "mesh"\nfile = "{name}"')


@pytest.mark.parametrize("fmt,name", [("gmsh22", "plate.msh"), ("vtk", "plate.vtk"), ("vtu", "plate.vtu")])
def test_mesh_blocks_and_physical_groups(tmp_path, fmt, name):
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0], [1.5, 1.5, 0]], float)
    cells = [("quad", np.array([[0, 1, 4, 3]])), ("triangle", np.array([[1, 2, 5], [1, 5, 4], [4, 5, 6]]))]
    tags = [np.array([1]), np.array([2, 2, 2])]
    mesh = meshio.Mesh(pts, cells, cell_data={"gmsh:physical": tags, "gmsh:geometrical": tags},
                       field_data={"base": np.array([1, 2]), "top": np.array([2, 2])})
    meshio.write(tmp_path / name, mesh, file_format=fmt)
    text = _mesh_text(name) + '\n[[fixed]]\nselect = { group = "%s" }\n' % ("base" if fmt == "gmsh22" else "gmsh:physical=1")
    case = parse_case(text, str(tmp_path / "m.toml"))
    model = build_model(case)
    assert model.nblocks == 4
    assert model.area.sum() == pytest.approx(2.0 + 0.25)
    assert model.bonds.count == 3
    assert (~model.free[:, 0]).all() and model.free[:, 1:].all()


def test_vtk_polygons(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [1.5, 0.5, 0], [1, 1, 0], [0, 1, 0], [2, 1, 0]], float)
    meshio.write(tmp_path / "poly.vtk", meshio.Mesh(pts, [("polygon", np.array([[0, 1, 2, 3, 4]])),
                                                        ("triangle", np.array([[2, 5, 3]]))]))
    model = build_model(parse_case(_mesh_text("poly.vtk"), str(tmp_path / "m.toml")))
    assert model.nblocks == 2 and model.bonds.count == 1
    assert model.area[0] == pytest.approx(1.25)


def test_an_explicit_block_keeps_its_own_material():
    from parrbsm.model.case import load_case
    from parrbsm.model.build import build_model
    m = build_model(load_case(DATA / "beam_impact.toml"))
    # the striker: 0.4 x 0.4 m of steel (7850 kg/m^3), not the beam's concrete
    assert m.mass[0, -1] == pytest.approx(7850.0 * 0.16)
    assert m.E[-1] == 200.0e9


def test_mesh_nodes_that_differ_by_round_off_are_welded(tmp_path):
    """A mesh written cell by cell (each cell its own nodes) with coordinates rounded
    differently: 1e-13 m apart on 0.25 m cells, far below the weld tolerance (1e-6 of the
    shortest edge), so the 4 x 2 grid still has its 10 bonds; cells 1e-6 m apart have none."""
    def cellwise(jitter, gap=0.0):
        rng = np.random.default_rng(3)
        pts, quads = [], []
        for j in range(2):
            for i in range(4):
                corners = np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float) * 0.25
                corners += gap * np.sign(corners.mean(axis=0) - corners)  # each cell shrunk by gap
                pts.extend(corners + jitter * rng.uniform(-1, 1, (4, 2)))
                quads.append(np.arange(4) + 4 * (4 * j + i))
        pts = np.column_stack([pts, np.zeros(len(pts))])
        meshio.write(tmp_path / "cells.vtu", meshio.Mesh(pts, [("quad", np.array(quads))]))
        return build_model(parse_case(_mesh_text("cells.vtu"), str(tmp_path / "m.toml")))
    model = cellwise(1e-13)
    assert model.nblocks == 8 and model.bonds.count == 10
    assert len(model.vertices) - 2 * model.bonds.count == 12  # the free edges: the plate's outline
    assert cellwise(0.0, gap=5e-7).bonds.count == 0


def test_the_summary_line_counts_bonds_and_free_edges(tmp_path):
    from conftest import run_cli
    (tmp_path / "g.toml").write_text(BASE)
    r = run_cli(tmp_path / "g.toml", "--no-output", cwd=tmp_path)
    assert r.returncode == 0 and "8 blocks, 10 bonds, 12 free edges" in r.stdout, r.stdout + r.stderr


def _wall_by_definition(origin, brick, courses, per_course):
    """A running-bond wall brick by brick: each polygon CCW from its lower left corner, with the
    joints of the courses below and above strictly inside it as extra vertices."""
    L, H = brick
    W = L * per_course
    joints = [np.arange(per_course + 1) * L if j % 2 == 0 else
              np.concatenate([[0.0], L / 2 + np.arange(per_course) * L, [W]]) for j in range(courses)]
    polys = []
    for j in range(courses):
        below = joints[j - 1] if j > 0 else []
        above = joints[j + 1] if j + 1 < courses else []
        for a, b in zip(joints[j][:-1], joints[j][1:]):
            poly = [(a, j * H)] + [(x, j * H) for x in below if a < x < b] + [(b, j * H), (b, (j + 1) * H)]
            poly += [(x, (j + 1) * H) for x in reversed(above) if a < x < b] + [(a, (j + 1) * H)]
            polys.append(np.asarray(poly) + np.asarray(origin))
    return polys


@pytest.mark.parametrize("args", [((0.0, 0.0), (0.2, 0.1), 30, 20), ((1.5, -2.0), (0.37, 0.11), 7, 3),
                                  ((0.0, 0.0), (1.0, 0.5), 1, 1), ((0.0, 0.0), (0.3, 0.1), 2, 1)])
def test_a_brick_wall_is_its_definition_and_its_courses_are_the_walls(args):
    """brick_blocks (a course at a time) gives the definition's polygons bit for bit, and a range
    of courses alone (a region's, model/region.py) gives the whole wall's bricks of those courses."""
    from parrbsm.geometry.generators import first_brick
    v, o = brick_blocks(*args)
    polys = _wall_by_definition(*args)
    assert len(o) - 1 == len(polys) == first_brick(args[2], args[3])
    for k, p in enumerate(polys):
        assert np.array_equal(v[o[k]:o[k + 1]].view(np.uint8), p.view(np.uint8)), k
    courses = args[2]
    for rows in {(0, 1), (courses // 2, courses), (max(0, courses - 2), courses)}:
        vr, orr = brick_blocks(*args, rows=rows)
        a, b = first_brick(rows[0], args[3]), first_brick(rows[1], args[3])
        assert np.array_equal(vr.view(np.uint8), v[o[a]:o[b]].view(np.uint8)) and np.array_equal(orr, o[a:b + 1] - o[a])
