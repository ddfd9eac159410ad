"""Cassie walks a scene in MuJoCo with CF-MPFC and PD + feedforward (thesis 8.3-8.4).

The closed loop of cfmpfc.sim.runner at 2 kHz: the CF-MPFC walker
(cfmpfc.control.cfmpfc_walker) tracks the plan in force with PD + feedforward (eq. 8.30)
every cycle; CF-MPFC (K = 16, N = 4, one real-time SQP iteration per tick, every QP
solved exactly by HPIPM) plans on the measured state at --planner-hz, its plans in force
at once (--timing ideal: the simulation waits for each solve) or after their measured
compute time (realtime). Ground-truth state and footholds. The plant is MuJoCo Cassie
with the fixed-spring model of chapter 8 (sec. 8.3), collision capsules on every link and
the motor curve (--springs simulates the leaf springs; see the README for how that walks).

Scenes: blocks (20, 25, 30 cm up and down in one trial, fig. 8.7), stones (table 5.1,
d_min 50 cm, --seed), beam (8 m x 23 cm), stairs (27 x 15 cm up and down), flat (a
changing forward velocity command), or a terrain YAML file. Prints success or the fall
reason, planner solve time per tick (mean, p99, max), the achieved planner rate, the
touchdown error against the plan, the minimum MuJoCo-measured swing-foot distance to the
terrain (cfmpfc.sim.clearance), the largest height change crossed and the real-time
factor; writes the run record, a PNG of solve times and tracking errors and a meshcat
HTML replay (executed motion, each plan's predicted footsteps and CoM).

JSON (--json PATH): the fields of `sim mpfc` ({"terrain", "seed", "success", "reason",
"sim_s", "distance_m", "mean_speed", "command", "footsteps", "footsteps_on_footholds",
"real_time_factor", "osc_us", "mpfc_ms"}; here "osc_us" is the PD + feedforward cycle and
"mpfc_ms" the CF-MPFC tick) plus "timing", "solve_ms": {"mean", "p99", "max"},
"planner_hz", "touchdown_error_m": {"mean", "max"}, "min_clearance_m", "max_step_m",
"iterations" (SQP iterations per tick), "swing_midpoint" (the between-knot clearance weight),
"swing_shank" (the tarsus clearance weight).
"""
from __future__ import annotations

import argparse
import dataclasses
import pathlib

import numpy as np

from cfmpfc.commands import sim_progress, write_json

V_DES = (0.5, 0.0)          # the planner's walking velocity (WholeBodySettings.velocity)
# ... but the stairs' 0.375 m/s (thesis 5.3.1): at 0.5 the 0.4 s steps mix one and two
# treads per step, and a foot lifting off 3 cm before a riser to climb two (30 cm) met
# the nosing (0 of 3 starts)
SCENE_V_DES = {"stairs": (0.375, 0.0)}
# every QP of algorithm 3 solved exactly (HPIPM): at OSQP's real-time budget (20 + 20
# iterations) the plans' touchdown rows keep ~3 cm violations in closed loop and the swing
# toe runs into the 20 cm block's face
PLANNER_BACKEND = "hpipm"
# The operator holds the line the course is built on (RunSettings.lateral_gain): the gait's
# lateral position is neutral, so the start's transient and every disturbance move the
# whole gait sideways for good; the 23 cm beam leaves the feet +-2.5 cm of it
LATERAL_GAIN = 1.0
# flat: a forward velocity command that changes (t_start, vx, vy, yaw rate)
FLAT_COMMANDS = ((0.0, 0.3, 0.0, 0.0), (3.0, 0.5, 0.0, 0.0), (6.0, 0.2, 0.0, 0.0),
                 (9.0, 0.4, 0.0, 0.0))
FLAT_SECONDS = 12.0


# --- building and running -------------------------------------------------------------

