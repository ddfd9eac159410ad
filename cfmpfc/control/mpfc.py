"""The MPFC controller: stance state machine, timing bookkeeping, trust region, pruning.

The controller owns everything that persists across ticks (stance foot, last good plan,
trust-region centre); the problem object only turns one tick's numbers into QP data.
A failed or invalid solve never raises: the controller keeps its last good plan, shifts
it in time, and says so in :attr:`MpfcOutput.status` and ``fallback``.
"""
from __future__ import annotations

import enum
import time
from dataclasses import dataclass, replace

import numpy as np

from cfmpfc.models.alip import Stance, nominal_step
from cfmpfc.sqp import miqp
from cfmpfc.terrain import FootholdSet
from cfmpfc.transcription.alip_mpfc import AlipMpfcProblem, MpfcSettings, MpfcTick

# controller solver name -> cfmpfc.sqp.miqp solver name ("admm" is handled here)
SOLVERS = {"miqp": "bnb", "admm": None, "gurobi": "gurobi", "daqp_bnb": "daqp_bnb",
           "brute_force": "brute_force"}


class MpfcStatus(str, enum.Enum):
    SOLVED = "solved"
    DOUBLE_STANCE = "double_stance"      # solution ignored during double stance (fig. 5.2)
    SOLVE_FAILED = "solve_failed"        # solver returned no solution
    INVALID_INPUT = "invalid_input"      # NaN state, bad command, ...
    NO_FOOTHOLDS = "no_footholds"        # nothing steppable near the robot


@dataclass(frozen=True)
class ControllerSettings:
    mpfc: MpfcSettings = MpfcSettings()
    solver: str = "miqp"
    admm_iterations: int = 0
    admm_rho: float = 0.1
    admm_weight: tuple = (0.3, 1.0, 0.3)  # W^T W of eq. 8.9
    # A solve budget for solver "miqp" (our branch and bound), as a real-time user gives
    # Gurobi its NodeLimit / TimeLimit: when spent, the best incumbent found is the plan
    # (counted in ``stats["budget_limited"]``), and without one the tick falls back. None
    # (both): the exact search of BnbSettings' defaults, whose node cap is only a safety
    # net -- hitting it falls back, as it always did.
    miqp_max_nodes: int | None = None     # nodes (deterministic: the choice for sweeps)
    miqp_time_limit: float | None = None  # seconds of wall clock

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {sorted(SOLVERS)}, got {self.solver!r}")
        n = self.miqp_max_nodes
        if n is not None and not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
            raise ValueError(f"miqp_max_nodes: expected None or an integer >= 1, got {n!r}")
        t = self.miqp_time_limit
        if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool)
                                  and np.isfinite(t) and t > 0):
            raise ValueError(f"miqp_time_limit: expected None or a finite number of seconds > 0, got {t!r}")
        if self.miqp_budget and self.solver != "miqp":
            raise ValueError(f"miqp_max_nodes / miqp_time_limit: a budget of solver 'miqp' only, "
                             f"solver is {self.solver!r}")
        if not (isinstance(self.admm_iterations, int) and self.admm_iterations >= 0):
            raise ValueError(f"admm_iterations: expected an integer >= 0, got {self.admm_iterations!r}")
        if not self.admm_rho > 0:
            raise ValueError(f"admm_rho: must be positive, got {self.admm_rho}")
        w = np.asarray(self.admm_weight, float)
        if w.shape != (3,) or np.any(w <= 0):
            raise ValueError(f"admm_weight: expected 3 positive numbers, got {self.admm_weight!r}")

    @property
    def miqp_budget(self) -> bool:
        """A node or time budget is set: a budget-limited incumbent is a plan."""
        return self.miqp_max_nodes is not None or self.miqp_time_limit is not None


@dataclass
class MpfcOutput:
    """What the controller commands this tick."""

    next_footstep: np.ndarray
    t_remaining: float
    ankle_torque: float
    status: MpfcStatus
    fallback: bool
    footsteps: np.ndarray           # the whole planned footstep sequence (N, 3)
    solve_time: float = 0.0         # seconds spent in the solver this tick
    detail: str = ""


