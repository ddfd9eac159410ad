"""The closed-loop scenes of the thesis (5.3.1, 8.4.1): terrain, commands and time.

| scene    | terrain                                             | command            |
|----------|-----------------------------------------------------|--------------------|
| flat     | 20 m of flat ground                                 | v_des = [0.375, 0] |
| beam     | 8 m x 23 cm beam between two platforms (fig. 5.5)   | v_des              |
| stairs   | 27 cm deep x 15 cm rise, 4 up, landing, 4 down      | v_des              |
| stones   | table-5.1 stepping stones, d_min 50 cm, seeded      | v_des              |
| blocks   | 20, 25, 30 cm blocks up and down in one trial (8.7) | v_des              |
| freeform | a flat field, no goal                               | changing v and yaw |
| beam35   | 8 m x 35 cm beam (perception's narrowest, fig. 7.4) | v_des              |
| stairs40 | 40 cm deep x 15 cm rise, 4 up, landing, 4 down      | v_des              |
| bricks   | settled brick steps 10-16 cm up, top, down (7.2.2)  | v_des              |
| sinusoid | 6 m of sine ground, 5 cm amplitude, 2 m wave (7.9)  | v_des              |
| obstacle | flat ground; a 30 x 30 x 20 cm box crosses ahead    | v_des              |

Any other course comes from a terrain YAML file (``Terrain.load``; a malformed file raises
``ValueError`` naming the field). A scene with a goal succeeds when the pelvis crosses its
``goal_x``; ``duration`` is enough time to get there at the commanded speed, with margin.
The obstacle scene moves its box through ``terrain_changes`` (the runner moves the
plant's geometry; the scene's footholds stay those of the ground): it crosses the path
3 m ahead of the start, in front of the walking robot, at 0.4 m/s.
On the courses with a goal the operator also holds the heading along +x: the yaw-rate
command is ``HEADING_GAIN`` times the heading error (thesis 5.3.1).
"""
from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass

import numpy as np

from cfmpfc.sim.runner import CommandSchedule, TerrainChange
from cfmpfc.terrain import (Box, Terrain, beam, block_course, flat, stairs_up_down,
                            stepping_stones)
from cfmpfc.terrain.rough import brick_course, sinusoid

SCENES = ("flat", "beam", "stairs", "stones", "blocks", "freeform", "beam35", "stairs40",
          "bricks", "sinusoid", "obstacle")
PERCEPTIVE_SCENES = ("beam35", "stairs40", "bricks", "sinusoid", "obstacle")
V_DES = (0.375, 0.0)                        # thesis 5.3.1
HEADING_GAIN = 1.0     # [1/s] "OSC is commanded a yaw rate proportional to the heading error"
# freeform: (t_start, vx, vy, yaw rate) -- forward, faster, turning, sideways, stop
FREEFORM = ((0.0, 0.3, 0.0, 0.0), (4.0, 0.5, 0.0, 0.0), (8.0, 0.3, 0.0, 0.3),
            (12.0, 0.2, 0.15, 0.0), (16.0, 0.0, 0.0, -0.2), (20.0, 0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Scene:
    """A terrain, the operator's commands over time, and how long to run."""

    name: str
    terrain: Terrain
    commands: CommandSchedule
    duration: float
    seed: int | None = None
    goal: bool = True                    # success = crossing terrain.goal_x
    heading_gain: float = 0.0            # [1/s] the operator steers the yaw rate to x
    terrain_changes: tuple = ()          # TerrainChange: boxes that move (obstacles)
    lateral_gain: float = 0.0            # [1/s] the operator steers v_y to y = start y


def _duration(terrain: Terrain, vx: float) -> float:
    """Time to walk from the start to the goal at ``vx``, times 1.5, plus 5 s."""
    distance = max(terrain.goal_x - terrain.start[0], 0.0)
    return 1.5 * distance / max(abs(vx), 0.1) + 5.0


def build_scene(name: str, seed: int = 0, v_des=None, seconds: float | None = None,
                d_min: float = 0.5) -> Scene:
    """The named scene (``SCENES``) or a terrain YAML file's course; ``d_min``: the
    stepping stones' smallest side (table 5.1)."""
    v = tuple(float(x) for x in (V_DES if v_des is None else v_des))
    if len(v) != 2 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"v_des: expected 2 finite numbers, got {v_des!r}")
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds: expected a positive duration, got {seconds!r}")
    goal, changes = True, ()
    if name == "freeform":
        terrain = Terrain("freeform", (Box([0.0, 0.0, -0.25], [40.0, 40.0, 0.5]),),
                          goal_x=1e6, floor_z=0.0)
        rows = FREEFORM if v_des is None else ((0.0, *v, 0.0),)
        commands, goal = CommandSchedule(rows), False
        duration = FREEFORM[-1][0] + 4.0
    else:
        if name == "flat":
            terrain = flat(length=22.0, goal_x=20.0)
        elif name == "beam":
            terrain = beam(8.0, 0.23)
        elif name == "stairs":
            terrain = stairs_up_down(depth=0.27, rise=0.15)
        elif name == "stones":
            terrain = stepping_stones(np.random.default_rng(seed), d_min=d_min)
        elif name == "blocks":
            terrain = block_course((0.2, 0.25, 0.3))
        elif name == "beam35":
            terrain = beam(8.0, 0.35)
        elif name == "stairs40":
            terrain = stairs_up_down(depth=0.40, rise=0.15)
        elif name == "bricks":
            terrain = brick_course(np.random.default_rng(seed))
        elif name == "sinusoid":
            terrain = sinusoid()
        elif name == "obstacle":
            terrain, changes = _obstacle_course()
        elif pathlib.Path(name).suffix in (".yaml", ".yml"):
            if not pathlib.Path(name).is_file():
                raise ValueError(f"terrain: no such file {name!r}")
            terrain = Terrain.load(name)
        else:
            raise ValueError(f"terrain: expected one of {', '.join(SCENES)} or a .yaml "
                             f"file, got {name!r}")
        commands = CommandSchedule.constant(v)
        duration = _duration(terrain, v[0])
    return Scene(terrain.name if name not in SCENES else name, terrain, commands,
                 float(seconds) if seconds is not None else duration,
                 seed if name in ("stones", "bricks") else None, goal,
                 HEADING_GAIN if goal else 0.0, changes)


def _obstacle_course(x: float = 3.0, speed: float = 0.4, t_cross: float = 6.3):
    """Flat ground and a 30 x 30 x 20 cm box crossing the path at ``x`` from y = -2 to
    y = +2 m, over y = 0 at ``t_cross`` (when the robot is about 1 m before it)."""
    ground = flat(length=10.0, goal_x=7.0)
    box = Box([x, -2.0, 0.1], [0.3, 0.3, 0.2])
    terrain = Terrain("obstacle", (*ground.boxes, box), ground.goal_x, ground.start,
                      ground.margin, ground.floor_z)
    change = TerrainChange(t_cross - 2.0 / speed, len(ground.boxes), (x, 2.0, 0.1),
                           4.0 / speed)
    return terrain, (change,)


__all__ = ["FREEFORM", "HEADING_GAIN", "PERCEPTIVE_SCENES", "SCENES", "Scene", "V_DES",
           "build_scene"]
