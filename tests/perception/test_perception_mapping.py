"""Elevation mapping (thesis 4.5, 7.1.2), grid helpers and inpainting."""
import numpy as np
import pytest

from cfmpfc.perception import grid
from cfmpfc.perception.inpaint import inpaint, least_neighbouring_value
from cfmpfc.perception.mapping import ElevationMap, MappingSettings, kalman_update, outside_boxes

I3 = np.eye(3)


def _cloud_at(xy, z, n=1):
    """World points given as a cloud in a sensor frame at the origin with identity pose."""
    pts = np.tile(np.array([xy[0], xy[1], z], float), (n, 1))
    return pts


def test_kalman_fusion_matches_eq_4_31_by_hand():
    # prior 1.0 m with variance 0.04; measurement 2.0 m with variance 0.01
    h, v = kalman_update(1.0, 0.04, 2.0, 0.01)
    assert h == pytest.approx((0.01 * 1.0 + 0.04 * 2.0) / 0.05)  # 1.8
    assert v == pytest.approx(0.04 * 0.01 / 0.05)                # 0.008
    # the map does the same: fix the noise model so that sigma_p^2 = 0.01 at 1 m range
    s = MappingSettings(noise_base=0.1, noise_quadratic=0.0, mahalanobis_threshold=100.0)
    m = ElevationMap(s)
    i, j = 50, 50
    xy = np.array([(m.origin[0] + i) * m.resolution, (m.origin[1] + j) * m.resolution])
    m.height[i, j], m.variance[i, j] = 1.0, 0.04
    sensor = np.array([xy[0], xy[1], 3.0])  # 1 m above the 2 m measurement
    m.integrate(np.array([[0.0, 0.0, -1.0]]), I3, sensor)
    assert m.height[i, j] == pytest.approx(1.8)
    assert m.variance[i, j] == pytest.approx(0.008)


def test_several_points_in_a_cell_equal_fusing_them_one_by_one():
    s = MappingSettings(noise_base=0.05, noise_quadratic=0.0, mahalanobis_threshold=100.0)
    m = ElevationMap(s)
    xy = np.array([(m.origin[0] + 10) * m.resolution, (m.origin[1] + 20) * m.resolution])
    zs = np.array([0.10, 0.12, 0.08, 0.11])
    pts = np.column_stack([np.zeros(4), np.zeros(4), zs - 1.0])
    m.integrate(pts, I3, np.array([xy[0], xy[1], 1.0]))
    # sequential: the first initialises the cell, the rest follow eq. 4.31
    var_p = np.array([(0.05) ** 2] * 4)
    h, v = zs[0], var_p[0]
    for z, vp in zip(zs[1:], var_p[1:]):
        h, v = kalman_update(h, v, z, vp)
    assert m.height[10, 20] == pytest.approx(h) and m.variance[10, 20] == pytest.approx(v)


def test_map_shifting_keeps_world_cells_and_forgets_the_rest():
    m = ElevationMap(MappingSettings(), (0.0, 0.0))
    m.height[:] = np.arange(m.height.size).reshape(m.shape)
    m.variance[:] = 1e-4
    before = m.height.copy()
    o0 = m.origin
    m.move_to((0.25, -0.1))  # 10 cells forward, 4 to the right
    di, dj = m.origin[0] - o0[0], m.origin[1] - o0[1]
    assert (di, dj) == (10, -4)
    np.testing.assert_array_equal(m.height[:-10, 4:], before[10:, :-4])
    assert np.isnan(m.height[-10:, :]).all() and np.isinf(m.variance[:, :4]).all()
    # grid helpers agree
    sa, sb = grid.overlap(o0, before.shape, m.origin, m.shape)
    np.testing.assert_array_equal(before[sa], m.height[sb])
    np.testing.assert_array_equal(grid.shift(before, o0, m.origin, np.nan), m.height)


def test_variance_grows_with_motion_and_time_and_cells_are_forgotten():
    s = MappingSettings(motion_variance=1e-3, time_variance=1e-4, max_variance=0.01)
    m = ElevationMap(s)
    m.height[:] = 0.0
    m.variance[:] = 1e-4
    m.predict(dt=1.0, distance=2.0)
    assert m.variance[0, 0] == pytest.approx(1e-4 + 1e-4 + 2e-3)
    m.predict(dt=0.0, distance=10.0)
    assert np.isnan(m.height).all()  # beyond max_variance: unknown again


def test_drift_correction_moves_the_map_to_the_stance_foot():
    m = ElevationMap(MappingSettings())
    m.height[:] = 0.30
    m.variance[:] = 1e-4
    m.height[49, 49] = 5.0  # an outlier inside the window: the median ignores it
    foot = np.array([(m.origin[0] + 50) * m.resolution, (m.origin[1] + 50) * m.resolution, 0.32])
    dz = m.correct_drift(foot)
    assert dz == pytest.approx(0.02)
    assert m.height[10, 10] == pytest.approx(0.32)
    # implausible corrections and contacts off the map are refused
    assert m.correct_drift(foot + np.array([0.0, 0.0, 1.0])) is None
    assert m.correct_drift(np.array([40.0, 0.0, 0.0])) is None
    assert m.correct_drift(np.array([np.nan, 0.0, 0.0])) is None


