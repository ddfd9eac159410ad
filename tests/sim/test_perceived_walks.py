"""Closed loops with perception and estimation (issue 14, item 3): ALIP MPFC + OSC on the
invariant EKF's state and the depth camera's footholds.

Only the beam is here: the 40 x 15 cm stairs are walked on ground truth (the slow test in
tests/control/test_walking.py) but not yet on perceived footholds, and the bricks not at
all (README, "Perception and estimation in the loop"). The footholds' latency is fixed (10 ms,
above the measured perception cycle) so that the outcome repeats: the perceived tread
(13-15 cm) is at the controller's limit, and a measured latency changes from run to run.
"""
import pytest

from cfmpfc.commands.sim.mpfc import perceived_source, run_scene
from cfmpfc.sim.margins import SOLE_RADIUS, touchdown_margins
from cfmpfc.sim.runner import CommandSchedule
from cfmpfc.sim.scenes import HEADING_GAIN, V_DES, Scene
from cfmpfc.terrain import beam


@pytest.mark.slow
@pytest.mark.parametrize("estimation", [False, True], ids=["true_state", "estimated"])
def test_perceived_35cm_beam_is_crossed(estimation):
    terrain = beam(3.0, 0.35)                       # the beam35 scene, 3 m of it
    scene = Scene("beam35_3m", terrain, CommandSchedule.constant(V_DES), 14.0, None, True,
                  HEADING_GAIN)
    source = perceived_source(True, estimation, latency="fixed", extra_latency_s=0.01)
    record, loop = run_scene(scene, source=source)
    assert record.success, record.meta["detail"]
    margins = touchdown_margins(record, terrain, loop.cassie)
    assert len(margins) >= 15
    assert all(m["margin"] >= -SOLE_RADIUS for m in margins)   # on the beam, every one
    src = record.meta["source"]
    assert src["counts"]["frame"].get("ok", 0) == src["frames"]
    if estimation:
        assert src["counts"]["estimate"] == {"ok": src["estimator_us"]["count"]}
        assert src["estimation"]["horizontal_drift_m"] < 0.1