def make_walker(terrain, plant, timing: str = "ideal", planner_hz: float | None = 20.0,
                iterations: int | None = None, cascaded=None, planner_settings=None, walker=None,
                backend: str = PLANNER_BACKEND):
    """A :class:`~cfmpfc.control.cfmpfc_walker.CfmpfcWalker` for ``terrain`` (the
    planner's problem is built for it; footholds and the clearance query still come from
    the measurement) tracking on ``plant`` (the simulated robot's model); ``timing`` and
    ``planner_hz`` replace the ``walker`` settings' own, and so does ``iterations`` unless
    it is None. The walker's ``swing_midpoint`` goes into the planner's cost weights
    (`planner_nlp`); without ``walker`` settings, backend "c" gets the defaults with it
    at 0, the problem of the committed C package."""
    import dataclasses

    from cfmpfc.control.cfmpfc import CfMpfc
    from cfmpfc.control.cfmpfc_walker import CfmpfcWalker, planner_nlp, walker_settings
    from cfmpfc.models.cassie import load_cassie
    from cfmpfc.control.cfmpfc import CfmpfcSettings
    model = plant if plant.nq == 19 else load_cassie()
    s = walker or walker_settings(backend=backend)
    nlp = planner_nlp(model, terrain, s, cascaded)
    planner_settings = planner_settings or CfmpfcSettings(backend=backend)
    s = dataclasses.replace(s, timing=timing, planner_hz=planner_hz,
                            iterations=s.iterations if iterations is None else iterations)
    return CfmpfcWalker(CfMpfc(nlp, planner_settings), plant, s)


def cfmpfc_scene(name: str, seed: int = 0, v_des=None, seconds: float | None = None):
    """The scene (cfmpfc.sim.scenes) for CF-MPFC: the planner's 0.5 m/s by default (the
    stairs: ``SCENE_V_DES``); flat
    is the changing-velocity walk (CF-MPFC plans forward walking, no yaw); the operator
    holds the course's line (``LATERAL_GAIN``)."""
    from dataclasses import replace

    from cfmpfc.sim.runner import CommandSchedule
    from cfmpfc.sim.scenes import build_scene
    scene = build_scene(name, seed, SCENE_V_DES.get(name, V_DES) if v_des is None else v_des,
                        seconds)
    scene = replace(scene, lateral_gain=LATERAL_GAIN)
    if name == "flat" and v_des is None:
        scene = replace(scene, commands=CommandSchedule(FLAT_COMMANDS), goal=False,
                        duration=FLAT_SECONDS if seconds is None else float(seconds))
    return scene


def run_cfmpfc(scene, timing: str = "ideal", planner_hz: float | None = 20.0,
               springs: bool = False, progress=None, faults=None, walker_settings=None,
               backend: str = PLANNER_BACKEND, source=None, start_offset=(0.0, 0.0)):
    """(record, closed loop, walker) of one CF-MPFC run of ``scene``; ``source``: the
    measurement source (None: ground truth; `cfmpfc.sim.perceived.Perceived` for footholds
    and the clearance query from the depth camera's map, and the estimated state)."""
    from cfmpfc.sim.runner import ClosedLoop, Faults, RunSettings
    loop = ClosedLoop(scene.terrain, RunSettings(duration=scene.duration, commands=scene.commands,
                                                 stop_at_goal=scene.goal, springs=springs,
                                                 faults=faults or Faults(),
                                                 lateral_gain=scene.lateral_gain,
                                                 path_y=float(scene.terrain.start[1]),
                                                 start_offset=start_offset), source=source)
    walker = make_walker(scene.terrain, loop.cassie, timing, planner_hz,
                         walker=walker_settings, backend=backend)
    return loop.run(walker, progress=progress), loop, walker


# --- what a run says --------------------------------------------------------------------

def planned_targets(record) -> list[tuple[float, int, np.ndarray]]:
    """(time, stance foot, planned next footstep) from a record's debug output: the
    CF-MPFC walker's plans (``plan``: footsteps[1] from the stance foot) or a walking
    controller's ``next_footstep`` beside its ``stance``."""
    out = []
    for e in record.debug:
        plan = e.get("plan")
        if plan is not None:
            steps = np.asarray(plan["footsteps"], float)
            if len(steps) > 1:
                out.append((float(plan["t_in_force"]), int(plan["stance_foot"]), steps[1]))
        elif e.get("next_footstep") is not None and e.get("stance") is not None:
            out.append((float(e["t"]), int(e["stance"]), np.asarray(e["next_footstep"], float)))
    return out


def touchdown_errors(record) -> np.ndarray:
    """Horizontal distance [m] of each touchdown's foot centre from the footstep the plan in
    force just before it wanted for that foot (touchdowns without a plan are skipped)."""
    targets = planned_targets(record)
    errors = []
    for td in record.touchdowns:
        foot = 0 if td.foot == "left" else 1
        best = None
        for t, stance, p in targets:
            if t < td.t - 1e-9 and stance != foot:
                best = p
            elif t >= td.t:
                break
        if best is not None and np.all(np.isfinite(best)):
            errors.append(float(np.linalg.norm(np.asarray(td.centre)[:2] - best[:2])))
    return np.asarray(errors)


