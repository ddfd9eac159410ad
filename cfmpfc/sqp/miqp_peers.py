"""Reference and peer MIQP solvers with the ``BranchAndBound`` interface
(``available()``, ``setup(problem)``, ``solve() -> MiqpResult``).

* ``BruteForce`` enumerates every assignment with an independent QP solver: the tests' reference.
* ``GurobiMiqp`` and ``DaqpBnb`` solve the big-M formulation of thesis eq. 5.6; Gurobi is the
  agreement reference for timing studies, DAQP's binary B&B the open-source peer.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from cfmpfc.sqp.bnb import BranchAndBound, ReducedMiqp, SetupCache
from cfmpfc.sqp.miqp_types import MiqpProblem, MiqpResult, MiqpStatus, check_problem, failed_result
from cfmpfc.sqp.qp import INF, make_qp_solver


class BruteForce:
    """Every assignment as its own convex QP (independent QP solver): the tests' reference.

    Before enumerating, each group's regions that cannot meet the group's variable bounds
    (an LP by HiGHS says so) are left out: those assignments are infeasible anyway, and the
    trust region on the first footstep usually leaves few. ``max_assignments`` refuses
    (status UNAVAILABLE) an enumeration larger than that."""

    name = "brute_force"

    def __init__(self, qp_solver: str = "proxsuite", max_assignments: int | None = None, **qp_settings):
        # a relative tolerance as well: the condensed MPFC QPs span ten decades, where an
        # absolute 1e-10 alone makes ProxSuite run to its iteration limit
        self.qp_solver, self.qp_settings = qp_solver, qp_settings or {"eps_abs": 1e-10, "eps_rel": 1e-10}
        self.max_assignments = max_assignments
        self.assignments = 0

    @staticmethod
    def available() -> bool:
        return True

    def setup(self, problem: MiqpProblem) -> None:
        self.problem = problem

    @staticmethod
    def _reachable(group, lb, ub) -> list:
        """Indices of the group's regions that intersect its variables' bound box."""
        from scipy.optimize import linprog
        lo, hi = lb[list(group.index)], ub[list(group.index)]
        if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
            return list(range(len(group.regions)))
        bounds = [(None if not np.isfinite(a) else a, None if not np.isfinite(b) else b) for a, b in zip(lo, hi)]
        keep = []
        for i, r in enumerate(group.regions):
            res = linprog(np.zeros(len(lo)), A_ub=r.A if r.A.shape[0] else None, b_ub=r.b if r.A.shape[0] else None,
                          A_eq=r.Aeq if r.Aeq.shape[0] else None, b_eq=r.beq if r.Aeq.shape[0] else None,
                          bounds=bounds, method="highs")
            if res.status != 2:  # 2: infeasible
                keep.append(i)
        return keep

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        p = self.problem
        bad = check_problem(p)
        if bad is not None:
            return failed_result(*bad, self.name, t0)
        choices = [self._reachable(g, p.lb, p.ub) for g in p.groups]
        self.assignments = int(np.prod([len(c) for c in choices])) if choices else 1
        if self.max_assignments is not None and self.assignments > self.max_assignments:
            return failed_result(MiqpStatus.UNAVAILABLE, f"{self.assignments} assignments to enumerate",
                                 self.name, t0)
        best, n = (np.inf, None, None), 0
        for a in itertools.product(*choices):
            r = make_qp_solver(self.qp_solver, p.with_assignment(a), **self.qp_settings).solve(False)
            n += 1
            if r.status.ok and p.objective(r.x) < best[0]:
                best = (p.objective(r.x), r.x, a)
        if best[1] is None:
            return failed_result(MiqpStatus.INFEASIBLE, "no feasible assignment", self.name, t0, n, n)
        return MiqpResult(MiqpStatus.OPTIMAL, best[1], best[0], np.asarray(best[2]), n, n,
                          {"total": time.perf_counter() - t0}, self.name)


def big_m_rows(problem: MiqpProblem, big_m: float):
    """Thesis eq. 5.6 on ``[x; mu]``: region rows relaxed by M (1 - mu), plus sum(mu_g) = 1.

    Returns (A, lo, hi, n_binaries).
    """
    n = problem.n
    nb = sum(len(g.regions) for g in problem.groups)
    rows, lo, hi = [], [], []
    k = n
    for g in problem.groups:
        idx = list(g.index)
        one = np.zeros(n + nb)
        for r in g.regions:
            R = np.vstack([r.A, r.Aeq, -r.Aeq])
            rb = np.concatenate([r.b, r.beq, -r.beq])
            blk = np.zeros((R.shape[0], n + nb))
            blk[:, idx] = R
            blk[:, k] = big_m
            rows.append(blk)
            lo.append(np.full(len(rb), -np.inf))
            hi.append(rb + big_m)
            one[k] = 1.0
            k += 1
        rows.append(one[None])
        lo.append(np.ones(1))
        hi.append(np.ones(1))
    Ax = np.hstack([problem.A, np.zeros((problem.A.shape[0], nb))])
    A = np.vstack([Ax] + rows) if rows else Ax
    return A, np.concatenate([problem.lA] + lo), np.concatenate([problem.uA] + hi), nb


def _assignment_from_mu(problem, mu):
    out, k = [], 0
    for g in problem.groups:
        m = len(g.regions)
        out.append(int(np.argmax(mu[k:k + m])))
        k += m
    return np.asarray(out, int)


@dataclass(frozen=True)
class PeerSettings:
    """Peer solver settings. A tolerance left at None is the solver's own default (Gurobi:
    MIPGap 1e-4, IntFeasTol 1e-5, FeasibilityTol 1e-6, OptimalityTol 1e-6; DAQP: primal_tol
    1e-6, exact search); a benchmark that sets ``mip_gap`` gives ours the same gap."""

    big_m: float = 10.0          # thesis: 10 on normalised rows
    threads: int = 1
    mip_gap: float | None = None
    int_feas_tol: float | None = None
    feas_tol: float | None = None
    opt_tol: float | None = None
    time_limit: float = 60.0

    def __post_init__(self):
        for nm in ("big_m", "mip_gap", "int_feas_tol", "feas_tol", "opt_tol", "time_limit"):
            v = getattr(self, nm)
            if v is None and nm not in ("big_m", "time_limit"):
                continue
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"PeerSettings.{nm} must be finite and > 0, got {v!r}")
        if not (isinstance(self.threads, int) and self.threads >= 1):
            raise ValueError("PeerSettings.threads must be an int >= 1")

    def gurobi_params(self) -> dict:
        params = {"OutputFlag": 0, "Threads": self.threads, "TimeLimit": self.time_limit}
        for key, v in (("MIPGap", self.mip_gap), ("IntFeasTol", self.int_feas_tol),
                       ("FeasibilityTol", self.feas_tol), ("OptimalityTol", self.opt_tol)):
            if v is not None:
                params[key] = v
        return params


class _GurobiModel:
    """One persistent Gurobi model of one problem structure (sizes and row senses): built
    once; each instance changes only coefficients that differ (``chgCoeff``), right-hand
    sides, bounds and the objective. Gurobi keeps the previous solution as its MIP start."""

    def __init__(self, env, params: dict, A, lo, hi, n: int, nb: int):
        import gurobipy as gp
        self.eq, up, dn = lo == hi, np.isfinite(hi) & (lo != hi), np.isfinite(lo) & (lo != hi)
        self.rows = np.concatenate([np.flatnonzero(self.eq), np.flatnonzero(up), np.flatnonzero(dn)])
        self.n_eq_up = int(self.eq.sum() + up.sum())
        m = self.model = gp.Model(env=env)
        for k, v in params.items():
            m.setParam(k, v)
        self.x = m.addMVar(n, lb=-gp.GRB.INFINITY)
        self.mu = m.addMVar(nb, vtype=gp.GRB.BINARY)
        self.xv = gp.MVar.fromlist(self.x.tolist() + self.mu.tolist()) if nb else self.x
        self.G = A[self.rows]
        sense = np.array(["="] * int(self.eq.sum()) + ["<"] * int(up.sum()) + [">"] * int(dn.sum()))
        self.cons = m.addMConstr(self.G, self.xv, sense, self._rhs(lo, hi)) if len(self.rows) else None
        self.constrs, self.vars = (self.cons.tolist() if self.cons is not None else []), self.xv.tolist()
        self.nb = nb

    def _rhs(self, lo, hi):
        r = self.rows
        return np.concatenate([hi[r[:self.n_eq_up]], lo[r[self.n_eq_up:]]])

    def update(self, p, A, lo, hi) -> int:
        """Write one instance's numbers; returns the number of coefficients changed."""
        import gurobipy as gp
        m, changed = self.model, 0
        if self.cons is not None:
            G = A[self.rows]
            ri, ci = np.nonzero(G != self.G)
            for r, c, v in zip(ri.tolist(), ci.tolist(), G[ri, ci].tolist()):
                m.chgCoeff(self.constrs[r], self.vars[c], v)
            changed = len(ri)
            self.G = G
            self.cons.RHS = self._rhs(lo, hi)
        inf = gp.GRB.INFINITY
        self.x.lb = np.maximum(p.lb, -inf)
        self.x.ub = np.minimum(p.ub, inf)
        m.setMObjective(0.5 * p.H, p.f, p.constant, self.x, self.x, self.x, gp.GRB.MINIMIZE)
        return changed

    def dispose(self):
        self.model.dispose()