class MpfcController:
    """ALIP MPFC around a chosen solver, ticking at the caller's rate."""

    def __init__(self, footholds: FootholdSet, settings: ControllerSettings = ControllerSettings()):
        self.settings = settings
        self.problem = AlipMpfcProblem(settings.mpfc)
        self.footholds = footholds
        self._solver = _make_solver(settings)
        self.stance = Stance.LEFT
        self.p_stance = np.zeros(3)
        self._last: MpfcOutput | None = None
        self._last_t = 0.0
        self._pruned: tuple | None = None
        # budget_limited: ticks whose plan is a budget-limited incumbent (miqp_max_nodes,
        # miqp_time_limit); they also count as SOLVED in statuses
        self.stats = {"solves": 0, "fallbacks": 0, "crossover_relaxed": 0, "budget_limited": 0,
                      "statuses": {}}
        self.record_problems = False
        self.recorded: list = []

    # -- state machine -----------------------------------------------------------
    def reset(self, stance: Stance, p_stance) -> None:
        self.stance = Stance(stance)
        self.p_stance = np.asarray(p_stance, float).copy()
        self._last = None

    def touchdown(self, p_new) -> None:
        """The swing foot landed at ``p_new``: it becomes the stance foot."""
        self.stance = self.stance.other
        self.p_stance = np.asarray(p_new, float).copy()
        self._last = None

    def set_footholds(self, footholds: FootholdSet) -> None:
        self.footholds = footholds
        self._pruned = None

    def _candidates(self) -> FootholdSet:
        """Footholds near the stance foot; recomputed only when the foot or the set changes."""
        s = self.settings.mpfc
        key = tuple(self.p_stance)
        if self._pruned is None or self._pruned[0] != key:
            near = self.footholds.near(self.p_stance, s.foothold_radius, s.max_footholds)[0] \
                if len(self.footholds) else FootholdSet()
            self._pruned = (key, near)
        return self._pruned[1]

    # -- one tick -----------------------------------------------------------------
    def step(self, t_since_touchdown: float, x_c, v_des) -> MpfcOutput:
        s = self.settings.mpfc
        t = float(t_since_touchdown)
        t_nominal = s.t_s2s - t
        if t < s.t_ds and self._last is not None:
            return self._report(replace(self._last, status=MpfcStatus.DOUBLE_STANCE,
                                        t_remaining=max(self._last.t_remaining - (t - self._last_t), 0.0)), t)
        x_c = np.asarray(x_c, float)
        v_des = np.asarray(v_des, float)
        if x_c.shape != (4,) or not np.all(np.isfinite(x_c)) or v_des.shape[0] < 2 \
                or not np.all(np.isfinite(v_des)) or not np.isfinite(t):
            return self._fallback(t, MpfcStatus.INVALID_INPUT, "state or command is not finite")
        candidates = self._candidates()
        if len(candidates) == 0:
            return self._fallback(t, MpfcStatus.NO_FOOTHOLDS, "no foothold within reach")
        lo = max(s.t_ss_min + s.t_ds - t, 1e-3)
        hi = max(s.t_ss_max + s.t_ds - t, lo)
        t_nominal = float(np.clip(t_nominal, lo, hi))
        trust_center, radius = None, np.inf
        late = s.trust_region == "stance" or s.t_s2s - t <= s.t_ss_min
        if self._last is not None and not self._last.fallback and late:
            trust_center = self._last.next_footstep
            radius = max(t_nominal, s.trust_region_min)
        tick = MpfcTick(x_c, self.p_stance, self.stance, t_nominal, (lo, hi), v_des[:2],
                        candidates, trust_center, radius)
        result, elapsed = self._solve(tick)
        if result is None and trust_center is not None:
            tick.trust_center = None  # the trust region can cut off every foothold: drop it once
            result, more = self._solve(tick)
            elapsed += more
        if result is None and s.crossover_min < s.crossover_margin:
            # a foothold narrower than two margins (a perceived beam) leaves no room for the
            # preferred lateral gap between the feet: retry once with the least one
            tick.crossover_margin = s.crossover_min
            result, more = self._solve(tick)
            elapsed += more
            self.stats["crossover_relaxed"] += int(result is not None)
        self.stats["solves"] += 1
        if result is None:
            return self._fallback(t, MpfcStatus.SOLVE_FAILED, "solver found no solution", elapsed)
        z = self.problem.expand(result.x)
        steps = self.problem.footsteps(z)
        detail = ""
        if getattr(result, "budget_limited", False):
            self.stats["budget_limited"] += 1
            detail = f"{result.status.value}: incumbent after {result.nodes} nodes"
        out = MpfcOutput(steps[0].copy(), float(z[self.problem.layout.T]),
                         float(z[self.problem.layout.u]), MpfcStatus.SOLVED, False, steps, elapsed,
                         detail)
        self._last, self._last_t = out, t
        return self._report(out, t)

    def _solve(self, tick: MpfcTick):
        try:
            data = self.problem.update(tick)
        except ValueError:
            return None, 0.0
        if self.record_problems:
            self.recorded.append((data, tick))
        start = time.perf_counter()
        try:
            result = self._solver(data, tick)
        except Exception:  # a solver bug must not take the control loop down
            result = None
        elapsed = time.perf_counter() - start
        if result is None or result.x is None or not np.all(np.isfinite(result.x)):
            return None, elapsed
        return result, elapsed

    def _fallback(self, t: float, status: MpfcStatus, detail: str, elapsed: float = 0.0) -> MpfcOutput:
        self.stats["fallbacks"] += 1
        if self._last is not None:
            out = replace(self._last, status=status, fallback=True, detail=detail, solve_time=elapsed,
                          t_remaining=max(self._last.t_remaining - (t - self._last_t), 0.0))
        else:
            s = self.settings.mpfc
            step = self.p_stance + nominal_step([0.0, 0.0], s.t_s2s, s.step_width, self.stance)
            out = MpfcOutput(step, max(s.t_s2s - t, 0.0), 0.0, status, True, step[None, :],
                             elapsed, detail)
        return self._report(out, t)

    def _report(self, out: MpfcOutput, t: float) -> MpfcOutput:
        key = out.status.value
        self.stats["statuses"][key] = self.stats["statuses"].get(key, 0) + 1
        return out


