"""MPFC with a solve budget for its MIQP: a budget-limited incumbent is a plan (counted),
no incumbent falls back, and without a budget the controller behaves as before."""
import dataclasses

import numpy as np
import pytest

from cfmpfc.control.mpfc import ControllerSettings, MpfcController, MpfcStatus
from cfmpfc.models.alip import Stance
from cfmpfc.sqp import bnb
from cfmpfc.sqp.miqp import BnbSettings, MiqpStatus, solve_miqp
from cfmpfc.sqp.miqp_types import failed_result
from cfmpfc.terrain import stepping_stones
from cfmpfc.transcription.alip_mpfc import MpfcSettings

V = np.array([0.4, 0.0])


def ticks(count=30, seed=0):
    """(stance, stance foot, ALIP state) on the stones of seed 3, seeded."""
    terrain = stepping_stones(np.random.default_rng(3), d_min=0.35)
    rng = np.random.default_rng(seed)
    for k in range(count):
        p0 = terrain.footholds[int(rng.integers(1, 8))].centroid
        x_c = np.array([rng.normal(0, 0.02), rng.normal(0, 0.03), rng.normal(0, 2), 10 + rng.normal(0, 3)])
        yield terrain, Stance.LEFT if k % 2 else Stance.RIGHT, p0, x_c


def controller(terrain, stance, p0, **kw):
    c = MpfcController(terrain.footholds, ControllerSettings(mpfc=MpfcSettings(horizon=3), **kw))
    c.reset(stance, p0)
    c.record_problems = True
    return c


def test_controller_plans_with_the_budget_limited_incumbent():
    used = 0
    for terrain, stance, p0, x_c in ticks():
        c = controller(terrain, stance, p0, miqp_max_nodes=2)
        out = c.step(0.15, x_c, V)
        assert len(c.recorded) == 1  # one solve: no retry
        data, tick = c.recorded[0]
        exact = solve_miqp(data, "bnb")
        if exact.nodes <= 2:
            assert c.stats["budget_limited"] == 0 and out.detail == ""
            continue
        # the independent reference: the same budgeted search run here
        ref = solve_miqp(data, "bnb", BnbSettings(max_nodes=2))
        assert ref.status is MiqpStatus.NODE_LIMIT and ref.x is not None
        assert out.status is MpfcStatus.SOLVED and not out.fallback
        assert c.stats["budget_limited"] == 1 and c.stats["fallbacks"] == 0
        assert out.detail.startswith("node_limit")
        steps = c.problem.footsteps(c.problem.expand(ref.x))
        np.testing.assert_allclose(out.footsteps, steps, atol=1e-12)
        for step, i in zip(out.footsteps, ref.assignment):  # on the footholds it chose
            assert tick.footholds[int(i)].violation(step) <= 1e-6
        assert ref.objective >= exact.objective - 1e-6 * max(1.0, abs(exact.objective))
        used += 1
    assert used >= 10


def test_tiny_time_limit_plans_with_the_first_incumbent():
    """1e-9 s: spent at the first node off the heap; the plan is the first incumbent, the
    one a one-node budget gives."""
    used = 0
    for terrain, stance, p0, x_c in ticks(12):
        timed = controller(terrain, stance, p0, miqp_time_limit=1e-9)
        noded = controller(terrain, stance, p0, miqp_max_nodes=1)
        a, b = timed.step(0.15, x_c, V), noded.step(0.15, x_c, V)
        assert a.status is b.status is MpfcStatus.SOLVED
        np.testing.assert_array_equal(a.footsteps, b.footsteps)
        if timed.stats["budget_limited"]:
            assert a.detail.startswith("time_limit") and b.detail.startswith("node_limit")
            used += 1
    assert used >= 5


def _limited_solve(keep_x):
    real = bnb.BranchAndBound.solve

    def solve(self):
        r = real(self)
        if keep_x:
            return dataclasses.replace(r, status=MiqpStatus.NODE_LIMIT)
        return failed_result(MiqpStatus.NODE_LIMIT, "no incumbent", self.name, 0.0, 5, 5)
    return solve


def test_budget_limited_without_an_incumbent_falls_back(monkeypatch):
    terrain, stance, p0, x_c = next(ticks())
    c = controller(terrain, stance, p0, miqp_max_nodes=5)
    first = c.step(0.15, x_c, V)
    monkeypatch.setattr(bnb.BranchAndBound, "solve", _limited_solve(keep_x=False))
    out = c.step(0.16, x_c, V)
    assert out.status is MpfcStatus.SOLVE_FAILED and out.fallback
    np.testing.assert_array_equal(out.next_footstep, first.next_footstep)
    assert c.stats["budget_limited"] == 0 and c.stats["fallbacks"] == 1


def test_without_a_budget_a_limited_result_still_falls_back(monkeypatch):
    """No budget set: the node cap is the exact search's safety net, as before."""
    monkeypatch.setattr(bnb.BranchAndBound, "solve", _limited_solve(keep_x=True))
    terrain, stance, p0, x_c = next(ticks())
    exact = controller(terrain, stance, p0)
    assert exact.step(0.15, x_c, V).status is MpfcStatus.SOLVE_FAILED
    budgeted = controller(terrain, stance, p0, miqp_max_nodes=100000)
    out = budgeted.step(0.15, x_c, V)
    assert out.status is MpfcStatus.SOLVED and budgeted.stats["budget_limited"] == 1


def test_budget_reaches_the_branch_and_bound(monkeypatch):
    from cfmpfc.control import mpfc
    made = []
    real = mpfc.miqp.make_miqp_solver
    monkeypatch.setattr(mpfc.miqp, "make_miqp_solver",
                        lambda name, settings=None: made.append((name, settings)) or real(name, settings))
    mpfc._make_solver(ControllerSettings(miqp_max_nodes=7, miqp_time_limit=0.02))
    mpfc._make_solver(ControllerSettings(miqp_time_limit=0.02))
    mpfc._make_solver(ControllerSettings())
    assert made[0] == ("bnb", BnbSettings(max_nodes=7, time_limit=0.02))
    assert made[1] == ("bnb", BnbSettings(time_limit=0.02))     # the default node cap
    assert made[2] == ("bnb", None)                              # exactly as before
    assert ControllerSettings(miqp_max_nodes=3).miqp_budget and not ControllerSettings().miqp_budget


@pytest.mark.parametrize("kw,match", [
    ({"miqp_max_nodes": 0}, "miqp_max_nodes"), ({"miqp_max_nodes": 2.0}, "miqp_max_nodes"),
    ({"miqp_max_nodes": True}, "miqp_max_nodes"), ({"miqp_time_limit": 0.0}, "miqp_time_limit"),
    ({"miqp_time_limit": -0.01}, "miqp_time_limit"), ({"miqp_time_limit": np.inf}, "miqp_time_limit"),
    ({"miqp_time_limit": np.nan}, "miqp_time_limit"), ({"miqp_time_limit": "0.01"}, "miqp_time_limit"),
    ({"solver": "admm", "miqp_max_nodes": 100}, "solver 'miqp' only"),
    ({"solver": "gurobi", "miqp_time_limit": 0.01}, "solver 'miqp' only")])
def test_budget_settings_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        ControllerSettings(**kw)
