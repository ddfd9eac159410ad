"""Whole-body costs (8.15-8.17) as least-squares residuals ``r`` with J = 1/2 |r|^2, so the
Gauss-Newton Hessian R'R is exact for them.

- orientation error via the log map, q and v against the references (8.24-8.25) with
  trapezoidal knot weights, the terminal cost folded into the last knot's weights;
- lambda and u against the stance references (linear residuals);
- the swing clearance alpha_k |max(0, phi_des - phi)|^2 against the terrain's signed
  distance phi (Jacobian grad(phi)' J_point, zero when clear), alpha_k decaying along the
  horizon;
- one term not in 8.15: an optional touchdown target (``CostWeights.foothold``, default
  0 = the thesis cost) pulling each landing foot half a stride ahead of the pelvis path. It
  stands in for the footstep variables of the cascaded problem (8.20), without which
  nothing in the whole-body cost asks for a stride: with the thesis cost alone the gait
  walks at about 75 % of the commanded speed.
- one more not in 8.15, on the same rows: while a foot swings, its y row holds a hinge
  ``|max(0, min_separation - side (y_swing - y_stance))|^2`` on the toe-heel midpoints
  (``CostWeights.separation``). Nothing else in 8.15 keeps the legs apart, and hip roll
  is nearly free (Q_q 0.01): approaching the 20 cm block's far edge the plans swung the
  foot across the stance foot's line (6 cm past it) and the tarsus met the edge.
- one more not in 8.16: the same clearance between the knots (``CostWeights.swing_midpoint``,
  0 = the thesis cost). The knots are 50 ms apart; a foot rising 30 cm onto a block moves
  ~10 cm between two of them, and the chord from a knot below the edge to one above the
  top, which the tracker follows, ran through the face while both knots kept their
  clearance. The point is the midpoint of the trapezoidal interpolation of intervals
  1..K-1 (interval 0 starts at the measured state), mapped to first order:
  (p_k + p_k+1)/2 + h_k/8 (J_k v_k - J_k+1 v_k+1), from q(t) = q_k + t v_k + t^2/(2 h_k)
  (v_k+1 - v_k). Its Jacobian spans both knots, so the Hessian couples two stages of the
  OCP form; `cfmpfc.sqp.ocp_qp` folds that block into stage k through the transition. A
  point extrapolated from the end knot alone, p_k+1 - h_k/2 J v_k+1, is stage-local, but
  the plan can move it by its choice of v_k+1 (it equals the forward Euler point from knot
  k): with it the closed loop fell at the 20 cm block from 12 of 12 starts. While the
  weight is 0 (the default) the rows have no columns at all: the thesis problem,
  unchanged. Off by default because it helps the blocks course past its 30 cm step up
  but made the beam fall (README, "CF-MPFC in closed loop").
- one more not in 8.16: the tarsi's clearance (``CostWeights.swing_shank``, 0 = the thesis
  cost) at every knot, both legs, ``|max(0, SHANK_CLEARANCE - phi)|^2`` at three points on
  each tarsus capsule's axis. The toe and heel points do not see the tarsus, which slopes
  up and back from the foot: stepping down a 27 cm stair tread, with the heel 7-9 cm past
  the edge, the swing or stance tarsus met the edge. While the weight is 0 (the default)
  the rows do not exist (the layout of the thesis problem and of the generated C solver).
  At 4000 the stairs were reached from 3 of 12 starts against 1 of 12 without (README).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from cfmpfc.models.symbolic import quat_conj_mul, quat_log
from cfmpfc.transcription.reference import base_path, clearance_profile
from cfmpfc.transcription.whole_body_layout import (D2_TO_PIN, D2V_TO_PIN, KIN_ROWS, POS0, VEL0,
                                                    family_pattern)


# three points on each tarsus capsule's axis [m, in the tarsus frame]: MuJoCo's capsule runs
# along x from 0.00 to 0.38 at y = -0.032 with radius 0.041 (cfmpfc.sim.mjcf)
SHANK_POINTS = ((0.18, -0.032, -0.002), (0.28, -0.032, -0.002), (0.377, -0.032, -0.002))
N_SHANK = 2 * len(SHANK_POINTS)                 # per knot, left then right
SHANK_CLEARANCE = 0.04      # of the axis from the walker's grown terrain (3 cm): 7 cm in all
_SHANK_FUNCTIONS: dict = {}


def shank_function(cassie):
    """CasADi q -> (positions (3 N_SHANK,), their derivative along the tangent (3 N_SHANK,
    nv)) of ``SHANK_POINTS`` on the left, then the right tarsus (built once per model)."""
    key = id(cassie.model)        # the entry holds the model: its id is not reused
    if key not in _SHANK_FUNCTIONS:
        from cfmpfc.models.symbolic import SymbolicModel
        sym = SymbolicModel(cassie.model)
        q = ca.SX.sym("q", sym.nq)
        pts = []
        for side in ("left", "right"):
            R, p = sym.frame_placement(q, f"{side}_tarsus")
            pts += [p + R @ ca.DM(list(x)) for x in SHANK_POINTS]
        pos = ca.vertcat(*pts)
        J = ca.jacobian(pos, q) @ ca.sparsify(sym.velocity_map(q))
        _SHANK_FUNCTIONS[key] = (cassie.model, ca.Function("shank", [q], [pos, J], {"cse": True}))
    return _SHANK_FUNCTIONS[key][1]


def cost_expression():
    """SX builder of the ``cost`` family: weighted orientation, q and v errors."""
    def cost(q, v, qref, vref, wo, wq, wv):
        ori = quat_log(quat_conj_mul(qref[3:7], q[3:7]))
        return ca.vertcat(wo * ori, wq * (q - qref), wv * (v - vref))
    return cost


class CostTerms:
    """Structure, per-tick weights and values of the residuals (a WholeBodyNlp part)."""

    def _cost_structure(self, res) -> None:
        K, nv, F, L = self.K, self.nv, self.fn.families, self.layout
        rows, cols = family_pattern(F["cost"], lambda j: np.r_[L.DQ[j], L.DV[j]])
        self.r_cost = res.add(F["cost"].rows * (K + 1), rows, cols)
        lin = np.r_[L.LC.ravel(), L.LH.ravel(), L.U.ravel()]
        self.r_lin = res.add(len(lin), np.arange(len(lin)), lin)
        kin = F["kin"]
        kr, kc = kin.pattern
        self._pos_cols = []          # per point: union of dq columns of its 3 position rows
        for i in range(4):
            sel = (kr >= POS0 + 3 * i) & (kr < POS0 + 3 + 3 * i) & (kc < nv)
            self._pos_cols.append(np.unique(kc[sel]))
        rr, rc = [], []
        for j in range(K):           # knots 1..K, points 0..3
            for i in range(4):
                rr.append(np.full(len(self._pos_cols[i]), 4 * j + i))
                rc.append(L.DQ[j + 1][self._pos_cols[i]])
        self.r_swing = res.add(4 * K, np.concatenate(rr), np.concatenate(rc))
        self._swing_gather = np.concatenate([(4 * j + i) * nv + self._pos_cols[i]
                                             for j in range(K) for i in range(4)])
        # x rows: the foot's own columns; y rows also carry the separation from the other foot
        own = [np.union1d(self._pos_cols[2 * f], self._pos_cols[2 * f + 1]) for f in range(2)]
        both = np.union1d(own[0], own[1])
        foot_cols = [[own[f], both] for f in range(2)]
        rr = [np.full(len(foot_cols[f][a]), 4 * j + 2 * f + a) for j in range(K) for f in range(2)
              for a in range(2)]
        rc = [L.DQ[j + 1][foot_cols[f][a]] for j in range(K) for f in range(2) for a in range(2)]
        self.r_foot = res.add(4 * K, np.concatenate(rr), np.concatenate(rc))
        self._foot_gather = np.concatenate([(4 * j + 2 * f + a) * nv + foot_cols[f][a]
                                            for j in range(K) for f in range(2) for a in range(2)])
        # between-knot clearance on interval j -> j+1 (j = 1..K-1): a point's position (dq)
        # and velocity (dq, dv) columns at both knots; no columns while it weighs nothing,
        # so the default problem keeps its knot-diagonal Hessian
        mid_cols = [np.union1d(self._pos_cols[i], kc[(kr >= VEL0 + 3 * i) & (kr < VEL0 + 3 + 3 * i)])
                    for i in range(4)]
        on = self.settings.weights.swing_midpoint > 0
        ends = (0, 1) if on else ()
        rr = [np.full(len(mid_cols[i]), 4 * (j - 1) + i) for j in range(1, K) for i in range(4)
              for e in ends]
        rc = [np.r_[L.DQ[j + e], L.DV[j + e]][mid_cols[i]] for j in range(1, K) for i in range(4)
              for e in ends]
        self.r_swing_mid = res.add(4 * (K - 1), np.concatenate(rr or [np.zeros(0, int)]),
                                   np.concatenate(rc or [np.zeros(0, int)]))
        # tarsus clearance at knots 1..K: rows only while it weighs something
        self._shank_on = self.settings.weights.swing_shank > 0
        if self._shank_on:
            f = shank_function(self.cassie)
            self._shank = f.map(K)
            jr, jc = f.sparsity_out(1).get_triplet()
            jr, jc = np.asarray(jr), np.asarray(jc)
            n = N_SHANK
            cols = [np.unique(jc[(jr >= 3 * i) & (jr < 3 * i + 3)]) for i in range(n)]
            rr = [np.full(len(cols[i]), n * j + i) for j in range(K) for i in range(n)]
            rc = [L.DQ[j + 1][cols[i]] for j in range(K) for i in range(n)]
            self.r_shank = res.add(n * K, np.concatenate(rr), np.concatenate(rc))
            self._shank_gather = np.concatenate([(n * j + i) * nv + cols[i]
                                                 for j in range(K) for i in range(n)])
        # gather index: ((4 (j - 1) + point) * 2 + end) * 2 nv + column of [dq; dv]
        self._mid_gather = np.concatenate([((4 * (j - 1) + i) * 2 + e) * 2 * nv + mid_cols[i]
                                           for j in range(1, K) for i in range(4) for e in ends]
                                          or [np.zeros(0, int)]).astype(np.int64)
        sel = kr >= VEL0
        self._kin_vel_src = (np.arange(kin.knots)[:, None] * len(kr) + np.flatnonzero(sel)[None]).ravel()
        self._kin_vel_dst = np.ravel_multi_index(
            (np.repeat(np.arange(kin.knots), sel.sum()), np.tile((kr[sel] - VEL0) // 3, kin.knots),
             np.tile((kr[sel] - VEL0) % 3, kin.knots), np.tile(kc[sel], kin.knots)), (K, 4, 3, 2 * nv))
        # dense scatter of the kin Jacobian's position rows: buffer index -> (j, i, axis, col)
        sel = (kr >= POS0) & (kr < VEL0) & (kc < nv)
        self._kin_pos_src = (np.arange(kin.knots)[:, None] * len(kr) + np.flatnonzero(sel)[None]).ravel()
        self._kin_pos_dst = np.ravel_multi_index(
            (np.repeat(np.arange(kin.knots), sel.sum()), np.tile((kr[sel] - POS0) // 3, kin.knots),
             np.tile((kr[sel] - POS0) % 3, kin.knots), np.tile(kc[sel], kin.knots)), (K, 4, 3, nv))

    def _cost_update(self, q0: np.ndarray) -> None:
        """References and weights of the tick set up by ``update`` (times, h, contact)."""
        s, K, nt, c = self.settings, self.K, self.nt, self.cassie
        w, times, h, contact = s.weights, self.times, self.h, self.contact
        # references (8.24-8.25)
        foot, t_anchor = self.gait.anchor_time(self.t)
        feet = c.contact_positions(q0).reshape(2, 2, 3).mean(1)
        half = s.stance_width / 2
        if foot < 0:
            anchor = feet.mean(0)
        else:
            anchor = feet[foot] + np.array([0.0, -half if foot == 0 else half, 0.0])
        ground = float(self.terrain.height_under(anchor[None])[0])
        base = base_path(times, anchor[:2], t_anchor, s.velocity, s.pelvis_height, ground,
                         from_rest=foot < 0)
        qref = np.tile(self.nominal.q, (K + 1, 1))
        qref[:, :3] = base
        qref[:, 3:7] = [0.0, 0.0, 0.0, 1.0]
        vref = np.zeros((K + 1, self.nv))
        moving = (times > t_anchor) if foot < 0 else np.ones(K + 1, bool)
        vref[:, :2] = np.where(moving[:, None], np.array(s.velocity)[None], 0.0)
        self.qref, self.vref = qref, vref
        # state weights: trapezoid, terminal cost on the last knot (8.17-8.18a)
        wk = np.r_[h[0] / 2, (h[:-1] + h[1:]) / 2, h[-1] / 2]
        pq, pqT = np.array(w.q)[D2_TO_PIN], np.array(w.q_T)[D2_TO_PIN]
        WO = 2 * wk[:, None] * np.array(w.quat)[None]
        WQ = 2 * wk[:, None] * pq[None]
        WV = 2 * wk[:, None] * np.array(w.v)[D2V_TO_PIN][None]
        WO[-1] += 2 * np.array(w.quat_T)
        WQ[-1] += 2 * pqT
        WV[-1] += 2 * np.array(w.v_T)[D2V_TO_PIN]
        self._cost_par = [qref.T, vref.T, np.sqrt(WO).T, np.sqrt(WQ).T, np.sqrt(WV).T]
        lh, lc, u = self.nominal.stance_references(contact[:K], self.motor_side)
        wl = np.array(w.lam)
        # lambda weights are given as (rods, points): match them to (lambda_c, lambda_h)
        s_lc = np.sqrt(2 * h[:, None] * wl[None, 2:])
        s_lh = np.sqrt(2 * h[:, None] * wl[None, :2])
        s_u = np.sqrt(2 * h[:nt, None] * np.array(w.u)[None])
        self._lin_ref = np.r_[lc.ravel(), lh.ravel(), u[:nt].ravel()]
        self._lin_s = np.r_[s_lc.ravel(), s_lh.ravel(), s_u.ravel()]
        # swing clearance (8.16): alpha_k decays along the horizon
        frac = self.gait.swing_fraction(times[1:])                       # (K, 2)
        phi_des = clearance_profile(frac, s.swing_height)[:, [0, 0, 1, 1]]
        alpha = s.swing_decay ** np.arange(1, K + 1)
        swinging = ~np.isnan(frac)[:, [0, 0, 1, 1]]
        self._phi_des = phi_des
        self._s_swing = np.where(swinging, np.sqrt(2 * wk[1:, None] * alpha[:, None] * w.swing), 0.0)
        # ... and at the midpoints of intervals 1..K-1, weighted by the interval
        frac = self.gait.swing_fraction((times[1:-1] + times[2:]) / 2)
        self._phi_mid = clearance_profile(frac, s.swing_height)[:, [0, 0, 1, 1]]
        alpha = s.swing_decay ** (np.arange(1, K) + 0.5)
        self._s_mid = np.where(~np.isnan(frac)[:, [0, 0, 1, 1]],
                               np.sqrt(2 * h[1:, None] * alpha[:, None] * w.swing_midpoint), 0.0)
        self._mid_on = bool(self._s_mid.any())
        self._s_shank = np.repeat(np.sqrt(2 * wk[1:] * w.swing_shank), N_SHANK)
        # touchdown target: half a stride ahead of the pelvis path, at the nominal width
        td = contact[1:, [0, 2]] & ~contact[:-1, [0, 2]]                  # (K, 2) feet
        stride = np.array(s.velocity) * (s.gait.t_ss + s.gait.t_ds) / 2
        target = np.zeros((K, 2, 2))
        for f, side in ((0, 1.0), (1, -1.0)):
            target[:, f] = base[1:, :2] + stride + np.array([0.0, side * half])
        self._foot_target = target.ravel()
        self._s_foot = np.repeat(np.where(td, np.sqrt(2 * w.foothold), 0.0), 2, 1).ravel()
        # lateral separation on the y rows of a swinging foot's knots (never a touchdown knot)
        swinging_foot = ~contact[1:, [0, 2]]
        self._s_sep = np.where(swinging_foot, np.sqrt(2 * wk[1:, None] * w.separation), 0.0)

    def _cost_evaluate(self, call, z, Q, V, kin_values, kin_jac, out, derivatives: bool) -> None:
        K, nv = self.K, self.nv
        r, R = out.r, out.R
        cr, cj = call("cost", Q, V, *self._cost_par)
        r[self.r_cost[0]] = cr
        lin = z[self.zs[2].start:]                  # [lambda_c | lambda_h | u], contiguous
        r[self.r_lin[0]] = self._lin_s * (lin - self._lin_ref)
        pos = kin_values.reshape(K, KIN_ROWS)[:, POS0:VEL0].reshape(K * 4, 3)
        phi, grad = self.terrain.distance(pos)
        psi = self._phi_des.ravel() - phi
        sw = self._s_swing.ravel() * (psi > 0)
        r[self.r_swing[0]] = sw * psi
        mid = pos.reshape(K, 2, 2, 3).mean(2)[..., :2].ravel()             # toe-heel midpoints
        rf = (self._s_foot * (mid - self._foot_target)).reshape(K, 2, 2)
        m = mid.reshape(K, 2, 2)
        hinge = self.settings.min_separation - (m[:, 0, 1] - m[:, 1, 1])      # (K,)
        self._sep = np.where(hinge[:, None] > 0, self._s_sep, 0.0)            # (K, foot)
        rf[:, :, 1] = np.where(self._s_sep > 0, self._sep * hinge[:, None], rf[:, :, 1])
        r[self.r_foot[0]] = rf.ravel()
        if self._shank_on:
            self._shank_evaluate(Q, out, derivatives)
        if not derivatives:
            self._midpoint_evaluate(pos, kin_values, kin_jac, None, out, False)
            return
        R[self.r_cost[1]] = cj
        R[self.r_lin[1]] = self._lin_s
        Jp = np.zeros(K * 4 * 3 * nv)
        Jp[self._kin_pos_dst] = kin_jac[self._kin_pos_src]
        rows = -(sw[:, None] * np.einsum("pa,pav->pv", grad, Jp.reshape(K * 4, 3, nv)))
        R[self.r_swing[1]] = rows.ravel()[self._swing_gather]
        self._midpoint_evaluate(pos, kin_values, kin_jac, Jp, out, True)
        Jm = Jp.reshape(K, 2, 2, 3, nv).mean(2)[:, :, :2]                   # (K, foot, xy, nv)
        Jf = self._s_foot.reshape(K, 2, 2, 1) * Jm
        # d(hinge) = -(J_left,y - J_right,y)
        Jsep = -self._sep[..., None] * (Jm[:, 0, 1] - Jm[:, 1, 1])[:, None, :]
        Jf[:, :, 1] = np.where(self._s_sep[..., None] > 0, Jsep, Jf[:, :, 1])
        R[self.r_foot[1]] = Jf.reshape(K * 4, nv).ravel()[self._foot_gather]

    def _shank_evaluate(self, Q, out, derivatives: bool) -> None:
        """The tarsus clearance rows (knots 1..K, N_SHANK points each)."""
        K, nv, n = self.K, self.nv, N_SHANK
        P, J = self._shank(np.asarray(Q)[:, 1:])
        phi, grad = self.terrain.distance(np.asarray(P).T.reshape(K * n, 3))
        psi = SHANK_CLEARANCE - phi
        sk = self._s_shank * (psi > 0)
        out.r[self.r_shank[0]] = sk * psi
        if derivatives:
            Jp = np.asarray(J).reshape(3 * n, K, nv).transpose(1, 0, 2).reshape(K * n, 3, nv)
            rows = -(sk[:, None] * np.einsum("pa,pav->pv", grad, Jp))
            out.R[self.r_shank[1]] = rows.ravel()[self._shank_gather]

    def _midpoint_evaluate(self, pos, kin_values, kin_jac, Jp, out, derivatives: bool) -> None:
        """The between-knot clearance rows; zero, and nothing computed, while they weigh
        nothing (the default, or no foot swinging in the horizon)."""
        K, nv = self.K, self.nv
        if not self._mid_on:
            out.r[self.r_swing_mid[0]] = 0.0
            if derivatives:
                out.R[self.r_swing_mid[1]] = 0.0
            return
        P, V = pos.reshape(K, 4, 3), kin_values.reshape(K, KIN_ROWS)[:, VEL0:].reshape(K, 4, 3)
        h8 = self.h[1:, None, None] / 8
        phi_m, grad_m = self.terrain.distance(((P[:-1] + P[1:]) / 2 + h8 * (V[:-1] - V[1:])).reshape(-1, 3))
        psi_m = self._phi_mid.ravel() - phi_m
        sm = self._s_mid.ravel() * (psi_m > 0)
        out.r[self.r_swing_mid[0]] = sm * psi_m
        if not derivatives:
            return
        Jv = np.zeros(K * 4 * 3 * 2 * nv)
        Jv[self._kin_vel_dst] = kin_jac[self._kin_vel_src]
        Jv, Jq = Jv.reshape(K, 4, 3, 2 * nv), Jp.reshape(K, 4, 3, nv)
        Jm = np.stack([h8[..., None] * Jv[:-1], -h8[..., None] * Jv[1:]], 2)  # (K-1, 4, end, 3, 2nv)
        Jm[..., :nv] += np.stack([Jq[:-1], Jq[1:]], 2) / 2
        rows = -(sm[:, None, None] * np.einsum("pa,peav->pev", grad_m, Jm.reshape(-1, 2, 3, 2 * nv)))
        out.R[self.r_swing_mid[1]] = rows.ravel()[self._mid_gather]


__all__ = ["CostTerms", "cost_expression"]
