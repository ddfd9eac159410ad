"""Recorded elevation-map sequences: scenes, a walking-like camera path, and file I/O.

The recorder walks the simulated camera through a MuJoCo scene built from
``cfmpfc.terrain`` (or a height field), mapping as it goes with the state estimate the
robot would have: forward motion, pelvis bobbing, sway, roll/pitch oscillation, impact
jitter at every touchdown (which also throws the attitude and height estimate off for a
tenth of a second) and a slow z drift of the estimate, which the stance-foot drift
correction removes. On the undulating ground the foot also sinks in by a varying amount,
as on grass, so the drift correction and the point cloud disagree (the thesis's Grass). It stores the raw fused maps (NaN = unknown) so benchmarks replay
identical data. Files are ``.npz`` with heights as int16 millimetres (ample for the
2.5 cm grid and a few mm of sensor noise), so a sequence takes about a megabyte.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cfmpfc.perception.mapping import ElevationMap, MappingSettings
from cfmpfc.perception.sensor import (DepthSensor, HeightField, Obstacle, SensorSettings, build_scene,
                                      camera_rotation)
from cfmpfc.terrain import Box, Terrain, curb, flat, stairs, stepping_stones

_NAN16 = np.int16(-32768)


@dataclass
class Sequence:
    """Maps ``heights[t]`` at ``origins[t]`` plus what the benchmark needs to replay them."""

    name: str
    resolution: float
    heights: np.ndarray            # (T, n, m) float32, NaN unknown
    origins: np.ndarray            # (T, 2) int
    stance: np.ndarray             # (T, 3) estimated stance-foot position
    times: np.ndarray              # (T,)
    warmup: int = 0                # frames spent standing still at the start
    obstacle_pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))  # (T, k, 3)
    obstacle_size: float = 0.15
    obstacle_spawn: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    obstacle_rest: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    def __len__(self) -> int:
        return len(self.heights)

    def save(self, path: str | Path) -> None:
        h = np.where(np.isfinite(self.heights), np.round(self.heights * 1000.0), _NAN16)
        h = np.clip(h, -32767, 32767).astype(np.int16)
        h[~np.isfinite(self.heights)] = _NAN16
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, name=self.name, resolution=self.resolution, heights_mm=h,
                            origins=self.origins, stance=self.stance.astype(np.float32),
                            times=self.times.astype(np.float32), warmup=self.warmup,
                            obstacle_pos=self.obstacle_pos.astype(np.float32),
                            obstacle_size=self.obstacle_size, obstacle_spawn=self.obstacle_spawn,
                            obstacle_rest=self.obstacle_rest)

    @classmethod
    def load(cls, path: str | Path) -> "Sequence":
        with np.load(path) as f:
            h = f["heights_mm"]
            heights = np.where(h == _NAN16, np.nan, h.astype(np.float32) / 1000.0).astype(np.float32)
            return cls(str(f["name"]), float(f["resolution"]), heights, f["origins"].astype(int),
                       f["stance"].astype(float), f["times"].astype(float), int(f["warmup"]),
                       f["obstacle_pos"].astype(float), float(f["obstacle_size"]),
                       f["obstacle_spawn"].astype(int), f["obstacle_rest"].astype(int))


# -- scenes -----------------------------------------------------------------------------
def brick_steps(rng: np.random.Generator, rises=(0.10, 0.12, 0.14, 0.16), depth: float = 0.45,
                brick_width: float = 0.25, width: float = 2.0) -> Terrain:
    """Steps laid from bricks that have settled: each brick a few mm off and a bit turned."""
    boxes = [Box([-0.75, 0.0, -0.5], [1.5, width, 1.0])]
    top = 0.0
    for k, rise in enumerate(rises):
        top += rise
        for y in np.arange(-width / 2, width / 2 - 1e-9, brick_width) + brick_width / 2:
            dz = rng.normal(0.0, 0.006)
            dx = rng.uniform(-0.02, 0.02)
            yaw = rng.normal(0.0, np.radians(2.0))
            t = top + dz
            boxes.append(Box([k * depth + depth / 2 + dx, y, t - 0.5], [depth, brick_width * 0.97, 1.0], yaw))
    end = len(rises) * depth
    boxes.append(Box([end + 1.0, 0.0, top - 0.5], [2.0, width, 1.0]))
    return Terrain("bricks", tuple(boxes), goal_x=end + 0.5, start=np.array([-0.3, 0.0, 0.0]))


def undulating_field(rng: np.random.Generator, amplitude: float = 0.04, wavelength: float = 2.5,
                     noise: float = 0.003, cell: float = 0.02) -> HeightField:
    hx, hy = 4.0, 2.0
    x = np.arange(-hx, hx + 1e-9, cell)
    y = np.arange(-hy, hy + 1e-9, cell)
    X, Y = np.meshgrid(x, y, indexing="xy")  # MuJoCo rows run along y
    z = amplitude * np.sin(2 * np.pi * X / wavelength) * np.cos(2 * np.pi * Y / (1.6 * wavelength))
    z += rng.normal(0.0, noise, z.shape)
    return HeightField(z, (2.0, 0.0), (hx, hy))


@dataclass(frozen=True)
class SceneSpec:
    terrain: Terrain
    start_x: float
    speed: float = 0.4
    ground_z: float | None = None
    hfield: HeightField | None = None
    obstacles: int = 0
    foot_sink: float = 0.0  # m, mean sinkage of the foot below the seen surface (grass)


def scene_specs(seed: int = 0) -> dict[str, SceneSpec]:
    """The benchmark's scenes (each builder gets its own seeded generator)."""
    rng = lambda k: np.random.default_rng(seed * 100 + k)  # noqa: E731
    below = Box([0.0, 0.0, -2.0], [0.1, 0.1, 0.1])  # a Terrain needs a box; the field is the ground
    return {
        "stairs": SceneSpec(stairs(depth=0.40, rise=0.15, steps=5), start_x=-1.0),
        "bricks": SceneSpec(brick_steps(rng(1)), start_x=-1.0, speed=0.35),
        "stones": SceneSpec(stepping_stones(rng(2), d_min=0.5), start_x=-0.9, ground_z=-0.6),
        "curb": SceneSpec(curb(0.12), start_x=-0.3),
        "undulating": SceneSpec(Terrain("undulating", (below,), goal_x=4.0), start_x=-0.5,
                                hfield=undulating_field(rng(3)), foot_sink=0.02),
        "obstacles_standing": SceneSpec(flat(), start_x=0.0, speed=0.0, obstacles=3),
        "obstacles_walking": SceneSpec(flat(), start_x=-0.5, speed=0.3, obstacles=3),
    }


