"""Cassie walks a scene in MuJoCo with ALIP MPFC + OSC (thesis 5.3.1): summary, plots, replay.

The closed loop of cfmpfc.sim.runner: MuJoCo at 2 kHz with the spring model, collision
capsules and the motor curve; the walking controller (cfmpfc.control.walking) at its own
rate, MPFC inside it on its planner schedule; ground-truth state and footholds. Scenes:
flat (20 m), beam (8 m x 23 cm), stairs (27 x 15 cm up and down), stones (table 5.1,
--seed), blocks (20/25/30 cm), freeform (changing velocity and yaw-rate commands), or a
terrain YAML file. Prints success or the fall reason, distance, mean speed against the
command, footsteps on their footholds, OSC and MPFC solve times and the real-time factor;
writes the velocity-tracking and footstep PNGs, the run record (.npz) and a self-contained
meshcat HTML replay.

--perception: footholds from the pelvis depth camera through the elevation map, S3 and
the convex decomposition, delivered after the measured perception time; footstep heights
looked up on the map (cfmpfc.sim.perceived). --estimation: the controller and the map see
the invariant EKF's state instead of the truth. Either adds the perception and estimation
figures (cycle time, latency, estimator cost, drift) to the summary, the JSON ("source")
and the replay (the live map, safe regions and footholds as the robot saw them).

JSON (--json PATH): {"terrain", "seed", "success", "reason", "sim_s", "distance_m",
"mean_speed": [vx, vy], "command": [vx, vy], "footsteps", "footsteps_on_footholds",
"real_time_factor", "osc_us": {"median", "p99", "max"}, "mpfc_ms": {"median", "p99", "max"}},
and, with --perception or --estimation, "perception", "estimation" (bools) and "source"
(cfmpfc.sim.perceived.Perceived.report()).
"""
from __future__ import annotations

import argparse
import math
import pathlib

import numpy as np

from cfmpfc.commands import sim_progress, write_json

CONTROLLERS = ("mpfc", "standing")


def make_controller(name: str, cassie, timing: str = "ideal", mpfc=None, **walking):
    """The controller to run: ``mpfc`` (walking: ALIP MPFC + OSC; ``walking`` overrides
    its settings; ``mpfc(table_b1)`` makes its MPFC settings from table B.1's for this
    robot) or ``standing``."""
    if name == "mpfc":
        from dataclasses import replace

        from cfmpfc.control.walking import WalkingController, WalkingSettings, table_b1
        if mpfc is not None:
            walking["mpfc"] = mpfc(table_b1(cassie.total_mass))
        return WalkingController(cassie, replace(WalkingSettings(), timing=timing, **walking))
    if name == "standing":
        from cfmpfc.control.standing import StandingController
        return StandingController(cassie)
    raise ValueError(f"controller: expected one of {CONTROLLERS}, got {name!r}")


def perceived_source(perception: bool, estimation: bool, seed: int = 0, **settings):
    """The measurement source for the options (None: ground truth)."""
    if not (perception or estimation):
        return None
    from cfmpfc.sim.perceived import Perceived, PerceivedSettings

    state = "estimated" if estimation else "ground_truth"
    return Perceived(PerceivedSettings(footholds="perception" if perception else "ground_truth",
                                       controller_state=state, perception_state=state,
                                       seed=seed, **settings))


def run_scene(scene, controller: str = "mpfc", timing: str = "ideal", progress=None,
              perception: bool = False, estimation: bool = False, source=None, mpfc=None,
              alip_filter: bool = False, start_offset=(0.0, 0.0), contact_damping: float = 0.0):
    """Run a :class:`~cfmpfc.sim.scenes.Scene`: (record, closed loop). With perception,
    the walking controller's footholds come with S3's safety margin already taken, which
    its ``foothold_margin`` is told, and with wider gaps across risers (``riser_gap``).
    ``mpfc``: as in :func:`make_controller`;
    ``alip_filter``: MPFC sees the ALIP Kalman filter's state (thesis 7.3);
    ``start_offset``: xy shift [m] of the start pose (`RunSettings.start_offset`);
    ``contact_damping``: the OSC's `OscSettings.contact_damping` [1/s]."""
    from cfmpfc.sim.runner import ClosedLoop, Faults, RunSettings

    source = source or perceived_source(perception, estimation, scene.seed or 0)
    walking = {"alip_filter": True} if alip_filter else {}
    if contact_damping:
        from dataclasses import replace

        from cfmpfc.control.osc import OscSettings
        walking["osc"] = replace(OscSettings(), contact_damping=contact_damping)
    settings = getattr(source, "settings", None)
    if controller == "mpfc" and getattr(settings, "footholds", None) == "perception":
        walking["foothold_margin"] = settings.s3.margin_px * settings.mapping.resolution
        walking["riser_gap"] = settings.riser_gap
    loop = ClosedLoop(scene.terrain, RunSettings(duration=scene.duration,
                                                 commands=scene.commands,
                                                 stop_at_goal=scene.goal,
                                                 heading_gain=scene.heading_gain,
                                                 start_offset=start_offset,
                                                 faults=Faults(terrain_changes=getattr(
                                                     scene, "terrain_changes", ()))),
                      source=source)
    record = loop.run(make_controller(controller, loop.cassie, timing, mpfc, **walking),
                      progress=progress)
    return record, loop


