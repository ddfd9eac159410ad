"""ALIP closed forms against independent references (expm, ODE integration, FD)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from cfmpfc.models.alip import (AlipModel, ResetDiscretisation, Stance, VelocitySubspace,
                                gait_reference, nominal_step, orbit_start, sway)

MODEL = AlipModel(mass=32.0, height=0.85)


@pytest.mark.parametrize("t", [0.0, 0.05, 0.3, 0.4, 1.0])
def test_Ad_Bd_match_expm(t):
    A = MODEL.A
    np.testing.assert_allclose(MODEL.Ad(t), expm(A * t), rtol=1e-12, atol=1e-9)
    # Bd = int_0^t expm(A s) ds B, via the augmented matrix exponential
    aug = np.zeros((5, 5))
    aug[:4, :4] = A
    aug[:4, 4] = MODEL.B
    np.testing.assert_allclose(MODEL.Bd(t), expm(aug * t)[:4, 4], rtol=1e-10, atol=1e-12)


def _integrate_double_stance(x_minus, p_minus, p_plus, t_ds, weight):
    """Integrate eq. 4.16 with the CoP moving as p- + f(t)(p+ - p-), CoM relative to p-."""
    m, g = MODEL.mass, MODEL.gravity
    H = MODEL.height

    def rhs(t, x):
        cop = weight(t) * (p_plus - p_minus)
        return [x[3] / (m * H), -x[2] / (m * H), -m * g * (x[1] - cop[1]), m * g * (x[0] - cop[0])]

    sol = solve_ivp(rhs, (0, t_ds), x_minus, rtol=1e-12, atol=1e-12)
    return sol.y[:, -1]


@pytest.mark.parametrize("kind,weight", [
    (ResetDiscretisation.FOH, lambda t: t / 0.1),
    (ResetDiscretisation.ZOH, lambda t: 1.0),
])
def test_reset_map_matches_integration(kind, weight):
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(size=4) * [0.1, 0.1, 5, 5]
        p_minus, p_plus = np.zeros(3), np.r_[rng.normal(size=2) * 0.2, 0.0]
        x_end = _integrate_double_stance(x, p_minus, p_plus, 0.1, weight)
        expected = x_end.copy()
        expected[:2] -= (p_plus - p_minus)[:2]
        Ar, Br = MODEL.reset_map(0.1, kind)
        np.testing.assert_allclose(Ar @ x + Br @ (p_plus - p_minus), expected, rtol=1e-7, atol=1e-8)


def test_split_reset_takes_sagittal_foh_and_coronal_zoh():
    foh, zoh = MODEL.B_ds(0.1, "foh"), MODEL.B_ds(0.1, "zoh")
    split = MODEL.B_ds(0.1, "split")
    np.testing.assert_array_equal(split[[0, 3]], foh[[0, 3]])
    np.testing.assert_array_equal(split[[1, 2]], zoh[[1, 2]])


def test_step_to_step_is_reset_then_single_stance():
    rng = np.random.default_rng(2)
    A, B = MODEL.step_to_step(0.3, 0.1)
    Ar, Br = MODEL.reset_map(0.1)
    x, dp = rng.normal(size=4), rng.normal(size=3)
    np.testing.assert_allclose(A @ x + B @ dp, expm(MODEL.A * 0.3) @ (Ar @ x + Br @ dp), rtol=1e-10)


def test_timing_linearisation_matches_finite_differences():
    x_c = np.array([0.05, -0.02, 1.0, 3.0])
    c, a_T, b_u = MODEL.timing_linearisation(x_c, 0.3)
    h = 1e-6
    fd_T = (MODEL.Ad(0.3 + h) @ x_c - MODEL.Ad(0.3 - h) @ x_c) / (2 * h)
    np.testing.assert_allclose(a_T, fd_T, rtol=1e-6)
    np.testing.assert_allclose(c, MODEL.Ad(0.3) @ x_c)
    np.testing.assert_allclose(b_u, MODEL.Bd(0.3))


def test_period_two_orbit_has_zero_subspace_cost():
    """Build an actual period-2 orbit with the desired velocity; its states are in the subspace."""
    t_ss, t_ds = 0.3, 0.1
    A, B = MODEL.step_to_step(t_ss, t_ds)
    sub = VelocitySubspace(A, B, t_ss + t_ds)
    v = np.array([0.4, 0.1])
    rng = np.random.default_rng(3)
    for _ in range(4):
        dp0 = np.r_[rng.normal(size=2) * 0.2, 0.0]
        dp1 = np.r_[2 * (t_ss + t_ds) * v - dp0[:2], 0.0]
        x0 = np.linalg.solve(np.eye(4) - A @ A, A @ B @ dp0 + B @ dp1)
        x1 = A @ x0 + B @ dp0
        np.testing.assert_allclose(A @ x1 + B @ dp1, x0, atol=1e-9)  # period 2
        for n, x in ((0, x0), (1, x1), (2, x0), (3, x1)):
            r = sub.projection(n) @ (x - sub.offset(n, v))
            assert np.linalg.norm(r) < 1e-9 * max(1.0, np.linalg.norm(x))
        # a state off the orbit has a nonzero residual
        r = sub.projection(0) @ (x0 + np.array([0, 0, 3.0, 0]) - sub.offset(0, v))
        assert np.linalg.norm(r) > 1e-3


def test_gait_reference_is_a_period_two_orbit_of_the_nominal_steps():
    A, B = MODEL.step_to_step(0.3, 0.1)
    v = [0.3, 0.0]
    s0 = nominal_step(v, 0.4, 0.15, Stance.LEFT)
    s1 = nominal_step(v, 0.4, 0.15, Stance.RIGHT)
    assert s0[1] == pytest.approx(-0.15) and s1[1] == pytest.approx(0.15)
    x0 = gait_reference(A, B, s0, s1)
    x1 = A @ x0 + B @ s0
    np.testing.assert_allclose(A @ x1 + B @ s1, x0, atol=1e-9)
    sub = VelocitySubspace(A, B, 0.4)
    assert np.linalg.norm(sub.projection(0) @ (x0 - sub.offset(0, v))) < 1e-9


@pytest.mark.parametrize("width", [0.15, 0.2])
def test_orbit_start_is_the_mirror_symmetric_stepping_in_place_state(width):
    """From the returned lift-off state, integrating left single stance (eq. 4.11) and the
    double stance onto the right foot (lateral CoP on it at once: the split reset's
    coronal ZOH) lands on the mirror image relative to the right foot."""
    y, vy = orbit_start(MODEL, 0.3, 0.1, width)
    assert -width / 2 < y < 0 < vy                 # between the feet, moving to the left foot
    m, g, H = MODEL.mass, MODEL.gravity, MODEL.height
    x0 = np.array([0.0, y, -vy * m * H, 0.0])
    ss = solve_ivp(lambda t, x: [x[3] / (m * H), -x[2] / (m * H), -m * g * x[1], m * g * x[0]],
                   (0, 0.3), x0, rtol=1e-12, atol=1e-12).y[:, -1]
    right = np.array([0.0, -width, 0.0])
    x1 = _integrate_double_stance(ss, np.zeros(3), right, 0.1, lambda t: 1.0)
    x1[:2] -= right[:2]
    np.testing.assert_allclose([x1[1], -x1[2] / (m * H)], [-y, -vy], atol=1e-9)


def test_sway_meets_its_ends_and_its_velocity_is_the_derivative():
    y0, y1, v1, T = -0.1, -0.064, 0.073, 0.4
    assert sway(0.0, T, y0, y1, v1) == pytest.approx((y0, 0.0), abs=1e-15)
    assert sway(T, T, y0, y1, v1) == pytest.approx((y1, v1), abs=1e-12)
    assert sway(T + 1.0, T, y0, y1, v1) == pytest.approx((y1, v1), abs=1e-12)   # held
    h = 1e-6
    for t in (0.05, 0.2, 0.37):
        fd = (sway(t + h, T, y0, y1, v1)[0] - sway(t - h, T, y0, y1, v1)[0]) / (2 * h)
        assert sway(t, T, y0, y1, v1)[1] == pytest.approx(fd, abs=1e-8)


def test_nominal_step_keeps_lateral_velocity_term():
    step = nominal_step([0.0, 0.2], 0.4, 0.15, Stance.RIGHT)
    assert step[1] == pytest.approx(0.2 * 0.4 + 0.15)


def test_invalid_model_parameters():
    with pytest.raises(ValueError, match="height"):
        AlipModel(height=-1.0)
    with pytest.raises(ValueError, match="t_ds"):
        MODEL.B_ds(0.0)
