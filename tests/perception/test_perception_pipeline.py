"""The whole pipeline, bad input, baselines and metrics."""
import numpy as np
import pytest

from cfmpfc.perception.baseline import PlaneSegmentation, PlaneSegmentationSettings
from cfmpfc.perception.metrics import coverage_iou, iou_stats, mask_iou, runtime_stats, sequence_ious
from cfmpfc.perception.pipeline import Pipeline
from cfmpfc.perception.s3 import S3
from cfmpfc.terrain import FootholdSet

RES = 0.025


def _stairs(n=100):
    i = np.arange(n)
    h = np.repeat((np.clip(i - 40, 0, None) // 16 * 0.15)[:, None], n, axis=1)
    return h.astype(float)


def test_stairs_give_one_foothold_per_tread_at_the_right_height():
    p = Pipeline(S3())
    r = p.process(_stairs(), RES, (0, -50))
    assert r.ok and set(r.timings) >= {"inpaint", "segment", "decompose", "plane_fit", "total"}
    heights = sorted(round(float(f.centroid[2]), 3) for f in r.footholds)
    assert heights[0] == pytest.approx(0.0) and 0.15 in heights
    for f in r.footholds:
        assert f.normal[2] == pytest.approx(1.0, abs=1e-6)
        assert r.mask.shape == (100, 100)


@pytest.mark.parametrize("bad, status", [
    (np.full((100, 100), np.nan), "no_data"),
    (np.full((100, 100), np.inf), "no_data"),
    (np.zeros((4, 4)), "map_too_small"),
    (np.zeros((1, 100)), "map_too_small"),
    (np.zeros(100), "bad_input"),
    ("not a map", "bad_input"),
    (None, "bad_input")])
def test_bad_maps_give_a_status_and_the_previous_footholds(bad, status):
    p = Pipeline(S3())
    first = p.process(np.zeros((60, 60)), RES)
    assert first.ok and len(first.footholds) >= 1
    r = p.process(bad, RES)
    assert r.status == status and not r.ok
    assert r.footholds is first.footholds  # previous set, the controller keeps walking
    fresh = Pipeline(S3()).process(bad, RES)
    assert isinstance(fresh.footholds, FootholdSet) and len(fresh.footholds) == 0


def test_inf_cells_non_square_maps_and_bad_resolution():
    p = Pipeline(S3())
    h = np.zeros((40, 90))
    h[5:10, 5:10] = np.inf
    h[20:25, 60:70] = -np.inf
    r = p.process(h, RES, (3, 7))
    assert r.ok and r.mask.shape == (40, 90) and len(r.footholds) >= 1
    assert p.process(np.zeros((40, 40)), 0.0).status == "bad_input"
    assert p.process(np.zeros((40, 40)), float("nan")).status == "bad_input"


def test_internal_failures_become_a_status():
    class Broken:
        settings = None

        def segment(self, *a):
            raise RuntimeError("boom")

    r = Pipeline(Broken(), inpainting="ns").process(np.zeros((30, 30)), RES)
    assert r.status.startswith("error: RuntimeError") and len(r.footholds) == 0


def test_plane_segmentation_baselines():
    h = _stairs()
    for refine in (True, False):
        seg = PlaneSegmentation(PlaneSegmentationSettings(refine=refine), rng=np.random.default_rng(0))
        r = Pipeline(seg).process(h, RES)
        assert r.ok and len(r.footholds) >= 3
    # a non-planar bump: the plain variant keeps the region, RANSAC splits it up
    x = (np.arange(100) - 50) * RES
    X, Y = np.meshgrid(x, x, indexing="ij")
    dome = 0.12 * np.exp(-(X ** 2 + Y ** 2) / 0.5)
    nr = PlaneSegmentation(PlaneSegmentationSettings(refine=False)).segment(dome, RES)
    em = PlaneSegmentation(PlaneSegmentationSettings(refine=True), rng=np.random.default_rng(1)).segment(dome, RES)
    assert nr.mask.sum() > em.mask.sum() > 0
    with pytest.raises(ValueError, match="max_inclination_deg"):
        PlaneSegmentationSettings(max_inclination_deg=95)


def test_iou_over_cells_present_in_both_frames():
    a = np.zeros((10, 10), np.uint8)
    a[:, 5:] = 1
    # the same world cells, seen from a map moved by 3 cells along i
    b = np.zeros((10, 10), np.uint8)
    b[:, 5:] = 1
    assert mask_iou(a, (0, 0), b, (3, 0)) == 1.0
    b2 = b.copy()
    b2[:, 5] = 0
    assert mask_iou(a, (0, 0), b2, (0, 0)) == pytest.approx(40 / 50)
    assert mask_iou(np.zeros((5, 5)), (0, 0), np.zeros((5, 5)), (0, 0)) == 1.0
    assert np.isnan(mask_iou(a, (0, 0), b, (50, 0)))
    assert sequence_ious([a, b, b2], [(0, 0), (3, 0), (3, 0)]).tolist() == [1.0, 0.8]
    valid = np.zeros((10, 10), bool)
    valid[:, 6:] = True
    assert mask_iou(a, (0, 0), b2, (0, 0), valid, valid) == 1.0


def test_coverage_iou_and_statistics():
    r = Pipeline(S3()).process(np.zeros((60, 60)), RES)
    assert coverage_iou(r.footholds, (0, 0), r.footholds, (0, 0), (60, 60), RES) == 1.0
    st = runtime_stats([0.001, 0.002, 0.003])
    assert st["median"] == pytest.approx(2.0) and st["max"] == pytest.approx(3.0)
    assert np.isnan(runtime_stats([])["median"])
    s = iou_stats([1.0, 0.5, np.nan])
    assert s["min"] == 0.5 and s["median"] == 0.75


def test_perception_from_clouds_never_raises():
    from cfmpfc.perception.pipeline import Perception
    from cfmpfc.perception.mapping import MappingSettings
    p = Perception(MappingSettings(max_points=2000))
    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(-1, 1, 8000), rng.uniform(-1, 1, 8000), np.full(8000, -1.0)])
    first = p.update(ground, np.eye(3), [0.0, 0.0, 1.0], stance=[0.0, 0.0, 0.0])
    assert first.status == "ok_subsampled" and len(first.footholds) >= 1  # huge: subsampled
    for bad, status in [(np.zeros((0, 3)), "empty_cloud"), (None, "empty_cloud"),
                        (np.full((5, 3), np.inf), "empty_cloud"), ("junk", "bad_cloud"),
                        (np.zeros((4, 2)), "bad_cloud")]:
        r = p.update(bad, np.eye(3), [0.0, 0.0, 1.0])
        assert r.status == status and r.footholds is first.footholds
    assert p.update(ground, np.eye(3), [np.nan, 0.0, 1.0]).status == "bad_pose"
    assert p.update(ground, "x", [0.0, 0.0, 1.0]).status == "bad_pose"
