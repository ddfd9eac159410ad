"""Best-first branch and bound over "each group in one of its regions" (see ``cfmpfc.sqp.miqp``).

``ReducedMiqp`` is the condensed problem every node reads: base rows (the convex QP) plus, per
group, every region's rows mapped to the reduced variables v.  A node QP is the base rows plus
the blocks of the assigned regions, one DAQP call.  The quadratic-growth bound of a child
(module docstring of ``miqp``) needs, per region row gamma, ``1 / (2 gamma' H^+ gamma)``.

Why the caches: at these sizes (10-60 variables) each numpy call costs microseconds, more than
its arithmetic, so the floor of a solve is the number of calls.  The MPFC controller re-solves
every 10 ms with the *same* ``Group``/``Region`` objects while the candidate footholds do not
change, and nothing is eliminated (the map v -> x is the identity).  Then the group row
blocks depend only on (regions, index, n): ``SetupCache`` keeps them, keyed on the regions
tuples' identity (verified with ``is`` on hit, so a recycled ``id`` can never alias) -- regions
are immutable values (read-only arrays).  The eigen-decomposition of H is reused only when H
is equal (``np.array_equal``).  Everything that depends on f, bounds or A is recomputed on
every setup, so a cached setup equals a fresh one exactly.
"""
from __future__ import annotations

import dataclasses
import heapq
import itertools
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from cfmpfc.sqp.miqp_types import MiqpProblem, MiqpResult, MiqpStatus, check_problem, failed_result
from cfmpfc.sqp.qp import INF, CondensedQp, QpStatus, condense, daqp_status



@dataclass(frozen=True)
class BnbSettings:
    rel_gap: float = 1e-8        # prune when bound >= incumbent - (abs_gap + rel_gap |incumbent|)
    abs_gap: float = 1e-10
    feas_tol: float = 1e-9       # a relaxed group within this of a region counts as inside
    max_nodes: int = 100000      # node budget (deterministic); spent: NODE_LIMIT with the incumbent
    time_limit: float | None = None  # wall-clock budget in seconds (None: none); spent: TIME_LIMIT
    condense: bool = True        # eliminate equality rows once at setup
    metric_bounds: bool = True   # prune children by the quadratic-growth bound
    flat_reg: float = 1e-9       # curvature added on flat, linear-term-free directions (x max eig)
    primal_tol: float = 1e-9     # DAQP tolerance

    def __post_init__(self):
        for nm in ("rel_gap", "abs_gap", "feas_tol", "primal_tol", "flat_reg"):
            v = getattr(self, nm)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"BnbSettings.{nm} must be finite and >= 0, got {v!r}")
        if not (isinstance(self.max_nodes, int) and not isinstance(self.max_nodes, bool)
                and self.max_nodes >= 1):
            raise ValueError(f"BnbSettings.max_nodes must be an int >= 1, got {self.max_nodes!r}")
        t = self.time_limit
        if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool)
                                  and np.isfinite(t) and t > 0):
            raise ValueError(f"BnbSettings.time_limit must be None or finite and > 0 seconds, got {t!r}")


@dataclass(eq=False)
class _GroupRows:
    """One group's regions mapped to the reduced variables v (read-only once built)."""

    index: list            # x indices of the group
    C: np.ndarray          # z = C v + c
    c: np.ndarray
    G: np.ndarray          # all region rows in v (node QPs take slices of these)
    h: np.ndarray
    lo: np.ndarray         # h on plane rows, -inf elsewhere
    sense: np.ndarray      # DAQP sense: 5 on plane rows
    starts: list           # region i owns rows starts[i]:ends[i]
    ends: list
    Gv: np.ndarray         # the same rows with every plane row also negated: violation = Gv v - hv
    hv: np.ndarray
    vstarts: np.ndarray    # reduceat offsets into Gv