class GurobiMiqp:
    """Gurobi on the big-M model (thesis eq. 5.6), run as a Gurobi user runs it in a loop:
    a persistent model per problem structure (kept in a small cache), updated per instance,
    never reset; default tolerances unless ``settings`` say otherwise. ``timings`` hold the
    wall time of ``setup`` (building or updating the model in Python) and ``solve``, and
    Gurobi's own ``runtime``."""

    name = "gurobi"
    MAX_MODELS = 16

    @staticmethod
    def available() -> bool:
        try:
            import gurobipy as gp
            with gp.Env(params={"OutputFlag": 0}):
                return True
        except Exception:
            return False

    def __init__(self, settings: PeerSettings | None = None):
        self.settings = settings or PeerSettings()
        self._env, self._models, self._current = None, {}, None
        self.coefficient_changes = 0

    def setup(self, problem: MiqpProblem) -> None:
        t0 = time.perf_counter()
        self.problem = problem
        self._bad = check_problem(problem)
        if self._bad is None:
            try:
                self._build(problem)
            except ImportError:
                self._bad = (MiqpStatus.UNAVAILABLE, "gurobipy is not installed (pip install gurobipy)")
            except Exception as e:  # licence or size limit
                self._bad = (MiqpStatus.UNAVAILABLE, f"gurobi: {e}")
        self._setup_time = time.perf_counter() - t0

    def _build(self, p):
        import gurobipy as gp
        A, lo, hi, nb = big_m_rows(p, self.settings.big_m)
        key = (p.n, nb, A.shape[0], (lo == hi).tobytes(), np.isfinite(lo).tobytes(), np.isfinite(hi).tobytes())
        if self._env is None:
            self._env = gp.Env(params={"OutputFlag": 0})
        gm = self._models.get(key)
        if gm is None:
            if len(self._models) >= self.MAX_MODELS:
                for old in self._models.values():
                    old.dispose()
                self._models.clear()
            gm = self._models[key] = _GurobiModel(self._env, self.settings.gurobi_params(), A, lo, hi, p.n, nb)
        self.coefficient_changes = gm.update(p, A, lo, hi)
        self._current = gm

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        if self._bad is not None:
            return failed_result(*self._bad, self.name, t0)
        import gurobipy as gp
        gm = self._current
        m = gm.model
        m.optimize()
        t1 = time.perf_counter()
        timings = {"setup": self._setup_time, "solve": t1 - t0, "runtime": m.Runtime, "total": t1 - t0}
        S = gp.GRB.Status
        # Gurobi's budget statuses map to ours; with a solution, x is its incumbent
        limits = {S.TIME_LIMIT: MiqpStatus.TIME_LIMIT, S.NODE_LIMIT: MiqpStatus.NODE_LIMIT}
        if m.Status in (S.INFEASIBLE, S.INF_OR_UNBD) or (m.Status in limits and m.SolCount == 0):
            st = limits.get(m.Status, MiqpStatus.INFEASIBLE)
            return MiqpResult(st, None, np.inf, None, int(m.NodeCount), 0, timings, self.name)
        if m.SolCount == 0:
            return MiqpResult(MiqpStatus.NUMERICAL_ERROR, None, np.inf, None, 0, 0, timings, self.name,
                              f"gurobi status {m.Status}")
        x = np.array(gm.x.X)
        mu = np.array(gm.mu.X) if gm.nb else np.zeros(0)
        # any other stop with a solution (SUBOPTIMAL, INTERRUPTED, ...): feasible, not certified
        st = MiqpStatus.OPTIMAL if m.Status == S.OPTIMAL else limits.get(m.Status, MiqpStatus.SOLVED)
        bound = float(m.ObjBound) if st in limits.values() else float("nan")
        return MiqpResult(st, x, self.problem.objective(x), _assignment_from_mu(self.problem, mu),
                          int(m.NodeCount), 0, timings, self.name, bound=bound)