def max_step(record) -> float:
    """The largest height change between consecutive touchdowns on surfaces [m]."""
    z = [td.centre[2] for td in record.touchdowns if td.on_surface]
    return float(np.max(np.abs(np.diff(z)))) if len(z) > 1 else 0.0


def min_clearance(record, loop) -> float | None:
    """The MuJoCo-measured minimum swing-foot distance to the terrain (cfmpfc.sim.clearance)."""
    from cfmpfc.sim.clearance import swing_clearance, swing_masks
    if not len(record.t):
        return None
    f = loop.settings.falls
    swing = swing_masks(record.contact_forces, record.t, f.liftoff_force, f.touchdown_force)
    return swing_clearance(loop.sim, record.q, swing).minimum


def _stat(x, scale: float, keys=("mean", "p99", "max")) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)] * scale
    if not len(x):
        return {k: None for k in keys}
    values = {"mean": np.mean(x), "median": np.median(x), "p99": np.percentile(x, 99),
              "max": np.max(x)}
    return {k: float(values[k]) for k in keys}


def result_json(scene, record, loop, timing: str) -> dict:
    """The stable JSON of one run (module docstring)."""
    from cfmpfc.sim.record import summarize
    s = summarize(record)
    tim = record.timings
    plan = np.asarray(tim.get("plan", np.full(len(record.t), np.nan)), float)
    track = np.asarray(tim.get("track", np.full(len(record.t), np.nan)), float)
    ticked = np.flatnonzero(np.isfinite(plan))
    ticks = len(ticked)
    walking_s = s["sim_s"] - (float(record.t[ticked[0]]) if ticks else 0.0)   # after a sway
    errors = touchdown_errors(record)
    return {"terrain": scene.name, "seed": scene.seed, "success": s["success"],
            "reason": s["reason"], "sim_s": s["sim_s"], "distance_m": s["distance_m"],
            "mean_speed": s["mean_speed"], "command": s["command"],
            "footsteps": s["footsteps"], "footsteps_on_footholds": s["footsteps_on_footholds"],
            "real_time_factor": s["real_time_factor"],
            "osc_us": _stat(track, 1e6, ("median", "p99", "max")),
            "mpfc_ms": _stat(plan, 1e3, ("median", "p99", "max")),
            "timing": timing, "solve_ms": _stat(plan, 1e3),
            "planner_hz": ticks / walking_s if ticks and walking_s > 0 else None,
            "touchdown_error_m": {"mean": float(errors.mean()) if len(errors) else None,
                                  "max": float(errors.max()) if len(errors) else None},
            "min_clearance_m": min_clearance(record, loop), "max_step_m": max_step(record)}


# --- outputs ------------------------------------------------------------------------------