def _group_rows(g, cq: CondensedQp) -> _GroupRows:
    R, rb, e, starts, Rv, rbv, vstarts = g.stacked
    idx = list(g.index)
    if cq.identity:  # v is x: the rows are the region rows placed in the group's columns
        n = cq.f.shape[0]
        C, c = cq.Z[idx], cq.x0[idx]
        G = np.zeros((R.shape[0], n))
        G[:, idx] = R
        Gv = np.zeros((Rv.shape[0], n))
        Gv[:, idx] = Rv
        h, hv = rb, rbv
    else:
        C, c = cq.Z[idx], cq.x0[idx]
        G, h = R @ C, rb - R @ c
        Gv, hv = Rv @ C, rbv - Rv @ c
    lo = np.where(e, h, -INF)
    return _GroupRows(idx, C, c, G, h, lo, (e * 5).astype(np.int32), starts[:-1].tolist(),
                      starts[1:].tolist(), Gv, hv, vstarts)


class _Layout:
    """All groups' rows stacked, so a point's violations of every region are three calls."""

    def __init__(self, groups: list, refs: tuple):
        self.groups, self.refs = groups, refs
        G = len(groups)
        nreg = [len(gr.vstarts) for gr in groups]
        nrow = [gr.hv.shape[0] for gr in groups]
        self.rofs = np.cumsum([0] + nreg).tolist()   # group g's regions: rofs[g]:rofs[g+1]
        vofs = np.cumsum([0] + nrow)
        if G:
            self.Gv = np.concatenate([gr.Gv for gr in groups])
            self.hv = np.concatenate([gr.hv for gr in groups])
            self.vstarts = np.concatenate([gr.vstarts + o for gr, o in zip(groups, vofs)])
            self.rownorm2 = (self.Gv ** 2).sum(axis=1)
        self.all_regions = [np.arange(k) for k in nreg]


class SetupCache:
    """What survives between ``setup`` calls of one solver (see module docstring)."""

    MAX_LAYOUTS = 16

    def __init__(self):
        self._layouts = {}
        self._last = None  # (groups tuple, n, layout) of the previous setup
        self._eig = None   # (H copy, w, V, info)

    def layout(self, groups: tuple, cq: CondensedQp) -> _Layout:
        n = cq.f.shape[0]
        if not cq.identity:  # the rows depend on this problem's condensing map
            return _Layout([_group_rows(g, cq) for g in groups], ())
        last = self._last  # the controller passes the same groups tuple tick after tick
        if last is not None and last[0] is groups and last[1] == n:
            return last[2]
        key = (n,) + tuple((id(g.regions), g.index) for g in groups)
        lay = self._layouts.get(key)
        if lay is None or not all(a is g.regions for a, g in zip(lay.refs, groups)):
            lay = _Layout([_group_rows(g, cq) for g in groups], tuple(g.regions for g in groups))
            if len(self._layouts) >= self.MAX_LAYOUTS:
                self._layouts.clear()
            self._layouts[key] = lay
        self._last = (groups, n, lay)  # holds the tuple: its id cannot be recycled meanwhile
        return lay

    def eig(self, H: np.ndarray):
        e = self._eig
        if e is not None and e[0].shape == H.shape and (e[0] == H).all():
            return e[1:]
        w, V, info = lapack.dsyev(H)
        self._eig = (H.copy(), w, V, info)
        return w, V, info


