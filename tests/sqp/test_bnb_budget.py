"""A solve budget for the branch and bound: NODE_LIMIT / TIME_LIMIT return the best incumbent,
feasible and never better than the exact optimum (unbudgeted search and brute force)."""
import dataclasses

import numpy as np
import pytest

from cfmpfc.models.alip import Stance
from cfmpfc.sqp.miqp import (BnbSettings, BruteForce, GurobiMiqp, Group, MiqpProblem, MiqpStatus,
                             PeerSettings, Region, solve_miqp)
from cfmpfc.sqp.miqp_types import BUDGET_LIMITED
from cfmpfc.terrain import stepping_stones
from cfmpfc.transcription.alip_mpfc import AlipMpfcProblem, MpfcSettings, MpfcTick


def mpfc_instances(horizon=3, footholds=8, count=30):
    """ALIP MPFC problems on random stepping stones (with their ticks), seeded."""
    terrain = stepping_stones(np.random.default_rng(3), d_min=0.35)
    rng = np.random.default_rng(0)
    prob = AlipMpfcProblem(MpfcSettings(horizon=horizon))
    for k in range(count):
        p0 = terrain.footholds[int(rng.integers(1, 8))].centroid
        near = terrain.footholds.near(p0, 1.5, footholds)[0]
        x_c = np.array([rng.normal(0, 0.02), rng.normal(0, 0.03), rng.normal(0, 2), 10 + rng.normal(0, 3)])
        tick = MpfcTick(x_c, p0, Stance.LEFT if k % 2 else Stance.RIGHT, 0.25, (0.2, 0.3),
                        np.array([0.4, 0.0]), near)
        yield prob, prob.update(tick), tick


def tol(J):
    return 1e-6 * max(1.0, abs(J))


def assert_feasible(prob, data, tick, r):
    """The incumbent's footsteps lie on the footholds it assigned (measured on the
    footholds, not the solver's regions) and it meets the base constraints."""
    steps = prob.footsteps(prob.expand(r.x))
    assert len(r.assignment) == len(steps)
    for step, i in zip(steps, r.assignment):
        assert tick.footholds[int(i)].violation(step) <= 1e-6
    Ax = data.A @ r.x
    assert np.all(Ax <= data.uA + 1e-6) and np.all(Ax >= data.lA - 1e-6)
    assert np.all(r.x <= data.ub + 1e-6) and np.all(r.x >= data.lb - 1e-6)
    assert r.objective == pytest.approx(data.objective(r.x))


def test_node_budget_returns_a_feasible_incumbent_no_better_than_the_optimum():
    limited = worse = 0
    for prob, data, tick in mpfc_instances():
        exact = solve_miqp(data, "bnb")
        assert exact.status is MiqpStatus.OPTIMAL
        r = solve_miqp(data, "bnb", BnbSettings(max_nodes=3))
        if exact.nodes <= 3:
            continue  # solved inside the budget
        limited += 1
        assert r.status is MiqpStatus.NODE_LIMIT and r.budget_limited and r.nodes == 3
        assert r.x is not None, "the first incumbent (regions nearest the relaxation) was feasible"
        assert_feasible(prob, data, tick, r)
        assert r.objective >= exact.objective - tol(exact.objective)
        assert r.bound <= exact.objective + tol(exact.objective)  # a valid lower bound
        worse += r.objective > exact.objective + tol(exact.objective)
    assert limited >= 15 and worse >= 5  # the budget bit, and cost something


def test_budgeted_incumbent_against_brute_force():
    """Settled by enumeration (10 footholds, N = 2: at most 100 assignments, ProxSuite)."""
    instances = list(mpfc_instances(horizon=2, footholds=10, count=5))
    prob, data, tick = instances[4]               # one that takes the exact search 20 nodes
    bf = BruteForce()
    bf.setup(data)
    ref = bf.solve()
    assert ref.status is MiqpStatus.OPTIMAL
    exact = solve_miqp(data, "bnb")
    assert exact.objective == pytest.approx(ref.objective, rel=1e-6)
    assert exact.nodes >= 10
    for budget in (1, 2, 5, 10, exact.nodes):
        r = solve_miqp(data, "bnb", BnbSettings(max_nodes=budget))
        assert r.status is (MiqpStatus.NODE_LIMIT if budget < exact.nodes else MiqpStatus.OPTIMAL)
        assert_feasible(prob, data, tick, r)
        assert r.objective >= ref.objective - tol(ref.objective)
        if r.budget_limited:
            assert r.bound <= ref.objective + tol(ref.objective)
        else:
            assert r.objective == pytest.approx(ref.objective, rel=1e-6)