def _stat(x, scale: float) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)] * scale
    if not len(x):
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


def controller_timings(record) -> tuple[np.ndarray, np.ndarray]:
    """(OSC cycle s, MPFC solve s) per tick, NaN where absent.

    Convention for controllers: ``timings["osc"]`` is the OSC cycle and ``timings["mpfc"]``
    the planner's solve, present only on ticks where it ran. Fallbacks: the OSC cycle is
    ``total`` less ``plan`` (or less the MPFC time); MPFC's time is ``mpfc_ms`` of the
    debug output on the ticks where that value changed (a new solve).
    """
    n = len(record.t)
    tim = record.timings
    if "mpfc" in tim:
        mpfc = np.asarray(tim["mpfc"], float)
    else:
        mpfc = np.full(n, np.nan)
        index = {float(t): i for i, t in enumerate(record.t)}
        previous = None
        for entry in record.debug:
            value, i = entry.get("mpfc_ms"), index.get(float(entry.get("t", -1.0)))
            if value is not None and i is not None and value != previous:
                mpfc[i] = float(value) * 1e-3
            previous = value
    if "osc" in tim:
        osc = np.asarray(tim["osc"], float)
    else:
        total = np.asarray(tim.get("total", record.compute_s), float)
        osc = total - (np.nan_to_num(np.asarray(tim["plan"], float)) if "plan" in tim
                       else np.nan_to_num(mpfc))
    return osc, mpfc


def result_json(scene, record) -> dict:
    """The stable JSON of one run (see the module docstring)."""
    from cfmpfc.sim.record import summarize

    s = summarize(record)
    osc, mpfc = controller_timings(record)
    return {"terrain": scene.name, "seed": scene.seed, "success": s["success"],
            "reason": s["reason"], "sim_s": s["sim_s"], "distance_m": s["distance_m"],
            "mean_speed": s["mean_speed"], "command": s["command"],
            "footsteps": s["footsteps"], "footsteps_on_footholds": s["footsteps_on_footholds"],
            "real_time_factor": s["real_time_factor"], "osc_us": _stat(osc, 1e6),
            "mpfc_ms": _stat(mpfc, 1e3),
            **({"source": record.meta["source"]} if "source" in record.meta else {})}