class ReducedMiqp:
    """The condensed problem with per-region row blocks; shared by B&B, ADMM and DAQP-BnB."""

    def __init__(self, problem: MiqpProblem, *, eliminate: bool = True, metric: bool = True,
                 boxes: bool = True, flat_reg: float = 1e-9, cache: SetupCache | None = None):
        p = problem
        self.problem = p
        cq = condense(p.H, p.f, p.A, p.lA, p.uA, p.lb, p.ub, eliminate=eliminate)
        self.cq, self.f = cq, cq.f
        self.const = cq.const + p.constant  # node objectives are the full objective
        cache = cache or SetupCache()
        lay = cache.layout(p.groups, cq)
        self.layout, self.groups = lay, lay.groups
        self.A, self.lo, self.hi, self.sense = cq.A, cq.lo, cq.hi, cq.sense
        if boxes and any(g.box is not None for g in p.groups):
            A, lo, hi, se = [cq.A], [cq.lo], [cq.hi], [cq.sense]
            for g, gr in zip(p.groups, lay.groups):
                if g.box is not None:
                    A.append(gr.C)
                    lo.append(g.box[0] - gr.c)
                    hi.append(g.box[1] - gr.c)
                    se.append(np.zeros(len(gr.index), np.int32))
            self.A, self.lo, self.hi = np.concatenate(A), np.concatenate(lo), np.concatenate(hi)
            self.sense = np.concatenate(se)
        if self.A.shape[0] == 0:  # DAQP wants at least one row
            self.A, self.lo, self.hi = np.zeros((1, cq.f.shape[0])), -np.ones(1), np.ones(1)
            self.sense = np.zeros(1, np.int32)
        self.metric_ok = False
        self.retries = 0  # node QPs DAQP failed on and ProxSuite solved again (solve_node)
        n = cq.f.shape[0]
        # Jacobi scaling v = d * u for every DAQP call: the condensed MPFC Hessian spans ten
        # decades at N = 6 (diagonal 1e-6 .. 1e10), where DAQP's node values lose digits and
        # it can cycle; in u the diagonal is 1 and its solutions are accurate. Rows keep their
        # units (A v = (A d) u), so every tolerance means what it meant.
        dH = np.abs(np.diag(cq.H)) if n else np.ones(0)
        self.d = d = 1.0 / np.sqrt(np.maximum(dH, max(1e-12 * float(dH.max(initial=0.0)), 1e-300)))
        self.dd = np.outer(d, d)
        self.Hs, self.fs, self.As = cq.H * self.dd, cq.f * d, self.A * d
        self.Gs = [gr.G * d for gr in self.groups]
        self.H = cq.H
        if n == 0:
            return
        w, V, info = cache.eig(self.Hs)
        if info != 0:
            return
        top = max(abs(float(w[0])), abs(float(w[-1])), 1e-300)  # dsyev: ascending order
        k = int(np.searchsorted(w, 1e-9 * top, side="right"))      # w[:k] are the flat ones
        pos = None  # None: every eigenvalue counts
        if k:
            pos = w > 1e-9 * top
            if flat_reg > 0:
                # Flat directions without a linear term (a variable the cost ignores and no
                # regularisation reaches): a tiny curvature there (in u, where the Hessian's
                # scale is 1) keeps DAQP on its fast path, changing the optimum by at most
                # flat_reg * top / 2 * |u_flat|^2. The bounds do not count it (no pruning
                # along a direction that costs nothing).
                N = V[:, :k]
                thr = 1e-12 * (1.0 + float(abs(self.fs).max()))
                flat = np.array([abs(t) <= thr for t in (self.fs @ N).tolist()])
                if flat.any():
                    Nf = N[:, flat]
                    self.Hs = self.Hs + (Nf * (flat_reg * top)) @ Nf.T
                    self.H = self.Hs / self.dd
        if metric and self.groups:
            self._metric(w, V, pos)

    def _metric(self, w, V, pos):
        """Per region row gamma, 1 / (2 gamma' H^+ gamma) (0 where gamma leaves range(H));
        computed in u (gamma' H^+ gamma = (d gamma)' Hs^+ (d gamma)), w, V being Hs's."""
        lay = self.layout
        Gu = lay.Gv * self.d
        Y = Gu @ V
        Y *= Y
        if pos is None:
            sig = Y @ (1.0 / w)
            ok = sig > 0
        else:
            sig = Y[:, pos] @ (1.0 / w[pos])
            ok = Y[:, ~pos].sum(axis=1) <= 1e-14 * (Gu * Gu).sum(axis=1)
        self.inv2s = np.divide(0.5 * (1.0 - 1e-9), sig, out=np.zeros_like(sig), where=ok)
        self.metric_ok = True

    def point(self, v: np.ndarray):
        """At v, for every region of every group (order of ``layout.rofs``): its largest row
        violation and the quadratic-growth bound increment of restricting to it."""
        lay = self.layout
        r = lay.Gv @ v
        r -= lay.hv
        reg = np.maximum.reduceat(r, lay.vstarts)
        if not self.metric_ok:
            return reg, np.zeros_like(reg)
        np.maximum(r, 0.0, out=r)
        r *= r
        r *= self.inv2s
        return reg, np.maximum.reduceat(r, lay.vstarts)

    def node_qp(self, assignment):
        """Rows of the relaxation where group g is in region assignment[g] (or free if < 0)."""
        return self._rows(self.A, [gr.G for gr in self.groups], assignment)

    def _scaled_node_rows(self, assignment):
        """``node_qp``'s rows with the columns scaled by d (the DAQP call's rows)."""
        return self._rows(self.As, self.Gs, assignment)

    def _rows(self, A0, Gs, assignment):
        """The relaxation's rows ``A0`` plus each assigned group's region rows of ``Gs``."""
        A, lo, hi, se = [A0], [self.lo], [self.hi], [self.sense]
        for gr, G, i in zip(self.groups, Gs, assignment):
            if i >= 0:
                s0, s1 = gr.starts[i], gr.ends[i]
                A.append(G[s0:s1])
                lo.append(gr.lo[s0:s1])
                hi.append(gr.h[s0:s1])
                se.append(gr.sense[s0:s1])
        if len(A) == 1:
            return A0, self.lo, self.hi, self.sense
        return np.concatenate(A), np.concatenate(lo), np.concatenate(hi), np.concatenate(se)

    def qp(self, H, f, A, lo, hi, sense, primal_tol=1e-9):
        """One DAQP solve of original-space data in the scaled variables: (v, value, flag)."""
        d = self.d
        u, fv, flag, _ = _daqp_solve(H * self.dd, f * d, A * d, hi, lo, sense, primal_tol=primal_tol)
        return d * np.asarray(u), fv, flag

    def relaxed(self, primal_tol=1e-9):
        """The relaxation without any region: (v, value, flag)."""
        u, fv, flag, _ = _daqp_solve(self.Hs, self.fs, self.As, self.hi, self.lo, self.sense,
                                     primal_tol=primal_tol)
        return self.d * np.asarray(u), fv, flag

    def solve_node(self, assignment, primal_tol=1e-9):
        """(status, v, full objective, constants included); the QP in u = v / d, one DAQP call.

        A DAQP call that fails numerically (cycling, iteration limit, ...) is retried by
        ProxSuite, an independent method (counted in ``retries``); INFEASIBLE and UNBOUNDED
        stand."""
        A, lo, hi, se = self._scaled_node_rows(assignment)
        u, fv, flag, _ = _daqp_solve(self.Hs, self.fs, A, hi, lo, se, primal_tol=primal_tol)
        if flag == 1 or flag == 2:
            return QpStatus.SOLVED, self.d * u, fv + self.const
        st = daqp_status(flag)
        if st in (QpStatus.INFEASIBLE, QpStatus.UNBOUNDED):
            return st, None, np.inf
        self.retries += 1
        return self._second_solver(*self.node_qp(assignment), primal_tol)

    def _second_solver(self, A, lo, hi, se, primal_tol):
        """ProxSuite (dense, absolute and relative tolerances) on a node QP DAQP failed on;
        its answer is checked feasible on the rows."""
        from cfmpfc.sqp.qp import QpProblem, make_qp_solver
        lo2 = np.where(se == 5, hi, lo)
        r = make_qp_solver("proxsuite_dense", QpProblem(self.H, self.f, A, lo2, hi),
                           eps_abs=max(primal_tol, 1e-10), eps_rel=1e-10, max_iter=10000).solve(False)
        if r.status is QpStatus.SOLVED:
            x = r.x
            res = A @ x
            if np.all(res <= hi + 1e-7 * (1.0 + np.abs(hi))) and np.all(res >= lo2 - 1e-7 * (1.0 + np.abs(lo2))):
                return QpStatus.SOLVED, x, float(0.5 * x @ self.H @ x + self.f @ x) + self.const
        return (r.status if r.status is QpStatus.INFEASIBLE else QpStatus.NUMERICAL_ERROR), r.x, np.inf


