"""``robot-sim``: MuJoCo Cassie (spring model) behind Cassie's UDP protocol.

It plays the robot's target PC: it listens on 127.0.0.1:25000 for ``cassie_user_in_t``
torque packets and sends ``cassie_out_t`` state packets to 127.0.0.1:25001, one per
0.5 ms step of simulated time (2 kHz). The plant is the closed-loop runner's own
(:class:`cfmpfc.sim.runner.ClosedLoop`: the same MuJoCo model, fall detection, touchdown
records and run record as ``cfmpfc sim``), driven by :class:`UdpRobotLink`, a "controller"
of the protocol that ticks at 2 kHz and whose torques come from the UDP link. So a walk
through the processes and a walk in one process end the same way and are compared with
the same numbers. Two clocks:

- ``lockstep`` (default): after sending state k it waits for the torque packet that
  answers k (its loopback byte is k's sequence number) and applies it over the next
  step, so simulated time advances only as fast as the stack answers, and the stack sees
  what the in-process runner's controller sees (torques computed from the state they act
  on). No answer within ``answer_timeout`` seconds (wall) is the robot's link-loss safety:
  the step runs with zero torque and the event is logged. Simulated time stands still
  while it waits, so this timeout only detects a dead stack; it is longer than the
  dispatcher's watchdog, whose zero-torque answers are the stack's own. Before the first
  state it waits (up to ``startup_timeout``) for the dispatcher's first packet, so a stack
  that is still loading finds the robot where it was put.
- ``realtime``: it steps on the wall clock at 2 kHz with the newest torque packet, as the
  robot does; with no packet for ``link_loss_timeout`` it applies zero torque.

It measures the end-to-end latency from sending a state packet to receiving the torque
packet that answers it, the one figure no single process can see. A side channel (port
25002, not Cassie's protocol) carries the true state for tests and ground-truth runs. The
IMU is ``cfmpfc.sim.imu.MujocoImu`` (optionally with the estimator's sensor noise model).
Fault injection (``drop_every``, ``malformed_every``) exercises the dispatcher.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cfmpfc.control.protocol import Command
from cfmpfc.estimation.lie import quat_xyzw_to_rot
from cfmpfc.hardware.cassie_io import fill_cassie_out
from cfmpfc.hardware.cassie_packets import (CASSIE_USER_IN, HEADER_LEN, PacketError,
                                            SequenceHeader, ground_truth_packet, new_cassie_out,
                                            pack, unpack)
from cfmpfc.hardware.loops import Outbox, ProcessLoop
from cfmpfc.hardware.udp import (CONTROLLER_PORT, GROUND_TRUTH_PORT, LOOPBACK, ROBOT_PORT,
                                 UdpEndpoint, check_address, check_port)

MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class RobotSimSettings:
    address: str = LOOPBACK                 # where the robot listens
    port: int = ROBOT_PORT
    controller_address: str = LOOPBACK
    controller_port: int = CONTROLLER_PORT
    ground_truth_port: int | None = GROUND_TRUTH_PORT
    allow_remote: bool = False
    mode: str = "lockstep"
    answer_timeout: float = 5.0             # lockstep: s (wall) to wait for an answer: above
                                            # the shipped dispatchers' 3 s watchdog, so the
                                            # stack's own fault handling acts first (1 s
                                            # fired once in CI on a loaded 2-core machine)
    startup_timeout: float = 120.0          # lockstep: s (wall) to wait for the controller
    link_loss_timeout: float = 0.01         # realtime: s (wall) without torques -> zero
    duration: float = 30.0                  # s of simulated time (the run is recorded)
    stop_at_goal: bool = False              # end when the pelvis crosses the terrain's goal
    terrain: str | None = None              # terrain YAML or builder name, None: the stack's
    collisions: bool = True                 # plant fidelity as the runner's RunSettings
    motor_curve: bool = True
    sensor_noise: bool = False              # IMU and encoder noise (cfmpfc.estimation.sensors)
    seed: int = 0                           # ... from this seed
    drop_every: int = 0                     # fault injection: skip every n-th state packet
    malformed_every: int = 0                # fault injection: send every n-th one truncated

    def __post_init__(self):
        for name in ("port", "controller_port"):
            check_port(getattr(self, name), name)
        for name in ("address", "controller_address"):
            check_address(getattr(self, name), self.allow_remote, name)
        if self.ground_truth_port is not None:
            check_port(self.ground_truth_port, "ground_truth_port")
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        for name in ("answer_timeout", "startup_timeout", "link_loss_timeout", "duration"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        for name in ("drop_every", "malformed_every", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {v!r}")


class UdpRobotLink:
    """A 2 kHz "controller" for the runner whose torques come over Cassie's UDP link."""

    def __init__(self, settings: RobotSimSettings, sim, report, stop_event):
        s = self.settings = settings
        self.sim, self.cassie, self.report, self.stop_event = sim, sim.cassie, report, stop_event
        self.rate_hz = 1.0 / sim.timestep
        self.link = UdpEndpoint((s.address, s.port), (s.controller_address, s.controller_port),
                                HEADER_LEN + CASSIE_USER_IN.itemsize, s.allow_remote)
        self.header = SequenceHeader()
        self.rec = new_cassie_out()
        self.u = np.zeros(self.cassie.nu)
        self.noise = None
        if s.sensor_noise:
            from cfmpfc.estimation.sensors import NoisySensors
            self.noise = NoisySensors(rng=np.random.default_rng(s.seed), dt=sim.timestep)
        self.sent = 0
        self.latency: list[float] = []           # s: state sent -> its answer received
        self.counts = {"no_answer": 0, "late_answers": 0, "malformed": 0, "dropped": 0,
                       "link_loss": 0}
        self._last_torque = time.perf_counter()
        self._next_tick = None

    # -- the protocol the runner calls ---------------------------------------------------
    def reset(self, t, measurement) -> None:
        from cfmpfc.sim.imu import MujocoImu

        self.imu = MujocoImu(self.sim)
        q, v = measurement.q, measurement.v
        gravity = np.array(self.sim.model.opt.gravity, float)
        self._imu = (np.asarray(v[3:6], float), quat_xyzw_to_rot(q[3:7]).T @ -gravity)
        if self.settings.mode == "lockstep" and not self._wait_for_controller():
            self._stop_detail = "no controller"

    def step(self, t, measurement) -> Command:
        if self.sent:
            sample = self.imu.read()                  # the step that just ended
            self._imu = (sample.gyro, sample.accel)
        if self.stop_event.is_set() or getattr(self, "_stop_detail", None):
            return Command(np.zeros(self.cassie.nu), status="stopped", stop=True,
                           detail=getattr(self, "_stop_detail", None) or "robot-sim stopped")
        seq, sent = self._send_state(measurement)
        if self.settings.mode == "lockstep":
            if seq is not None:
                self._wait_answer(seq, sent, self.settings.answer_timeout
                                  if self.sent > 1 else self.settings.startup_timeout)
        else:
            self._take_newest()
            self._hold_wall_clock()
        return Command(self.u.copy())

    # -- the link ------------------------------------------------------------------------
    def _send_state(self, meas) -> tuple[int | None, float]:
        """Send state k (and its ground truth); its sequence number, or None when fault
        injection withheld or spoiled it (then no answer is waited for: the torque of the
        previous step stays, as on the robot)."""
        s, sim = self.settings, self.sim
        q, v = meas.q, meas.v
        gyro, accel = self._imu
        q_m, v_m = q, v
        if self.noise is not None:
            reading = self.noise.read(meas.t, gyro, accel, q[7:], v[6:])
            gyro, accel = reading.imu.gyro, reading.imu.accel
            q_m, v_m = np.r_[q[:7], reading.q_joints], np.r_[v[:6], reading.v_joints]
        fill_cassie_out(self.cassie, q_m, v_m, sim.applied_torque(self.u), gyro, accel, self.rec)
        header = self.header.outgoing()
        self.sent += 1
        if s.ground_truth_port is not None:
            forces = meas.contact_forces if meas.contact_forces is not None else np.zeros((4, 3))
            self.link.sock.sendto(ground_truth_packet(header[0], meas.t, q, v, forces),
                                  (s.controller_address, s.ground_truth_port))
        packet = pack(self.rec, header)
        if s.drop_every and self.sent % s.drop_every == 0:
            self.counts["dropped"] += 1
            return None, time.perf_counter()
        if s.malformed_every and self.sent % s.malformed_every == 0:
            self.link.send(packet[:-7])
            return None, time.perf_counter()
        self.link.send(packet)
        return header[0], time.perf_counter()

    def _take(self, packet: bytes) -> int | None:
        """Apply a torque packet; return the state sequence number it answers."""
        try:
            header, rec = unpack(packet, CASSIE_USER_IN)
            u = np.asarray(rec["torque"], float)
            if not np.all(np.isfinite(u)):
                raise PacketError("non-finite torques")
        except PacketError as exc:
            self.counts["malformed"] += 1
            self.report("malformed_packet", f"torque packet dropped: {exc}")
            return None
        self.header.receive(header)
        self.u = u
        return header[1]

    def _wait_for_controller(self) -> bool:
        """Lockstep start: hold still until the dispatcher's first packet arrives."""
        deadline = time.perf_counter() + self.settings.startup_timeout
        while not self.stop_event.is_set() and time.perf_counter() < deadline:
            packet = self.link.receive(0.05)
            if packet is not None and self._take(packet) is not None:
                self.u = np.zeros(self.cassie.nu)      # a greeting, not a command
                return True
        self.report("no_controller", f"nothing arrived within {self.settings.startup_timeout} s")
        return False

    def _wait_answer(self, seq: int, sent: float, timeout: float) -> None:
        deadline = sent + timeout
        while not self.stop_event.is_set():
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                self.counts["no_answer"] += 1
                self.u = np.zeros(self.cassie.nu)
                self.report("no_answer", f"no torque packet for state {seq} within "
                                         f"{timeout} s: zero torque")
                return
            packet = self.link.receive(min(remaining, 0.05))
            if packet is None:
                continue
            answered = self._take(packet)
            if answered == seq:
                self.latency.append(time.perf_counter() - sent)
                return
            if answered is not None:
                self.counts["late_answers"] += 1

    def _take_newest(self) -> None:
        packet = self.link.receive(0.0)
        if packet is not None and self._take(packet) is not None:
            self._last_torque = time.perf_counter()
        elif time.perf_counter() - self._last_torque > self.settings.link_loss_timeout:
            if np.any(self.u):
                self.counts["link_loss"] += 1
                self.report("link_loss", "no torque packet: zero torque")
            self.u = np.zeros(self.cassie.nu)

    def _hold_wall_clock(self) -> None:
        now = time.perf_counter()
        self._next_tick = now if self._next_tick is None else self._next_tick + 1 / self.rate_hz
        delay = self._next_tick - time.perf_counter()
        if delay > 0:
            time.sleep(delay)

    def close(self) -> None:
        self.link.close()


