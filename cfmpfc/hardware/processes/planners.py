"""The planner processes: ``mpfc`` (ALIP MPFC) and ``cfmpfc`` (CF-MPFC), and how their
controllers are built from the YAML settings (shared with the tracker's halves)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from cfmpfc.control.protocol import WalkCommand
from cfmpfc.hardware import messages
from cfmpfc.hardware.config import as_mapping, build
from cfmpfc.hardware.loops import Outbox, ProcessLoop
from cfmpfc.hardware.processes.common import MeasurementView, Ticker


def walking_settings(cassie, mapping: dict, where: str):
    """WalkingSettings from YAML. Its ``mpfc`` section overrides, field by field, the MPFC
    settings the walking controller builds for itself when given none (the robot's mass,
    its reset map and margins), so the YAML carries the thesis's table B.1 and nothing
    the controller decides on its own; ``mass: robot`` is Cassie's mass from the model."""
    import dataclasses

    from cfmpfc.control.mpfc import ControllerSettings
    from cfmpfc.control.walking import WalkingController, WalkingSettings
    from cfmpfc.transcription.alip_mpfc import MpfcSettings

    data = dict(mapping or {})
    planner = data.pop("mpfc", None)
    settings = build(WalkingSettings, data, where)
    if planner is None:
        return settings
    if not isinstance(planner, dict):
        raise ValueError(f"{where}.mpfc: expected a mapping, got {type(planner).__name__}")
    planner, table = dict(planner), dict(planner.get("mpfc") or {})
    planner.pop("mpfc", None)
    if table.get("mass") == "robot":
        table.pop("mass")
    own = WalkingController(cassie, settings).mpfc.settings      # the controller's choice
    mpfc = build(MpfcSettings, {**as_mapping(own.mpfc), **table}, f"{where}.mpfc.mpfc")
    extra = build(ControllerSettings, planner, f"{where}.mpfc")
    chosen = {k: getattr(extra, k) for k in planner}
    return dataclasses.replace(settings, mpfc=dataclasses.replace(own, mpfc=mpfc, **chosen))


def cfmpfc_walker(cls, cassie, walker: dict, terrain, where: str):
    """A CF-MPFC walker half (``cls``) planning for ``terrain`` on the fixed-spring model
    and tracking on the spring-model robot, as ``cfmpfc sim cfmpfc --springs`` builds it."""
    from cfmpfc.control.cfmpfc import CfMpfc
    from cfmpfc.control.cfmpfc_walker import CfmpfcWalkerSettings, planner_nlp
    from cfmpfc.models.cassie import load_cassie

    settings = build(CfmpfcWalkerSettings, walker, where)
    return cls(CfMpfc(planner_nlp(load_cassie(), terrain, settings)), cassie, settings)


# --- ALIP MPFC ----------------------------------------------------------------------------

@dataclass(frozen=True)
class MpfcProcessSettings:
    walking: dict = field(default_factory=dict)   # WalkingSettings (the same as the osc's)
    command: tuple = (0.375, 0.0, 0.0)            # default walk command: vx, vy, yaw rate

    def __post_init__(self):
        if len(self.command) != 3 or not all(math.isfinite(x) for x in self.command):
            raise ValueError(f"command: expected [vx, vy, yaw_rate], got {self.command!r}")


