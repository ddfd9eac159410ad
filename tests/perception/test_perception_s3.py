"""S3 (thesis 6.1): safety criteria, hysteresis, cleaning, settings."""
import numpy as np
import pytest

from cfmpfc.perception.criteria import (CurvatureCriterion, InclinationCriterion, MaskCriterion,
                                        RoughnessCriterion, normal_z_and_roughness)
from cfmpfc.perception.s3 import S3, S3Settings

RES = 0.025
N = 80


def _xy():
    x = (np.arange(N) - N // 2) * RES
    return np.meshgrid(x, x, indexing="ij")


def test_flat_plane_is_safe_everywhere():
    r = S3().segment(np.full((N, N), 0.3), RES)
    assert r.mask.dtype == np.uint8 and r.mask.shape == (N, N)
    assert r.mask.all()
    np.testing.assert_allclose(r.height, 0.3, atol=1e-6)


def test_step_edge_is_unsafe_within_the_margin_and_more_so_below_it():
    X, _ = _xy()
    E = np.where(X > 0, 0.15, 0.0)
    s = S3Settings()
    m = S3(s).segment(E, RES).mask
    row = m[:, N // 2]
    edge = N // 2 + 1  # first cell of the top
    unsafe = np.nonzero(row == 0)[0]
    # the edge and the safety margin on both sides of it are unsafe
    assert unsafe.min() <= edge - 1 - s.margin_px and unsafe.max() >= edge + s.margin_px
    # far from the edge it is safe again
    assert row[: edge - 15].all() and row[edge + 15:].all()
    # no less is cut below the edge than above it, and the band is one strip
    assert (edge - unsafe.min()) >= (unsafe.max() - edge + 1)
    assert np.all(np.diff(unsafe) == 1)
    # the curvature score is what makes the difference: below < 1, above exactly 1
    c = CurvatureCriterion(s.log_sigma_px, s.curvature_scale)(E.astype(np.float32), RES)[:, N // 2]
    assert c[edge - 2] < 0.6 and np.all(c[edge:] == 1.0)


@pytest.mark.parametrize("deg, safe", [(15.0, True), (30.0, True), (55.0, False), (70.0, False)])
def test_slope_beyond_the_inclination_limit_is_unsafe(deg, safe):
    assert (deg < S3Settings().inclination_limit_deg) == safe  # about 45.6 deg
    X, Y = _xy()
    E = np.tan(np.radians(deg)) * (0.8 * X + 0.6 * Y)
    m = S3().segment(E, RES).mask
    inner = m[10:-10, 10:-10]  # away from the map border
    assert inner.all() if safe else not inner.any()


def test_inclination_criterion_is_cos_squared_of_the_slope():
    X, _ = _xy()
    for deg in (0.0, 20.0, 45.0):
        c = InclinationCriterion(5)(np.tan(np.radians(deg)) * X.astype(np.float32), RES)
        assert np.median(c) == pytest.approx(np.cos(np.radians(deg)) ** 2, abs=1e-3)
    nz, rough = normal_z_and_roughness(np.zeros((20, 20), np.float32), 5, RES)
    assert np.allclose(nz, 1.0) and np.allclose(rough, 0.0)


def test_curvature_penalises_only_positive_laplacian():
    X, Y = _xy()
    bowl = (X ** 2 + Y ** 2).astype(np.float32)  # lower than its surroundings
    dome = -bowl
    crit = CurvatureCriterion(2.0, 5.0)
    assert np.all(crit(dome, RES)[10:-10, 10:-10] == 1.0)  # no bonus, no penalty
    assert np.all(crit(bowl, RES)[10:-10, 10:-10] < 1.0)


def test_hysteresis_keeps_marginal_cells_safe_and_moves_with_the_map():
    # a constant score of 0.5: below k_safe = 0.7 alone, above it with 0.4 of hysteresis
    half = MaskCriterion(np.full((N, N), 0.5))
    s3 = S3(S3Settings(hysteresis=0.4, margin_px=0, clean_px=0), criteria=[half])
    first = s3.segment(np.zeros((N, N)), RES)
    assert not first.mask.any()  # no history yet: unsafe
    # seed a previous mask with a safe square, then segment again
    s3._prev = np.zeros((N, N), np.uint8)
    s3._prev[20:40, 20:40] = 1
    s3._prev_origin = (0, 0)
    again = s3.segment(np.zeros((N, N)), RES, origin=(0, 0))
    assert again.mask[20:40, 20:40].all() and again.mask.sum() == 400
    # the map moved by (5, -3) cells: the remembered square moves with it
    moved = s3.segment(np.zeros((N, N)), RES, origin=(5, -3))
    assert moved.mask[15:35, 23:43].all() and moved.mask.sum() == 400
    # without hysteresis the same scores are never safe
    s3_none = S3(S3Settings(hysteresis=0.0, margin_px=0, clean_px=0), criteria=[half])
    s3_none._prev, s3_none._prev_origin = moved.mask, (5, -3)
    assert not s3_none.segment(np.zeros((N, N)), RES, origin=(5, -3)).mask.any()


def test_hysteresis_only_saves_cells_scoring_above_k_safe_minus_k_hyst():
    scores = np.ones((N, N))
    scores[10:30, 10:30] = 0.05  # below 0.7 - 0.6: flips to unsafe despite the history
    scores[50:70, 50:70] = 0.15  # above it: the previous "safe" holds (table 6.2 at 0.6)
    s3 = S3(S3Settings(hysteresis=0.6, margin_px=0, clean_px=0))
    s3.segment(np.zeros((N, N)), RES)  # all safe
    s3.criteria = [MaskCriterion(scores)]
    m = s3.segment(np.zeros((N, N)), RES).mask
    assert not m[10:30, 10:30].any() and m[50:70, 50:70].all()


def test_more_criteria_plug_in_and_combine_by_geometric_mean():
    no_go = np.ones((N, N))
    no_go[30:50, 30:50] = 0.0  # a semantic "do not step here"
    crits = S3Settings().criteria() + [MaskCriterion(no_go), RoughnessCriterion()]
    r = S3(S3Settings(), criteria=crits).segment(np.zeros((N, N)), RES)
    assert not r.mask[30:50, 30:50].any() and r.mask[:20].all()
    assert np.allclose(r.score[:20], 1.0)


def test_height_lookup_on_the_smoothed_layer():
    r = S3().segment(np.full((N, N), 0.2), RES, origin=(-N // 2, -N // 2))
    assert r.height_at([0.1, -0.2]) == pytest.approx(0.2, abs=1e-6)
    assert np.isnan(r.height_at([5.0, 0.0]))


def test_settings_validate_and_name_the_field():
    assert S3Settings.hardware().hysteresis == 0.6 and S3Settings.hardware().inpainting == "ns"
    assert S3Settings.simulation().hysteresis == 0.4 and S3Settings().inpainting == "lnv"
    for kw, name in [({"threshold": 1.5}, "threshold"), ({"margin_px": -1}, "margin_px"),
                     ({"inclination_window_px": 4}, "inclination_window_px"),
                     ({"inpainting": "magic"}, "inpainting"), ({"hysteresis": -0.1}, "hysteresis")]:
        with pytest.raises(ValueError, match=name):
            S3Settings(**kw)
    with pytest.raises(ValueError, match="criteria"):
        S3(criteria=[])
