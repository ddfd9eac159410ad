"""The elevation-map signed-distance field against the box terrain's exact one."""
import numpy as np
import pytest

from cfmpfc.control.cfmpfc_walker import grown_clearance_query
from cfmpfc.perception import grid
from cfmpfc.perception.sdf import ElevationMapDistance
from cfmpfc.terrain import blocks, stairs_up_down
from cfmpfc.terrain.distance import TerrainDistance, TerrainQuery

RES = 0.025


def rasterised(terrain, center=(1.0, 0.0), shape=(100, 100)):
    """The map a perfect sensor would give: box tops sampled at the cell centres."""
    td = TerrainDistance(terrain)
    origin = grid.origin_for(center, shape, RES)
    X, Y = grid.cell_centers(origin, shape, RES)
    H = td.height_under(np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]).reshape(shape)
    return td, ElevationMapDistance(H, origin, RES)


def samples(td, n=3000, seed=0):
    """Points over the map's interior, from 10 cm under the surface to 40 cm above."""
    rng = np.random.default_rng(seed)
    p = np.c_[rng.uniform(0.3, 1.7, n), rng.uniform(-0.5, 0.5, n), np.zeros(n)]
    p[:, 2] = td.height_under(p) + rng.uniform(-0.1, 0.4, n)
    return p


@pytest.mark.parametrize("terrain", [blocks(0.2), stairs_up_down(0.4, 0.15)],
                         ids=["block", "stairs"])
def test_map_and_box_distances_agree_within_the_resolution(terrain):
    td, md = rasterised(terrain)
    p = samples(td)
    phi_b, g_b = td.distance(p)
    phi_m, g_m = md.distance(p)
    free = phi_b >= 0                       # the clearance cost's side of the surface
    assert free.sum() > 1000
    # box edges fall on cell centres: the map puts them half a cell off at most
    assert np.max(np.abs(phi_m - phi_b)[free]) <= 0.5 * RES + 1e-6
    inside = ~free                           # under the surface: the sign agrees
    assert np.all(phi_m[inside] <= 0.5 * RES)
    far = phi_b > 3 * RES                    # away from edges the directions agree too
    cos = np.sum(g_m[far] * g_b[far], axis=1)
    assert np.percentile(cos, 5) > 0.95


def test_map_gradient_is_the_derivative_of_its_distance():
    td, md = rasterised(stairs_up_down(0.4, 0.15))
    p = samples(td, 400, seed=1)
    _, g = md.distance(p)
    h = 1e-5
    fd = np.stack([(md.distance(p + h * e)[0] - md.distance(p - h * e)[0]) / (2 * h)
                   for e in np.eye(3)], axis=1)
    err = np.abs(fd - g).max(axis=1)
    assert np.percentile(err, 95) < 1e-4       # kinks (nearest-slab switches) excepted


def test_grown_map_matches_the_grown_boxes():
    """The CF-MPFC walker's clearance margins: boxes grown in their arrays vs the map
    dilated by a max filter, two independent constructions."""
    terrain = blocks(0.2)
    td, md = rasterised(terrain)
    p = samples(td, seed=2)
    # growth past every far face, and only past one with a drop beyond it (the walker's)
    for margin, behind, behind_drop in ((0.03, 0.07, 0.0), (0.03, 0.0, 0.12)):
        boxes = grown_clearance_query(td, margin, behind, behind_drop)
        grown = md.grown(margin, behind, behind_drop)
        phi_b, _ = boxes.distance(p)
        phi_m, _ = grown.distance(p)
        free = phi_b >= 0
        # rasterised edges are half a cell off, and margins round up to whole cells
        assert np.max(np.abs(phi_m - phi_b)[free]) <= 1.5 * RES + 1e-6
        assert np.all(grown.height >= md.height)
    # the drop rule moved the block's far face out by 12 cm, and nothing else by more than
    # the margin: the first ground's far face abuts the (higher) block
    past = np.array([[1.7 + 0.03 + 0.10, 0.0, 0.1]])           # 10 cm past the grown margin
    assert boxes.distance(past)[0][0] < 0 and grown.distance(past)[0][0] < 0


def test_heights_and_footstep_lookup():
    td, md = rasterised(stairs_up_down(0.4, 0.15))
    p = samples(td, 500, seed=3)
    inner = np.abs(((p[:, 0] + 0.0125) % 0.4) - 0.2) < 0.15     # away from the risers
    assert np.allclose(md.height_under(p)[inner], td.height_under(p)[inner])
    assert md.footstep_height([0.2, 0.0]) == pytest.approx(0.15, abs=1e-6)
    assert np.isnan(md.footstep_height([10.0, 0.0]))             # off the map
    assert isinstance(md, TerrainQuery) and isinstance(td, TerrainQuery)


def test_bad_maps_raise_naming_the_field():
    with pytest.raises(ValueError, match="height"):
        ElevationMapDistance(np.full((10, 10), np.nan), (0, 0), RES)
    with pytest.raises(ValueError, match="resolution"):
        ElevationMapDistance(np.zeros((10, 10)), (0, 0), 0.0)
    with pytest.raises(ValueError, match="smoothed"):
        ElevationMapDistance(np.zeros((10, 10)), (0, 0), RES, smoothed=np.zeros((5, 5)))
