"""Perception and estimation in the loop (thesis ch. 7, fig. 7.1): a measurement source.

:class:`Perceived` is a ``MeasurementSource`` of the closed-loop runner. It sees the plant
through the robot's sensors instead of handing the controller the truth:

- **state**: the contact-aided invariant EKF (``cfmpfc.estimation``) on the pelvis IMU,
  the joint encoders and the foot forces (``MujocoSensors``), updated after every plant
  step (2 kHz; ``estimator_every`` > 1 runs it at a lower rate), from the true standing
  state at t = 0. Each consumer takes the estimate or the truth on its own
  (``controller_state``, ``perception_state``);
- **terrain**: the pelvis depth camera (``CameraRig``: a decimated RealSense D455 ray-cast
  in the plant's own MuJoCo scene, so it sees the terrain *and* the robot's legs) at
  ``camera_hz``; each frame is captured from the true camera pose, cleared of flying
  pixels (``cfmpfc.perception.depth_filter``: without it every edge loses 3-4 more
  cells, and the 35 cm beam shrinks to 13 cm of safe tread instead of 20), and fused into
  the robot-centric elevation map at the pose the perception consumer believes (leg crop,
  stance-foot drift correction), then LNV inpainting, S3 and the convex decomposition with
  table B.4's simulation parameters. Two readings of the table, both stated here: the
  safety margin's "kernel size 4 px" is the *size* of the elliptical erosion kernel, as in
  the reference implementation (``getStructuringElement(MORPH_ELLIPSE, (k, k))``), i.e.
  a radius of 2 px (5 cm; ``S3Settings.margin_px`` is a radius), which is what makes the
  thesis's 35 cm beam and 40 cm stairs traversable (15 cm of safe tread, as the ground
  truth's 23 cm beam and 27 cm stairs leave with their 4 cm margins); and the camera
  cannot see under the robot, so at reset the map is seeded with the feet's height within
  ``seed_radius`` of them (what the robot knows standing; LNV would otherwise fill that
  hole from the lowest neighbour, a pit beside a beam). Footholds beyond the leg's reach,
  more than ``max_step_height`` above or below the stance foot (the floor half a metre
  under a beam, which S3 rightly finds flat), are not delivered;
- **latency**: a frame's ``FootholdSet`` and terrain query take effect after the
  measured CPU time of that perception cycle (map update + pipeline, ``time.thread_time``:
  other processes' load does not count), through a realtime ``PlannerSchedule``; a cycle
  longer than the frame period delays the next frame (throttled by compute). The
  controller keeps the previous set meanwhile. A measured latency differs by a fraction
  of a millisecond from run to run, and a marginal walk with it: ``latency="fixed"``
  delays by ``extra_latency_s`` alone, for runs that must repeat (tests, sweeps);
- **footstep height lookup** (section 7.3): ``Measurement.extras["footstep_height"]``
  looks planned footsteps up on the smoothed, inpainted map; the walking controller
  puts that height on the swing-foot target;
- **terrain query**: ``Measurement.terrain`` is the map's signed-distance field
  (``cfmpfc.perception.sdf.ElevationMapDistance``, the ``TerrainQuery`` the box terrain
  also implements), for CF-MPFC's swing clearance.

Faults (``SensingFaults``) and every status are counted; nothing raises into the loop: a
rejected frame holds the map and keeps the last foothold set, an estimator problem is
its status (``degraded``, ``lost``) and the estimate goes on. ``report()`` summarises
frames, statuses, CPU times, delivery latencies, estimation errors against the truth
(drift of position and yaw, velocity error) and the estimator's cost; ``snapshots`` keep
the map, the safe mask and the footholds as the robot saw them for the replay.
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from cfmpfc.control.protocol import Measurement, PlannerSchedule, WalkCommand
from cfmpfc.estimation.estimator import CassieStateEstimator
from cfmpfc.estimation.lie import quat_xyzw_to_rot, yaw_of
from cfmpfc.estimation.sensors import NoisySensors
from cfmpfc.perception import grid
from cfmpfc.perception.depth_filter import drop_flying_pixels
from cfmpfc.perception.pipeline import Perception, Pipeline
from cfmpfc.perception.s3 import S3
from cfmpfc.perception.sdf import ElevationMapDistance
from cfmpfc.perception.sensor import DepthSensor, Scene
from cfmpfc.sim.camera_rig import CameraRig
from cfmpfc.sim.imu import MujocoSensors, TruthRecorder
from cfmpfc.sim.perceived_settings import (CAMERA_GROUPS, FOOTHOLD_SOURCES, STATE_SOURCES,
                                           PerceivedSettings)
from cfmpfc.terrain import FootholdSet
from cfmpfc.terrain.distance import TerrainDistance


@dataclass
class PerceivedFrame:
    """What one camera frame delivered: footholds, the map's terrain query, its status."""

    t_capture: float
    footholds: FootholdSet
    query: ElevationMapDistance | None
    status: str
    cpu_s: float
    delay_s: float = 0.0       # after capture, when it may take effect (compute + extra)


