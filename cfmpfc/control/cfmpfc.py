"""CF-MPFC controller: the real-time loop around `CascadedNlp` and `AdmmSqpSolver`.

Each tick ``step(t, q, v, footholds)``: validate the state and the footholds (non-finite
ones and ones with more halfspaces than the problem's row slots are dropped and reported;
only those within ``foothold_radius`` of the stance foot are candidates), shift the
previous plan to the new knot times (footsteps moved on by the steps taken) as the warm
start together with its shifted multipliers, run one real-time SQP iteration whose QP
step is algorithm 3 (solve, project onto the footholds in the W'W = diag(0.3, 1, 0.3)
norm, polish), and keep the plan.

Never raises: a bad state, no usable foothold, or a failed solve returns a status and the
previous plan (``used_previous_plan``), saying why in ``message``. The problem structure
never changes (fixed footstep variables and row slots), so a foothold set that changes
size between ticks only changes numbers.
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.control.whole_body_mpc import plan_state
from cfmpfc.sqp.admm_sqp import AdmmSqpSettings, AdmmSqpSolver, AdmmStep
from cfmpfc.sqp.sparse_qp import SparseQpSettings
from cfmpfc.sqp.sqp import SqpResult, SqpStatus
from cfmpfc.terrain import ConvexFoothold, FootholdSet
from cfmpfc.transcription.cascaded import CascadedNlp, CascadedPlan, stance_of

STATUSES = ("ok", "invalid_state", "invalid_footholds", "no_foothold", "solver_failed")
BACKENDS = ("osqp", "hpipm", "c")


@dataclass(frozen=True)
class CfmpfcSettings:
    """``iterations`` SQP iterations per tick (1: real-time iteration), ``first_iterations``
    on the cold start; ``foothold_radius`` [m] and ``max_footholds`` prune the candidates
    around the stance foot; ``limit_margin`` [rad] tolerated on measured joint angles."""

    iterations: int = 1
    first_iterations: int = 6
    foothold_radius: float = 2.0
    max_footholds: int = 40
    limit_margin: float = 0.02
    inside_tol: float = 2e-3
    solver: AdmmSqpSettings = field(default_factory=AdmmSqpSettings)
    backend: str = "osqp"       # QP backend of algorithm 3: "osqp" (``solver`` as given,
                                # real-time OSQP budgets) or "hpipm" (every QP exact:
                                # `cfmpfc.sqp.ocp_qp`, SparseQpSettings.exact); "c": the
                                # whole tick in the generated C solver (`cfmpfc.control.
                                # cfmpfc_c`, the OSQP path in C)
    c_library: str | None = None  # backend "c": a built libcfmpfc_solver.so or a package
                                  # directory (None: the committed codegen/cfmpfc)

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"CfmpfcSettings.backend: expected one of {BACKENDS}, got {self.backend!r}")
        if self.c_library is not None and not isinstance(self.c_library, (str, os.PathLike)):
            raise ValueError(f"CfmpfcSettings.c_library: expected a path or None, got {self.c_library!r}")
        for name in ("iterations", "first_iterations", "max_footholds"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"CfmpfcSettings.{name}: expected an int >= 1, got {v!r}")
        for name in ("foothold_radius", "limit_margin", "inside_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"CfmpfcSettings.{name}: expected >= 0, got {v!r}")

    def solver_settings(self) -> AdmmSqpSettings:
        """``solver`` with the backend applied: "hpipm" solves every QP of algorithm 3 to
        tolerance and polishes whenever step 1's footsteps are not members (a convex QP
        whose optimum satisfies the added rows keeps that optimum, so nothing is lost)."""
        if self.backend in ("osqp", "c"):
            return self.solver
        sq = dataclasses.replace(self.solver.sqp, qp=SparseQpSettings.exact())
        return dataclasses.replace(self.solver, sqp=sq, skip_polish_tol=1e-9)


@dataclass
class CfmpfcTick:
    """What one tick did: status, the plan in force (new or previous), solver details."""

    status: str
    plan: CascadedPlan | None
    sqp: SqpResult | None
    used_previous_plan: bool
    message: str = ""
    timings: dict = field(default_factory=dict)
    footholds_used: int = 0
    footholds_dropped: int = 0
    admm: AdmmStep | None = None
    footsteps_inside: bool | None = None


def _finite_foothold(f) -> bool:
    try:
        arrays = [np.asarray(f.normal, float), np.asarray(f.A, float), np.asarray(f.c, float),
                  np.asarray(f.offset, float)]
    except (TypeError, ValueError, AttributeError):
        return False
    return isinstance(f, ConvexFoothold) and all(np.all(np.isfinite(a)) for a in arrays)


class CfMpfc:
    """setup once, `step(t, q, v, footholds)` per control tick."""

    def __init__(self, nlp: CascadedNlp, settings: CfmpfcSettings | None = None):
        self.nlp = nlp
        self.settings = settings or CfmpfcSettings()
        self.solver = AdmmSqpSolver(nlp, self.settings.solver_settings())
        self._W = np.sqrt(np.asarray(self.settings.solver.admm.weights, float))
        self.plan: CascadedPlan | None = None
        self.footholds: FootholdSet | None = None
        self._candidate_set: FootholdSet | None = None
        self._valid_set: FootholdSet | None = None   # reused while the same footholds come in
        self._c = None                               # backend "c": the tick runs in C
        if self.settings.backend == "c":
            from cfmpfc.control.cfmpfc_c import CBackend
            self._c = CBackend(self, self.settings.c_library)

    def reset(self) -> None:
        self.plan = None
        if self._c is not None:
            self._c.reset()

    # -- checks ----------------------------------------------------------------------
    def _check_state(self, t, q, v) -> str:
        c = self.nlp.cassie
        if q.shape != (c.nq,) or v.shape != (c.nv,):
            return f"expected q ({c.nq},) and v ({c.nv},), got {q.shape}, {v.shape}"
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return "state contains NaN or inf"
        if abs(np.linalg.norm(q[3:7]) - 1) > 1e-3:
            return "base quaternion is not unit norm"
        if not (np.isfinite(t) and t >= 0):
            return f"walking time must be finite and >= 0, got {t!r}"
        m = self.settings.limit_margin
        bad = np.flatnonzero((q[7:] < c.q_lower - m) | (q[7:] > c.q_upper + m))
        if len(bad):
            return "measured joints outside their limits: " + ", ".join(c.joint_names[i] for i in bad)
        return ""

    def _candidates(self, footholds, stance_point) -> tuple[FootholdSet | None, int, str]:
        """(candidate set or None, number dropped, message)."""
        try:
            items = list(footholds)
        except TypeError:
            return None, 0, f"footholds: expected a FootholdSet, got {type(footholds).__name__}"
        slots = self.nlp.settings.slots
        good = [f for f in items if _finite_foothold(f) and np.asarray(f.A).shape[0] <= slots]
        dropped = len(items) - len(good)
        valid = self._valid_set                  # the same valid footholds as last tick:
        if valid is None or len(valid) != len(good) or not all(   # keep that set (cached
                a is b for a, b in zip(valid.footholds, good)):      # geometry)
            valid = self._valid_set = FootholdSet(good) if good else None
        if valid is None:
            return None, dropped, f"no valid foothold ({dropped} dropped: non-finite or > {slots} halfspaces)"
        near, _ = valid.near(stance_point, self.settings.foothold_radius,
                             self.settings.max_footholds)
        if len(near) == 0:
            return FootholdSet([]), dropped, (f"no foothold within {self.settings.foothold_radius} m "
                                              "of the stance foot")
        # the same footholds as last tick: keep that set, whose projection data are cached
        # (the previous set holds its footholds, so their ids cannot have been reused)
        prev = self._candidate_set
        if prev is not None and len(prev) == len(near) and all(
                a is b for a, b in zip(prev.footholds, near.footholds)):
            near = prev
        self._candidate_set = near
        return near, dropped, (f"dropped {dropped} invalid footholds" if dropped else "")

    # -- the tick --------------------------------------------------------------------
    def step(self, t: float, q, v, footholds, iterations: int | None = None) -> CfmpfcTick:
        """One control tick at walking time ``t``; never raises."""
        if self._c is not None:
            return self._c.step(t, q, v, footholds, iterations)
        t0 = time.perf_counter()

        def keep(status, msg, **kw):
            return CfmpfcTick(status, self.plan, kw.pop("sqp", None), self.plan is not None, msg,
                              {"total": time.perf_counter() - t0}, **kw)

        try:
            q = np.asarray(q, float).copy()
            v = np.asarray(v, float).copy()
            msg = self._check_state(t, q, v)
            if msg:
                return keep("invalid_state", msg)
            q[3:7] /= np.linalg.norm(q[3:7])
            nlp = self.nlp
            foot, _ = stance_of(nlp.wb.gait, t)
            pts = nlp.cassie.contact_positions(q)
            stance_point = pts[2 * foot:2 * foot + 2].mean(0)
            cands, dropped, fmsg = self._candidates(footholds, stance_point)
            if cands is None:
                return keep("invalid_footholds", fmsg, footholds_dropped=dropped)
            if len(cands) == 0:
                return keep("no_foothold", fmsg, footholds_dropped=dropped)
            nlp.footholds = cands
            nlp.restrict(None)
            self.solver.project = lambda points, fs=cands: fs.project_many(points, self._W)
            duals, n_it = None, iterations or self.settings.iterations
            if self.plan is None:
                wb = nlp.wb
                rough = np.zeros(nlp.n_var)
                rough[:wb.n_var] = wb.pack(np.tile(q, (wb.K + 1, 1)), np.tile(v, (wb.K + 1, 1)),
                                           np.zeros((wb.K, 12)), np.zeros((wb.K, 2)),
                                           np.zeros((wb.nt, wb.nu)))
                nlp.update(t, q, v, rough)
                guess = nlp.reference_guess()
                nlp.update(t, q, v, guess)
                n_it = iterations or self.settings.first_iterations
            else:
                guess = nlp.shift(self.plan, t)
                nlp.update(t, q, v, guess)
                passed = int(np.searchsorted(self.plan.trajectory.times, t + 1e-9) - 1)
                if self.solver.duals is not None:
                    duals = nlp.shift_duals(self.solver.duals, passed)
            t1 = time.perf_counter()
            res = self.solver.solve(guess, n_it, duals)
            info = self.solver.last
            timings = {"prepare": t1 - t0, **res.timings}
            if not res.status.ok and res.status is not SqpStatus.LINE_SEARCH_FAILED:
                timings["total_tick"] = time.perf_counter() - t0
                return CfmpfcTick("solver_failed", self.plan, res, self.plan is not None,
                                  f"SQP: {res.status.value} {res.message}".strip(), timings,
                                  len(cands), dropped, info)
            plan = nlp.unpack(res.z)
            inside = self._inside(plan)
            self.plan, self.footholds = plan, cands
            timings["total_tick"] = time.perf_counter() - t0
            status = "ok" if res.status.ok else "solver_failed"
            note = " ".join(x for x in (res.status.value, fmsg,
                                        "" if inside else "a footstep is outside its foothold") if x)
            return CfmpfcTick(status, plan, res, False, note, timings, len(cands), dropped, info,
                              inside)
        except Exception as exc:  # the control loop must never see an exception
            return keep("solver_failed", f"{type(exc).__name__}: {exc}")

    def _inside(self, plan: CascadedPlan) -> bool:
        fs = self.nlp.footholds
        for p, i in zip(plan.footsteps[1:], plan.regions):
            if i < 0 or fs[i].violation(p) > self.settings.inside_tol:
                return False
        return True


def plan_state_at(plan: CascadedPlan, model, t: float):
    """(q, v) of a plan's whole-body trajectory at time t."""
    return plan_state(plan.trajectory, model, t)


__all__ = ["BACKENDS", "CfMpfc", "CfmpfcSettings", "CfmpfcTick", "STATUSES", "plan_state_at"]
