"""MPFC controller: state machine, fallbacks and bad input never raise into the loop."""
import numpy as np
import pytest

from cfmpfc.control.mpfc import ControllerSettings, MpfcController, MpfcStatus
from cfmpfc.models.alip import Stance
from cfmpfc.terrain import ConvexFoothold, FootholdSet, flat
from cfmpfc.transcription.alip_mpfc import MpfcSettings

X = np.array([0.0, 0.05, -1.0, 5.0])


def _controller(footholds=None, **kw):
    c = MpfcController(footholds if footholds is not None else flat().footholds, ControllerSettings(**kw))
    c.reset(Stance.LEFT, [0.0, 0.075, 0.0])
    return c


def test_solves_and_plans_a_step_to_the_right_in_left_stance():
    c = _controller()
    out = c.step(0.15, X, [0.4, 0.0])
    assert out.status is MpfcStatus.SOLVED and not out.fallback
    assert out.next_footstep[1] < 0.075 - 0.04 + 1e-9  # right foot, no crossover
    assert 0.27 + 0.1 - 0.15 - 1e-6 <= out.t_remaining <= 0.33 + 0.1 - 0.15 + 1e-6
    c.touchdown(out.next_footstep)
    assert c.stance is Stance.RIGHT
    out2 = c.step(0.15, X * [1, -1, -1, 1], [0.4, 0.0])
    assert out2.next_footstep[1] > out.next_footstep[1] + 0.04 - 1e-9


def test_double_stance_keeps_the_plan():
    c = _controller()
    first = c.step(0.12, X, [0.4, 0.0])
    ds = c.step(0.05, X, [0.4, 0.0])  # before t_ds: solutions are ignored (fig. 5.2)
    assert ds.status is MpfcStatus.DOUBLE_STANCE
    np.testing.assert_array_equal(ds.next_footstep, first.next_footstep)


def test_nan_state_falls_back_to_last_plan():
    c = _controller()
    good = c.step(0.15, X, [0.4, 0.0])
    bad = c.step(0.16, np.array([np.nan, 0, 0, 0]), [0.4, 0.0])
    assert bad.status is MpfcStatus.INVALID_INPUT and bad.fallback
    np.testing.assert_array_equal(bad.next_footstep, good.next_footstep)
    assert bad.t_remaining == pytest.approx(good.t_remaining - 0.01)
    assert c.stats["fallbacks"] == 1


def test_empty_foothold_set_reports_and_returns_a_step():
    c = _controller(FootholdSet())
    out = c.step(0.15, X, [0.4, 0.0])
    assert out.status is MpfcStatus.NO_FOOTHOLDS and out.fallback
    assert np.all(np.isfinite(out.next_footstep))


def test_infeasible_problem_reports_solve_failed():
    # the only foothold is on the wrong side: stepping there would cross the legs
    only = FootholdSet([ConvexFoothold.rectangle([0.2, 0.6, 0.0], 0.3, 0.2)])
    c = _controller(only)
    out = c.step(0.15, X, [0.4, 0.0])
    assert out.status is MpfcStatus.SOLVE_FAILED and out.fallback


def test_a_foothold_too_narrow_for_the_margin_retries_with_the_least_one():
    """A strip 2 cm left of the crossover line at 7 cm (left stance at y = 7.5 cm): no
    right footstep keeps 7 cm, one keeps the 4 cm floor; without a floor it fails."""
    strip = FootholdSet([ConvexFoothold.rectangle([1.0, 0.11, 0.0], 4.0, 0.18)])  # y 2..20 cm
    c = _controller(strip, mpfc=MpfcSettings(crossover_margin=0.07, crossover_min=0.04))
    out = c.step(0.15, X, [0.4, 0.0])
    assert out.status is MpfcStatus.SOLVED and not out.fallback
    assert 0.02 - 1e-6 <= out.next_footstep[1] <= 0.075 - 0.04 + 1e-6
    assert c.stats["crossover_relaxed"] == 1
    strict = _controller(strip, mpfc=MpfcSettings(crossover_margin=0.07, crossover_min=0.07))
    assert strict.step(0.15, X, [0.4, 0.0]).status is MpfcStatus.SOLVE_FAILED
    assert strict.stats["crossover_relaxed"] == 0


def test_bad_settings():
    with pytest.raises(ValueError, match="solver"):
        ControllerSettings(solver="nope")
    with pytest.raises(ValueError, match="admm_weight"):
        ControllerSettings(admm_weight=(1, 0, 1))
    with pytest.raises(ValueError, match="crossover_min"):
        MpfcSettings(crossover_min=-0.01)


@pytest.mark.parametrize("rule, boxed", [("stance", (False, True, True)),
                                         ("thesis", (False, False, True))])
def test_trust_region_rule(rule, boxed):
    """Sec. 5.1.4: the box on p_1 about the previous solve's p_1, radius the nominal time
    left in metres. "stance": from a stance's second solve on; "thesis": only once t_ss_min
    (0.27 s) or less of the nominal single stance (0.3 s after 0.1 s of double stance) is
    left."""
    c = MpfcController(flat().footholds, ControllerSettings(mpfc=MpfcSettings(trust_region=rule)))
    c.reset(Stance.LEFT, [0.0, 0.075, 0.0])
    c.record_problems = True
    previous = None
    for t, box in zip((0.05, 0.12, 0.14), boxed):   # 0.35, 0.28 and 0.26 s left
        out = c.step(t, X, [0.4, 0.0])
        assert out.status is MpfcStatus.SOLVED
        tick = c.recorded[-1][1]
        assert (tick.trust_center is not None) == box, t
        if box:
            np.testing.assert_array_equal(tick.trust_center, previous)
            assert tick.trust_radius == pytest.approx(max(0.4 - t, 0.04))
        previous = out.next_footstep.copy()
    with pytest.raises(ValueError, match="trust_region"):
        MpfcSettings(trust_region="always")