class Perceived:
    """The measurement source (module docstring). ``clock``: the CPU clock that measures
    a perception cycle (tests inject one)."""

    def __init__(self, settings: PerceivedSettings | None = None, clock=time.thread_time):
        self.settings = settings or PerceivedSettings()
        self.clock = clock
        self.sim = None

    # --- runner protocol ----------------------------------------------------------------
    def reset(self, sim, terrain) -> None:
        s = self.settings
        self.sim, self.cassie = sim, sim.cassie
        self.truth_terrain = TerrainDistance(terrain)
        self.truth_footholds = terrain.footholds
        self.rig = CameraRig(self.cassie, s.mount)
        rng = np.random.default_rng(s.seed)
        self._rng_faults = np.random.default_rng(s.seed + 1)
        scene = Scene(sim.model, sim.data, geomgroup=CAMERA_GROUPS,
                      bodyexclude=int(sim.model.body("pelvis").id))
        self.camera = DepthSensor(scene, s.sensor, rng)
        start = np.asarray(getattr(terrain, "start", np.zeros(3)), float)
        self.perception = Perception(s.mapping, Pipeline(S3(s.s3), decomposition=s.decomposition),
                                     center_xy=start[:2])
        q, v = sim.state()
        self._seed_map(q)
        self.schedule = PlannerSchedule(s.camera_hz, "ideal" if s.latency == "none"
                                        else "realtime")
        self.estimator = self.sensors = None
        if s.estimating:
            self.estimator = CassieStateEstimator(s.estimator, self.cassie)
            self.estimator.reset(sim.time, q, v, sim.contact_forces()[:, 2]
                                 > s.estimator.contact.thresholds[0])
            self.sensors = MujocoSensors(sim, s.noise, rng)
            self.sensors.noise = NoisySensors(s.noise, rng, s.estimator_every * sim.timestep)
        self.truth = TruthRecorder(sim) if s.record_truth else None
        self.estimate = None
        self._steps = 0
        self._last_good_frame = -math.inf
        self._last_frame: PerceivedFrame | None = None
        self._next_snapshot = 0.0
        self._next_sample = 0.0
        self.frames: list[dict] = []
        self.snapshots: list[dict] = []
        self.deliveries: list[tuple[float, float, float]] = []  # (t_capture, t_in_force, delay)
        self._in_force_id = None
        self.counts = {"frame": Counter(), "estimate": Counter(), "events": Counter(),
                       "faults": Counter(), "errors": Counter()}
        self._estimate_cost: list[float] = []
        self.errors: list[tuple] = []          # (t, position error (3), yaw error, |dv|)
        self.covariances: list[tuple] = []      # (t, trace of the IMU velocity covariance)
        self._last_measurement = None
        self._first = None
        if s.footholds == "perception":         # the standing robot's first frame, there
            self._frame(sim.time)               # before it starts (it waited for it)
            self._first = self._last_frame
            if self._first is not None:
                self._first.delay_s = 0.0           # in force at once

    def observe(self, t: float, sim) -> None:
        """After every plant step: the estimator, the camera when a frame is due."""
        try:
            self._steps += 1
            if self.truth is not None:
                self.truth.sample()
            if self.estimator is not None:
                reading = self.sensors.read()
                if self._steps % self.settings.estimator_every == 0:
                    self._estimate(t, reading)
            if self.settings.footholds == "perception" and self.schedule.due(t):
                self._frame(t)
            if t >= self._next_sample - 1e-12:
                self._next_sample = t + 0.01
                self._sample_errors(t)
        except Exception as exc:  # noqa: BLE001 - the loop never sees an exception
            self.counts["errors"][f"observe: {type(exc).__name__}: {exc}"] += 1

    def measure(self, t: float, sim, command: WalkCommand) -> Measurement:
        try:
            return self._measure(t, sim, command)
        except Exception as exc:  # noqa: BLE001
            self.counts["errors"][f"measure: {type(exc).__name__}: {exc}"] += 1
            if self._last_measurement is not None:
                m = self._last_measurement
                return Measurement(t, m.q, m.v, command, m.footholds, m.terrain,
                                   m.contact_forces, m.source, dict(m.extras))
            q, v = sim.state()
            return Measurement(t, q, v, command, FootholdSet(), None, None, "source_error")

    # --- the consumers' views -----------------------------------------------------------
    def _state(self, consumer: str):
        """(q, v, source) the consumer takes."""
        if getattr(self.settings, consumer) == "estimated" and self.estimate is not None:
            return self.estimate.q, self.estimate.v, "estimated"
        q, v = self.sim.state()
        return q, v, "ground_truth"

    def _contacts(self, consumer: str):
        if getattr(self.settings, consumer) == "estimated" and self.estimate is not None:
            return np.asarray(self.estimate.detected, bool)
        return self.sim.contact_forces()[:, 2] > self.settings.estimator.contact.thresholds[0]

    def _measure(self, t, sim, command) -> Measurement:
        s = self.settings
        q, v, source = self._state("controller_state")
        extras = {}
        if self.estimate is not None:
            extras["estimate_status"] = self.estimate.status
        if s.footholds == "perception":
            frame = self.schedule.current(t) or self._first
            if frame is None:
                footholds, terrain = FootholdSet(), None
                extras["perception_status"] = "no_frame_yet"
            else:
                if id(frame) != self._in_force_id:
                    self._in_force_id = id(frame)
                    self.deliveries.append((frame.t_capture, t, frame.delay_s))
                footholds, terrain = frame.footholds, frame.query
                stale = t - self._last_good_frame > s.stale_s
                extras["perception_status"] = "footholds_stale" if stale else frame.status
                if s.height_lookup and terrain is not None:
                    extras["footstep_height"] = terrain.footstep_height
        else:
            footholds, terrain = self.truth_footholds, self.truth_terrain
        m = Measurement(t, np.array(q), np.array(v), command, footholds, terrain,
                        sim.contact_forces(), source, extras)
        self._last_measurement = m
        return m

    # --- estimation ---------------------------------------------------------------------
    def _estimate(self, t: float, reading) -> None:
        f = self.settings.faults
        reading, fault = f.imu(t, reading)
        if fault:
            self.counts["faults"][fault] += 1
        reading, fault = f.contacts(t, reading)
        if fault:
            self.counts["faults"][fault] += 1
        c0 = self.clock()
        est = self.estimator.update(reading)
        self._estimate_cost.append(self.clock() - c0)
        self.estimate = est
        self.counts["estimate"][est.status] += 1
        for e in est.events:
            self.counts["events"][e] += 1

    def _sample_errors(self, t: float) -> None:
        if self.estimate is None:
            return
        q, v = self.sim.state()
        e = self.estimate
        yaw = math.remainder(yaw_of(quat_xyzw_to_rot(e.q[3:7])) - yaw_of(quat_xyzw_to_rot(q[3:7])),
                             2 * math.pi)
        self.errors.append((t, *(e.q[:3] - q[:3]), yaw, float(np.linalg.norm(e.v[:3] - v[:3]))))
        self.covariances.append((t, float(np.trace(e.covariance[3:6, 3:6]))))

    # --- perception ---------------------------------------------------------------------
    def _frame(self, t: float) -> None:
        s = self.settings
        q_true, _ = self.sim.state()
        R, p = self.rig.pose(q_true)
        image, fault = s.faults.depth(t, self.camera.capture_image(R, p), self._rng_faults)
        if fault:
            self.counts["faults"][fault] += 1
        no_depth = bool(np.all(~np.isfinite(image)))
        image, flying = drop_flying_pixels(image) if s.flying_pixel_filter else (image, 0)
        image = np.where(image >= s.sensor.min_range, image, 0.0)   # a covered lens: nothing
        points = self.camera.points(image)
        fraction = len(points) / image.size
        q, _, _ = self._state("perception_state")
        last = self._last_frame
        if fraction < s.min_valid_fraction:
            status = "no_depth" if no_depth else "blocked_view"
            frame = PerceivedFrame(t, last.footholds if last else FootholdSet(),
                                   last.query if last else None, status, 0.0)
            self._log_frame(t, frame, fraction, {}, 0, flying)
            self.schedule.submit(t, frame, 0.0)
            return
        before = self.perception.map.snapshot()
        c0 = self.clock()
        result = self.rig.frame(self.perception, points, q, self._contacts("perception_state"),
                                1.0 / s.camera_hz)
        cpu = self.clock() - c0
        changed = _changed_cells(before, self.perception.map.snapshot())
        query = last.query if last else None
        if result.height is not None and np.all(np.isfinite(result.height)):
            query = ElevationMapDistance(result.height, result.origin, self.perception.map.resolution)
        frame = PerceivedFrame(t, self._reachable(result.footholds, q), query, result.status,
                               cpu)
        if result.status in ("ok", "ok_subsampled"):
            self._last_good_frame = t
        self._log_frame(t, frame, fraction, result.timings, changed, flying)
        self._snapshot(t, frame, result)
        self._last_frame = frame
        frame.delay_s = {"measured": cpu + s.extra_latency_s, "fixed": s.extra_latency_s,
                         "none": 0.0}[s.latency]
        self.schedule.submit(t, frame, frame.delay_s)

    def _seed_map(self, q) -> None:
        """Cells within ``seed_radius`` of the feet take their height (the robot stands there)."""
        r = self.settings.seed_radius
        if r <= 0:
            return
        emap = self.perception.map
        X, Y = grid.cell_centers(emap.origin, emap.shape, emap.resolution)
        for foot in self.cassie.contact_positions(q).reshape(2, 2, 3).mean(1):
            near = (X - foot[0]) ** 2 + (Y - foot[1]) ** 2 <= r * r
            fresh = near & ~np.isfinite(emap.height)
            emap.height[fresh] = foot[2]
            emap.variance[fresh] = 1e-4

    def _reachable(self, footholds, q) -> FootholdSet:
        """The footholds within ``max_step_height`` of the stance foot's height."""
        z = self.rig.stance_foot(q, self._contacts("perception_state"))[2]
        keep = []
        for f in footholds:
            lo, hi = f.bounding_box()
            if abs(float(f.height_at(0.5 * (lo[:2] + hi[:2]))) - z) <= self.settings.max_step_height:
                keep.append(f)
        if len(keep) < len(footholds):
            self.counts["events"]["unreachable_footholds"] += len(footholds) - len(keep)
            return FootholdSet(keep)
        return footholds

    def _log_frame(self, t, frame, fraction, timings, changed, flying) -> None:
        self.counts["frame"][frame.status] += 1
        self.frames.append({"t": t, "status": frame.status, "cpu_s": frame.cpu_s,
                            "valid_fraction": fraction, "footholds": len(frame.footholds),
                            "changed_cells": int(changed), "flying_pixels": int(flying),
                            **{f"t_{k}": float(v) for k, v in timings.items()}})

    def _snapshot(self, t, frame, result) -> None:
        s = self.settings
        if s.snapshot_hz <= 0 or t < self._next_snapshot - 1e-12:
            return
        self._next_snapshot = t + 1.0 / s.snapshot_hz
        emap = self.perception.map
        self.snapshots.append({
            "t": t, "origin": tuple(emap.origin), "resolution": emap.resolution,
            "height": emap.height.astype(np.float32),
            "mask": None if result.mask is None else result.mask.astype(bool),
            "mask_origin": tuple(result.origin),
            "footholds": [f.vertices.copy() for f in frame.footholds]})

    # --- results ------------------------------------------------------------------------
    def sensor_log(self, name: str = ""):
        """The run's ground truth as a ``SensorLog`` (``record_truth``), for
        ``cfmpfc.estimation.evaluate.run_estimator``."""
        return None if self.truth is None else self.truth.log(name)

    def report(self) -> dict:
        s = self.settings
        out = {"footholds": s.footholds, "controller_state": s.controller_state,
               "perception_state": s.perception_state,
               "counts": {k: dict(v) for k, v in self.counts.items()}}
        frames = [f for f in self.frames if f["cpu_s"] > 0]
        if frames:
            out["perception_cpu_ms"] = _stats([f["cpu_s"] for f in frames], 1e3)
            for key in ("inpaint", "segment", "decompose", "plane_fit", "total_cpu"):
                vals = [f[f"t_{key}"] for f in frames if f"t_{key}" in f]
                if vals:
                    out.setdefault("pipeline_ms", {})[key] = _stats(vals, 1e3)
            out["frames"] = len(self.frames)
            out["footholds_per_frame"] = _stats([f["footholds"] for f in frames], 1.0)
        if self.deliveries:
            lat = [b - a for a, b, _ in self.deliveries]
            out["delivery_latency_ms"] = _stats(lat, 1e3)
            # per frame, how much later than its own delay it took effect (>= 0: the wait
            # for the controller's next measurement; < 0 would be a frame used too early)
            out["delivery_wait_ms"] = _stats([b - a - d for a, b, d in self.deliveries], 1e3)
        if self._estimate_cost:
            out["estimator_us"] = _stats(self._estimate_cost, 1e6)
            out["estimator_rate_hz"] = 1.0 / (s.estimator_every * self.sim.timestep)
        if len(self.errors) >= 2:
            e = np.array(self.errors)
            d = e[-1, 1:4] - e[0, 1:4]
            out["estimation"] = {
                "duration_s": float(e[-1, 0] - e[0, 0]),
                "position_drift_m": float(np.linalg.norm(d)),
                "horizontal_drift_m": float(np.linalg.norm(d[:2])),
                "vertical_drift_m": float(abs(d[2])),
                "max_position_error_m": float(np.linalg.norm(e[:, 1:4], axis=1).max()),
                "yaw_drift_deg": float(math.degrees(e[-1, 4] - e[0, 4])),
                "velocity_error_rms": float(np.sqrt(np.mean(e[:, 5] ** 2))),
                "velocity_error_p99": float(np.percentile(e[:, 5], 99)),
                "velocity_error_max": float(e[:, 5].max())}
        return out