class MpfcLoop(ProcessLoop):
    """The footstep planner: the walking state machine and ALIP MPFC on every newest
    state, a plan on MPFC_OUTPUT whenever MPFC ticked (its schedule, robot time). It
    starts with the first state after the first foothold set."""

    name = "mpfc"
    subscriptions = ("CASSIE_STATE_ESTIMATE", "FOOTHOLDS", "WALK_COMMAND")

    def __init__(self, settings: MpfcProcessSettings = MpfcProcessSettings(),
                 outbox: Outbox | None = None, cassie=None):
        super().__init__(outbox)
        from cfmpfc.hardware.walking_split import PlannerHalf
        from cfmpfc.models.cassie import load_cassie

        self.settings = s = settings
        self.cassie = cassie if cassie is not None else load_cassie(springs=True)
        self.planner = PlannerHalf(self.cassie, walking_settings(self.cassie, s.walking,
                                                                 "mpfc.walking"))
        self.view = MeasurementView(self.cassie, WalkCommand(s.command[:2], s.command[2]))
        self.ticker = Ticker(self.planner.rate_hz)   # the state machine runs when the OSC's does
        self._started = False
        self.solve_times: list[float] = []

    def handle(self, channel, msg, arrival) -> None:
        try:
            if self.view.take(channel, msg):
                return
            meas = self.view.measurement(msg, channel)
        except messages.MessageError as exc:
            self.fault("bad_message", str(exc))
            return
        if not self._started:
            if meas.footholds is None:           # never plan blind: wait for the terrain
                return
            self.planner.reset(meas.t, meas)
            self._started = True
        if not self.ticker.due(meas.t):
            return
        out = self.planner.plan_tick(meas.t, meas, msg.utime, msg.packet_count)
        if out is not None:
            self.solve_times.append(out.solve_time)
            if out.fallback:
                self.fault("mpfc_fallback", f"{out.status}: {out.detail}")
            self.publish("MPFC_OUTPUT", out)


# --- CF-MPFC ------------------------------------------------------------------------------

@dataclass(frozen=True)
class CfmpfcProcessSettings:
    walker: dict = field(default_factory=dict)    # CfmpfcWalkerSettings (as the tracker's)
    command: tuple = (0.5, 0.0, 0.0)              # the planner's walking velocity, yaw rate

    def __post_init__(self):
        if len(self.command) != 3 or not all(math.isfinite(x) for x in self.command):
            raise ValueError(f"command: expected [vx, vy, yaw_rate], got {self.command!r}")


class CfmpfcLoop(ProcessLoop):
    """The whole-body planner: CF-MPFC ticks on its schedule (robot time) from the newest
    state and footholds; each new plan on CFMPFC_OUTPUT. Starts with the first state after
    the first foothold set (the cold-start plan is solved on it)."""

    name = "cfmpfc"
    subscriptions = ("CASSIE_STATE_ESTIMATE", "FOOTHOLDS", "WALK_COMMAND")

    def __init__(self, settings: CfmpfcProcessSettings = CfmpfcProcessSettings(),
                 outbox: Outbox | None = None, cassie=None, terrain=None):
        super().__init__(outbox)
        from cfmpfc.hardware.cfmpfc_split import CfmpfcPlannerHalf
        from cfmpfc.models.cassie import load_cassie
        from cfmpfc.terrain import flat

        self.settings = s = settings
        self.cassie = cassie if cassie is not None else load_cassie(springs=True)
        self.planner = cfmpfc_walker(CfmpfcPlannerHalf, self.cassie, s.walker,
                                     terrain if terrain is not None else flat(), "cfmpfc.walker")
        self.view = MeasurementView(self.cassie, WalkCommand(s.command[:2], s.command[2]))
        self._started = False

    def handle(self, channel, msg, arrival) -> None:
        try:
            if self.view.take(channel, msg):
                return
            meas = self.view.measurement(msg, channel)
        except messages.MessageError as exc:
            self.fault("bad_message", str(exc))
            return
        if not self._started:
            if meas.footholds is None:
                return
            self.planner.reset(meas.t, meas)
            self._started = True
        out = self.planner.plan_tick(meas.t, meas, msg.utime, msg.packet_count)
        if out is not None:
            if out.status not in ("ok",):
                self.fault("cfmpfc_status", f"{out.status}")
            self.publish("CFMPFC_OUTPUT", out)


__all__ = ["CfmpfcLoop", "CfmpfcProcessSettings", "MpfcLoop", "MpfcProcessSettings",
           "cfmpfc_walker", "walking_settings"]
