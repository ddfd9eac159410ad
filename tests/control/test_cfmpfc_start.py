"""The CF-MPFC walker's gait initiation in MuJoCo: in double stance the standing balance
sways the CoM onto the stepping-in-place orbit's lift-off state (`alip.orbit_start`), with
both feet loaded, and only then does the planner's cold start run at walking time zero."""
import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.control.cfmpfc import CfmpfcTick
from cfmpfc.control.cfmpfc_walker import CfmpfcWalker, CfmpfcWalkerSettings
from cfmpfc.models.alip import AlipModel, orbit_start
from cfmpfc.sim.runner import ClosedLoop, RunSettings
from cfmpfc.terrain import terrain as T
from cfmpfc.transcription.cascaded import CascadedPlan, CascadedSettings
from cfmpfc.transcription.whole_body_layout import Trajectory

pytest.importorskip("mujoco")


class StandingPlanner:
    """CfMpfc's interface: a standing plan from the tick's walking time, calls recorded."""

    def __init__(self, cassie):
        self.cassie, self.calls = cassie, []
        self.nlp = type("Nlp", (), {})()
        self.nlp.cassie = cassie
        self.nlp.wb = type("Wb", (), {})()
        self.nlp.settings = CascadedSettings()
        self.nlp.wb.settings = self.nlp.settings.whole_body
        self.nlp.alip_model = AlipModel(mass=cassie.total_mass, height=0.83)
        self.q = cassie.nominal_configuration()
        self.eq = cassie.static_equilibrium(self.q)

    def reset(self):
        pass

    def step(self, t, q, v, footholds, iterations=None):
        self.calls.append((t, np.array(q)))
        K = 16
        tr = Trajectory(t + 0.05 * np.arange(K + 1), np.tile(self.q, (K + 1, 1)),
                        np.zeros((K + 1, self.cassie.nv)), np.tile(self.eq.lambda_c, (K, 1)),
                        np.tile(self.eq.lambda_h, (K, 1)), np.tile(self.eq.u, (3, 1)),
                        np.ones((K + 1, 4), bool))
        plan = CascadedPlan(tr, np.zeros((4, 3)), np.zeros(4), np.zeros((2, 4)), (0, 0, 0), 0, 0)
        return CfmpfcTick("ok", plan, None, False, "")


def test_sway_reaches_the_orbit_start_with_both_feet_down():
    loop = ClosedLoop(T.flat(), RunSettings(duration=0.45, springs=False, stop_at_goal=False))
    cassie = loop.cassie
    planner = StandingPlanner(cassie)
    sway = 0.4
    walker = CfmpfcWalker(planner, cassie, CfmpfcWalkerSettings(start_sway_s=sway))
    rec = loop.run(walker)
    assert rec.meta["success"], rec.meta
    # no planning during the sway; the cold start at its end, at walking time zero
    t_first, q_first = planner.calls[0]
    assert t_first == 0.0
    i = int(np.searchsorted(rec.t, sway - 1e-9))
    np.testing.assert_allclose(q_first, rec.q[i], atol=1e-12)
    # both feet stay loaded (every toe and heel point) through the sway
    during = rec.t < sway
    assert np.all(rec.contact_forces[during][:, :, 2] > 1.0)
    # at lift-off: the CoM's lateral offset from the left foot and its velocity (orbit_start)
    y1, v1 = orbit_start(planner.nlp.alip_model, 0.3, 0.1,
                         planner.nlp.settings.whole_body.stance_width)
    q, v = rec.q[i], rec.v[i]
    data = cassie.model.createData()
    com = pin.centerOfMass(cassie.model, data, q, v)
    left = cassie.contact_positions(q)[:2].mean(0)
    y, vy = com[1] - left[1], data.vcom[0][1]
    y0 = -cassie.settings.stance_width / 2            # where it starts: between the feet
    assert abs(y - y1) < 0.015 and abs(y - y0) > abs(y1 - y0) / 2, (y, y1, y0)
    assert abs(vy - v1) < 0.03, (vy, v1)
    statuses = {rec.statuses[k] for k in rec.status_index[during]}
    assert statuses == {"ok"}