def test_points_on_the_robot_are_cropped():
    m = ElevationMap(MappingSettings())
    pts = np.array([[0.3, 0.0, 0.5], [0.6, 0.2, 0.0]])
    keep = outside_boxes(pts, [(np.array([0.3, 0.0, 0.4]), np.array([0.05, 0.05, 0.4]), I3)])
    assert keep.tolist() == [False, True]
    m.integrate(pts, I3, np.zeros(3), crop_boxes=[(np.array([0.3, 0.0, 0.4]), np.array([0.05, 0.05, 0.4]), I3)])
    assert np.count_nonzero(np.isfinite(m.height)) == 1


def test_new_obstacles_take_over_a_cell_only_after_a_few_frames():
    s = MappingSettings(noise_base=0.005, noise_quadratic=0.0)
    m = ElevationMap(s)
    xy = np.array([(m.origin[0] + 30) * m.resolution, (m.origin[1] + 30) * m.resolution])
    ground = np.column_stack([np.zeros(5), np.zeros(5), np.full(5, -1.0)])
    for _ in range(5):
        m.integrate(ground, I3, np.array([xy[0], xy[1], 1.0]))
    assert m.height[30, 30] == pytest.approx(0.0, abs=1e-9)
    box = ground + np.array([0.0, 0.0, 0.15])
    m.integrate(box, I3, np.array([xy[0], xy[1], 1.0]))
    assert m.height[30, 30] < 0.01  # one frame of a box in mid-air leaves no trace
    for _ in range(10):
        m.integrate(box, I3, np.array([xy[0], xy[1], 1.0]))
    assert m.height[30, 30] == pytest.approx(0.15, abs=0.01)


@pytest.mark.parametrize("cloud, status", [
    (np.zeros((0, 3)), "empty_cloud"), (np.full((10, 3), np.nan), "empty_cloud"),
    ([], "empty_cloud"), (np.array([[100.0, 0.0, 0.0]]), "empty_cloud"),
    (np.array([[5.0, 0.0, 0.0]]), "no_points_in_map")])
def test_bad_clouds_give_a_status(cloud, status):
    m = ElevationMap(MappingSettings())
    assert m.integrate(cloud, I3, np.zeros(3)) == status
    assert np.isnan(m.height).all()


def test_huge_clouds_are_subsampled():
    m = ElevationMap(MappingSettings(max_points=1000))
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-1, 1, 50_000), rng.uniform(-1, 1, 50_000), np.zeros(50_000)])
    assert m.integrate(pts, I3, np.zeros(3)) == "subsampled"
    assert 500 < np.count_nonzero(np.isfinite(m.height)) <= 1000


def test_settings_validate_and_presets():
    assert MappingSettings().shape == (100, 100)
    hw = MappingSettings.hardware()
    assert hw.shape == (100, 100) and hw.resolution == 0.03
    for kw, name in [({"resolution": 0.0}, "resolution"), ({"length": -1.0}, "length"),
                     ({"drift_window_px": 0}, "drift_window_px"), ({"max_points": 0}, "max_points")]:
        with pytest.raises(ValueError, match=name):
            MappingSettings(**kw)


def test_inpainting_fills_holes_and_refuses_empty_maps():
    h = np.zeros((30, 30))
    h[:, 15:] = 0.2
    h[10:20, 10:20] = np.nan
    for method in ("ns", "lnv"):
        out = inpaint(h, method)
        assert out.dtype == np.float32 and np.isfinite(out).all()
        assert np.all(out[~np.isnan(h)] == h[~np.isnan(h)].astype(np.float32))
        assert out[10:20, 10:20].min() >= -1e-6 and out[10:20, 10:20].max() <= 0.2 + 1e-6
    lnv = least_neighbouring_value(h.astype(np.float32))
    # grown inwards from the rim, each cell taking its lowest known neighbour
    assert set(np.unique(lnv[10:20, 10:20])) <= {0.0, np.float32(0.2)}
    assert np.all(lnv[10:20, 10:14] == 0.0) and np.all(lnv[10, 10:16] == 0.0)
    assert inpaint(np.full((5, 5), np.nan)) is None
    with pytest.raises(ValueError, match="method"):
        inpaint(h, "magic")


def test_bilinear_lookup():
    a = np.arange(16.0).reshape(4, 4)
    v = grid.bilinear(a, (0, 0), 1.0, np.array([[1.5, 2.0], [0.0, 0.0], [9.0, 0.0]]))
    assert v[0] == pytest.approx(0.5 * (6 + 10)) and v[1] == 0.0 and np.isnan(v[2])
