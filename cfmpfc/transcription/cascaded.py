"""Cascaded-fidelity MPFC (thesis 8.23): the whole-body NLP stitched to a step-to-step ALIP tail.

Composition, not a rewrite: :class:`CascadedNlp` owns a `WholeBodyNlp` (its variables,
rows, functions and per-tick numbers are used as they are) and appends

    z = [ z_wb | p_0 .. p_{N-1} (3 each) | x_c (4) | x^a_0 .. x^a_{S-1} (4 each) ]

with N footsteps in total (table D.1: 4), F = K h / (T_ss + T_ds) of them landing inside the
whole-body horizon (2 for K 16, h 0.05, 0.3 + 0.1 s) and S = N - F ALIP knots, x^a_s the
ALIP state at the end of the single stance on p_{F+s} (relative to it).

Footstep bookkeeping (sec. 8.3.2): p_0 is always the foot of the current single stance (in
double stance the foot that just landed), fixed to its measured position by three rows; the
touchdowns inside the horizon are always p_1 then p_2 = p_F, and since K h is a whole number
of gait cycles the stance point of the last knot is always p_F. The structure never changes
across ticks: touchdown rows exist for every knot and foot, each with the column of the one
footstep that can land there (p_n lands within the n-th K / F knots, since the horizon holds
F whole steps); a tick only writes values and bounds (inactive rows: infinite bounds, zero
coefficients). The gait's walking clock starts at t = 0 (no standing phase).

Rows added to the whole-body ones:
  stance    p_0 = measured stance-foot midpoint (toe/heel);
  touchdown toe z = heel z = p_n,z and toe-heel midpoint xy = p_n,xy at the knot foot n
            lands (8.20) -- this replaces the whole-body "height under the guess" rows at
            those knots (freed here), so p_n may move to a stone of another height;
  stitch    x_c = g(q_K, v_K, p_F) (8.21, 8.23g);
  alip_0    x^a_0 = exp(A T_rem) x_c (8.23h), T_rem from t_K to the end of the single stance
            on p_F (in double stance the remainder plus T_ss: the ALIP ignores double stance
            there, as eq. 8.23h does);
  s2s       x^a_{s+1} = A_s2s x^a_s + B_s2s (p_{F+s+1} - p_{F+s}) (8.23i), `AlipModel`;
  member    per footstep n >= 1: 3 identity rows, ``slots`` halfspace rows and a plane
            row: the convex restriction of p_n in P (8.23j) to the foothold chosen by the
            ADMM projection, written by :meth:`restrict` (rectangles as bounds on the
            identity rows; unused slots are padding: zero row, open bounds).
Costs added (sec. 5.1.1 with table D.3): ||Pi_k (x^a_s - d_k)||_Q for the ALIP knots (Q_N on
the last), ||p_{n+1} - p_n - dp*_n||_R for every step, as least-squares residuals.

The set-membership interface used by `cfmpfc.sqp.admm_sqp`: ``membership`` (step indices of
the footsteps and the row / nonzero slots), :meth:`group_points`, :meth:`restrict`.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cfmpfc.models.alip import AlipModel, Stance, VelocitySubspace, nominal_step
from cfmpfc.sqp.admm_sqp import Membership
from cfmpfc.sqp.sqp import NlpStructure, NlpValues
from cfmpfc.transcription.cascaded_functions import TD_AXIS, TD_ROWS, CascadedFunctions
from cfmpfc.transcription.cascaded_membership import FootholdRestriction
from cfmpfc.transcription.reference import GaitSettings
from cfmpfc.transcription.whole_body import WholeBodyNlp
from cfmpfc.transcription.whole_body_layout import (KIN_CON, CostWeights, RowBlocks,
                                                    WholeBodySettings)

INF = np.inf
# Stance width l: table D.1 prints 0.2 m; 0.15 m is the thesis's simulation value for ALIP
# MPFC (table B.4). With 0.2 the 23 cm beam (17 cm of footholds) pins one foot at an
# edge every step and the gait tilts off it (closed loop in MuJoCo, with the walker's
# start sway and lateral hold: tilted after 5.4 m; with 0.15: 3 of 3 starts cross, see
# the README); the nominal pose, path and steps all follow l.
STANCE_WIDTH = 0.15


def _default_whole_body() -> WholeBodySettings:
    weights = CostWeights()
    if "foothold" in {f.name for f in dataclasses.fields(CostWeights)}:
        weights = dataclasses.replace(weights, foothold=0.0)   # footstep variables instead
    return WholeBodySettings(gait=GaitSettings(t_start=0.0), weights=weights,
                             stance_width=STANCE_WIDTH)


@dataclass(frozen=True)
class CascadedSettings:
    """CF-MPFC problem. Defaults: thesis tables D.1 and D.3 (the stance width: ``STANCE_WIDTH``)."""

    footsteps: int = 4                       # N, the stance foot included
    Q: tuple = (4.0, 4.0, 4.0, 4.0)
    Q_N: tuple = (10.0, 10.0, 10.0, 10.0)
    R: tuple = (15.0, 15.0, 0.0)
    slots: int = 8                           # halfspace rows reserved per footstep
    whole_body: WholeBodySettings = field(default_factory=_default_whole_body)

    def __post_init__(self):
        for name, n in (("Q", 4), ("Q_N", 4), ("R", 3)):
            a = np.asarray(getattr(self, name), float)
            if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ValueError(f"CascadedSettings.{name}: expected {n} non-negative weights")
            object.__setattr__(self, name, tuple(float(x) for x in a))
        if not (isinstance(self.slots, int) and 3 <= self.slots <= 64):
            raise ValueError(f"CascadedSettings.slots: expected an int in [3, 64], got {self.slots!r}")
        g = self.whole_body.gait
        cycles = self.whole_body.knots * g.dt / (g.t_ss + g.t_ds)
        if abs(cycles - round(cycles)) > 1e-9 or round(cycles) < 1:
            raise ValueError("CascadedSettings.whole_body: K h must be a whole number of gait "
                             f"cycles (T_ss + T_ds), got {cycles:.3f}")
        if g.t_start != 0.0:
            raise ValueError("CascadedSettings.whole_body.gait.t_start: CF-MPFC plans walking "
                             "from t = 0 (expected 0)")
        if not (isinstance(self.footsteps, int) and round(cycles) + 1 <= self.footsteps <= 12):
            raise ValueError(f"CascadedSettings.footsteps: expected an int in "
                             f"[{round(cycles) + 1}, 12], got {self.footsteps!r}")

    @property
    def in_horizon(self) -> int:
        g = self.whole_body.gait
        return int(round(self.whole_body.knots * g.dt / (g.t_ss + g.t_ds)))


@dataclass
class CascadedPlan:
    """A plan unpacked: whole-body trajectory, footsteps, ALIP states, chosen footholds."""

    trajectory: object                      # whole_body.Trajectory
    footsteps: np.ndarray                   # (N, 3), p_0 the stance foot
    alip_c: np.ndarray                      # (4,) x_c at the last knot
    alip: np.ndarray                        # (S, 4)
    regions: tuple                          # per footstep n >= 1: foothold index or -1
    stance_foot: int                        # 0 left, 1 right: the foot of p_0
    step: int                               # gait step number of p_0


def stance_of(gait, t: float) -> tuple[int, int]:
    """(foot of p_0, step number of p_0) at gait time t >= 0 (walking clock, t_start 0)."""
    ph = gait.phase(t)
    return int(ph.stance), int(ph.index // 2)


class CascadedNlp(FootholdRestriction):
    """The NLP (8.23) of fixed structure; `update` writes one tick's numbers."""

    def __init__(self, cassie, terrain, settings: CascadedSettings | None = None,
                 wb_functions=None, functions: CascadedFunctions | None = None):
        t0 = time.perf_counter()
        self.settings = s = settings or CascadedSettings()
        self.cassie = cassie
        self.wb = WholeBodyNlp(cassie, terrain, s.whole_body, wb_functions)
        self.fn = functions or CascadedFunctions(cassie, s.whole_body.knots, s.whole_body.codegen)
        wb, K = self.wb, self.wb.K
        self.K, self.N, self.F = K, s.footsteps, s.in_horizon
        self.S = self.N - self.F
        N, S = self.N, self.S
        nz, nd = wb.n_var, wb.n_step
        self.Pz = nz + np.arange(3 * N).reshape(N, 3)
        self.Pd = nd + np.arange(3 * N).reshape(N, 3)
        self.XCz, self.XCd = nz + 3 * N + np.arange(4), nd + 3 * N + np.arange(4)
        self.XAz = nz + 3 * N + 4 + np.arange(4 * S).reshape(S, 4)
        self.XAd = nd + 3 * N + 4 + np.arange(4 * S).reshape(S, 4)
        self.n_var, self.n_step = nz + 3 * N + 4 + 4 * S, nd + 3 * N + 4 + 4 * S
        g = s.whole_body.gait
        q_nom = wb.nominal.q
        pin.centerOfMass(cassie.model, cassie.data, q_nom)
        feet = cassie.contact_positions(q_nom)
        height = float(cassie.data.com[0][2] - feet[:, 2].mean())
        self.alip_model = AlipModel(mass=cassie.total_mass, height=height)
        self.t_s2s = g.t_ss + g.t_ds
        self.A_s2s, self.B_s2s = self.alip_model.step_to_step(g.t_ss, g.t_ds)
        self.subspace = VelocitySubspace(self.A_s2s, self.B_s2s, self.t_s2s)
        self._build_structure()
        self.membership = Membership(self.Pd[1:], self.Pz[1:], self.c_member[0],
                                     np.arange(self.c_member[1].start, self.c_member[1].stop))
        self._wbv = NlpValues.allocate(wb.structure)
        self.footholds = None           # the candidate set `restrict` indexes into
        self.regions = None             # per footstep n >= 1 (None: membership rows off)
        self._init_membership()
        self.values_ready = False
        self.build_s = time.perf_counter() - t0

    # -- structure ----------------------------------------------------------------------
    def _build_structure(self):
        wb, K, N, F, S = self.wb, self.K, self.N, self.F, self.S
        ws = wb.structure
        res, con = RowBlocks(), RowBlocks()
        self.r_wb = res.add(ws.n_res, ws.res_rows, ws.res_cols)
        d4 = np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4)       # dense 4x4 row-major
        self.r_alip = [res.add(4, d4[0], self.XAd[k][d4[1]]) for k in range(S)]
        self.r_step = [res.add(2, [0, 0, 1, 1], [self.Pd[n, 0], self.Pd[n + 1, 0],
                                                 self.Pd[n, 1], self.Pd[n + 1, 1]])
                       for n in range(N - 1)]
        self.c_wb = con.add(ws.n_con, ws.con_rows, ws.con_cols)
        self.c_stance = con.add(3, np.arange(3), self.Pd[0])
        td = self.fn.families["td"]
        tr, tc = td.pattern
        rows = [tr + TD_ROWS * j for j in range(K)]
        cols = [wb.DQ[j + 1][tc] for j in range(K)]
        # knot j's touchdown (if any) is always footstep 1 + j F // K: the horizon holds F
        # whole steps, so each step's landing falls in its own K / F knots
        self._td_step = 1 + (np.arange(K) * F) // K
        prow = np.arange(TD_ROWS * K)
        pcol = self.Pd[np.repeat(self._td_step, TD_ROWS), np.tile(TD_AXIS, K)]
        self._td_fam_nnz = len(tr) * K
        self.c_td = con.add(TD_ROWS * K, np.r_[np.concatenate(rows), prow],
                            np.r_[np.concatenate(cols), pcol])
        st = self.fn.families["stitch"]
        sr, sc = st.pattern
        scol = np.r_[wb.DQ[K], wb.DV[K], self.Pd[F]][sc]
        self._st_nnz = len(sr)
        self.c_stitch = con.add(4, np.r_[sr, np.arange(4)], np.r_[scol, self.XCd])
        self.c_alip0 = con.add(4, np.r_[np.arange(4), d4[0]], np.r_[self.XAd[0], self.XCd[d4[1]]])
        d43 = np.repeat(np.arange(4), 3), np.tile(np.arange(3), 4)
        self.c_s2s = [con.add(4, np.r_[np.arange(4), d4[0], d43[0], d43[0]],
                              np.r_[self.XAd[k + 1], self.XAd[k][d4[1]], self.Pd[F + k + 1][d43[1]],
                                    self.Pd[F + k][d43[1]]]) for k in range(S - 1)]
        m = self.settings.slots + 4
        self.c_member = con.add(m * (N - 1), np.repeat(np.arange(m * (N - 1)), 3),
                                np.repeat(self.Pd[1:], m, axis=0).ravel())
        rr, rc = res.arrays()
        cr, cc = con.arrays()
        self.structure = NlpStructure(self.n_var, self.n_step, res.n, con.n, rr, rc, cr, cc)
        # constant Jacobian values
        self._const_C = np.zeros(con.nnz)
        self._const_C[self.c_stance[1]] = 1.0
        self._const_C[self.c_stitch[1].start + self._st_nnz:self.c_stitch[1].stop] = -1.0
        for k, sl in enumerate(self.c_s2s):
            B = self.B_s2s.ravel()
            self._const_C[sl[1]] = np.r_[np.ones(4), -self.A_s2s.ravel(), -B, B]
        self._alip_R = []
        Q, QN = np.array(self.settings.Q), np.array(self.settings.Q_N)
        for k in range(S):
            w = np.sqrt(2 * (QN if k == S - 1 else Q))
            self._alip_R.append(w[:, None] * self.subspace.projection(F + k))
        self._step_w = np.sqrt(2 * np.array(self.settings.R[:2]))

    @property
    def stages(self):
        """The stage-wise structure of the QP (`cfmpfc.transcription.stages`)."""
        from cfmpfc.transcription.stages import cascaded_stages
        return cascaded_stages(self)

    # -- per tick ------------------------------------------------------------------------
    def update(self, t: float, q0, v0, guess: np.ndarray) -> None:
        """Numbers of the solve at walking time t >= 0 from (q0, v0); ``guess`` the warm start."""
        wb, K, F = self.wb, self.K, self.F
        s = self.settings
        if not (np.isfinite(t) and t >= 0):
            raise ValueError(f"t: CF-MPFC needs a walking time >= 0, got {t!r}")
        wb.update(t, q0, v0, guess[:wb.n_var])
        self.t = float(t)
        contact = wb.contact
        land = contact[1:, [0, 2]] & ~contact[:-1, [0, 2]]                 # (K, foot)
        events = sorted(zip(*np.nonzero(land)))                           # (knot j, foot)
        self.touchdowns = [(int(j), int(f), n + 1) for n, (j, f) in enumerate(events) if n < F]
        # free the whole-body "height under the guess" rows at touchdowns: ours replace them
        for j, f, _ in self.touchdowns:
            for i in (2 * f, 2 * f + 1):
                r = wb.c_kin[0].start + KIN_CON * j + 12 + i
                wb.lo[r], wb.hi[r] = -INF, INF
        self.stance_foot, self.step = stance_of(wb.gait, t)
        pts = self.cassie.contact_positions(q0)
        self.p0 = pts[2 * self.stance_foot:2 * self.stance_foot + 2].mean(0)
        ph = wb.gait.phase(wb.times[-1] + 1e-9)
        g = s.whole_body.gait
        rem = ph.end - wb.times[-1] + (g.t_ss if ph.contact == (True, True) else 0.0)
        self.t_rem = float(rem)
        self.Ad_rem = self.alip_model.Ad(self.t_rem)
        vel = np.array(s.whole_body.velocity)
        self.nominal_steps = self._nominal_steps(self.stance_foot)
        self.alip_ref = np.array([self.subspace.offset(F + k, vel) for k in range(self.S)])
        # touchdown rows: bounds and the -1 on the landing footstep's column
        self._td_lo = np.full(K * TD_ROWS, -INF)
        self._td_hi = np.full(K * TD_ROWS, INF)
        self._td_pC = np.zeros(K * TD_ROWS)
        self._td_n = np.zeros(K * TD_ROWS, int)                            # 0: inactive
        for j, f, n in self.touchdowns:
            if n != self._td_step[j]:
                raise ValueError(f"touchdown of footstep {n} at knot {j + 1}: the structure "
                                 f"expects footstep {self._td_step[j]} there")
            rows = TD_ROWS * j + 4 * f + np.arange(4)
            self._td_lo[rows] = self._td_hi[rows] = 0.0
            self._td_n[rows] = n
            self._td_pC[rows] = -1.0
        self.values_ready = True

    def _nominal_steps(self, foot: int) -> np.ndarray:
        """(N - 1, 3) nominal steps p_{n+1} - p_n (eq. 5.4) from stance foot ``foot``."""
        s = self.settings.whole_body
        sigma = -1 if foot == 0 else 1                                    # Stance.LEFT = -1
        return np.array([nominal_step(np.array(s.velocity), self.t_s2s, s.stance_width,
                                      Stance(sigma * (-1) ** n)) for n in range(self.N - 1)])

    # -- evaluation ------------------------------------------------------------------------
    def evaluate(self, z: np.ndarray, out: NlpValues, derivatives: bool = True) -> None:
        if not self.values_ready:
            raise RuntimeError("CascadedNlp.update() must run before evaluate()")
        wb, K, F = self.wb, self.K, self.F
        wv = self._wbv
        wb.evaluate(z[:wb.n_var], wv, derivatives)
        out.r[self.r_wb[0]], out.c[self.c_wb[0]] = wv.r, wv.c
        out.lo[self.c_wb[0]], out.hi[self.c_wb[0]] = wv.lo, wv.hi
        P = z[self.Pz]
        xc, xa = z[self.XCz], z[self.XAz]
        Q = z[wb.zs[0]].reshape(K + 1, wb.nq).T
        V = z[wb.zs[1]].reshape(K + 1, wb.nv)
        r, c, lo, hi = out.r, out.c, out.lo, out.hi
        # residuals
        for k, sl in enumerate(self.r_alip):
            r[sl[0]] = self._alip_R[k] @ (xa[k] - self.alip_ref[k])
        for n, sl in enumerate(self.r_step):
            r[sl[0]] = self._step_w * (P[n + 1, :2] - P[n, :2] - self.nominal_steps[n, :2])
        # constraints
        c[self.c_stance[0]] = P[0]
        lo[self.c_stance[0]] = hi[self.c_stance[0]] = self.p0
        td = self.fn.families["td"]
        o = (td.call_jac if derivatives else td.call_value)(Q[:, 1:])
        active = self._td_n > 0
        pval = P[np.maximum(self._td_n, 1), np.tile(TD_AXIS, K)]
        c[self.c_td[0]] = np.where(active, o[0] - pval, 0.0)
        lo[self.c_td[0]], hi[self.c_td[0]] = self._td_lo, self._td_hi
        st = self.fn.families["stitch"]
        so = (st.call_jac if derivatives else st.call_value)(Q[:, K], V[K], P[F])
        c[self.c_stitch[0]] = so[0] - xc
        c[self.c_alip0[0]] = xa[0] - self.Ad_rem @ xc
        for k, sl in enumerate(self.c_s2s):
            c[sl[0]] = xa[k + 1] - self.A_s2s @ xa[k] - self.B_s2s @ (P[F + k + 1] - P[F + k])
        for sl in (self.c_stitch, self.c_alip0, *self.c_s2s):
            lo[sl[0]] = hi[sl[0]] = 0.0
        m = self.settings.slots + 4
        rows = self._mC.reshape(-1, 3)
        c[self.c_member[0]] = np.einsum("ri,ri->r", rows, np.repeat(P[1:], m, axis=0))
        lo[self.c_member[0]], hi[self.c_member[0]] = self._mlo, self._mhi
        if not derivatives:
            return
        out.R[self.r_wb[1]] = wv.R
        R = out.R
        for k, sl in enumerate(self.r_alip):
            R[sl[1]] = self._alip_R[k].ravel()
        for sl in self.r_step:
            w = self._step_w
            R[sl[1]] = [-w[0], w[0], -w[1], w[1]]
        C = out.C
        C[self.c_wb[1]] = wv.C
        C[self.c_stance[1]] = 1.0
        a = self.c_td[1].start
        C[a:a + self._td_fam_nnz] = np.where(active.reshape(K, TD_ROWS)[:, td.pattern[0]].ravel(),
                                             o[1], 0.0)
        C[a + self._td_fam_nnz:self.c_td[1].stop] = self._td_pC
        b = self.c_stitch[1].start
        C[b:b + self._st_nnz] = so[1]
        C[b + self._st_nnz:self.c_stitch[1].stop] = -1.0
        C[self.c_alip0[1]] = np.r_[np.ones(4), -self.Ad_rem.ravel()]
        for sl in self.c_s2s:
            C[sl[1]] = self._const_C[sl[1]]
        C[self.c_member[1]] = self._mC

    def retract(self, z: np.ndarray, dz: np.ndarray) -> np.ndarray:
        wb = self.wb
        out = np.empty_like(z)
        out[:wb.n_var] = wb.retract(z[:wb.n_var], dz[:wb.n_step])
        out[wb.n_var:] = z[wb.n_var:] + dz[wb.n_step:]
        return out

    # -- iterates --------------------------------------------------------------------------
    def complete(self, z_wb: np.ndarray, footsteps: np.ndarray) -> np.ndarray:
        """A full iterate from a whole-body iterate and footsteps: x_c, x^a by the stitching
        map and the ALIP tail (so those rows hold exactly)."""
        wb, K, F = self.wb, self.K, self.F
        z = np.zeros(self.n_var)
        z[:wb.n_var] = z_wb
        P = np.asarray(footsteps, float).reshape(self.N, 3)
        z[self.Pz] = P
        q = z_wb[wb.zs[0]].reshape(K + 1, wb.nq)[K]
        v = z_wb[wb.zs[1]].reshape(K + 1, wb.nv)[K]
        xc = np.array(self.fn.families["stitch"].call_value(q, v, P[F])[0]).copy()
        z[self.XCz] = xc
        x = self.Ad_rem @ xc
        for k in range(self.S):
            z[self.XAz[k]] = x
            if k + 1 < self.S:
                x = self.A_s2s @ x + self.B_s2s @ (P[F + k + 1] - P[F + k])
        return z

    def nominal_footsteps(self) -> np.ndarray:
        """p_0 measured, then the nominal steps (after `update`)."""
        P = np.zeros((self.N, 3))
        P[0] = self.p0
        for n in range(self.N - 1):
            P[n + 1] = P[n] + self.nominal_steps[n]
        return P

    def reference_guess(self) -> np.ndarray:
        return self.complete(self.wb.reference_guess(), self.nominal_footsteps())

    def unpack(self, z: np.ndarray) -> CascadedPlan:
        regions = self.regions if self.regions is not None else (-1,) * (self.N - 1)
        return CascadedPlan(self.wb.unpack(z[:self.wb.n_var]), z[self.Pz].copy(), z[self.XCz].copy(),
                            z[self.XAz].copy(), tuple(regions), self.stance_foot, self.step)

    def shift(self, plan: CascadedPlan, t: float) -> np.ndarray:
        """Warm start at time t from an earlier plan: whole-body states re-sampled, footsteps
        moved on by the steps taken since (the last one extended by a nominal step)."""
        z_wb = self.wb.shift(plan.trajectory, t)
        foot, step = stance_of(self.wb.gait, t)
        k = min(max(0, step - plan.step), self.N - 1)
        P = plan.footsteps.copy()
        if k:
            nominal = self._nominal_steps(foot)
            P = np.vstack([P[k:], np.zeros((k, 3))])
            for n in range(self.N - k, self.N):
                P[n] = P[n - 1] + nominal[n - 1]
        return self.complete(z_wb, P)

    def shift_duals(self, y: np.ndarray, knots: int) -> np.ndarray | None:
        """Multipliers moved on by ``knots`` knots: whole-body rows by the whole-body map
        (when it has one); the footstep, touchdown, stitching and ALIP rows start from zero
        (their meaning moves with the footstep indices, a stale guess misleads the QP)."""
        if y is None or len(y) != self.structure.n_con or not hasattr(self.wb, "shift_duals"):
            return None
        out = np.zeros(self.structure.n_con)
        n = self.wb.structure.n_con
        out[:n] = self.wb.shift_duals(np.asarray(y, float)[:n], knots)
        return out


def with_cost_weights(settings: CascadedSettings | None, **weights) -> CascadedSettings:
    """``settings`` (None: the defaults) with the whole-body `CostWeights` named replaced."""
    base = settings or CascadedSettings()
    wb = base.whole_body
    w = dataclasses.replace(wb.weights, **{k: float(v) for k, v in weights.items()})
    return dataclasses.replace(base, whole_body=dataclasses.replace(wb, weights=w))


def with_swing_midpoint(settings: CascadedSettings | None, weight: float) -> CascadedSettings:
    """``settings`` with the between-knot swing clearance at ``weight``
    (`CostWeights.swing_midpoint`)."""
    return with_cost_weights(settings, swing_midpoint=weight)


__all__ = ["CascadedNlp", "CascadedSettings", "CascadedPlan", "stance_of", "with_cost_weights",
           "with_swing_midpoint"]
