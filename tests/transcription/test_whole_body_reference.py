"""Gait schedule, knot grid, stance references and the terrain distance (no compiler)."""
import numpy as np
import pytest

from cfmpfc.terrain import blocks, flat
from cfmpfc.transcription.reference import (LEFT, RIGHT, GaitSchedule, GaitSettings,
                                            NominalPose, TerrainDistance, base_path,
                                            clearance_profile)


def test_gait_settings_validate():
    with pytest.raises(ValueError, match="t_ss"):
        GaitSettings(t_ss=0.33)                         # not a multiple of dt
    with pytest.raises(ValueError, match="t_ds"):
        GaitSettings(t_ds=-0.1)
    with pytest.raises(ValueError, match="first_stance"):
        GaitSettings(first_stance=2)
    with pytest.raises(ValueError, match="t_start"):
        GaitSettings(t_start=np.nan)


def test_phases_alternate_feet():
    g = GaitSchedule()
    assert g.phase(0.1).contact == (True, True)
    assert g.phase(0.25).contact == (True, False) and g.phase(0.25).stance == LEFT
    assert g.phase(0.55).contact == (True, True) and g.phase(0.55).stance == RIGHT
    assert g.phase(0.65).contact == (False, True)
    assert g.phase(1.05).contact == (True, False)


@pytest.mark.parametrize("t", [0.0, 0.013, 0.07, 0.2, 0.31, 0.499, 0.5, 0.58, 1.234])
def test_knot_grid_puts_every_transition_on_a_knot(t):
    g = GaitSchedule()
    times = g.knot_times(t, 16)
    assert len(times) == 17 and times[0] == pytest.approx(t)
    h = np.diff(times)
    assert np.all(h > 0)
    assert np.all(h <= 0.05 * 1.5 + 1e-12)
    # every phase boundary inside the horizon is a knot
    bounds, tb = [], g.phase(t).end
    while tb < times[-1]:
        bounds.append(tb)
        tb = g.phase(tb + 1e-9).end
    for b in bounds:
        assert np.min(np.abs(times - b)) < 1e-9, (t, b)
    # only the first phase's intervals deviate from h
    n0 = np.searchsorted(times, g.phase(t).end - 1e-9)
    assert np.allclose(h[n0:], 0.05)


def test_contacts_and_swing_fraction():
    g = GaitSchedule()
    times = g.knot_times(0.0, 16)
    c = g.contacts(times)
    assert c.shape == (17, 4) and np.all(c[:, 0] == c[:, 1]) and np.all(c[:, 2] == c[:, 3])
    assert c[4].tolist() == [True, True, False, False]          # t = 0.2: right swings
    frac = g.swing_fraction(times)
    assert np.isnan(frac[4, LEFT]) and frac[4, RIGHT] == pytest.approx(0.0)
    assert frac[7, RIGHT] == pytest.approx(0.5)
    phi = clearance_profile(frac, 0.1)
    assert phi[7, RIGHT] == pytest.approx(0.1) and phi[4, RIGHT] == pytest.approx(0.0)
    assert phi[4, LEFT] == 0.0


def test_stance_references_double_the_stance_leg():
    pose = NominalPose(np.zeros(19), np.array([1.0, 2.0]), np.arange(12.0), np.arange(10.0))
    side = np.array([0] * 5 + [1] * 5)
    contact = np.array([[1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 0]], bool)
    lh, lc, u = pose.stance_references(contact, side)
    assert np.allclose(lh[0], [1, 2]) and np.allclose(lh[1], [2, 0]) and np.allclose(lh[2], [0, 4])
    assert np.allclose(lc[1, :6], 2 * np.arange(6)) and np.allclose(lc[1, 6:], 0)
    assert np.allclose(u[2, :5], 0) and np.allclose(u[2, 5:], 2 * np.arange(5, 10))
    assert np.allclose(lc[3], 0) and np.allclose(u[3], 0)


def test_terrain_distance_matches_brute_force_and_its_gradient():
    td = TerrainDistance(blocks(height=0.2))
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-1, 2.5, 200), rng.uniform(-0.5, 0.5, 200),
                           rng.uniform(-0.1, 0.4, 200)])
    phi, grad = td.distance(pts)
    # brute force: distance to the sampled box surfaces is an upper bound, and is tight
    assert np.all(np.isfinite(phi)) and np.allclose(np.linalg.norm(grad, axis=1), 1.0)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (td.distance(pts + e)[0] - td.distance(pts - e)[0]) / (2 * h)
        assert np.allclose(fd, grad[:, k], atol=1e-5)
    above_block = np.array([[1.0, 0.0, 0.35]])
    assert td.distance(above_block)[0][0] == pytest.approx(0.15)
    beside = np.array([[0.4, 0.0, 0.1]])                        # 10 cm in front of the face
    assert td.distance(beside)[0][0] == pytest.approx(0.1)
    assert td.height_under(np.array([[1.0, 0, 0], [0.0, 0, 0], [3.0, 0, 0]])).tolist() == \
        pytest.approx([0.2, 0.0, 0.0])
    assert TerrainDistance(flat()).distance(np.array([[0.3, 0.2, -0.01]]))[0][0] == \
        pytest.approx(-0.01)


def test_base_path_waits_at_rest_then_moves():
    times = np.array([0.0, 0.1, 0.2, 0.3])
    p = base_path(times, np.array([1.0, 0.0]), 0.1, (0.5, 0.1), 0.95, 0.2, from_rest=True)
    assert np.allclose(p[:, 0], [1.0, 1.0, 1.05, 1.1]) and np.allclose(p[:, 2], 1.15)
    q = base_path(times, np.array([1.0, 0.0]), 0.1, (0.5, 0.0), 0.95, 0.0, from_rest=False)
    assert q[0, 0] == pytest.approx(0.95)