def _fmt_stat(st: dict, unit: str) -> str:
    if st["median"] is None:
        return "none"
    return f"median {st['median']:.3g}, p99 {st['p99']:.3g}, max {st['max']:.3g} {unit}"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--terrain", default="flat", metavar="SCENE|FILE.yaml",
                   help="flat, beam, stairs, stones, blocks, freeform or a terrain YAML file")
    p.add_argument("--seed", type=int, default=0, help="stepping-stones seed (default 0)")
    p.add_argument("--v-des", type=float, nargs=2, default=None, metavar=("VX", "VY"),
                   help="commanded velocity in m/s (default 0.375 0; freeform: its schedule)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated time at most (default: enough to reach the goal)")
    p.add_argument("--timing", default="ideal", choices=("ideal", "realtime"),
                   help="MPFC's plans take effect at once or after their compute time")
    p.add_argument("--controller", default="mpfc", choices=CONTROLLERS,
                   help="mpfc (walking) or standing (joint PD; for checking the plant)")
    p.add_argument("--out", default="out", help="folder for the PNGs and the record (out)")
    p.add_argument("--html", default=None, metavar="PATH",
                   help="replay page (default OUT/sim_mpfc_<scene>.html; '' for none)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the summary as JSON")
    p.add_argument("--perception", action="store_true",
                   help="footholds from the simulated depth camera, elevation map and S3")
    p.add_argument("--estimation", action="store_true",
                   help="the controller and the map see the invariant EKF's state")
    p.add_argument("--alip-filter", action="store_true",
                   help="MPFC sees the ALIP Kalman filter's state (thesis 7.3)")
    p.add_argument("--contact-damping", type=float, default=0.0, metavar="C",
                   help="OSC contact rows ask a stance point for -C times its velocity "
                        "(1/s; default 0: eq. 4.28d)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def main(args: argparse.Namespace) -> int:

    from cfmpfc.sim.scenes import build_scene
    from cfmpfc.viz.walk_plots import plot_footsteps, plot_velocity_tracking

    try:
        scene = build_scene(args.terrain, args.seed, args.v_des, args.seconds)
        if not (math.isfinite(args.contact_damping) and args.contact_damping >= 0):
            raise ValueError(f"--contact-damping: expected a number >= 0, got "
                             f"{args.contact_damping!r}")
    except ValueError as exc:
        print(f"cfmpfc sim mpfc: {exc}")
        return 2
    terrain = scene.terrain
    goal = f"goal at x = {terrain.goal_x:.2f} m" if scene.goal else "no goal"
    seed = f" (seed {scene.seed})" if scene.seed is not None else ""
    seen = ", ".join(x for x, on in (("perception", args.perception),
                                     ("estimation", args.estimation)) if on) or "ground truth"
    print(f"scene {scene.name}{seed}: {len(terrain.footholds)} footholds, {goal}, "
          f"{scene.duration:.1f} s at most; controller {args.controller}, timing {args.timing}, "
          f"{seen}")
    progress, close_bar = sim_progress(scene.duration, args.no_progress)

    record, loop = run_scene(scene, args.controller, args.timing, progress,
                             args.perception, args.estimation, alip_filter=args.alip_filter,
                             contact_damping=args.contact_damping)
    close_bar()
    out = result_json(scene, record)
    if args.perception or args.estimation:
        out.update(perception=bool(args.perception), estimation=bool(args.estimation))
    print(f"result: {'SUCCESS' if out['success'] else 'FAILED'} ({out['reason']}"
          f"{': ' + record.meta['detail'] if record.meta.get('detail') else ''})")
    print(f"distance {out['distance_m']:.2f} m in {out['sim_s']:.2f} s; mean speed "
          f"[{out['mean_speed'][0]:.3f}, {out['mean_speed'][1]:.3f}] m/s against the command "
          f"[{out['command'][0]:.3f}, {out['command'][1]:.3f}]")
    print(f"footsteps {out['footsteps']}, on their footholds {out['footsteps_on_footholds']}")
    print(f"OSC cycle: {_fmt_stat(out['osc_us'], 'us')}")
    print(f"MPFC solve: {_fmt_stat(out['mpfc_ms'], 'ms')}")
    rtf = out["real_time_factor"]
    print(f"real-time factor {rtf:.2f} (simulated {out['sim_s']:.2f} s in "
          f"{record.meta['wall_s']:.2f} s)" if rtf else "real-time factor n/a")
    if "source" in out:
        from cfmpfc.sim.perceived import summary_lines
        for line in summary_lines(out["source"]):
            print(line)
    folder = pathlib.Path(args.out)
    stem = f"sim_mpfc_{scene.name}"
    paths = [record.save(folder / f"{stem}.npz"),
             plot_velocity_tracking(record, folder / f"{stem}_velocity.png",
                                    f"{scene.name}: velocity tracking"),
             plot_footsteps(record, terrain, loop.cassie, folder / f"{stem}_footsteps.png")]
    html = folder / f"{stem}.html" if args.html is None else args.html
    if html:
        from cfmpfc.viz.perception_replay import perception_layers
        from cfmpfc.viz.replay import write_replay
        decorate, tracks = perception_layers(getattr(loop.source, "snapshots", ()))
        paths.append(write_replay(record, loop.cassie, terrain, html, f"cfmpfc sim {scene.name}",
                                  decorate=decorate, tracks=tracks))
    for path in paths:
        print(f"wrote {path}")
    write_json(args.json, out)
    return 0 if out["success"] else 1