def summary_lines(report: dict) -> list[str]:
    """Human-readable lines of :meth:`Perceived.report` (what ``cfmpfc sim mpfc`` prints)."""
    lines = [f"footholds: {report['footholds']}; state: controller {report['controller_state']}, "
             f"perception {report['perception_state']}"]
    c = report.get("counts", {})
    if "perception_cpu_ms" in report:
        st, lat = report["perception_cpu_ms"], report.get("delivery_latency_ms", {})
        lines.append(f"perception cycle (map update, S3, decomposition), CPU: median "
                     f"{st['median']:.1f}, p99 {st['p99']:.1f}, max {st['max']:.1f} ms over "
                     f"{report.get('frames', 0)} frames; footholds in force after median "
                     f"{lat.get('median', float('nan')):.1f} ms")
        lines.append("frame statuses: " + ", ".join(f"{k} {v}" for k, v in c.get("frame", {}).items()))
    if "estimator_us" in report:
        st = report["estimator_us"]
        lines.append(f"estimator update at {report['estimator_rate_hz']:.0f} Hz, CPU: median "
                     f"{st['median']:.0f}, p99 {st['p99']:.0f} us; statuses "
                     + ", ".join(f"{k} {v}" for k, v in c.get("estimate", {}).items()))
    e = report.get("estimation")
    if e:
        lines.append(f"estimate over {e['duration_s']:.1f} s: drift {100 * e['position_drift_m']:.1f} cm "
                     f"(horizontal {100 * e['horizontal_drift_m']:.1f}, vertical "
                     f"{100 * e['vertical_drift_m']:.1f}), yaw {e['yaw_drift_deg']:.2f} deg; velocity "
                     f"error rms {e['velocity_error_rms']:.3f}, p99 {e['velocity_error_p99']:.3f} m/s")
    for key in ("faults", "events", "errors"):
        if c.get(key):
            lines.append(f"{key}: " + ", ".join(f"{k} {v}" for k, v in c[key].items()))
    return lines


def _changed_cells(before, after, jump: float = 0.05) -> int:
    """Cells known in both maps whose height moved by more than ``jump`` beyond the
    map's common shift (the drift correction): the terrain changed where it was seen."""
    (h0, o0), (h1, o1) = before, after
    sa, sb = grid.overlap(o0, h0.shape, o1, h1.shape)
    if sa is None:
        return 0
    d = h1[sb] - h0[sa]
    d = d[np.isfinite(d)]
    if not len(d):
        return 0
    return int(np.count_nonzero(np.abs(d - np.median(d)) > jump))


def _stats(x, scale: float) -> dict:
    x = np.asarray(x, float) * scale
    return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)),
            "min": float(x.min()), "max": float(x.max()), "count": int(len(x))}


__all__ = ["FOOTHOLD_SOURCES", "Perceived", "PerceivedFrame", "PerceivedSettings",
           "STATE_SOURCES", "summary_lines"]
