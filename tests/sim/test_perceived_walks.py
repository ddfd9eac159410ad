"""Closed loops with perception and estimation (issue 14, item 3): ALIP MPFC + OSC on the
invariant EKF's state and the depth camera's footholds.

The beam and the 40 x 15 cm stairs are here; the bricks are not crossed yet (README,
"Perception and estimation in the loop"). The footholds' latency is fixed (10 ms,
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


@pytest.mark.slow
@pytest.mark.parametrize("estimation", [
    pytest.param(False, marks=pytest.mark.xfail(
        strict=True, reason="issue 14 target not met: from this start (the suite's pinned "
        "numerics) the robot tilts on the first tread down (8.6 s). From four starts 1 mm "
        "apart it crosses at 1 of 4 pinned and 3 of 4 unpinned, against 0 and 1 before a "
        "riser ahead in a wide gap kept the toe's clearance (README, 'Perception and "
        "estimation in the loop')")),
    True,
], ids=["true_state", "estimated"])
def test_perceived_40cm_stairs_are_crossed_up_and_down(estimation):
    """40 x 15 cm stairs, 4 up, a landing, 4 down, on perceived footholds: the perceived
    treads are 15-25 cm of the 40 (S3's band across each riser), which the walking
    controller's riser clearance must still see (``riser_gap``)."""
    from cfmpfc.sim.scenes import build_scene
    scene = build_scene("stairs40")
    source = perceived_source(True, estimation, latency="fixed", extra_latency_s=0.01)
    record, loop = run_scene(scene, source=source)
    assert record.success, record.meta["detail"]
    assert record.q[-1, 0] > 3.6                               # past the last step down
    margins = touchdown_margins(record, scene.terrain, loop.cassie)
    assert len(margins) >= 40
    assert all(m["steppable"] for m in margins), [m for m in margins if not m["steppable"]]