# -- the walking-like path ------------------------------------------------------------------
@dataclass
class Gait:
    """Pelvis motion of a walking biped, true and as estimated (with z drift)."""

    start_x: float
    speed: float
    rng: np.random.Generator
    step_time: float = 0.4
    height: float = 0.95
    drift_rate: float = 0.006      # m/s of estimate z drift
    walk_after: float = 1.0        # s of standing before walking
    foot_sink: float = 0.0         # m: on grass the foot stands below what the camera sees

    def __post_init__(self):
        self._jitter = {}
        self._drift_walk = 0.0
        self._last_t = 0.0

    def x(self, t: float) -> float:
        return self.start_x + self.speed * max(0.0, t - self.walk_after)

    def foot(self, k: int, ground) -> np.ndarray:
        tk = k * self.step_time
        xy = np.array([self.x(tk) + 0.5 * self.speed * self.step_time, 0.1 if k % 2 else -0.1])
        return np.array([xy[0], xy[1], ground(xy)])

    def pose(self, t: float, ground):
        """True (roll, pitch, yaw, xyz), estimated xyz, estimated stance foot, both feet."""
        T = self.step_time
        k = int(t // T)
        stance = self.foot(k, ground)
        nxt = self.foot(k + 1, ground)
        phase = (t - k * T) / T
        if k not in self._jitter:  # the impact shakes the robot and fools the estimator
            self._jitter[k] = (self.rng.normal(0.0, [0.004, np.radians(0.6), np.radians(0.6)]),
                               self.rng.normal(0.0, [0.004, np.radians(0.8), np.radians(0.8)]),
                               self.foot_sink * self.rng.uniform(0.5, 1.5))
        decay = np.exp(-(t - k * T) / 0.03)
        jz, jr, jp = self._jitter[k][0] * decay
        ez, er, ep = self._jitter[k][1] * np.exp(-(t - k * T) / 0.1)
        sink = self._jitter[k][2]
        z = max(stance[2], nxt[2] - 0.05) + self.height + 0.015 * np.cos(2 * np.pi * phase) + jz
        y = 0.03 * np.sin(np.pi * t / T)
        roll = 0.025 * np.sin(np.pi * t / T) + jr
        pitch = 0.02 * np.sin(2 * np.pi * t / T) + jp
        yaw = 0.01 * np.sin(np.pi * t / T)
        self._drift_walk += self.rng.normal(0.0, 0.0005) * np.sqrt(max(t - self._last_t, 0.0) * 30)
        self._last_t = t
        drift = self.drift_rate * t + self._drift_walk
        true = (roll, pitch, yaw, np.array([self.x(t), y, z]))
        est_xyz = true[3] + np.array([0.0, 0.0, drift + ez])
        est_att = (roll + er, pitch + ep, yaw)
        prev = self.foot(k - 1, ground)
        swing = prev + (nxt - prev) * phase
        swing[2] += 0.1 * np.sin(np.pi * phase)
        stance_est = stance + np.array([0.0, 0.0, drift - sink])
        return true, (est_att, est_xyz), stance_est, (stance, swing), drift


def record(name: str, spec: SceneSpec, duration: float = 5.0, rate: float = 30.0, seed: int = 0,
           mapping: MappingSettings | None = None, sensor: SensorSettings | None = None) -> Sequence:
    """Drive the camera along the gait through the scene and keep every fused map."""
    rng = np.random.default_rng(seed)
    obstacles = tuple(Obstacle((40.0 + 2 * k, 0.0, 0.075)) for k in range(spec.obstacles))
    scene = build_scene(spec.terrain, ground_z=spec.ground_z, hfield=spec.hfield, legs=True,
                        obstacles=obstacles)
    cam = DepthSensor(scene, sensor, rng)
    gait = Gait(spec.start_x, spec.speed, rng, foot_sink=spec.foot_sink)
    ground = lambda xy: scene.height_at(xy)  # noqa: E731
    emap = ElevationMap(mapping or MappingSettings(), (spec.start_x, 0.0))
    n = int(round(duration * rate))
    dt = 1.0 / rate
    heights, origins, stances, times, obs_pos = [], [], [], [], []
    spawn = np.full(spec.obstacles, -1)
    rest = np.full(spec.obstacles, -1)
    still = np.zeros(spec.obstacles, int)
    half = scene.leg_half + 0.03
    prev_xy = None
    for f in range(n):
        t = f * dt
        for k in range(spec.obstacles):  # drop the obstacles one after another
            if spawn[k] < 0 and t >= 1.5 + 1.0 * k:
                _drop(scene, k, gait.x(t) + 0.9 + rng.uniform(-0.1, 0.1), rng)
                spawn[k] = f
        if spec.obstacles:
            scene.step(dt)
        true, (est_att, est_xyz), stance_est, feet, drift = gait.pose(t, ground)
        roll, pitch, yaw, xyz = true
        legs = [0.5 * (xyz + np.array([0.0, s * 0.1, -0.05]) + foot) for s, foot in zip((-1, 1), feet)]
        scene.set_legs(legs)
        R = camera_rotation(roll, pitch, yaw, 60.0)
        mount = xyz + np.array([0.05, 0.0, 0.05])
        points = cam.capture(R, mount)
        # the estimate: attitude and height off after impacts, z drifting
        R_est = camera_rotation(*est_att, 60.0)
        crop = [(c + np.array([0.0, 0.0, drift]), half, np.eye(3)) for c in legs]
        emap.move_to(est_xyz[:2])
        moved = 0.0 if prev_xy is None else float(np.linalg.norm(est_xyz[:2] - prev_xy))
        prev_xy = est_xyz[:2]
        emap.predict(dt, moved)
        emap.correct_drift(stance_est)
        emap.integrate(points, R_est, est_xyz + np.array([0.05, 0.0, 0.05]), crop_boxes=crop)
        h, o = emap.snapshot()
        heights.append(h.astype(np.float32))
        origins.append(o)
        stances.append(stance_est)
        times.append(t)
        if spec.obstacles:
            pos, speed = scene.obstacle_state()
            obs_pos.append(pos + np.array([0.0, 0.0, drift]))
            for k in range(spec.obstacles):
                if spawn[k] >= 0 and rest[k] < 0:
                    still[k] = still[k] + 1 if speed[k] < 0.03 else 0
                    if still[k] >= 3:
                        rest[k] = f
    return Sequence(name, emap.resolution, np.array(heights), np.array(origins, int), np.array(stances),
                    np.array(times), warmup=int(gait.walk_after * rate),
                    obstacle_pos=np.array(obs_pos) if obs_pos else np.zeros((0, 0, 3)),
                    obstacle_spawn=spawn, obstacle_rest=rest)


def _drop(scene, k: int, x: float, rng: np.random.Generator) -> None:
    body = scene.obstacles[k]
    m, d = scene.model, scene.data
    q = m.jnt_qposadr[m.body_jntadr[body]]
    v = m.jnt_dofadr[m.body_jntadr[body]]
    side = rng.choice([-1.0, 1.0])  # away from the feet at +-0.1 m
    d.qpos[q:q + 3] = [x, side * rng.uniform(0.25, 0.45), rng.uniform(0.6, 0.9)]
    quat = rng.normal(size=4)
    d.qpos[q + 3:q + 7] = quat / np.linalg.norm(quat)
    d.qvel[v:v + 3] = rng.uniform(-0.3, 0.3, 3)
    d.qvel[v + 3:v + 6] = rng.uniform(-3.0, 3.0, 3)


def record_all(folder: str | Path, names=None, seed: int = 0) -> dict[str, Path]:
    """Record the named scenes (default all): 4 s of terrain, 5 s with obstacles."""
    specs = scene_specs(seed)
    out = {}
    for name in names or specs:
        path = Path(folder) / f"{name}.npz"
        duration = 5.0 if specs[name].obstacles else 4.0
        record(name, specs[name], duration=duration, seed=seed).save(path)
        out[name] = path
    return out
