"""Convex decomposition (thesis 6.2): ACD, whittling, cut solver, inner approximation."""
import cv2
import numpy as np
import pytest

from cfmpfc.perception import polygons as pg
from cfmpfc.perception.decomposition import (DecompositionSettings, convex_pieces, coverage,
                                             covered_cells, fit_footholds, open_holes, outlines)
from cfmpfc.perception.polygons import _inside

RES = 0.025


def _star(rng, n=24, depth=0.3):
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = 1.0 - depth * rng.uniform(0, 1, n)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def _convex(poly):
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return np.all(cross >= -1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_whittling_output_is_convex_and_inside_its_input(seed):
    rng = np.random.default_rng(seed)
    poly = pg.ccw(_star(rng))
    out = pg.whittle(poly)
    assert len(out) >= 3 and _convex(out)
    assert pg.signed_area(out) > 0.2 * pg.signed_area(poly)
    # no vertex of the input lies strictly inside the output (algorithm 1's stop rule)
    N, c = pg.edge_normals(out)
    assert np.all(np.min(c[None, :] - poly @ N.T, axis=1) <= 1e-7)
    # sampled points of the output are inside the input
    lo, hi = out.min(axis=0), out.max(axis=0)
    pts = rng.uniform(lo, hi, (4000, 2))
    pts = pts[np.all(pts @ N.T <= c - 1e-9, axis=1)]
    assert len(pts) > 100 and _inside(pts, poly).all()


def test_whittling_an_l_shape_and_a_convex_polygon():
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    out = pg.whittle(L)
    assert _convex(out) and pg.signed_area(out) == pytest.approx(2.0, abs=1e-6)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    np.testing.assert_allclose(pg.signed_area(pg.whittle(square)), 1.0)


def test_cut_solver_reaches_the_optimum_on_the_circle():
    rng = np.random.default_rng(3)
    for _ in range(20):
        V = rng.normal(size=(12, 2))
        a0 = rng.normal(size=2)
        a = pg.make_cut(V, 0, a0, tol=1e-6)
        assert np.linalg.norm(a) == pytest.approx(1.0)
        d = V[1:] - V[0]
        f = lambda u: float(np.sum(np.maximum(d @ u, 0.0) ** 2))  # noqa: E731
        # a local minimum: no small rotation does better
        for da in (-1e-3, 1e-3):
            c, s = np.cos(da), np.sin(da)
            assert f(a) <= f(np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])) + 1e-9


def test_acd_splits_deep_pockets_only():
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    parts = pg.acd(L, 0.25)
    assert len(parts) == 2
    assert sum(pg.signed_area(p) for p in parts) == pytest.approx(3.0)
    assert len(pg.acd(L, 1.0)) == 1  # the pocket is 0.71 m deep
    for p in parts:
        assert pg.pocket_concavity(p, pg.convex_hull_indices(p)).max() <= 0.25


def _random_mask(seed, n=100):
    rng = np.random.default_rng(seed)
    m = np.zeros((n, n), np.uint8)
    for _ in range(6):  # safe blobs
        c = rng.integers(10, n - 10, 2)
        cv2.ellipse(m, (int(c[1]), int(c[0])), tuple(int(v) for v in rng.integers(8, 30, 2)),
                    float(rng.uniform(0, 180)), 0, 360, 1, -1)
    for _ in range(4):  # obstacles: holes
        c = rng.integers(10, n - 10, 2)
        cv2.circle(m, (int(c[1]), int(c[0])), int(rng.integers(2, 6)), 0, -1)
    return m


@pytest.mark.parametrize("seed", range(6))
def test_inner_approximation_invariant_by_sampling(seed):
    m = _random_mask(seed)
    origin = (-50, -50)
    pieces = convex_pieces(m, origin, RES)
    assert pieces, "expected some footholds"
    covered = coverage(pieces, origin, m.shape, RES)
    assert np.count_nonzero(covered & m) >= 0.99 * np.count_nonzero(covered)
    # and the same by random points (not only cell centres)
    rng = np.random.default_rng(seed)
    for P in pieces:
        N, c = pg.edge_normals(P)
        pts = rng.uniform(P.min(axis=0), P.max(axis=0), (500, 2))
        pts = pts[np.all(pts @ N.T <= c, axis=1)]
        ij = np.floor(pts / RES + 0.5).astype(int) - np.array(origin)
        assert np.mean(m[ij[:, 0], ij[:, 1]]) >= 0.97
    # the pieces cover a fair share of the safe area
    assert covered.sum() > 0.5 * m.sum()


def test_holes_are_opened_and_small_regions_dropped():
    m = np.zeros((60, 60), np.uint8)
    m[5:55, 5:55] = 1
    m[25:35, 25:35] = 0  # a hole
    m[0:3, 0:3] = 1      # too small
    opened = open_holes(m)
    contours, hier = cv2.findContours(opened, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    assert all(h[3] < 0 for h in hier[0])  # no holes left
    assert opened.sum() < m.sum() <= opened.sum() + 30  # the slit is thin
    polys = outlines(m, (0, 0), RES, 1.0, 0.05)
    assert len(polys) == 1
    pieces = convex_pieces(m, (0, 0), RES)
    cov = coverage(pieces, (0, 0), m.shape, RES)
    assert not cov[26:34, 26:34].any() and len(pieces) >= 2


def test_plane_fit_recovers_a_tilted_plane():
    n = 60
    I, J = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    height = 0.1 + 0.2 * I * RES - 0.1 * J * RES
    m = np.ones((n, n), np.uint8)
    pieces = convex_pieces(m, (0, 0), RES)
    fs = fit_footholds(pieces, height, (0, 0), RES)
    assert len(fs) == 1
    f = fs[0]
    assert f.height_at([0.5, 0.5]) == pytest.approx(0.1 + 0.1 - 0.05, abs=1e-6)
    assert f.A[:, 2] == pytest.approx(0.0)  # vertical-prism halfspaces
    I2, J2 = covered_cells(pieces[0], (0, 0), m.shape, RES)
    assert len(I2) > 0.9 * n * n


def test_settings_validate():
    with pytest.raises(ValueError, match="concavity"):
        DecompositionSettings(concavity=0.0)
    with pytest.raises(ValueError, match="max_vertices"):
        DecompositionSettings(max_vertices=2)
    assert convex_pieces(np.zeros((20, 20), np.uint8), (0, 0), RES) == []