def test_incumbents_improve_with_the_node_budget():
    """Best first with the same order: a larger budget visits a superset of nodes."""
    for prob, data, tick in list(mpfc_instances(count=20))[::4]:
        objectives = [solve_miqp(data, "bnb", BnbSettings(max_nodes=b)).objective for b in (1, 3, 10, 100000)]
        assert all(a >= b - tol(b) for a, b in zip(objectives, objectives[1:]))


def test_tiny_time_limit_stops_after_the_first_incumbent():
    """1e-9 s: spent before the first node off the heap; the root and the first incumbent
    are always solved, so the result is TIME_LIMIT with that incumbent."""
    seen = 0
    for prob, data, tick in mpfc_instances(count=20):
        exact = solve_miqp(data, "bnb")
        r = solve_miqp(data, "bnb", BnbSettings(time_limit=1e-9))
        if exact.nodes <= 1:
            continue
        seen += 1
        assert r.status is MiqpStatus.TIME_LIMIT and r.nodes == 1
        assert r.x is not None
        assert_feasible(prob, data, tick, r)
        assert r.objective >= exact.objective - tol(exact.objective)
        # the same incumbent as a budget of one node: only the stopping rule differs
        n1 = solve_miqp(data, "bnb", BnbSettings(max_nodes=1))
        np.testing.assert_array_equal(n1.assignment, r.assignment)
    assert seen >= 10


def interval(lo, hi):
    return Region(np.array([[1.0], [-1.0]]), np.array([hi, -lo]))


def test_budget_spent_without_an_incumbent_returns_none():
    """x, y each in [0, 1] or [1.5, 2.5], x + y = 2.2, nearest to (1.15, 1.05): the first
    incumbent (both in [0, 1], the regions nearest the relaxation) is infeasible, so a
    one-node budget has no point to give, and says so; the exact search finds the optimum
    (x = 1, y = 1.2 is out; x in [0, 1] with y = 1.5, or the mirror: J = 0.45^2 + 0.35^2
    ... the enumeration decides)."""
    regions = (interval(0.0, 1.0), interval(1.5, 2.5))
    p = MiqpProblem(2 * np.eye(2), -2 * np.array([1.15, 1.05]), np.array([[1.0, 1.0]]),
                    np.array([2.2]), np.array([2.2]), groups=(Group((0,), regions), Group((1,), regions)),
                    constant=1.15 ** 2 + 1.05 ** 2)
    ref = solve_miqp(p, "brute_force")
    exact = solve_miqp(p, "bnb")
    assert ref.status is exact.status is MiqpStatus.OPTIMAL and exact.nodes > 1
    assert exact.objective == pytest.approx(ref.objective, rel=1e-9)
    r = solve_miqp(p, "bnb", BnbSettings(max_nodes=1))
    assert r.status is MiqpStatus.NODE_LIMIT and r.x is None and r.assignment is None
    assert r.objective == np.inf and r.bound <= ref.objective + 1e-9
    t = solve_miqp(p, "bnb", BnbSettings(time_limit=1e-9))
    assert t.status is MiqpStatus.TIME_LIMIT and t.x is None


def test_unlimited_results_are_not_budget_limited():
    prob, data, tick = next(mpfc_instances())
    r = solve_miqp(data, "bnb", BnbSettings(max_nodes=100000, time_limit=1e6))
    assert r.status is MiqpStatus.OPTIMAL and not r.budget_limited and np.isnan(r.bound)
    assert set(BUDGET_LIMITED) == {MiqpStatus.NODE_LIMIT, MiqpStatus.TIME_LIMIT}


@pytest.mark.parametrize("kw", [{"max_nodes": 0}, {"max_nodes": 2.5}, {"max_nodes": True},
                                {"time_limit": 0}, {"time_limit": -1.0}, {"time_limit": np.inf},
                                {"time_limit": np.nan}, {"time_limit": "1"}, {"time_limit": True}])
def test_budget_settings_are_validated(kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=f"BnbSettings.{name}"):
        BnbSettings(**kw)


def test_budget_settings_accept_good_values():
    s = BnbSettings(max_nodes=7, time_limit=0.015)
    assert dataclasses.replace(s, time_limit=None).time_limit is None and s.max_nodes == 7


@pytest.mark.skipif(not GurobiMiqp.available(), reason="gurobipy not installed")
def test_gurobi_time_limit_maps_to_time_limit():
    """Gurobi's TIME_LIMIT is ours (it used to be reported as NODE_LIMIT)."""
    prob, data, tick = next(mpfc_instances())
    g = GurobiMiqp(PeerSettings(time_limit=1e-9))
    g.setup(data)
    r = g.solve()
    assert r.status is MiqpStatus.TIME_LIMIT and r.budget_limited
    if r.x is not None:  # an incumbent found before the first check: feasible, no better
        assert_feasible(prob, data, tick, r)
        exact = solve_miqp(data, "bnb")
        assert r.objective >= exact.objective - tol(exact.objective)
