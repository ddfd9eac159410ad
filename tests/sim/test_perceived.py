"""Perception and estimation in the loop (cfmpfc.sim.perceived): latency, faults, held maps."""
import itertools

import numpy as np
import pytest

from cfmpfc.control.protocol import WalkCommand
from cfmpfc.control.standing import StandingController
from cfmpfc.sim.perceived import Perceived, PerceivedSettings
from cfmpfc.sim.runner import ClosedLoop, Faults, RunSettings, TerrainChange
from cfmpfc.sim.sensing_faults import SensingFaults
from cfmpfc.terrain import Box, Terrain, flat


def ground_with_boxes():
    """Flat ground with a 15 cm box (60 x 60 cm) ahead of the robot."""
    ground = flat(length=6.0)
    ahead = Box([0.9, 0.0, 0.075], [0.6, 0.6, 0.15])
    return Terrain("box", (*ground.boxes, ahead), 4.0, floor_z=0.0)


class StepClock:
    """A CPU clock that advances ``step`` seconds at every reading."""

    def __init__(self, step):
        self.ticks = itertools.count()
        self.step = step

    def __call__(self):
        return next(self.ticks) * self.step


def stand(terrain, settings, seconds, clock=None, faults=Faults()):
    source = Perceived(settings, clock=clock) if clock else Perceived(settings)
    loop = ClosedLoop(terrain, RunSettings(duration=seconds, stop_at_goal=False, faults=faults),
                      source=source)
    record = loop.run(StandingController(loop.cassie))
    return source, record, loop


def test_footholds_take_effect_after_the_measured_perception_time():
    """Each frame's footholds reach the controller once its CPU time has passed in
    simulated time (and not before); with latency 'none' at the next control tick."""
    s = PerceivedSettings(controller_state="ground_truth", perception_state="ground_truth")
    source, record, _ = stand(flat(), s, 0.3, clock=StepClock(0.02))
    assert record.meta["reason"] == "duration"
    cpu = np.array([f["cpu_s"] for f in source.frames])
    assert np.allclose(cpu, 0.02)                     # one clock step per perception cycle
    delays = np.array([b - a for a, b, _ in source.deliveries])
    assert delays[0] == 0.0      # the frame taken at reset: the robot waited for it
    delays = delays[1:]
    assert len(delays) >= 8
    tick = 1e-3                                       # the standing controller's period
    assert np.all(delays >= 0.02 - 1e-9) and np.all(delays <= 0.02 + tick + 1e-9)
    report = record.meta["source"]
    assert report["delivery_latency_ms"]["median"] == pytest.approx(20.0, abs=1.0)

    s_now = PerceivedSettings(controller_state="ground_truth", perception_state="ground_truth",
                              latency="none")
    source, _, _ = stand(flat(), s_now, 0.2, clock=StepClock(0.02))
    delays = np.array([b - a for a, b, _ in source.deliveries])[1:]
    assert np.all(delays <= tick + 1e-9)


def test_perceived_footholds_and_map_match_the_terrain():
    """Standing in front of a 15 cm box: the map shows it, the footholds hold the ground
    and the box top at their true heights, and the map's terrain query is a signed
    distance that is zero on the box top."""
    s = PerceivedSettings(controller_state="ground_truth", perception_state="ground_truth")
    source, record, loop = stand(ground_with_boxes(), s, 0.4)
    meas = source.measure(0.4, loop.sim, WalkCommand())
    heights = sorted(round(float(f.height_at(f.centroid[:2])), 2) for f in meas.footholds)
    assert any(abs(h) < 0.02 for h in heights)
    assert any(abs(h - 0.15) < 0.02 for h in heights)
    phi, grad = meas.terrain.distance(np.array([[0.9, 0.0, 0.15 + 0.10]]))
    assert phi[0] == pytest.approx(0.10, abs=0.02) and grad[0, 2] > 0.9
    assert meas.extras["footstep_height"]([0.9, 0.0]) == pytest.approx(0.15, abs=0.01)
    assert record.meta["source"]["counts"]["frame"]["ok"] == len(source.frames)


def test_depth_faults_hold_the_map_and_keep_the_last_footholds():
    faults = SensingFaults(depth_nan=((0.20, 0.30),), depth_blocked=((0.35, 0.45),),
                           depth_holes=((0.50, 0.60, 0.3),))
    s = PerceivedSettings(controller_state="ground_truth", perception_state="ground_truth",
                          faults=faults, snapshot_hz=0.0)
    source, record, _ = stand(ground_with_boxes(), s, 0.7)
    assert record.meta["reason"] == "duration"            # never an exception in the loop
    by_t = {round(f["t"], 4): f for f in source.frames}
    nan = [f for t, f in by_t.items() if 0.20 <= t < 0.30]
    blocked = [f for t, f in by_t.items() if 0.35 <= t < 0.45]
    holes = [f for t, f in by_t.items() if 0.50 <= t < 0.60]
    assert nan and all(f["status"] == "no_depth" for f in nan)
    assert blocked and all(f["status"] == "blocked_view" for f in blocked)
    assert holes and all(f["status"] == "ok" for f in holes)
    normal = [f["valid_fraction"] for t, f in by_t.items() if t < 0.2]
    assert max(f["valid_fraction"] for f in holes) < min(normal) - 0.1
    # a rejected frame delivers the previous footholds: same count, no new map
    assert all(f["footholds"] == nan[0]["footholds"] for f in nan + blocked)
    counts = record.meta["source"]["counts"]
    assert counts["faults"]["depth_nan"] == len(nan)
    assert counts["frame"]["no_depth"] == len(nan)
    assert counts["frame"]["blocked_view"] == len(blocked)