class DaqpBnb:
    """DAQP's own binary branch and bound (open source) on the big-M model.

    It gets the same condensed, regularised, Jacobi-scaled dense QP as ``BranchAndBound`` (so
    the comparison is about the search, not the linear algebra), with binaries ``mu`` appended (first:
    DAQP reads leading bounds as simple bounds on the first variables). The binaries carry a
    tiny curvature eps * mu^2 that DAQP needs; with sum(mu_g) = 1 it adds the same constant
    eps * G to every integer point. Like Gurobi it keeps a persistent ``daqp.Model`` per
    structure, and the big-M rows of the regions are assembled once per set of regions
    (they change only when the candidate footholds do); each instance writes only H, f, the
    base rows and bounds. DAQP searches to a zero gap (its default)."""

    name = "daqp_bnb"
    MAX_MODELS = 16

    @staticmethod
    def available() -> bool:
        return BranchAndBound.available()

    def __init__(self, settings: PeerSettings | None = None):
        self.settings = settings or PeerSettings()
        self._cache = SetupCache()
        self._blocks = {}   # id(layout) -> (layout, big-M region rows and their rhs)
        self._models = {}   # structure -> (daqp.Model, sense)

    def _region_block(self, red):
        """Big-M rows of every region in [mu, v] order, and the sum(mu_g) = 1 rows (cached)."""
        lay = red.layout
        hit = self._blocks.get(id(lay))
        if hit is not None and hit[0] is lay:
            return hit[1]
        M, nv = self.settings.big_m, red.cq.f.shape[0]
        nb = lay.rofs[-1]
        Gv = lay.Gv if len(red.groups) else np.zeros((0, nv))
        hv = lay.hv if len(red.groups) else np.zeros(0)
        owner = np.repeat(np.arange(nb), np.diff(np.r_[lay.vstarts, len(hv)])) if nb else np.zeros(0, int)
        rows = np.zeros((len(hv), nb + nv))
        rows[np.arange(len(hv)), owner] = M
        rows[:, nb:] = Gv
        one = np.zeros((len(red.groups), nb + nv))
        for g in range(len(red.groups)):
            one[g, lay.rofs[g]:lay.rofs[g + 1]] = 1.0
        block = (rows, hv + M, one, nb)
        if len(self._blocks) >= 64:
            self._blocks.clear()
        self._blocks[id(lay)] = (lay, block)
        return block

    def setup(self, problem: MiqpProblem) -> None:
        t0 = time.perf_counter()
        self.problem, self._bad = problem, check_problem(problem)
        if self._bad is None:
            red = ReducedMiqp(problem, metric=False, boxes=False, cache=self._cache)
            self._red = red
            if not red.cq.consistent:
                self._bad = (MiqpStatus.INFEASIBLE, "equality rows inconsistent")
        if self._bad is None:
            rows, rhs, one, nb = self._region_block(red)
            nv, G = red.cq.f.shape[0], one.shape[0]
            # in the Jacobi-scaled variables u = v / d, as our B&B solves its nodes
            base = np.zeros((red.A.shape[0], nb + nv))
            base[:, nb:] = red.As
            rows = rows.copy()
            rows[:, nb:] *= red.d
            A = np.concatenate([base, rows, one])
            H = np.zeros((nb + nv, nb + nv))
            H[nb:, nb:] = red.Hs
            top = max(float(np.abs(np.diag(red.Hs)).max()), 1.0)
            H[np.arange(nb), np.arange(nb)] = 1e-8 * top
            f = np.r_[np.zeros(nb), red.fs]
            bu = np.r_[np.ones(nb), red.hi, rhs, np.ones(G)]
            bl = np.r_[np.zeros(nb), red.lo, np.full(len(rhs), -INF), np.ones(G)]
            sense = np.zeros(len(bu), np.int32)
            sense[:nb] = 16
            sense[nb:nb + red.A.shape[0]] = red.sense
            sense[len(bu) - G:] = 5
            self._nv, self._nb = nv, nb
            self._model = self._load(H, f, A, bu, bl, sense)
        self._setup_time = time.perf_counter() - t0

    def _load(self, H, f, A, bu, bl, sense):
        """The structure's persistent DAQP model, set up once and updated per instance."""
        import daqp
        key = (A.shape, sense.tobytes())
        hit = self._models.get(key)
        if hit is None:
            if len(self._models) >= self.MAX_MODELS:
                self._models.clear()
            m = daqp.Model()
            tol = self.settings.feas_tol
            if tol is not None:
                m.settings = {"primal_tol": tol}
            flag, _ = m.setup(H, f, A, bu, bl, sense.copy())
            if flag < 0:
                raise ValueError(f"daqp setup failed: {flag}")
            self._models[key] = m
            return m
        if hit.update(H=H, f=f, A=A, bupper=bu, blower=bl, sense=sense.copy()) < 0:
            raise ValueError("daqp update failed")
        return hit

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        if self._bad is not None:
            return failed_result(*self._bad, self.name, t0)
        y, _, flag, info = self._model.solve()
        t1 = time.perf_counter()
        timings = {"setup": self._setup_time, "solve": t1 - t0, "total": t1 - t0}
        p, nb = self.problem, self._nb
        if flag < 1:
            ms = {-1: MiqpStatus.INFEASIBLE}.get(int(flag), MiqpStatus.NUMERICAL_ERROR)
            return MiqpResult(ms, None, np.inf, None, int(info.get("nodes", 0)), 0, timings, self.name,
                              f"daqp exit flag {flag}")
        y = np.asarray(y)
        x = self._red.cq.to_x(self._red.d * y[nb:])
        return MiqpResult(MiqpStatus.OPTIMAL, x, p.objective(x), _assignment_from_mu(p, y[:nb]),
                          int(info.get("nodes", 0)), 0, timings, self.name)
