"""Exact mixed-integer QP for "each group lies in exactly one of its convex regions".

Problem (dense numpy; MPFC has 10-60 variables): ``min 1/2 x'Hx + f'x`` subject to
``lA <= A x <= uA``, ``lb <= x <= ub`` and, for every group g, ``x[g.index]`` in one of
``g.regions`` (each region ``{z : A z <= b, Aeq z = beq}``, rows normalised to unit norm).

Why a dedicated branch and bound instead of a generic MIQP solver: the integer structure is
"pick one region per group", so a node is a partial assignment and its relaxation is the QP
with the unassigned groups free (or in an optional hull box).  Everything that does not
change between nodes is done once at setup: equality rows are condensed away
(``x = x0 + Z v``), every region's rows are mapped to the reduced space, and the reduced
Hessian is factorised.  The factorisation gives a cheap, *valid* bound for a child without a
QP: if ``v*`` solves the parent relaxation, every feasible ``v`` of the child satisfies
``J(v) >= J* + 1/2 (v - v*)' H (v - v*)``, and over one violated halfspace
``gamma' v <= h`` that quadratic is at least ``r^2 / (2 gamma' H^+ gamma)`` (``r`` the
violation).  Children far from the parent's point are pruned without solving anything; the
rest are solved best-first with DAQP.  A good incumbent comes first (each group in the region
nearest its relaxed point), and a relaxation whose free groups already sit in regions closes
its subtree at once.

Peers share the interface (``available()``, ``setup(problem)``, ``solve()``): Gurobi and
DAQP's own binary branch and bound on the big-M formulation of thesis eq. 5.6, and a
brute-force enumerator (every assignment, another QP solver) as the tests' reference.

Layout: the problem data live in ``cfmpfc.sqp.miqp_types`` (below every solver), the
search in ``cfmpfc.sqp.bnb`` (with the setup caches that make consecutive control ticks
cheap), the peers in ``cfmpfc.sqp.miqp_peers``; this module is the public face and
re-exports them all.  Regions are immutable values (read-only arrays): solvers cache
per-region work keyed on their identity.
"""
from __future__ import annotations

from cfmpfc.sqp.bnb import BnbSettings, BranchAndBound, ReducedMiqp, SetupCache
from cfmpfc.sqp.miqp_peers import BruteForce, DaqpBnb, GurobiMiqp, PeerSettings, big_m_rows
from cfmpfc.sqp.miqp_types import BUDGET_LIMITED, Group, MiqpProblem, MiqpResult, MiqpStatus, Region

SOLVERS = {"bnb": BranchAndBound, "gurobi": GurobiMiqp, "daqp_bnb": DaqpBnb,
           "brute_force": BruteForce}


def make_miqp_solver(name: str, settings=None):
    """A solver with ``available()``, ``setup(problem)`` and ``solve() -> MiqpResult``."""
    if name not in SOLVERS:
        raise ValueError(f"name: unknown MIQP solver {name!r}; choose from {sorted(SOLVERS)}")
    cls = SOLVERS[name]
    return cls() if settings is None else cls(settings)


def solve_miqp(problem: MiqpProblem, solver: str = "bnb", settings=None) -> MiqpResult:
    s = make_miqp_solver(solver, settings)
    s.setup(problem)
    return s.solve()


__all__ = ["Region", "Group", "MiqpProblem", "MiqpStatus", "MiqpResult", "BUDGET_LIMITED", "BnbSettings",
           "BranchAndBound", "GurobiMiqp", "DaqpBnb", "BruteForce", "PeerSettings",
           "make_miqp_solver", "solve_miqp", "ReducedMiqp", "SetupCache", "big_m_rows", "SOLVERS"]