def plot_run(record, path, title: str = "") -> pathlib.Path:
    """Solve time per planner tick and the motor tracking error between ticks."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plan = np.asarray(record.timings.get("plan", []), float)
    t = np.asarray(record.t)
    ticks = np.isfinite(plan) if len(plan) else np.zeros(len(t), bool)
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(t[ticks], 1e3 * plan[ticks], ".", ms=3)
    ax[0].set_ylabel("CF-MPFC tick [ms]")
    ax[0].set_title(title)
    err = [(e["t"], e["tracking_error"]) for e in record.debug if "tracking_error" in e]
    if err:
        te, ev = np.array(err).T
        ax[1].plot(te, ev, "-", lw=1)
    ax[1].set_ylabel("max motor error [rad]")
    ax[1].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw_plans(viewer, record, max_plans: int = 150) -> None:
    """Each plan's predicted footsteps and CoM over the replay (every k-th plan)."""
    plans = [e["plan"] for e in record.debug if "plan" in e]
    if not plans:
        return
    stride = max(1, int(np.ceil(len(plans) / max_plans)))
    for k, plan in enumerate(plans[::stride]):
        com = np.asarray(plan["com"], float)
        if len(com) >= 2 and np.all(np.isfinite(com)):
            viewer.add_com_path(com, name=f"plans/{k}/com")
        steps = np.asarray(plan["footsteps"], float)[1:]
        if len(steps) and np.all(np.isfinite(steps)):
            viewer.add_footsteps(steps, name=f"plans/{k}/footsteps", radius=0.012)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--terrain", default="blocks", metavar="SCENE|FILE.yaml",
                   help="blocks, stones, beam, stairs, flat or a terrain YAML file (blocks)")
    p.add_argument("--seed", type=int, default=0, help="stepping-stones seed (default 0)")
    p.add_argument("--timing", default="ideal", choices=("ideal", "realtime"),
                   help="plans take effect at once or after their measured compute time")
    p.add_argument("--planner-hz", type=float, default=20.0,
                   help="planner ticks per simulated second (20); 0: as fast as it solves "
                        "(realtime only)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated time at most (default: enough to reach the goal)")
    p.add_argument("--v-des", type=float, nargs=2, default=None, metavar=("VX", "VY"),
                   help="commanded velocity (default 0.5 0; flat: a changing schedule)")
    p.add_argument("--iterations", type=int, default=1, metavar="N",
                   help="real-time SQP iterations per planner tick (1; at most 20)")
    p.add_argument("--swing-midpoint", type=float, default=None, metavar="W",
                   help="weight of the swing clearance between knots (CostWeights."
                        "swing_midpoint, not in the thesis; default: the walker's, 1000 on a "
                        "terrain with 10 cm or more of height change, else 0, and 0 with "
                        "--backend c, whose committed package is generated without it; "
                        "0: off; 4000 = Q_psi)")
    p.add_argument("--swing-shank", type=float, default=0.0, metavar="W",
                   help="weight of the tarsus clearance (CostWeights.swing_shank, not in the "
                        "thesis; default 0: off; not with --backend c)")
    p.add_argument("--springs", action="store_true", help="simulate the leaf springs")
    p.add_argument("--lateral-gain", type=float, default=None, metavar="G",
                   help=f"the operator's lateral velocity per metre off the course's line "
                        f"[1/s] ({LATERAL_GAIN:g}; 0: none)")
    p.add_argument("--backend", default=PLANNER_BACKEND, choices=("hpipm", "osqp", "c"),
                   help="the planner's QP path: hpipm (exact, default), osqp (20 + 20 "
                        "iterations) or c (the generated C solver of the osqp path)")
    p.add_argument("--perception", action="store_true",
                   help="footholds and the swing-clearance query (the map's signed distance) "
                        "from the pelvis depth camera through the elevation map and S3, "
                        "delivered after the measured perception time (as sim mpfc)")
    p.add_argument("--estimation", action="store_true",
                   help="the planner and the tracker see the invariant EKF's state (needs --springs)")
    p.add_argument("--out", default="out", help="folder for the PNG and the record (out)")
    p.add_argument("--html", default=None, metavar="PATH",
                   help="replay page (default OUT/sim_cfmpfc_<scene>.html; '' for none)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _fmt(st: dict, unit: str, keys=("mean", "max")) -> str:
    if st.get(keys[0]) is None:
        return "none"
    return ", ".join(f"{k} {st[k]:.3g}" for k in keys) + f" {unit}"


def main(args: argparse.Namespace) -> int:
    hz = None if args.planner_hz == 0 else args.planner_hz
    if hz is None and args.timing != "realtime":
        print("cfmpfc sim cfmpfc: --planner-hz 0 (as fast as it solves) needs --timing realtime")
        return 2
    if hz is not None and not (0 < hz <= 2000):
        print(f"cfmpfc sim cfmpfc: --planner-hz: expected 0 < rate <= 2000, got {hz}")
        return 2
    try:
        scene = cfmpfc_scene(args.terrain, args.seed, args.v_des, args.seconds)
        if args.lateral_gain is not None:
            if not (np.isfinite(args.lateral_gain) and args.lateral_gain >= 0):
                raise ValueError(f"--lateral-gain: expected a gain >= 0, got {args.lateral_gain}")
            scene = dataclasses.replace(scene, lateral_gain=args.lateral_gain)
        if not 1 <= args.iterations <= 20:
            raise ValueError(f"--iterations: expected 1 to 20, got {args.iterations}")
        from cfmpfc.control.cfmpfc_walker import midpoint_weight, walker_settings
        if args.swing_midpoint is not None and not (np.isfinite(args.swing_midpoint)
                                                    and args.swing_midpoint >= 0):
            raise ValueError(f"--swing-midpoint: expected a weight >= 0, got {args.swing_midpoint}")
        if not (np.isfinite(args.swing_shank) and args.swing_shank >= 0):
            raise ValueError(f"--swing-shank: expected a weight >= 0, got {args.swing_shank}")
        if args.swing_shank and args.backend == "c":
            raise ValueError("--swing-shank with --backend c: the C solver has no tarsus "
                             "clearance rows")
        walker = walker_settings(args.swing_midpoint, args.backend, iterations=args.iterations,
                                 swing_shank=args.swing_shank)
        args.swing_midpoint = midpoint_weight(scene.terrain, walker)
        if args.swing_midpoint and args.backend == "c":
            raise ValueError("--swing-midpoint with --backend c: the committed C package is "
                             "generated without it (build one with `cfmpfc codegen cfmpfc "
                             "--solver --swing-midpoint W` and pass it as CfmpfcSettings.c_library)")
    except ValueError as exc:
        print(f"cfmpfc sim cfmpfc: {exc}")
        return 2
    seed = f" (seed {scene.seed})" if scene.seed is not None else ""
    rate = f"{hz:g} Hz" if hz else "as fast as it solves"
    print(f"scene {scene.name}{seed}: {len(scene.terrain.footholds)} footholds, "
          f"{scene.duration:.1f} s at most; CF-MPFC ({args.backend}) at {rate}, "
          f"{args.iterations} SQP iteration{'s' if args.iterations > 1 else ''} per tick, "
          f"timing {args.timing}, "
          + (f"between-knot clearance {args.swing_midpoint:g}, " if args.swing_midpoint else "")
          + (f"tarsus clearance {args.swing_shank:g}, " if args.swing_shank else "")
          + f"{'spring' if args.springs else 'fixed-spring'} plant; operator lateral hold "
          f"{scene.lateral_gain:g} 1/s")
    source = None
    if args.estimation and not args.springs:
        print("cfmpfc sim cfmpfc: --estimation needs --springs (the estimator's leg "
              "kinematics and contact detection are the spring model's, as on the robot)")
        return 2
    if args.perception or args.estimation:
        from cfmpfc.commands.sim.mpfc import perceived_source
        source = perceived_source(args.perception, args.estimation, scene.seed or 0)
        print(f"footholds: {'perceived' if args.perception else 'ground truth'}; state: "
              f"{'estimated' if args.estimation else 'ground truth'}")
    progress, close_bar = sim_progress(scene.duration, args.no_progress)

    record, loop, _ = run_cfmpfc(scene, args.timing, hz, args.springs, progress,
                                 walker_settings=walker, backend=args.backend, source=source)
    close_bar()
    out = result_json(scene, record, loop, args.timing)
    out["iterations"] = args.iterations
    out["swing_midpoint"] = args.swing_midpoint
    out["swing_shank"] = args.swing_shank
    detail = record.meta.get("detail")
    print(f"result: {'SUCCESS' if out['success'] else 'FAILED'} ({out['reason']}"
          f"{': ' + detail if detail else ''})")
    print(f"distance {out['distance_m']:.2f} m in {out['sim_s']:.2f} s; mean speed "
          f"[{out['mean_speed'][0]:.3f}, {out['mean_speed'][1]:.3f}] m/s against "
          f"[{out['command'][0]:.3f}, {out['command'][1]:.3f}]; largest step "
          f"{100 * out['max_step_m']:.1f} cm")
    print(f"planner tick: {_fmt(out['solve_ms'], 'ms', ('mean', 'p99', 'max'))}; achieved "
          f"{out['planner_hz'] or 0:.1f} Hz ({args.timing})")
    sqp = _stat(record.timings.get("sqp", []), 1e3)
    print(f"  of which the SQP iteration: {_fmt(sqp, 'ms', ('mean', 'p99', 'max'))}")
    print(f"PD + feedforward cycle: {_fmt(out['osc_us'], 'us', ('median', 'p99', 'max'))}")
    print(f"footsteps {out['footsteps']}, on footholds {out['footsteps_on_footholds']}; "
          f"touchdown error against the plan {_fmt(out['touchdown_error_m'], 'm')}")
    mc = out["min_clearance_m"]
    print(f"minimum swing-foot distance to the terrain (MuJoCo): "
          f"{'n/a' if mc is None else f'{100 * mc:.1f} cm'}")
    rtf = out["real_time_factor"]
    print(f"real-time factor {rtf:.2f} (simulated {out['sim_s']:.2f} s in "
          f"{record.meta['wall_s']:.1f} s)" if rtf else "real-time factor n/a")
    folder = pathlib.Path(args.out)
    stem = f"sim_cfmpfc_{scene.name}"
    paths = [record.save(folder / f"{stem}.npz"),
             plot_run(record, folder / f"{stem}.png", f"{scene.name}, {args.timing}")]
    html = folder / f"{stem}.html" if args.html is None else args.html
    if html:
        from cfmpfc.viz.replay import write_replay
        paths.append(write_replay(record, loop.cassie, scene.terrain, html,
                                  f"cfmpfc sim cfmpfc {scene.name}",
                                  decorate=lambda viewer: draw_plans(viewer, record)))
    for path in paths:
        print(f"wrote {path}")
    write_json(args.json, out)
    return 0 if out["success"] else 1