def footstep_projector(footholds: FootholdSet, fallback_height: float, W: np.ndarray):
    """ADMM's set-membership step for ALIP MPFC: all footsteps onto the footholds (eq. 8.9).

    ALIP MPFC leaves footstep heights free in the relaxation (nothing costs them), so the
    height compared is the terrain's under each point (the stance foot's where there is
    none) rather than the relaxed value. Runs the compiled kernel of
    ``cfmpfc.control.footstep_projection`` (numpy where no C compiler exists).
    """
    from cfmpfc.control.footstep_projection import project_footsteps

    def project(points):
        return project_footsteps(footholds, points, W, fallback_height)
    return project


def _make_solver(settings: ControllerSettings):
    """A callable ``(problem data, tick) -> result with .ok and .x`` for the chosen solver."""
    name = settings.solver
    if name == "admm":
        from cfmpfc.sqp.admm import Admm, AdmmSettings

        admm = Admm(AdmmSettings(iterations=settings.admm_iterations, rho=settings.admm_rho,
                                 weights=tuple(settings.admm_weight)))
        W = np.diag(np.sqrt(settings.admm_weight))

        def solve_admm(data, tick):
            admm.setup(data)
            result = admm.solve(footstep_projector(tick.footholds, tick.p_stance[2], W))
            return result if result.status is miqp.MiqpStatus.SOLVED else None
        return solve_admm
    budget = settings.miqp_budget
    bnb = miqp.BnbSettings(max_nodes=settings.miqp_max_nodes or miqp.BnbSettings.max_nodes,
                           time_limit=settings.miqp_time_limit) if budget else None
    solver = miqp.make_miqp_solver(SOLVERS[name], bnb)
    if not solver.available():
        raise ValueError(f"solver: {name!r} is not installed here")
    S = miqp.MiqpStatus
    accepted = (S.OPTIMAL, *miqp.BUDGET_LIMITED) if budget else (S.OPTIMAL,)

    def solve_miqp(data, tick):
        solver.setup(data)
        result = solver.solve()
        # a budget-limited result without an incumbent has x None: the caller falls back
        return result if result.status in accepted else None
    return solve_miqp
