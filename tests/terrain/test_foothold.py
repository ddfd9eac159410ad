"""Footholds and foothold sets: geometry against brute force and scipy."""
import numpy as np
import pytest
from scipy.optimize import minimize

from cfmpfc.terrain import ConvexFoothold, FootholdSet


def _random_foothold(rng, tilt=0.2):
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=7))
    radius = rng.uniform(0.1, 0.4)
    xy = np.column_stack([np.cos(angles), np.sin(angles)]) * radius + rng.normal(size=2)
    n = np.array([*rng.uniform(-tilt, tilt, size=2), 1.0])
    z = (0.3 - xy @ n[:2]) / n[2]
    return ConvexFoothold.from_vertices(np.column_stack([xy, z]))


def test_vertices_lie_on_plane_and_inside():
    rng = np.random.default_rng(0)
    for _ in range(20):
        f = _random_foothold(rng)
        for v in f.vertices:
            assert f.contains(v, tol=1e-9)
        assert f.contains(f.centroid)
        assert not f.contains(f.centroid + np.array([0, 0, 0.01]))
        assert f.violation(f.centroid + np.array([5.0, 0, 0])) > 1.0


def test_area_of_tilted_rectangle():
    f = ConvexFoothold.from_vertices([[0, 0, 0], [2, 0, 0], [2, 1, 1], [0, 1, 1]])
    assert f.area == pytest.approx(2 * np.sqrt(2))
    assert f.contains([1, 0.5, 0.5])


def test_weighted_projection_matches_scipy():
    rng = np.random.default_rng(1)
    for _ in range(30):
        f = _random_foothold(rng)
        q = f.centroid + rng.normal(size=3) * 0.5
        w = rng.uniform(0.3, 2.0, size=3)
        p = f.project(q, np.diag(w))
        assert f.contains(p, tol=1e-8)
        cons = [{"type": "ineq", "fun": lambda x: f.c - f.A @ x},
                {"type": "eq", "fun": lambda x: f.normal @ x - f.offset}]
        ref = minimize(lambda x: np.sum((w * (x - q)) ** 2), f.centroid, constraints=cons,
                       method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        val = np.sum((w * (p - q)) ** 2)
        assert val <= np.sum((w * (ref.x - q)) ** 2) + 1e-8


def test_projection_of_inside_point_moves_it_onto_the_plane_only():
    f = ConvexFoothold.rectangle([0, 0, 0.2], 1.0, 1.0)
    np.testing.assert_allclose(f.project([0.1, 0.2, 0.5]), [0.1, 0.2, 0.2])


def test_hform_and_serialisation_roundtrip():
    f = ConvexFoothold.rectangle([1, 2, 0.1], 0.4, 0.3, yaw=0.3)
    g = ConvexFoothold.from_dict(f.to_dict())
    np.testing.assert_allclose(g.vertices, f.vertices)
    h = ConvexFoothold.from_hform(f.normal, f.offset, f.A, f.c)
    assert h.area == pytest.approx(0.12)
    lo, hi = f.bounding_box()
    assert np.all(lo <= f.centroid) and np.all(f.centroid <= hi)


def test_shrunk_polygon_is_inside_by_margin():
    f = ConvexFoothold.rectangle([0, 0, 0], 1.0, 0.5)
    g = f.shrunk(0.1)
    assert g.area == pytest.approx(0.8 * 0.3)
    with pytest.raises(ValueError):
        f.shrunk(0.3)  # nothing left


@pytest.mark.parametrize("bad,match", [
    (dict(normal=[0, 0, 0], offset=0, A=np.eye(3), c=np.ones(3)), "normal"),
    (dict(normal=[0, 0, 1], offset=np.nan, A=np.eye(3), c=np.ones(3)), "offset"),
    (dict(normal=[1, 0, 0.01], offset=0, A=np.eye(3), c=np.ones(3)), "steep"),
    (dict(normal=[0, 0, 1], offset=0, A=np.eye(3)[:2], c=np.ones(2)), "A, c"),
])
def test_bad_foothold_data(bad, match):
    with pytest.raises(ValueError, match=match):
        ConvexFoothold(**bad)


def test_from_dict_names_missing_field():
    with pytest.raises(ValueError, match="missing field"):
        ConvexFoothold.from_dict({"normal": [0, 0, 1]})


def test_set_projection_pruning_and_height():
    rng = np.random.default_rng(4)
    fs = FootholdSet(_random_foothold(rng, tilt=0.0) for _ in range(8))
    W = np.diag([0.3, 1.0, 0.3]) ** 0.5
    for _ in range(10):
        q = rng.normal(size=3)
        p, i = fs.project(q, W)
        vals = [np.sum((W @ (f.project(q, W) - q)) ** 2) for f in fs]
        assert i == int(np.argmin(vals))
        assert fs[i].contains(p, 1e-8)
    near, idx = fs.near(fs[3].centroid, radius=0.0)
    assert 3 in idx and all(fs[j].distance_xy(fs[3].centroid) == 0 for j in idx)
    far, idx = fs.near([100, 100, 0], radius=1.0)
    assert len(far) == 0 and idx == []
    c = fs[2].centroid
    assert fs.height_at(c[:2]) >= c[2] - 1e-9
    assert np.isnan(fs.height_at([100, 100]))
    with pytest.raises(ValueError, match="empty"):
        FootholdSet().project([0, 0, 0])


def test_vectorised_queries_match_per_foothold_geometry():
    rng = np.random.default_rng(7)
    fs = FootholdSet([_random_foothold(rng, tilt=0.3) for _ in range(9)])
    W = np.diag(np.sqrt([0.3, 1.0, 0.3]))
    Q = rng.normal(size=(40, 3)) * [1.5, 1.5, 0.3]
    P, I = fs.project_many(Q, W)
    for q, p, i in zip(Q, P, I):
        vals = [np.sum((W @ (f.project(q, W) - q)) ** 2) for f in fs]
        assert vals[i] == pytest.approx(min(vals), abs=1e-12)
        np.testing.assert_allclose(p, fs[i].project(q, W), atol=1e-9)
        np.testing.assert_allclose(fs.distances_xy(q[:2]), [f.distance_xy(q[:2]) for f in fs], atol=1e-12)
    with pytest.raises(ValueError, match="points"):
        fs.project_many(np.full((1, 3), np.nan), W)