def map_height(emap, x, y):
    i = int(round(x / emap.resolution)) - emap.origin[0]
    j = int(round(y / emap.resolution)) - emap.origin[1]
    return emap.height[i, j]


def test_a_terrain_change_in_view_is_mapped_and_reported():
    """The box ahead sinks into the ground: the map follows and the frames report it."""
    changes = (TerrainChange(0.3, 1, (0.9, 0.0, -0.2), 0.01),)
    s = PerceivedSettings(controller_state="ground_truth", perception_state="ground_truth")
    source, record, loop = stand(ground_with_boxes(), s, 0.8,
                                 faults=Faults(terrain_changes=changes))
    assert record.meta["reason"] == "duration"
    gid = loop.sim.model.geom("terrain_box_1").id
    assert loop.sim.model.geom_pos[gid][2] == pytest.approx(-0.2)
    assert map_height(source.perception.map, 0.9, 0.0) == pytest.approx(0.0, abs=0.03)
    before = [f["changed_cells"] for f in source.frames if f["t"] < 0.3]
    after = [f["changed_cells"] for f in source.frames if f["t"] >= 0.3]
    assert max(before) <= 3 and max(after) > 10        # a stray cell of noise at most


@pytest.mark.slow
def test_walk_through_an_imu_dropout_a_false_contact_and_a_change_behind():
    """ALIP MPFC + OSC on the estimated state and perceived footholds: a 50 ms IMU
    dropout widens the covariance and the walk goes on; impact spikes on the swing
    foot do not enter the filter (the point moves); a box beside the path sinks once
    the robot has passed it and the map holds what it saw."""
    from cfmpfc.control.walking import WalkingController, WalkingSettings

    ground = flat(length=6.0)
    side = Box([0.5, 0.75, 0.075], [0.4, 0.4, 0.15])
    terrain = Terrain("side_box", (*ground.boxes, side), 4.0, floor_z=0.0)
    faults = SensingFaults(imu_dropout=((1.5, 1.55),),
                           false_contact=((2.0, 2.02), (2.15, 2.17), (2.3, 2.32)))
    source = Perceived(PerceivedSettings(faults=faults, latency="fixed", extra_latency_s=0.01))
    loop = ClosedLoop(terrain, RunSettings(duration=3.5, stop_at_goal=False, faults=Faults(
        terrain_changes=(TerrainChange(2.6, 1, (0.5, 0.75, -0.2), 0.01),))), source=source)
    controller = WalkingController(loop.cassie, WalkingSettings(foothold_margin=0.05))
    record = loop.run(controller)
    assert record.meta["reason"] == "duration", record.meta["detail"]
    report = record.meta["source"]
    counts = report["counts"]
    assert counts["faults"]["imu_dropout"] == 100              # 50 ms at 2 kHz
    assert counts["events"]["imu_dropout"] == 100
    assert counts["estimate"]["degraded"] >= 100
    t, cov = np.array(source.covariances).T
    before = cov[(t > 1.4) & (t < 1.5)].max()
    during = cov[(t >= 1.5) & (t < 1.56)].max()
    assert during > 3 * before                                  # widened, then recovers
    assert cov[(t > 2.6) & (t < 2.9)].max() < 2 * before
    spikes = counts["faults"]["false_contact"]
    assert spikes == 120
    moving = counts["events"].get("contact_moving", 0) + counts["events"].get("contact_rejected", 0)
    assert moving > 0
    e = np.array(source.errors)                     # t, position error, yaw error, |dv|
    t_e, dv = e[:, 0], e[:, 5]
    dropout = (t_e >= 1.5) & (t_e < 1.65)
    assert dv[dropout].max() < 0.3                  # grows while the IMU is out ...
    assert dv[(t_e >= 1.65) & (t_e < 1.8)].max() < 0.03     # ... and is gone 0.1 s after
    assert dv[~dropout].max() < 0.05                # the impact spikes change nothing
    x = record.q[-1, 0]
    assert x > 0.75                                             # past the box (0.3-0.7 m)
    assert map_height(source.perception.map, 0.5, 0.75) == pytest.approx(0.15, abs=0.02)


def test_a_box_that_is_not_in_the_plant_cannot_move():
    with pytest.raises(ValueError, match="terrain_changes"):
        ClosedLoop(flat(), RunSettings(faults=Faults(terrain_changes=(
            TerrainChange(0.1, 0, (0.0, 0.0, 1.0)),))))      # flush with the ground plane
    with pytest.raises(ValueError, match="box"):
        TerrainChange(0.1, -1, (0.0, 0.0, 1.0))


def test_settings_validate_naming_the_field():
    with pytest.raises(ValueError, match="footholds"):
        PerceivedSettings(footholds="radar")
    with pytest.raises(ValueError, match="controller_state"):
        PerceivedSettings(controller_state="guess")
    with pytest.raises(ValueError, match="estimator_every"):
        PerceivedSettings(estimator_every=0)
    with pytest.raises(ValueError, match="depth_holes"):
        SensingFaults(depth_holes=((0.0, 1.0, 2.0),))
