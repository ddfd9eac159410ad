"""The CF-MPFC walker split in two processes: the planner and the PD + feedforward tracker.

In simulation one :class:`~cfmpfc.control.cfmpfc_walker.CfmpfcWalker` plans on its schedule
and tracks the plan in force at 2 kHz. Here both halves are that class:

- :class:`CfmpfcPlannerHalf` (``cfmpfc`` process) ticks the planner when its schedule is
  due and returns each new plan as a ``cfmpfc_output_t``: knot times in robot time, the
  knots, and the torque of every interval (the plan spline's zero-order hold, so the
  tracker needs no contact forces to rebuild it);
- :class:`CfmpfcTrackerHalf` (the ``osc`` process with ``controller: pd``) has its
  schedule replaced by the newest message: the plan in force is rebuilt from it (once
  per message) and tracked by the walker's own PD + feedforward and spring mapping.

Both halves start their walking clock at their first state message, which is the same
packet, so their gait clocks agree.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from cfmpfc.control.cfmpfc_walker import CfmpfcWalker, PlanInForce
from cfmpfc.control.tracking import PlanSpline
from cfmpfc.hardware import lcmt, messages


def plan_message(utime, packet_count, walker: CfmpfcWalker, cur: PlanInForce
                 ) -> lcmt.cfmpfc_output_t:
    sp, plan = cur.spline, cur.plan
    msg = lcmt.cfmpfc_output_t()
    msg.utime, msg.packet_count = int(utime), int(packet_count)
    msg.num_knots, msg.nq, msg.nv, msg.nu = len(sp.times), sp.q.shape[1], sp.v.shape[1], \
        sp.u.shape[1]
    msg.t = sp.times + walker.t0
    msg.q, msg.v = sp.q, sp.v
    msg.num_intervals, msg.u = len(sp.u), sp.u
    steps = np.atleast_2d(np.asarray(plan.footsteps, float))
    msg.num_footsteps, msg.footsteps = len(steps), steps
    msg.stance_foot, msg.step = int(plan.stance_foot), int(plan.step)
    msg.status, msg.solve_time, msg.detail = str(cur.status), float(cur.solve_s), ""
    return msg


@dataclass
class _Trajectory:
    """What PlanSpline reads of a plan, with every interval's torque given."""

    times: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray


def plan_of(msg: lcmt.cfmpfc_output_t, model, t0: float) -> PlanInForce:
    """The plan in force a message carries, on the walking clock that started at ``t0``."""
    channel = "CFMPFC_OUTPUT"
    n, K = msg.num_knots, msg.num_intervals
    if K != n - 1 or (msg.nq, msg.nv, msg.nu) != (model.nq, model.nv, model.nu):
        raise messages.MessageError(f"{channel}: sizes ({n} knots, {K} intervals, nq {msg.nq}, "
                                    f"nv {msg.nv}, nu {msg.nu}) do not fit the planning model")
    tr = _Trajectory(messages._finite(channel, "t", msg.t, (n,)) - t0,
                     messages._finite(channel, "q", msg.q, (n, model.nq)),
                     messages._finite(channel, "v", msg.v, (n, model.nv)),
                     messages._finite(channel, "u", msg.u, (K, model.nu)))
    try:
        spline = PlanSpline(tr, model)
    except ValueError as exc:
        raise messages.MessageError(f"{channel}: {exc}") from exc
    steps = messages._finite(channel, "footsteps", msg.footsteps, (msg.num_footsteps, 3))
    plan = SimpleNamespace(trajectory=tr, footsteps=steps, stance_foot=int(msg.stance_foot),
                           step=int(msg.step), regions=())
    return PlanInForce(spline, plan, float(tr.times[0]), float(msg.solve_time), msg.status)


class CfmpfcPlannerHalf(CfmpfcWalker):
    """The planner: one :meth:`plan_tick` per state message, no tracking. The halves walk
    from rest (no start sway): the sway is tracking, and the two clocks must agree."""

    sways = False

    def plan_tick(self, t: float, meas, utime: int, packet_count: int):
        """The new plan as a message if one came into force on this state, else None."""
        q, v = np.asarray(meas.q, float), np.asarray(meas.v, float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return None
        if self.schedule.due(t):
            self._plan(t, t - self.t0, q, v, meas, {})
        cur = self.schedule.current(t)
        if cur is None or cur is self._in_force:
            return None
        self._in_force = cur
        return plan_message(utime, packet_count, self, cur)


class _LatestPlan:
    """The schedule's interface over the newest plan message (rebuilt once per message)."""

    def __init__(self, walker):
        self.walker, self.message, self._built = walker, None, (None, None)
        self.rejected = 0

    def reset(self) -> None:
        self.message, self._built = None, (None, None)

    def due(self, t: float) -> bool:
        return False

    def current(self, t: float):
        msg = self.message
        if msg is None:
            return self._built[1]
        if msg is not self._built[0]:
            try:
                self._built = (msg, plan_of(msg, self.walker.model, self.walker.t0))
            except messages.MessageError:
                self.rejected += 1
                self._built = (msg, self._built[1])
        return self._built[1]


class CfmpfcTrackerHalf(CfmpfcWalker):
    """PD + feedforward on the plans of CFMPFC_OUTPUT (``measurement.extras["plan"]``)."""

    sways = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.schedule = _LatestPlan(self)

    def reset(self, t: float, measurement=None) -> None:
        super().reset(t, None)                   # no cold-start plan: the planner makes it

    def step(self, t: float, measurement):
        self.schedule.message = (measurement.extras or {}).get("plan")
        return super().step(t, measurement)


__all__ = ["CfmpfcPlannerHalf", "CfmpfcTrackerHalf", "plan_message", "plan_of"]