def _daqp_solve(*args, **kw):
    import daqp
    global _daqp_solve
    _daqp_solve = daqp.solve  # bind once: the call sits on every node's path
    return daqp.solve(*args, **kw)


class BranchAndBound:
    """Best-first B&B over group assignments (see ``cfmpfc.sqp.miqp``'s docstring).

    ``setup`` reuses the previous ticks' group row blocks (``SetupCache``); ``solve`` costs
    one DAQP call per node plus a handful of numpy calls per expanded node."""

    name = "bnb"

    @staticmethod
    def available() -> bool:
        try:
            import daqp  # noqa: F401
            return True
        except ImportError:
            return False

    def __init__(self, settings: BnbSettings | None = None):
        self.settings = settings or BnbSettings()
        self._bad = None
        self._red = None
        self._failed = 0   # node QPs of the last solve that failed in both QP solvers
        self._cache = SetupCache()

    def setup(self, problem: MiqpProblem) -> None:
        t0 = time.perf_counter()
        self.problem = problem
        self._bad = check_problem(problem)
        self._red = None
        if self._bad is None:
            try:
                s = self.settings
                self._red = ReducedMiqp(problem, eliminate=s.condense, metric=s.metric_bounds,
                                        flat_reg=s.flat_reg, cache=self._cache)
                if not self._red.cq.consistent:
                    self._bad = (MiqpStatus.INFEASIBLE, "equality rows inconsistent")
            except (np.linalg.LinAlgError, ValueError) as e:
                self._bad = (MiqpStatus.NUMERICAL_ERROR, f"setup: {e}")
        self._setup_time = time.perf_counter() - t0

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        if self._bad is not None:
            r = failed_result(*self._bad, self.name, t0)
            r.timings["setup"] = self._setup_time
            return r
        s, red = self.settings, self._red
        G, ro, tol = len(red.groups), red.layout.rofs, s.primal_tol
        red.retries, self._failed = 0, 0
        nodes = qps = 1
        st, v, J = red.solve_node((-1,) * G, tol)
        t_root = time.perf_counter() - t0
        if st is not QpStatus.SOLVED:
            status = {QpStatus.INFEASIBLE: MiqpStatus.INFEASIBLE,
                      QpStatus.UNBOUNDED: MiqpStatus.UNBOUNDED}.get(st, MiqpStatus.NUMERICAL_ERROR)
            if status is MiqpStatus.UNBOUNDED:  # relaxation unbounded: fall back to enumeration
                return self._finish(*self._enumerate(), t0, t_root)
            return self._counted(failed_result(status, f"root relaxation: {st.value}", self.name, t0,
                                               nodes, qps))
        if G == 0:
            return self._finish(MiqpStatus.OPTIMAL, v, (), nodes, qps, t0, t_root)
        UB, best_v, best_a = np.inf, None, None
        cut = np.inf  # prune a bound at or above this: UB - (abs_gap + rel_gap |UB|)

        # incumbent: every group in the region nearest its relaxed point
        reg, inc = red.point(v)
        guess = tuple(int(reg[ro[g]:ro[g + 1]].argmin()) for g in range(G))
        st2, v2, J2 = red.solve_node(guess, tol)
        qps += 1
        if st2 is QpStatus.SOLVED:
            UB, best_v, best_a = J2, v2, guess
            cut = UB - (s.abs_gap + s.rel_gap * abs(UB))
        # global pre-pruning of regions by the root bound (one mask over every group's
        # regions); the incumbent's regions stay candidates
        alive = (J + inc) < cut
        if best_a is not None:
            alive[[ro[g] + best_a[g] for g in range(G)]] = True
        heap, counter = [], itertools.count()
        inf = np.inf

        def expand(a, v, J, reg, inc):
            """Push children of node (a, v, J); may close the node with a leaf."""
            nonlocal UB, best_v, best_a, qps, cut
            masked = np.where(alive, reg, inf)   # violation of each candidate region
            free, inside = [], {}
            for g in range(G):
                if a[g] >= 0:
                    continue
                seg = masked[ro[g]:ro[g + 1]]
                j = int(seg.argmin())
                m = float(seg[j])
                if m == inf:  # no candidate region left for this group
                    return
                if m <= s.feas_tol:
                    inside[g] = j
                free.append((g, m))
            if len(inside) == len(free):  # relaxation already feasible: its subtree is solved
                leaf = tuple(inside.get(g, a[g]) for g in range(G))
                st3, v3, J3 = red.solve_node(leaf, tol)
                qps += 1
                if st3 is QpStatus.SOLVED:
                    if J3 < UB:
                        UB, best_v, best_a = J3, v3, leaf
                        cut = UB - (s.abs_gap + s.rel_gap * abs(UB))
                    if J3 <= J + s.abs_gap + s.rel_gap * abs(J3):
                        return
            lbs = J + inc
            live = (lbs < cut) & alive
            best = None
            for g, m in free:  # branch on the group with fewest live children
                key = (int(np.count_nonzero(live[ro[g]:ro[g + 1]])), -m)
                if best is None or key < best[0]:
                    best = (key, g)
            g = best[1]
            kids = np.flatnonzero(live[ro[g]:ro[g + 1]])
            if kids.size == 0:
                return
            order = kids[np.argsort(reg[ro[g]:ro[g + 1]][kids], kind="stable")].tolist()
            lb = lbs[ro[g]:ro[g + 1]].tolist()
            for i in order:
                heapq.heappush(heap, (lb[i], next(counter), a[:g] + (i,) + a[g + 1:]))

        expand((-1,) * G, v, J, reg, inc)
        # the budget stops the search between nodes (the root and the first incumbent are
        # always solved); best first, the popped bound is the least open one
        limited, bound = None, np.inf
        deadline = None if s.time_limit is None else t0 + s.time_limit
        while heap:
            lb, _, a = heapq.heappop(heap)
            if lb >= cut:
                break
            if nodes >= s.max_nodes:
                limited, bound = MiqpStatus.NODE_LIMIT, lb
                break
            if deadline is not None and time.perf_counter() >= deadline:
                limited, bound = MiqpStatus.TIME_LIMIT, lb
                break
            st, v, Jn = red.solve_node(a, tol)
            nodes += 1
            qps += 1
            if st is not QpStatus.SOLVED:
                if st not in (QpStatus.INFEASIBLE, QpStatus.UNBOUNDED):
                    self._failed += 1  # its subtree is unexplored: no certificate
                continue
            if Jn >= cut:
                continue
            if min(a) >= 0:
                UB, best_v, best_a = Jn, v, a
                cut = UB - (s.abs_gap + s.rel_gap * abs(UB))
                continue
            expand(a, v, Jn, *red.point(v))
        if best_v is None:
            status = limited or (MiqpStatus.NUMERICAL_ERROR if self._failed else MiqpStatus.INFEASIBLE)
            msg = "budget spent before a feasible assignment" if limited else "no feasible assignment"
            r = failed_result(status, msg, self.name, t0, nodes, qps)
            return self._counted(dataclasses.replace(r, bound=bound if limited and not self._failed
                                                     else np.nan))
        r = self._finish(limited or MiqpStatus.OPTIMAL, best_v, best_a, nodes, qps, t0, t_root)
        if limited:
            # a failed node's subtree is unexplored: its bound is unknown, so is the global one
            lower = min(bound, cut) if not self._failed else np.nan
            r = dataclasses.replace(r, bound=lower, message=r.message or
                                    f"{limited.value}: incumbent after {nodes} nodes")
        return r

    def _enumerate(self):
        red, nodes, best = self._red, 0, (np.inf, None, None)
        for a in itertools.product(*[range(len(g.regions)) for g in self.problem.groups]):
            st, v, J = red.solve_node(a, self.settings.primal_tol)
            nodes += 1
            if st is QpStatus.SOLVED and J < best[0]:
                best = (J, v, a)
            elif st not in (QpStatus.SOLVED, QpStatus.INFEASIBLE, QpStatus.UNBOUNDED):
                self._failed += 1
        status = MiqpStatus.OPTIMAL if best[1] is not None else MiqpStatus.INFEASIBLE
        return status, best[1], best[2], nodes, nodes

    def _counted(self, r: MiqpResult) -> MiqpResult:
        """Attach the node-failure counts (and, with failures, the weaker status)."""
        retries = self._red.retries if self._red is not None else 0
        return dataclasses.replace(r, node_retries=retries, node_failures=self._failed)

    def _finish(self, status, v, a, nodes, qps, t0, t_root):
        t = {"setup": self._setup_time, "root": t_root}
        if v is None:
            return self._counted(MiqpResult(status, None, np.inf, None, nodes, qps, t, self.name))
        x = self._red.cq.to_x(v)
        t["total"] = time.perf_counter() - t0
        t["search"] = t["total"] - t_root
        msg = ""
        if self._failed and status is MiqpStatus.OPTIMAL:
            # a node QP failed in both solvers: the best point found is feasible, not certified
            status = MiqpStatus.SOLVED
            msg = f"{self._failed} node QP(s) failed numerically in DAQP and ProxSuite"
        return MiqpResult(status, x, self.problem.objective(x), np.asarray(a, int), nodes, qps, t,
                          self.name, msg, self._red.retries, self._failed)
