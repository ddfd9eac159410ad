"""ALIP MPFC, thesis problem (5.1), as dense QP data plus one foothold group per step.

Decision vector ``z`` (layout fixed at construction, see :class:`MpfcLayout`):

    x_0 .. x_N   ALIP states at the end of each stance (4 each; x_0 ends the current one)
    p_1 .. p_N   footsteps (3 each; p_0, the current stance foot, is a parameter)
    u            ankle torque during the current stance
    T            remaining duration of the current stance
    s_0 .. s_N   CoM soft-limit slacks (position, velocity) per state

Costs (sec. 5.1.1): subspace cost ``||Pi_n (x_n - d_n)||_Q`` for ``n = 1..N-1`` and
``Q_N`` at ``x_N`` (or the gait-tracking cost 5.10), step regularisation
``||dp_n - dp*_n||_R`` for every step ``n = 0..N-1`` (the thesis sums from 1; the next
step is regularised too so the relaxation stays well posed), ``w_T (T - T*)^2``,
``w_u u^2`` and ``soft_cost * ||s||^2``.

Constraints (5.1b-c, 5.1.3-5.1.4): timing-linearised initial state, step-to-step
dynamics, foothold membership (big-M rows of eq. 5.6 live in the solvers; here each
footstep's regions are given as H-form), CoM soft limits at touchdown and at stance
start, timing bounds, no crossover, ankle torque limit and the trust region on ``p_1``.

The structure (matrix sparsity, index layout) is built once; :meth:`update` only
writes numbers for the current tick. By default the states are eliminated before the
data reach a solver (``z = S w + s0``; the state block of the equality rows is constant,
so its inverse is computed once): the solvers then see a small inequality-only QP in the
footsteps, ``u``, ``T`` and the slacks. :meth:`expand` maps a solution back to ``z``.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from cfmpfc.models.alip import AlipModel, ResetDiscretisation, Stance, VelocitySubspace, gait_reference
from cfmpfc.sqp.miqp import Group, MiqpProblem, Region
from cfmpfc.terrain import FootholdSet

COSTS = ("subspace", "gait")
# When the trust region on p_1 (a box about the previous solve's p_1, radius the nominal
# time left in metres, sec. 5.1.4) applies: "thesis", once t_ss_min or less of the nominal
# single stance is left, as the thesis words it, so the first ticks of a stance choose p_1
# freely; "stance", from the second solve of a stance on, also in double stance (before
# 2026-12-24: there the touchdown tick's plan can pin p_1 to the stone it stands on, and
# the exact MIQP crossed 3 of 20 fields at d_min 35 cm against 19 of 20, README).
TRUST_REGIONS = ("thesis", "stance")


def _diag(name, values, n):
    arr = np.asarray(values, float)
    if arr.shape != (n,) or np.any(arr < 0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {n} non-negative diagonal entries, got {values!r}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class MpfcSettings:
    """MPFC parameters; defaults are the simulation column of thesis table B.1."""

    horizon: int = 2
    t_ss: float = 0.3
    t_ds: float = 0.1
    t_ss_min: float = 0.27
    t_ss_max: float = 0.33
    height: float = 0.85
    mass: float = 32.0
    step_width: float = 0.15
    w_T: float = 100.0
    w_u: float = 0.01
    u_max: float = 22.0
    Q: tuple = (10.0, 10.0, 5.0, 5.0)
    Q_N: tuple = (1000.0, 1000.0, 20.0, 20.0)
    R: tuple = (25.0, 25.0, 0.0)
    com_pos_limit: tuple = (0.4, 0.4)
    com_vel_limit: tuple = (2.5, 1.5)
    soft_cost: float = 1000.0
    big_m: float = 10.0
    crossover_margin: float = 0.04
    crossover_min: float = 0.04         # the margin a solve infeasible with the one above retries
    trust_region_min: float = 0.04
    trust_region: str = "thesis"        # when the box on p_1 applies: TRUST_REGIONS
    reset: str = "split"
    cost: str = "subspace"
    optimise_timing: bool = True
    foothold_radius: float = 1.5
    max_footholds: int = 20
    regularisation: float = 1e-6

    def __post_init__(self):
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 10):
            raise ValueError(f"horizon: expected an integer in 1..10, got {self.horizon!r}")
        for name in ("t_ss", "t_ds", "t_ss_min", "t_ss_max", "height", "mass", "u_max",
                     "soft_cost", "big_m", "foothold_radius"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive, got {v!r}")
        for name in ("step_width", "w_T", "w_u", "crossover_margin", "crossover_min",
                     "trust_region_min",
                     "regularisation"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be non-negative, got {v!r}")
        if not self.t_ss_min <= self.t_ss <= self.t_ss_max:
            raise ValueError(f"t_ss: nominal {self.t_ss} outside [t_ss_min, t_ss_max] = "
                             f"[{self.t_ss_min}, {self.t_ss_max}]")
        object.__setattr__(self, "Q", _diag("Q", self.Q, 4))
        object.__setattr__(self, "Q_N", _diag("Q_N", self.Q_N, 4))
        object.__setattr__(self, "R", _diag("R", self.R, 3))
        object.__setattr__(self, "com_pos_limit", _diag("com_pos_limit", self.com_pos_limit, 2))
        object.__setattr__(self, "com_vel_limit", _diag("com_vel_limit", self.com_vel_limit, 2))
        ResetDiscretisation(self.reset)  # raises ValueError on a bad name
        if self.cost not in COSTS:
            raise ValueError(f"cost: expected one of {COSTS}, got {self.cost!r}")
        if self.trust_region not in TRUST_REGIONS:
            raise ValueError(f"trust_region: expected one of {TRUST_REGIONS}, got "
                             f"{self.trust_region!r}")
        if not (isinstance(self.max_footholds, int) and self.max_footholds >= 1):
            raise ValueError(f"max_footholds: expected a positive integer, got {self.max_footholds!r}")

    @classmethod
    def from_dict(cls, data: dict) -> "MpfcSettings":
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"MpfcSettings: unknown field(s) {sorted(unknown)}")
        return cls(**data)

    @property
    def t_s2s(self) -> float:
        return self.t_ss + self.t_ds


@dataclass(frozen=True)
class MpfcLayout:
    """Index layout of the decision vector."""

    horizon: int

    @property
    def n_states(self) -> int:
        return self.horizon + 1

    def x(self, n: int) -> slice:
        return slice(4 * n, 4 * n + 4)

    def p(self, n: int) -> slice:
        """Footstep ``n`` for ``n = 1..N``."""
        start = 4 * self.n_states + 3 * (n - 1)
        return slice(start, start + 3)

    @property
    def u(self) -> int:
        return 4 * self.n_states + 3 * self.horizon

    @property
    def T(self) -> int:
        return self.u + 1

    def s(self, n: int) -> slice:
        start = self.T + 1 + 2 * n
        return slice(start, start + 2)

    @property
    def size(self) -> int:
        return self.T + 1 + 2 * self.n_states


@dataclass
class MpfcTick:
    """The numbers of one solve: what the controller measured and commands."""

    x_c: np.ndarray                 # current ALIP state (relative to the stance foot)
    p_stance: np.ndarray            # current stance foot position p_0
    stance: Stance                  # which foot is in stance
    t_nominal: float                # nominal remaining stance time T*
    t_bounds: tuple[float, float]   # bounds on T
    v_des: np.ndarray               # desired walking velocity (x, y)
    footholds: FootholdSet          # candidate footholds (already pruned)
    trust_center: np.ndarray | None = None   # previous p_1 solution, if any
    trust_radius: float = np.inf
    crossover_margin: float | None = None    # None: the settings' (a retry may relax it)


class AlipMpfcProblem:
    """Builds the MPFC QP once and refreshes its numbers every tick."""

    def __init__(self, settings: MpfcSettings = MpfcSettings(), condensed: bool = True):
        self.settings = s = settings
        self.condensed = condensed
        self.layout = L = MpfcLayout(s.horizon)
        self.model = AlipModel(mass=s.mass, height=s.height)
        self.A_s2s, self.B_s2s = self.model.step_to_step(s.t_ss, s.t_ds, s.reset)
        self.A_r, self.B_r = self.model.reset_map(s.t_ds, s.reset)
        self.subspace = VelocitySubspace(self.A_s2s, self.B_s2s, s.t_s2s)
        n = L.size
        self._build_rows()
        self._build_hessian()
        self.f = np.zeros(n)
        self._regions: dict = {}       # foothold -> Region (footholds are immutable)
        self._group_key: tuple | None = None
        self._group_cache: tuple = ()
        self._prepare_condensing()
        self._build_tick_maps()
        self.lb = np.full(n, -np.inf)
        self.ub = np.full(n, np.inf)

    # -- structure -------------------------------------------------------------
    def _build_rows(self) -> None:
        s, L = self.settings, self.layout
        N, n = s.horizon, L.size
        rows: list[np.ndarray] = []
        self._rows: dict[str, slice] = {}

        def add(name, block):
            start = sum(len(r) for r in rows)
            rows.append(np.atleast_2d(block))
            self._rows[name] = slice(start, start + len(np.atleast_2d(block)))

        # initial state: x_0 - a_T T - b_u u = c - a_T T*   (a_T, b_u filled per tick)
        blk = np.zeros((4, n))
        blk[:, L.x(0)] = np.eye(4)
        add("initial", blk)
        # dynamics: x_{n+1} - A x_n - B p_{n+1} + B p_n = 0 (p_0 term in the bound)
        for k in range(N):
            blk = np.zeros((4, n))
            blk[:, L.x(k + 1)] = np.eye(4)
            blk[:, L.x(k)] = -self.A_s2s
            blk[:, L.p(k + 1)] = -self.B_s2s
            if k > 0:
                blk[:, L.p(k)] = self.B_s2s
            add(f"dynamics{k}", blk)
        # CoM soft limits on every x_n (touchdown) and x_n^+ (stance start, n < N)
        mH = s.mass * s.height
        sel_pos = np.zeros((2, 4))
        sel_pos[0, 0] = sel_pos[1, 1] = 1.0
        sel_vel = np.zeros((2, 4))
        sel_vel[0, 3], sel_vel[1, 2] = 1 / mH, -1 / mH
        for k in range(L.n_states):
            for tag, M in (("td", np.eye(4)), ("start", self.A_r)):
                if tag == "start" and k == N:
                    continue
                for kind, sel, col in (("pos", sel_pos, 0), ("vel", sel_vel, 1)):
                    for sign in (1.0, -1.0):
                        blk = np.zeros((2, n))
                        blk[:, L.x(k)] = sign * sel @ M
                        if tag == "start":
                            # x^+ = A_r x + B_r (p_{k+1} - p_k)
                            blk[:, L.p(k + 1)] = sign * sel @ self.B_r
                            if k > 0:
                                blk[:, L.p(k)] = -sign * sel @ self.B_r
                        blk[:, L.s(k).start + col] = -1.0
                        add(f"soft_{tag}_{kind}_{k}_{int(sign)}", blk)
        # no crossover: sigma_k (p_{k+1,y} - p_{k,y}) >= margin (sign set per tick)
        for k in range(N):
            blk = np.zeros((1, n))
            blk[0, L.p(k + 1).start + 1] = 1.0
            if k > 0:
                blk[0, L.p(k).start + 1] = -1.0
            add(f"crossover{k}", blk)
        self.A = np.vstack(rows)
        self.lA = np.full(len(self.A), -np.inf)
        self.uA = np.full(len(self.A), np.inf)
        soft = [(name, r) for name, r in self._rows.items() if name.startswith("soft_")]
        self._soft_rows = np.concatenate([np.arange(r.start, r.stop) for _, r in soft])
        self._soft_limit = np.concatenate([
            np.array(s.com_pos_limit if name.split("_")[2] == "pos" else s.com_vel_limit)
            for name, _ in soft])
        # x^+ rows of the first stance carry -sign*sel@B_r p_0: it moves to the bound
        self._soft_p0 = np.concatenate([
            self.A[r, L.p(1)] if name.startswith("soft_start") and name.split("_")[3] == "0"
            else np.zeros((2, 3)) for name, r in soft])

    # -- numbers of one tick ---------------------------------------------------
    def update(self, tick: MpfcTick) -> MiqpProblem:
        """Write this tick's numbers and return the problem for a solver."""
        s, L = self.settings, self.layout
        x_c = np.asarray(tick.x_c, float)
        p0 = np.asarray(tick.p_stance, float)
        v_des = np.asarray(tick.v_des, float)[:2]
        for name, arr, shape in (("x_c", x_c, (4,)), ("p_stance", p0, (3,)), ("v_des", v_des, (2,))):
            if arr.shape != shape or not np.isfinite(arr).all():
                raise ValueError(f"{name}: expected {shape[0]} finite numbers, got {arr!r}")
        lo_T, hi_T = tick.t_bounds
        if not (np.isfinite(tick.t_nominal) and lo_T <= hi_T):
            raise ValueError(f"t_bounds: invalid timing {tick.t_bounds} around {tick.t_nominal}")
        if len(tick.footholds) == 0:
            raise ValueError("footholds: no candidate foothold near the robot")
        sigma = int(tick.stance)

        # initial state (5.1b): only the T and u columns and the right-hand side move
        c, a_T, b_u = self.model.timing_linearisation(x_c, tick.t_nominal)
        self._a_T, self._b_u = a_T, b_u
        r = self._rows["initial"]
        self.A[r, L.T] = -a_T
        self.A[r, L.u] = -b_u
        self.lA[r] = self.uA[r] = c - a_T * tick.t_nominal
        # first step's dynamics carry p_0 on the right-hand side
        r = self._rows["dynamics0"]
        self.lA[r] = self.uA[r] = -self.B_s2s @ p0
        # soft limits: "sign * value - slack <= limit", shifted by p_0 at the first stance start
        self.uA[self._soft_rows] = self._soft_limit + self._soft_p0 @ p0
        # crossover: sigma_k * dy_k >= margin with alternating stance
        signs = sigma * self._alternating
        rhs = np.zeros(s.horizon)
        rhs[0] = p0[1]
        margin = s.crossover_margin if tick.crossover_margin is None else tick.crossover_margin
        self.lA[self._cross_rows] = np.where(signs > 0, rhs + margin, -np.inf)
        self.uA[self._cross_rows] = np.where(signs > 0, np.inf, rhs - margin)
        # cost: f is linear in (v_des, p_0, T*, sigma), precomputed as one matrix; the constant
        # (the cost at z = 0) is quadratic in the same numbers
        theta = np.array([v_des[0], v_des[1], p0[0], p0[1], p0[2], tick.t_nominal, sigma])
        self.f = self._F @ theta
        self.constant = self._cost_constant(theta)
        # bounds
        self.lb[:] = self._lb0
        self.ub[:] = self._ub0
        if s.optimise_timing:
            self.lb[L.T], self.ub[L.T] = lo_T, hi_T
        else:
            self.lb[L.T] = self.ub[L.T] = tick.t_nominal
        if tick.trust_center is not None and np.isfinite(tick.trust_radius):
            c = np.asarray(tick.trust_center, float)[:2]
            i = L.p(1).start
            self.lb[i:i + 2] = c - tick.trust_radius
            self.ub[i:i + 2] = c + tick.trust_radius
        groups = self._groups(tuple(tick.footholds))
        if not self.condensed:
            return MiqpProblem(H=self.H, f=self.f.copy(), A=self.A.copy(), lA=self.lA.copy(),
                               uA=self.uA.copy(), lb=self.lb.copy(), ub=self.ub.copy(), groups=groups,
                               constant=self.constant)
        return self._condense(groups)

    # -- structured condensing ------------------------------------------------------
    def _prepare_condensing(self) -> None:
        """The states are affine in the other variables; the map's state block is constant."""
        L = self.layout
        eq = np.concatenate([np.arange(self._rows["initial"].start, self._rows["initial"].stop)]
                            + [np.arange(self._rows[f"dynamics{k}"].start, self._rows[f"dynamics{k}"].stop)
                               for k in range(self.settings.horizon)])
        self._eq_rows = eq
        self._in_rows = np.setdiff1d(np.arange(len(self.A)), eq)
        self._ix = np.arange(4 * L.n_states)           # states first in the layout
        self._iw = np.arange(4 * L.n_states, L.size)    # footsteps, u, T, slacks
        self._Ex_inv = np.linalg.inv(self.A[np.ix_(eq, self._ix)])  # I on the diagonal blocks
        self._S = np.zeros((L.size, len(self._iw)))
        self._S[self._iw, np.arange(len(self._iw))] = 1.0
        self._S[self._ix] = -self._Ex_inv @ self.A[np.ix_(eq, self._iw)]  # T, u columns per tick
        self._wT, self._wu = L.T - 4 * L.n_states, L.u - 4 * L.n_states

    def _condense(self, groups) -> MiqpProblem:
        """Eliminate the states: ``z = S w + s0`` with ``w`` the non-state variables."""
        eq, ix, iw = self._eq_rows, self._ix, self._iw
        S = self._S
        E0 = self._Ex_inv[:, :4]  # only the initial-state rows touch T and u
        S[ix, self._wT] = E0 @ self._a_T
        S[ix, self._wu] = E0 @ self._b_u
        s0 = np.zeros(self.layout.size)
        s0[ix] = self._Ex_inv @ self.uA[eq]
        self._s0 = s0
        HS = self.H @ S
        Hr = S.T @ HS
        Hs0 = self.H @ s0
        fr = S.T @ (Hs0 + self.f)
        A_in = self.A[self._in_rows]
        shift = A_in @ s0
        return MiqpProblem(H=0.5 * (Hr + Hr.T), f=fr, A=A_in @ S, lA=self.lA[self._in_rows] - shift,
                           uA=self.uA[self._in_rows] - shift, lb=self.lb[iw], ub=self.ub[iw],
                           groups=groups, constant=self.constant + s0 @ (0.5 * Hs0 + self.f))

    def expand(self, w: np.ndarray) -> np.ndarray:
        """The full decision vector from a solution of the last problem returned."""
        return w if not self.condensed else self._S @ w + self._s0

    def _groups(self, footholds: tuple) -> tuple:
        """One group per footstep over the candidate footholds, cached while they repeat."""
        if self._group_key != footholds:
            regions = []
            for f in footholds:
                if f not in self._regions:
                    self._regions[f] = Region(f.A, f.c, f.normal[None, :], np.array([f.offset]))
                regions.append(self._regions[f])
            L = self.layout
            shift = 4 * L.n_states if self.condensed else 0  # the states are eliminated
            self._group_cache = tuple(
                Group(tuple(range(L.p(k).start - shift, L.p(k).stop - shift)), tuple(regions))
                for k in range(1, self.settings.horizon + 1))
            self._group_key = footholds
        return self._group_cache

    def _build_hessian(self) -> None:
        """The Hessian depends on the settings only; ``f`` carries every tick's numbers."""
        s, L = self.settings, self.layout
        n = L.size
        H = np.diag(np.full(n, s.regularisation))
        self._state_weights = []
        for k in range(L.n_states):
            if s.cost == "subspace" and k == 0:
                self._state_weights.append(None)
                continue
            W = np.diag(s.Q_N if k == s.horizon else s.Q)
            if s.cost == "subspace":
                Pi = self.subspace.projection(k)
                W = Pi.T @ W @ Pi
            self._state_weights.append(W)
            H[L.x(k), L.x(k)] += 2 * W
        # footstep regularisation on dp_k = p_{k+1} - p_k (D_k z = dp_k, p_0 aside)
        R = np.diag(s.R)
        self._step_maps = []
        for k in range(s.horizon):
            D = np.zeros((3, n))
            D[:, L.p(k + 1)] = np.eye(3)
            if k > 0:
                D[:, L.p(k)] = -np.eye(3)
            self._step_maps.append(D)
            H += 2 * D.T @ R @ D
        H[L.u, L.u] += 2 * s.w_u
        H[L.T, L.T] += 2 * s.w_T
        for k in range(L.n_states):
            idx = L.s(k)
            H[idx, idx] += 2 * s.soft_cost * np.eye(2)
        self.H = H

    def _cost_term(self, v_des: np.ndarray, p0: np.ndarray, t_nominal: float, sigma: int) -> np.ndarray:
        """The linear cost term ``f`` from the thesis's formulas (used to build ``_F``)."""
        s, L = self.settings, self.layout
        f = np.zeros(L.size)
        steps = [np.array([v_des[0] * s.t_s2s, v_des[1] * s.t_s2s + sigma * (-1) ** k * s.step_width, 0.0])
                 for k in range(s.horizon + 1)]  # eq. 5.4 (as nominal_step, any sign)
        # state cost (solvers minimise 1/2 z'Hz + f'z, so (x-d)'W(x-d) gives f = -2 W d)
        for k, W in enumerate(self._state_weights):
            if W is None:
                continue
            if s.cost == "subspace":
                d = self.subspace.offset(k, v_des)
            else:
                nxt = steps[k + 1] if k < s.horizon else steps[k - 1]
                d = gait_reference(self.A_s2s, self.B_s2s, steps[k], nxt)
            f[L.x(k)] += -2 * W @ d
        R = np.diag(s.R)
        for k, D in enumerate(self._step_maps):
            offset = -steps[k] - (p0 if k == 0 else 0.0)
            f += 2 * D.T @ (R @ offset)
        f[L.T] += -2 * s.w_T * t_nominal
        return f

    def _cost_constant(self, theta: np.ndarray) -> float:
        """The cost at z = 0: ``theta' C theta`` with C from the same formulas as ``_F``."""
        return float(theta @ self._C @ theta)

    def _constant_term(self, v_des, p0, t_nominal, sigma) -> float:
        """The cost at z = 0 from the thesis's formulas (used to build ``_C``)."""
        s = self.settings
        steps = [np.array([v_des[0] * s.t_s2s, v_des[1] * s.t_s2s + sigma * (-1) ** k * s.step_width, 0.0])
                 for k in range(s.horizon + 1)]
        c = 0.0
        for k, W in enumerate(self._state_weights):
            if W is None:
                continue
            if s.cost == "subspace":
                d = self.subspace.offset(k, v_des)
            else:
                nxt = steps[k + 1] if k < s.horizon else steps[k - 1]
                d = gait_reference(self.A_s2s, self.B_s2s, steps[k], nxt)
            c += d @ W @ d
        R = np.diag(s.R)
        for k in range(s.horizon):
            offset = -steps[k] - (p0 if k == 0 else 0.0)
            c += offset @ R @ offset
        return c + s.w_T * t_nominal ** 2

    def _build_tick_maps(self) -> None:
        """What every tick reuses: ``f = F theta`` (f is linear in theta), bound templates."""
        s, L = self.settings, self.layout
        basis = np.eye(7)
        # theta = (v_x, v_y, p0_x, p0_y, p0_z, T*, sigma); sigma only scales the lateral offset,
        # so the map is linear in it as well (checked in the tests against _cost_term)
        self._F = np.column_stack([
            self._cost_term(e[0:2], e[2:5], e[5], 0) if i < 6 else
            self._cost_term(np.zeros(2), np.zeros(3), 0.0, 1) for i, e in enumerate(basis)])
        # the constant is a quadratic form in theta (sigma^2 = 1 folds into it exactly): its
        # symmetric matrix from the polarisation of the thesis formula over the basis
        term = lambda t: self._constant_term(t[0:2], t[2:5], t[5], t[6])  # noqa: E731
        q = [term(e) for e in basis]
        self._C = np.array([[q[i] if i == j else 0.5 * (term(basis[i] + basis[j]) - q[i] - q[j])
                             for j in range(7)] for i in range(7)])
        self._lb0 = np.full(L.size, -np.inf)
        self._ub0 = np.full(L.size, np.inf)
        self._lb0[L.u], self._ub0[L.u] = -s.u_max, s.u_max
        for k in range(L.n_states):
            self._lb0[L.s(k)] = 0.0
        self._cross_rows = np.array([self._rows[f"crossover{k}"].start for k in range(s.horizon)])
        for k in range(1, s.horizon):  # later steps' dynamics have a zero right-hand side
            r = self._rows[f"dynamics{k}"]
            self.lA[r] = self.uA[r] = 0.0
        self._alternating = (-1.0) ** np.arange(s.horizon)

    # -- reading a solution -------------------------------------------------------
    def footsteps(self, z: np.ndarray) -> np.ndarray:
        return np.array([z[self.layout.p(k)] for k in range(1, self.settings.horizon + 1)])

    def states(self, z: np.ndarray) -> np.ndarray:
        return np.array([z[self.layout.x(k)] for k in range(self.layout.n_states)])
