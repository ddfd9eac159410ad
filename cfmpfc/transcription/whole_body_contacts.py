"""Whole-body contact rows: no-slip (8.18e), rod velocities (8.18d), touchdown heights and
friction.

- no-slip J_c,i v = 0 for the stance feet and J_h v = 0 for the rods, knots 1..K (the
  measured x_0 is data, not a decision); 5 rows per foot: the toe's 3 and the heel's 2
  across the toe-heel axis (the sixth, along the axis, is implied by rigidity and would
  make the linearised rows rank deficient);
- touchdown: toe and heel heights equal the surface under them at the first contact knot
  (on flat ground the no-slip rows alone leave the landing height free);
- friction (mu 0.6): the inscribed pyramid |f_x|, |f_y| <= mu/sqrt(2) f_z, f_z >= 0, exact
  (linear) in the QP because forces are in world axes and surfaces are horizontal; off
  contact the same rows with slope -1 (|f_x|, |f_y| <= -f_z, f_z >= 0: f = 0), so no row
  changes type when the schedule moves (see ``cfmpfc.sqp.sparse_qp``, stable types).

The ``kin`` function family returns the no-slip and rod rows followed by the four contact
points' positions and world velocities; they also feed the swing-clearance (at the knots and
between them) and touchdown-target costs.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from cfmpfc.transcription.whole_body_layout import INF, KIN_CON, KIN_ROWS, POS0


def kinematics_expression(sym, cassie):
    """SX builder of the ``kin`` family: 10 no-slip rows, 2 rod rows, 4 x 3 positions, 4 x 3
    velocities."""
    cids = list(cassie.contact_frame_ids)
    loops = list(cassie.loop_frame_ids)

    def kin(q, v):
        vel = [ca.vertcat(*sym.frame_velocity(q, v, f))[:3] for f in cids]
        pos = [sym.frame_placement(q, f)[1] for f in cids]
        rows = []
        for foot in range(2):
            e = pos[2 * foot] - pos[2 * foot + 1]
            n1 = ca.cross(e, ca.DM([0.0, 0.0, 1.0]))
            n1 = n1 / ca.norm_2(n1)
            n2 = ca.cross(e, n1)
            n2 = n2 / ca.norm_2(n2)
            heel = vel[2 * foot + 1]
            rows += [vel[2 * foot], ca.dot(n1, heel), ca.dot(n2, heel)]
        for a, b in loops:
            d = sym.frame_placement(q, a)[1] - sym.frame_placement(q, b)[1]
            rel = ca.vertcat(*sym.frame_velocity(q, v, a))[:3] - \
                ca.vertcat(*sym.frame_velocity(q, v, b))[:3]
            rows.append(ca.dot(d, rel) / ca.norm_2(d))
        return ca.vertcat(*rows, *pos, *vel)

    return kin


class ContactRows:
    """Structure, bounds and values of the contact rows (a WholeBodyNlp part)."""

    def _kinematics_structure(self, con) -> None:
        """12 velocity rows + 4 heights per knot 1..K, gathered from the kin buffer."""
        K, L = self.K, self.layout
        kr, kc = self.fn.families["kin"].pattern
        keep_row = np.r_[np.arange(POS0), POS0 + 3 * np.arange(4) + 2]
        new_row = -np.ones(KIN_ROWS, int)
        new_row[keep_row] = np.arange(KIN_CON)
        sel = new_row[kr] >= 0
        self._kin_con_src = (np.arange(K)[:, None] * len(kr) + np.flatnonzero(sel)[None]).ravel()
        rows = np.concatenate([new_row[kr[sel]] + KIN_CON * j for j in range(K)])
        cols = np.concatenate([np.r_[L.DQ[j + 1], L.DV[j + 1]][kc[sel]] for j in range(K)])
        self.c_kin = con.add(KIN_CON * K, rows, cols)
        self._kin_val_rows = (np.arange(K)[:, None] * KIN_ROWS + keep_row[None]).ravel()

    def _friction_structure(self, con) -> None:
        K, L = self.K, self.layout
        m = self.settings.mu / np.sqrt(2)
        #   rows per point: fz, fx - m fz, -fx - m fz, fy - m fz, -fy - m fz
        fr = np.array([0, 1, 1, 2, 2, 3, 3, 4, 4])
        fc = np.array([2, 0, 2, 0, 2, 1, 2, 1, 2])
        self._fric_vals = np.array([1, 1, -m, -1, -m, 1, -m, -1, -m])
        frows = np.concatenate([fr + 5 * p for p in range(4 * K)])
        fcols = np.concatenate([L.LC.reshape(4 * K, 3)[p][fc] for p in range(4 * K)])
        self.c_fric = con.add(20 * K, frows, fcols)

    def _contact_constant_jacobian(self, C: np.ndarray) -> None:
        C[self.c_fric[1]] = np.tile(self._fric_vals, 4 * self.K)

    def _contact_bounds(self, lo: np.ndarray, hi: np.ndarray, guess: np.ndarray) -> None:
        """Rows active on the schedule ``self.contact``; touchdown heights are the surface
        under the warm start's feet."""
        K, contact, c = self.K, self.contact, self.cassie
        kin_lo = np.full((K, KIN_CON), -INF)
        kin_hi = np.full((K, KIN_CON), INF)
        act = np.repeat(contact[1:, [0, 2]], 5, 1)                      # 5 no-slip rows per foot
        kin_lo[:, :10] = np.where(act, 0.0, -INF)
        kin_hi[:, :10] = np.where(act, 0.0, INF)
        kin_lo[:, 10:12] = kin_hi[:, 10:12] = 0.0
        touchdown = contact[1:] & ~contact[:-1]                        # (K, 4)
        if touchdown.any():
            qg = guess[self.zs[0]].reshape(K + 1, self.nq)
            for j, i in zip(*np.nonzero(touchdown)):
                p = c.contact_positions(qg[j + 1])[i]
                kin_lo[j, 12 + i] = kin_hi[j, 12 + i] = self.terrain.height_under(p[None])[0]
        lo[self.c_kin[0]], hi[self.c_kin[0]] = kin_lo.ravel(), kin_hi.ravel()
        fl = np.full((K * 4, 5), -INF)
        fh = np.zeros((K * 4, 5))
        fl[:, 0], fh[:, 0] = 0.0, INF
        lo[self.c_fric[0]], hi[self.c_fric[0]] = fl.ravel(), fh.ravel()
        slope = np.where(contact[:K].ravel(), self.settings.mu / np.sqrt(2), -1.0)
        vals = np.tile(self._fric_vals, (4 * K, 1))
        vals[:, [2, 4, 6, 8]] = -slope[:, None]
        self._const_C[self.c_fric[1]] = vals.ravel()
        self._fric_slope = slope

    def _contact_evaluate(self, kin_values, kin_jac, LC, out, derivatives: bool) -> None:
        out.c[self.c_kin[0]] = kin_values[self._kin_val_rows]
        f = LC.T.reshape(4 * self.K, 3)
        fz = self._fric_slope * f[:, 2]
        out.c[self.c_fric[0]] = np.column_stack([f[:, 2], f[:, 0] - fz, -f[:, 0] - fz,
                                                 f[:, 1] - fz, -f[:, 1] - fz]).ravel()
        if derivatives:
            out.C[self.c_kin[1]] = kin_jac[self._kin_con_src]
            out.C[self.c_fric[1]] = self._const_C[self.c_fric[1]]


__all__ = ["ContactRows", "kinematics_expression"]
