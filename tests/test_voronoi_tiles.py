"""The tiled Voronoi tessellation (geometry/voronoi_tiles.py): any set of tiles is made alone bit
for bit as in the whole, its cells are the Voronoi cells of their generators, and the blocks are
numbered tile after tile. Small tiles (per_tile) give many tiles on a small scene."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from parrbsm.geometry.edges import find_shared_edges
from parrbsm.geometry.generators import _voronoi_cells, disc_polygon, morton_order, rectangle, voronoi_blocks
from parrbsm.geometry.polygons import polygon_defects, polygon_properties
from parrbsm.geometry.voronoi_tiles import PER_TILE, tile_layout, tiled_voronoi

SCENES = {
    "rectangle": (rectangle((0.5, -1.0), (3.0, 2.0)), True, 0),
    "rectangle relaxed twice": (rectangle((0.5, -1.0), (3.0, 2.0)), True, 2),
    "disc relaxed once": (disc_polygon((0.2, -0.1), 1.0, 64), False, 1),
}
N = 3000


def _cells_of(v, o, rows):
    take = np.concatenate([np.arange(o[i], o[i + 1]) for i in rows])
    return v[take], np.diff(o)[rows]


@pytest.mark.parametrize("scene", SCENES)
def test_any_set_of_tiles_is_made_alone_bit_for_bit_as_in_the_whole(scene):
    domain, rect, relax = SCENES[scene]
    layout = tile_layout(domain, N, per_tile=150)
    assert layout.count >= 12
    v, o, g, ids = tiled_voronoi(domain, N, seed=3, relax=relax, rectangle=rect, layout=layout)
    assert np.array_equal(ids, np.arange(N))
    for sub in ([0], [layout.count - 1], [3, 7], list(range(layout.count // 2))):
        v2, o2, g2, ids2 = tiled_voronoi(domain, N, seed=3, relax=relax, tiles=sub, rectangle=rect, layout=layout)
        assert np.array_equal(ids2, np.concatenate([np.arange(layout.offsets[t], layout.offsets[t + 1]) for t in sub]))
        verts, counts = _cells_of(v, o, ids2)
        assert np.array_equal(np.diff(o2), counts)
        assert np.array_equal(v2, verts)  # bits, not round-off
        assert np.array_equal(g2, g[ids2])


@pytest.mark.parametrize("scene", SCENES)
def test_tiled_cells_are_the_voronoi_cells_of_their_generators(scene):
    """Against Qhull's Voronoi of the same generators (generators._voronoi_cells) to round-off,
    each vertex is as far from its cell's generator as from the nearest of all, the cells cover
    the domain and every edge inside it is shared by exactly two cells."""
    domain, rect, relax = SCENES[scene]
    layout = tile_layout(domain, N, per_tile=150)
    v, o, g, _ = tiled_voronoi(domain, N, seed=5, relax=relax, rectangle=rect, layout=layout)
    vq, oq, _ = _voronoi_cells(g, domain)
    assert np.array_equal(np.diff(oq), np.diff(o))
    span = float(np.ptp(domain, axis=0).max())
    assert np.abs(vq - v).max() < 5e-15 * span  # measured up to 5.8e-16 of the span
    owner = np.repeat(np.arange(N), np.diff(o))
    nearest, _ = cKDTree(g).query(v)
    assert np.abs(np.hypot(*(v - g[owner]).T) - nearest).max() < 5e-15 * span  # measured up to 3.4e-16
    area, _, _ = polygon_properties(v, o)
    nxt = np.roll(domain, -1, axis=0)
    assert area.sum() == pytest.approx(0.5 * np.sum(domain[:, 0] * nxt[:, 1] - nxt[:, 0] * domain[:, 1]), rel=1e-12)
    assert (polygon_defects(v, o, 1e-9) == 0).all()
    a, _, _, _, boundary = find_shared_edges(v, o)
    perimeter = np.hypot(*(nxt - domain).T).sum()
    assert np.hypot(*(boundary.q - boundary.p).T).sum() == pytest.approx(perimeter, rel=1e-12)
    assert len(a) == len(find_shared_edges(vq, oq)[0])


def test_tiles_share_the_blocks_by_area_and_draw_their_own_generators():
    """N_t in proportion to the tile's share of the domain (to one block), a tile's generators
    from its own stream (the same seed gives the same, another seed others), ids tile by tile."""
    domain = disc_polygon((0.0, 0.0), 1.0, 64)
    layout = tile_layout(domain, N, per_tile=150)
    assert layout.counts.sum() == N and layout.offsets[-1] == N
    from parrbsm.geometry.voronoi_tiles import clipped_area
    share = np.array([clipped_area(domain, layout.box(t)) for t in range(layout.count)])
    assert np.abs(layout.counts - N * share / share.sum()).max() < 1.0
    _, _, g1, _ = tiled_voronoi(domain, N, seed=1, layout=layout)
    _, _, g2, _ = tiled_voronoi(domain, N, seed=1, layout=layout)
    _, _, g3, _ = tiled_voronoi(domain, N, seed=2, layout=layout)
    assert np.array_equal(g1, g2) and not np.array_equal(g1, g3)
    for t in range(layout.count):  # tile t's generators lie in its box
        x0, y0, x1, y1 = layout.box(t)
        gt = g1[layout.offsets[t]:layout.offsets[t + 1]]
        assert ((gt[:, 0] >= x0) & (gt[:, 0] <= x1) & (gt[:, 1] >= y0) & (gt[:, 1] <= y1)).all()


def test_a_large_tessellation_is_made_in_tiles_and_a_small_one_as_before():
    """voronoi_blocks tiles a scene of more than one tile of PER_TILE cells; below that it keeps
    the single stream of default_rng(seed) (the shipped cases' tessellations)."""
    n_small = PER_TILE // 2
    assert tile_layout(rectangle((0, 0), (1.0, 1.0)), n_small).count == 1
    v, o = voronoi_blocks([0, 0], [1.0, 1.0], n_small, seed=4)
    pts = np.random.default_rng(4).random((n_small, 2))
    vq, oq, _ = _voronoi_cells(pts[morton_order(pts)], rectangle((0, 0), (1.0, 1.0)))
    assert np.array_equal(v, vq) and np.array_equal(o, oq)
    n_large = 3 * PER_TILE
    layout = tile_layout(rectangle((0, 0), (3.0, 1.0)), n_large)
    assert layout.count == 3
    v, o = voronoi_blocks([0, 0], [3.0, 1.0], n_large, seed=4)
    vt, ot, _, _ = tiled_voronoi(rectangle((0, 0), (3.0, 1.0)), n_large, seed=4, rectangle=True, layout=layout)
    assert np.array_equal(v, vt) and np.array_equal(o, ot)


def test_a_disc_whose_box_corners_hold_no_tile():
    """Tiles of the bounding box outside the disc draw no generators and are no tiles: the rings
    around the others skip them (the whole and any region alike)."""
    domain = disc_polygon((0.0, 0.0), 1.0, 64)
    layout = tile_layout(domain, N, per_tile=30)
    assert layout.count < (len(layout.xs) - 1) * (len(layout.ys) - 1)  # measured 109 of 121
    v, o, _, ids = tiled_voronoi(domain, N, seed=1, relax=1, layout=layout)
    corner = [t for t in range(layout.count) if (layout.ij[t] == 0).any()][:2]
    v2, o2, _, ids2 = tiled_voronoi(domain, N, seed=1, relax=1, tiles=corner, layout=layout)
    verts, counts = _cells_of(v, o, ids2)
    assert np.array_equal(np.diff(o2), counts) and np.array_equal(v2, verts)
    from parrbsm.geometry.voronoi_tiles import voronoi_region
    v3, o3, _, ids3 = voronoi_region(domain, N, 0, N // 2, seed=1, relax=1, layout=layout)
    verts, counts = _cells_of(v, o, ids3)
    assert np.array_equal(np.diff(o3), counts) and np.array_equal(v3, verts)