class RobotSim(ProcessLoop):
    """The simulated robot as a loop: the runner's closed loop in one worker thread."""

    name = "robot-sim"

    def __init__(self, settings: RobotSimSettings = RobotSimSettings(), outbox: Outbox | None = None,
                 terrain=None, initial_state=None):
        super().__init__(outbox)
        import threading

        from cfmpfc.hardware.config import terrain_from_spec
        from cfmpfc.sim.runner import ClosedLoop, RunSettings

        self.settings = s = settings
        self.terrain = terrain_from_spec(s.terrain) if s.terrain is not None or terrain is None \
            else terrain
        self.loop = ClosedLoop(self.terrain, RunSettings(duration=s.duration,
                                                         stop_at_goal=s.stop_at_goal,
                                                         record_debug=False,
                                                         collisions=s.collisions,
                                                         motor_curve=s.motor_curve))
        self.sim, self.cassie = self.loop.sim, self.loop.cassie
        self._stop = threading.Event()
        self.robot = UdpRobotLink(s, self.sim, self.fault, self._stop)
        self.initial_state = initial_state
        self.record = None
        self.done = False

    def workers(self):
        return [self.run]

    def run(self, stop) -> None:
        import threading

        def relay():                                   # the runner's stop -> the link's
            stop.wait()
            self._stop.set()
        threading.Thread(target=relay, daemon=True).start()
        q0, v0 = self.initial_state if self.initial_state is not None else (None, None)
        self.record = self.loop.run(self.robot, q0, v0)
        self.done = True
        self.log.warning("robot-sim: run ended: %s %s", self.record.reason,
                         self.record.meta.get("detail", ""))

    @property
    def steps(self) -> int:
        return self.robot.sent

    @property
    def latency(self) -> list:
        return self.robot.latency

    @property
    def counts(self) -> dict:
        return self.robot.counts

    def stats(self) -> dict:
        from cfmpfc.sim.record import summarize

        out = super().stats()
        lat = np.array(self.robot.latency) * 1e3
        out.update(self.robot.counts)
        out.update({"steps": self.robot.sent, "sim_time": self.sim.time})
        if lat.size:
            out["latency_ms"] = {"median": float(np.median(lat)),
                                 "p99": float(np.percentile(lat, 99)),
                                 "max": float(lat.max()), "count": int(lat.size)}
        if self.record is not None:
            summary = summarize(self.record)
            out["run"] = {k: summary[k] for k in ("success", "reason", "detail", "sim_s",
                                                  "distance_m", "mean_speed", "footsteps",
                                                  "footsteps_on_footholds")}
            out["run"]["touchdowns"] = [{"t": td.t, "foot": td.foot, "centre": list(td.centre),
                                         "on_foothold": bool(td.on_foothold)}
                                        for td in self.record.touchdowns]
        return out

    def close(self) -> None:
        self._stop.set()
        self.robot.close()


__all__ = ["MODES", "RobotSim", "RobotSimSettings", "UdpRobotLink"]
