"""The bridge process: the plant FMU served as a MAVLink vehicle (contract 2, sim profile).

Lockstep (default): publish the state of step k (ODOMETRY, time_usec = t_k), wait for the
HIL_ACTUATOR_CONTROLS stamped t_k, apply it, doStep, repeat -- deterministic, as fast as the two
processes allow. A lost datagram is covered by re-sending the state (bounded retries); a controller
silent for `command_timeout` gets the failsafe (zero wrench, STATUSTEXT, logged event) and ends the
run with exit_codes.FAILSAFE. Real time (`realtime=True`): step k happens at wall time k dt / rate; the
latest command for the step is applied, the previous one held if it is late, and the failsafe
engages while the controller is silent and releases when it is back.

In thruster mode ([plant] input_mode = "thrusters") HIL_ACTUATOR_CONTROLS carries the eight thruster
commands in controls[0:8] instead of the wrench, and each step also logs /plant/thrusters.

The run ends when the controller disarms (COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM, param1 = 0:
its reference is flown), at the scenario's time limit, or on a failsafe. Input that breaks the
contract (garbage, NaN, a stale or future time_usec, a wrong source) is counted by reason and never
reaches the plant.
"""

import collections
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fmu_src.variables import (
    N_THRUSTERS,
    OUT_EULER,
    OUT_NU,
    OUT_NU_DOT,
    OUT_POS,
    OUT_QUAT,
    OUT_TAU_APPLIED,
    OUT_THRUST,
)
from uuv.core.disturbance import current_from
from uuv.core.mixer import FRAMES
from uuv.core.thruster import CURVES
from uuv.core.sensors import sensors_from
from uuv.mavlink import exit_codes, lean, wire
from uuv.mavlink.handover import LISTENING
from uuv.mavlink.lifetime import LinkedProcess
from uuv.mavlink.signing import Signing
from uuv.mavlink.timing import Samples, spread
from uuv.runlog.json_template import EXTRA, EXTRA_INT, F64, Template
from uuv.runlog.topics import POSE_PERIOD_NS
from uuv.runlog.writer import LOCKSTEP_WRITE_EVERY
from uuv.scenario import Scenario

from .plant import plant_from_scenario

COUNTERS_PERIOD_NS = 1_000_000_000  # /counters once per simulated second
SCENE_PERIOD_NS = 5_000_000_000  # /scene (hull and the reference path so far) every 5 simulated s
SCENE_PATH_POINTS = 2000  # at most this many path points are kept (200 s of 10 Hz reports; then thinned)
MAX_RESEND_INTERVAL = 0.5  # s wall
DISARMED = "disarmed"  # the controller ended the run
ANSWERED = "answered"  # the fast answer stepped the plant and sent the next state itself


def plant_state_message(sim_ns: int, time: float, outputs: np.ndarray, current: list, error_code: int) -> dict:
    """`/plant/state` of one step from a copy of the FMU's outputs (as lists: one `tolist` and list
    slices cost less than numpy's slices, and orjson writes a list of floats as it writes the array)."""
    values = outputs.tolist()
    return {"time": time, "pos": values[OUT_POS], "quat": values[OUT_QUAT], "nu": values[OUT_NU],
            "nu_dot": values[OUT_NU_DOT], "euler": values[OUT_EULER], "current": current, "error_code": error_code}


def plant_wrench_message(sim_ns: int, time: float, requested: np.ndarray, outputs: np.ndarray) -> dict:
    """`/plant/wrench` of the step from `time`: the wrench asked for, and as applied (`outputs`: a copy
    of the FMU's outputs after that step)."""
    return {"time": time, "requested": requested, "applied": outputs[OUT_TAU_APPLIED].tolist()}


def plant_state_template() -> Template:
    """`plant_state_message`'s JSON, key for key: main = the outputs' copy, extra = (time, current (3),
    error_code). The log renders it in one compiled call (`RunLog.publish_rendered`, checked once)."""
    template = Template()
    template.begin(b"{")
    template.field("time", EXTRA, 0)
    for key, part in (("pos", OUT_POS), ("quat", OUT_QUAT), ("nu", OUT_NU), ("nu_dot", OUT_NU_DOT),
                      ("euler", OUT_EULER)):
        template.sliced(key, F64, part)
    template.field("current", EXTRA, 1, 3)
    template.field("error_code", EXTRA_INT, 4)
    template.end(b"}")
    return template


def plant_wrench_template() -> Template:
    """`plant_wrench_message`'s JSON: main = the outputs' copy after the step, extra = (time, requested (6))."""
    template = Template()
    template.begin(b"{")
    template.field("time", EXTRA, 0)
    template.field("requested", EXTRA, 1, 6)
    template.sliced("applied", F64, OUT_TAU_APPLIED)
    template.end(b"}")
    return template


@dataclass(frozen=True)
class Command:
    time_usec: int
    value: np.ndarray  # the wrench, or in thruster mode the eight commands
    received: float  # wall, monotonic


@dataclass
class VehicleTimeouts:
    """Wall-clock limits of the link (s). Defaults tolerate a loaded CI machine."""
    connect_timeout: float = 30.0  # waiting for the controller's first HEARTBEAT
    command_timeout: float = 5.0  # no valid command for this long: failsafe
    resend_interval: float = 0.02  # lockstep: first re-send of the state; the interval then doubles
    failsafe_exit: float = 10.0  # real time: a failsafe this long ends the run


@dataclass
class Stats:
    retries: int = 0
    max_retries_per_step: int = 0
    duplicate_commands: int = 0
    failsafes: int = 0
    late_commands: int = 0
    round_trip_s: Samples = field(default_factory=Samples)  # state sent -> its command received
    step_lateness_s: Samples = field(default_factory=Samples)  # real time: how late each step started


class SimVehicle(LinkedProcess):
    """One run of a scenario's plant behind a MAVLink endpoint, sim profile. A profile subclass
    (`ardusub_vehicle.ArduSubVehicle`) changes what is said on the wire, not the run around it."""

    name, system, component, announcement = "bridge", wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT, LISTENING
    fast_answer = True  # lockstep commands may take `fast_answer.FastAnswer` (False: the general path only)

    def __init__(self, scenario: Scenario, url: str, log_path, *, realtime: bool = False, rate: float = 1.0,
                 timing: VehicleTimeouts | None = None, summary_path=None, signing: Signing | None = None,
                 wire: str = "lean"):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        super().__init__(scenario, url, log_path, summary_path=summary_path, signing=signing, wire=wire)
        self.realtime, self.rate = realtime, rate
        self.timing = timing or VehicleTimeouts()
        self.dt = scenario.run.dt
        self.full_scale = np.array(scenario.full_scale)
        self.thrusters = scenario.plant.thrusters
        self.neutral = np.zeros(N_THRUSTERS if self.thrusters else 6)  # no thrust: the failsafe's command
        if self.thrusters:
            self.frame, self.curve = FRAMES[scenario.plant.frame], CURVES[scenario.plant.thrust_curve]
        self.stats = Stats()
        self.k = 0
        self.peer = None  # (sysid, compid) of the controller, fixed by its first HEARTBEAT
        self.ocean = current_from(scenario)  # the current over step k, fed to the FMU by _step
        self.current = self.ocean.value.tolist()
        self.sensors = sensors_from(scenario)  # between the plant and the wire; perfect: not in the loop
        if self._compiled_answer():
            from .compiled_answer import compiled
            compiled(signing is not None)  # compiled or loaded before the link opens (as the controller's)
        self.measured = None  # (pos, quat, nu) of this step as sent
        self._next_counters_ns = 0
        self._failsafe_on = False
        self._applied_usec = -1
        self._last_command_wall = None
        self._attached_wall = None
        self._loop_start = None
        self._wrench_log = None
        self._renderers = None  # `_log_renderers`
        self._inbox = collections.deque()
        self._target = None  # the last POSITION_TARGET_LOCAL_NED: (time_boot_ms, position)
        self._path: list = []
        self._path_stride, self._path_seen = 1, 0  # every `stride`-th reported point is in `_path`
        self._next_scene_ns = 0
        self._next_pose_ns = 0
        self._waiting = None  # lockstep, while waiting for this step's command: (state sent, re-sends so far)
        self._answered = False  # the fast answer took this step's command; the next state is out
        self._state_sent = None  # when the fast answer sent it (wall, monotonic)
        self._fast = None  # the fast answer (`fast_answer.FastAnswer.answer`), where the run is its common case

    # -- time ----------------------------------------------------------------------------------------
    @property
    def t_usec(self) -> int:
        return wire.usec(self.k * self.dt)

    def sim_ns(self) -> int:
        return self.t_usec * 1000

    # -- the run -------------------------------------------------------------------------------------
    def _main(self) -> int:
        with plant_from_scenario(self.scenario, instance_name="bridge") as self.plant:
            self.log.fmu(self.plant.guid, path=str(self.plant.fmu_files.fmu))
            return self._serve()

    def _serve(self) -> int:
        if not self._attach():
            self.outcome = "no controller"
            return exit_codes.NO_PEER
        limit_steps = math.floor(self.scenario.run.time_limit / self.dt + 1e-9) + 1
        self._install_fast_answer(limit_steps)
        wall_start = self._loop_start = time.monotonic()
        command = self.neutral
        while self.k <= limit_steps:
            if self._answered:
                self._answered, sent = False, self._state_sent
            else:
                sent = self._publish_state()
            if self.realtime:
                deadline = wall_start + (self.k + 1) * self.dt / self.rate
                self.stats.step_lateness_s.append(max(0.0, time.monotonic() - (deadline - self.dt / self.rate)))
                command = self._command_realtime(deadline, command, sent)
            else:
                command = self._command_lockstep(sent)
                if command is ANSWERED:
                    continue
            if command is DISARMED:
                self.outcome = "complete"
                return exit_codes.OK
            if command is None:  # the failsafe is applied for one last step, then the run ends
                self.outcome = "failsafe"
                self._step(self.neutral)
                return exit_codes.FAILSAFE
            self._step(command)
        self.outcome = "time limit"
        self._event("error", f"time limit {self.scenario.run.time_limit} s reached before the controller ended the run")
        return exit_codes.TIME_LIMIT

    def _install_fast_answer(self, limit_steps: int) -> None:
        """The fast path for lockstep commands (`fast_answer`), where the run is its common case: in one
        compiled call (`compiled_answer`) when the scenario flies the fast kernel (numba is then wanted),
        else in Python."""
        if self._fast_answer_applies() and self.link.lean and getattr(self.link.transport, "isolated", False):
            if self._compiled_answer():
                from .compiled_answer import CompiledAnswer as Answer
            else:
                from .fast_answer import FastAnswer as Answer
            self._fast = Answer(self, limit_steps).answer

    def _fast_answer_applies(self) -> bool:
        """What the fast answer needs of the run (the link's part apart): lockstep, wrench mode, perfect sensors."""
        return self.fast_answer and not self.realtime and not self.thrusters and self.sensors.perfect

    def _compiled_answer(self) -> bool:
        """Whether the fast answer is the compiled one: the scenario flies `[controller] kernel = "fast"`."""
        return self._fast_answer_applies() and self.scenario.controller.kernel == "fast"

    def _step(self, command: np.ndarray) -> None:
        """One FMU step under `command`: the wrench, or in thruster mode the eight commands."""
        self._drive(command)
        self.plant.step(self.dt)
        self._stepped(command)

    def _drive(self, command):
        """The FMU's inputs for the step under `command` (`_step`'s first part)."""
        if self.thrusters:
            self.plant.set_thrust_commands(command)
        else:
            self.plant.set_wrench(command)
        if self.ocean.varying:
            self.plant.set_current(self.ocean.value)

    def _stepped(self, command) -> None:
        """After the FMU's step under `command`: the current advanced, the step's logs, the next step."""
        requested = (self.frame.settled_wrench(np.clip(command, -1.0, 1.0), self.curve) if self.thrusters
                     else command)
        if self.ocean.varying:
            self.current = self.ocean.advance().tolist()
        self._wrench_log = (self.k, requested)  # logged with the next state's copy of the outputs, after its send
        if self.thrusters:
            self.log.publish("/plant/thrusters", {"time": self.k * self.dt, "commands": command,
                                                  "thrust": self.plant.outputs[OUT_THRUST]}, self.sim_ns())
        self.k += 1

    def _attach(self) -> bool:
        """Sim profile: wait for the controller's first HEARTBEAT; it is the only commander, and its
        address the only one heard from then on (latched)."""
        deadline = time.monotonic() + self.timing.connect_timeout
        while time.monotonic() < deadline:
            for msg in self._messages(0.1):
                if msg.get_type() == "HEARTBEAT" and msg.type == mavlink.MAV_TYPE_GCS and self._trusted(msg):
                    self._latch(msg)
                    self._heartbeat(force=True)
                    self._attached_wall = time.monotonic()
                    self._event("info", f"controller {self.peer} attached; flying {self.scenario.name} "
                                        f"{'in real time x%g' % self.rate if self.realtime else 'in lockstep'}")
                    return True
                if msg.get_type() != "HEARTBEAT":
                    self._refuse("unexpected_message")
        self._event("error", f"no controller HEARTBEAT on {self.url} within {self.timing.connect_timeout} s")
        return False

    # -- one step's exchange -----------------------------------------------------------------------------
    def _send_state(self) -> None:
        """This step's state on the wire (sim profile: one ODOMETRY)."""
        self.link.send((lean if self.link.lean else wire).odometry(self.t_usec, *self.measured))

    def _publish_state(self) -> float:
        """Send, then log, this step's state; returns when it was sent (wall, monotonic)."""
        out = self.plant.outputs
        pos, quat, nu = out[OUT_POS], out[OUT_QUAT], out[OUT_NU]
        self.measured = (pos, quat, nu) if self.sensors.perfect else self.sensors.measure(pos, quat, nu)
        sent = time.monotonic()
        self._send_state()
        self._log_state()
        return sent

    def _log_state(self) -> None:
        """What goes with this step's state once it is sent: its logs, the counters, the heartbeat."""
        out = self.plant.outputs
        sim_ns = self.sim_ns()
        if not self.sensors.perfect:
            self.log.publish("/sensors/measured", {"time": self.k * self.dt, "pos": self.measured[0],
                                                   "quat": self.measured[1], "nu": self.measured[2],
                                                   "fresh": list(self.sensors.fresh)}, sim_ns)
        outputs = out.copy()  # one copy of the outputs now, the messages built from it while waiting
        if self._wrench_log is not None:  # the last step's, logged after the new state is out
            self._publish_wrench(outputs)
        t, current, error_code = self.k * self.dt, self.current, self.plant.error_code
        if (renderers := self._log_renderers()) is not None:
            self.log.publish_rendered("/plant/state", sim_ns, renderers[0], outputs, (t, *current, error_code),
                                      plant_state_message, t, outputs, current, error_code)
        else:
            self.log.publish_built("/plant/state", sim_ns, plant_state_message, t, outputs, current, error_code)
        if sim_ns >= self._next_pose_ns:  # the 3D view needs no more than the wire's rate
            self.log.vehicle_pose(sim_ns, out[OUT_POS], out[OUT_QUAT])
            self._next_pose_ns = sim_ns + POSE_PERIOD_NS
        if sim_ns >= self._next_counters_ns:
            self._publish_counters()
            self._next_counters_ns = sim_ns + COUNTERS_PERIOD_NS
        self._heartbeat()
        self.log.stepped(self.k, wait=True)  # every LOCKSTEP_WRITE_EVERY-th state: the log's queue written now

    def _publish_wrench(self, outputs: np.ndarray) -> None:
        """The last step's /plant/wrench (`outputs`: a copy of the FMU's outputs after it)."""
        k, requested = self._wrench_log
        self._wrench_log = None
        sim_ns, t = wire.usec(k * self.dt) * 1000, k * self.dt
        if (renderers := self._log_renderers()) is not None:
            self.log.publish_rendered("/plant/wrench", sim_ns, renderers[1], outputs, (t, *requested),
                                      plant_wrench_message, t, requested, outputs)
        else:
            self.log.publish_built("/plant/wrench", sim_ns, plant_wrench_message, t, requested, outputs)

    def _log_write_every(self) -> int:
        """With the compiled answer and log (lockstep, the fast kernel) the bridge writes its log's queue
        every LOCKSTEP_WRITE_EVERY states, before it waits for the command, and the controller writes
        its own meanwhile (`RunLog`'s `write_every`). Elsewhere the idle turns write it: in real time
        the wall clock leaves the time, and with the reference kernel's Python logs the pair's writing
        is too uneven to share a wait (its loop measured 516 -> 539 us a step with it)."""
        return LOCKSTEP_WRITE_EVERY if self._compiled_log() else 0

    def _compiled_log(self) -> bool:
        """With the compiled answer: the path that compiles with numba anyway (the general path and the
        Python answer import none)."""
        return self._compiled_answer()

    def _log_renderers(self):
        """The compiled (/plant/state, /plant/wrench) when the log is compiled (made at the first call), else None."""
        if not self.log.compiled:
            return None
        if self._renderers is None:
            from uuv.runlog.compiled_log import Renderer
            self._renderers = (Renderer(plant_state_template()), Renderer(plant_wrench_template()))
        return self._renderers

    def _command_lockstep(self, sent: float):
        """The wrench commanded for this step, DISARMED, or None after the failsafe. While waiting the
        state is re-sent with a doubling interval (a lost datagram either way costs one re-send)."""
        now = time.monotonic()
        deadline, interval = now + self.timing.command_timeout, self.timing.resend_interval
        resend, retries = now + interval, 0
        try:
            return self._wait_lockstep(sent, deadline, interval, resend, retries)
        finally:
            self._waiting = None

    def _wait_lockstep(self, sent, deadline, interval, resend, retries):
        while True:
            self._waiting = (sent, retries)
            for msg in self._messages(max(0.0, min(deadline, resend) - time.monotonic())):
                result = self._handle(msg)
                if result is DISARMED:
                    return result
                if result is None:
                    continue
                if result.time_usec == self.t_usec:
                    self._accepted(result.time_usec, time.monotonic(), sent, retries)
                    return result.value
                if result.time_usec == self._applied_usec:
                    self.stats.duplicate_commands += 1  # the answer to a re-sent or duplicated state
                else:
                    self._refuse("stale_time")
            if self._answered:
                return ANSWERED
            now = time.monotonic()
            if now >= deadline:
                self._failsafe()
                return None
            if now >= resend:
                self.stats.retries += 1
                retries += 1
                self._send_state()
                interval = min(2 * interval, MAX_RESEND_INTERVAL)
                resend = now + interval
            self._heartbeat()

    def _accepted(self, time_usec: int, now: float, sent: float, retries: int) -> None:
        """Lockstep: the command for this step is in (`now`), `retries` re-sends of its state after `sent`."""
        self.stats.round_trip_s.append(now - sent)
        self.stats.max_retries_per_step = max(self.stats.max_retries_per_step, retries)
        self._applied_usec = time_usec

    def _command_realtime(self, deadline: float, held: np.ndarray, sent: float):
        """Until this step's wall deadline: the command for this step, else the newest late one,
        else the held wrench; zero (failsafe) while the controller is silent."""
        newest = None
        while True:
            for msg in self._messages(max(0.0, deadline - time.monotonic())):
                result = self._handle(msg)
                if result is DISARMED:
                    return result
                if result is not None and (newest is None or result.time_usec > newest.time_usec):
                    newest = result
            if time.monotonic() >= deadline:
                break
        if newest is not None and newest.time_usec > self._applied_usec:
            self._release_failsafe()
            if newest.time_usec < self.t_usec:
                self.stats.late_commands += 1
            else:
                self.stats.round_trip_s.append(newest.received - sent)
            self._applied_usec = newest.time_usec
            return newest.value
        silent = time.monotonic() - (self._last_command_wall or self._attached_wall)
        if silent < self.timing.command_timeout:
            return held
        if not self._failsafe_on:
            self._failsafe()
        return None if silent >= self.timing.command_timeout + self.timing.failsafe_exit else self.neutral

    def _failsafe(self) -> None:
        self._failsafe_on = True
        self.stats.failsafes += 1
        self._event("error", f"failsafe: no valid command for {self.timing.command_timeout:g} s at t = "
                             f"{self.k * self.dt:.2f} s; wrench zeroed")

    def _release_failsafe(self) -> None:
        if self._failsafe_on:
            self._failsafe_on = False
            self._event("warning", f"controller back at t = {self.k * self.dt:.2f} s; failsafe released")

    def _messages(self, timeout: float):
        """Received messages one by one; those after the one the caller stops at stay for its next call."""
        if not self._inbox:
            self._inbox.extend(self.link.receive(timeout, self._fast))
            if self._inbox and self._inbox[0] is ANSWERED:  # (only ever the first: `Link.receive`)
                self._inbox.popleft()
        while self._inbox and not self._answered:  # answered: what came after it is the next step's
            yield self._inbox.popleft()

    def _open_to_anyone(self, msg) -> bool:
        return msg.get_type() == "HEARTBEAT"  # other GCSs may say hello; they are ignored

    def _dispatch(self, msg):
        kind, source = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if self._speaks_as_peer(msg) and self._trusted(msg) and not self.link.from_peer(msg.address):
                self._heartbeat_from_elsewhere(msg)
            return None
        if kind == "HIL_ACTUATOR_CONTROLS":
            if msg.time_usec > self.t_usec:
                return self._refuse("future_time")
            try:
                value = (wire.commands_from_actuator_controls(msg) if self.thrusters else
                         wire.wrench_from_actuator_controls(msg, self.full_scale))
            except wire.WireError as e:
                return self._refuse(e.reason)
            if not self.realtime and msg.time_usec not in (self.t_usec, self._applied_usec):
                return self._refuse("stale_time")  # lockstep waits for this step's command (or sees a duplicate)
            if not self._from_peer(msg):
                return None
            self._last_command_wall = time.monotonic()
            return Command(msg.time_usec, value, self._last_command_wall)
        if kind in ("POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET"):
            if self._from_peer(msg):
                self._reference(msg)
            return None
        if kind == "COMMAND_LONG":
            if msg.target_system != wire.VEHICLE_SYSTEM:
                return self._refuse("wrong_target")
            if not self._from_peer(msg):
                return None
            supported = msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            self.link.send(mavlink.MAVLink_command_ack_message(
                msg.command, mavlink.MAV_RESULT_ACCEPTED if supported else mavlink.MAV_RESULT_UNSUPPORTED, 0, 0,
                *source))
            if not supported:
                return self._refuse("unsupported_command")
            if msg.param1 == 0:
                self._event("info", f"controller disarmed at t = {self.k * self.dt:.2f} s: run complete")
                return DISARMED
            return None
        return self._refuse("unexpected_message")

    def _heartbeat_from_elsewhere(self, msg) -> None:
        """The controller's ids, trusted, from an address other than the latched one: a restarted
        controller, or an impostor. Signed, the signature says it is ours: re-attach. Unsigned, only
        once the failsafe has engaged (the old controller is silent); before that it is refused."""
        if msg.address in self._former_addresses:
            self._from_peer(msg)  # the one it left is still alive: refused, and the run is contested
        elif self.signing is not None:
            self._relatch(msg, "authenticated by its signature")
        elif self._failsafe_on:
            self._relatch(msg, "unsigned, after the failsafe engaged")
        else:
            self._from_peer(msg)  # refused and counted: the attached controller is alive

    def _reference(self, msg) -> None:
        """The controller's report of its reference: to /reference/pose, and the path to /scene."""
        if msg.get_type() == "POSITION_TARGET_LOCAL_NED":
            self._target = (msg.time_boot_ms, [msg.x, msg.y, msg.z])
            return
        if self._target is None or self._target[0] != msg.time_boot_ms:
            return
        sim_ns, pos = msg.time_boot_ms * 1_000_000, self._target[1]
        self.log.reference_pose(sim_ns, pos, list(msg.q))
        self._add_to_path(pos)
        if sim_ns >= self._next_scene_ns:
            self.log.scene(sim_ns, list(self._path))
            self._next_scene_ns = sim_ns + SCENE_PERIOD_NS

    def _add_to_path(self, pos) -> None:
        """The path so far in bounded memory: past SCENE_PATH_POINTS every other point is dropped and
        the stride doubles. Kept whole, an hour of HIL held 36 000 points (~5 MB) and re-encoded them
        all into each /scene."""
        self._path_seen += 1
        if (self._path_seen - 1) % self._path_stride:
            return
        self._path.append(pos)
        if len(self._path) >= SCENE_PATH_POINTS:
            del self._path[1::2]
            self._path_stride *= 2

    # -- reporting --------------------------------------------------------------------------------------
    def _heartbeat_message(self, active: bool):
        return wire.heartbeat(vehicle=True, active=active)

    def _event(self, level: str, text: str) -> None:
        """A warning or event: /log, and STATUSTEXT on the link (once a controller listens)."""
        super()._event(level, text)
        if getattr(self, "link", None) is not None and self.peer is not None:
            severity = {"info": mavlink.MAV_SEVERITY_INFO, "warning": mavlink.MAV_SEVERITY_WARNING}.get(
                level, mavlink.MAV_SEVERITY_ERROR)
            self.link.send(wire.statustext(text, severity))

    def counters(self) -> dict[str, int]:
        return {"retries": self.stats.retries, "max_retries_per_step": self.stats.max_retries_per_step,
                "duplicate_commands": self.stats.duplicate_commands, "failsafes": self.stats.failsafes,
                "late_commands": self.stats.late_commands, **self._thruster_counters(), **super().counters()}

    def _thruster_counters(self) -> dict[str, int]:
        """Thruster mode: commands beyond +-1 the plant clamped (the wire allows float32 slack only)."""
        plant = getattr(self, "plant", None)
        return {"clamped_thruster_commands": plant.clamped_commands} if self.thrusters and plant else {}

    def _publish_counters(self) -> None:
        self.log.publish("/counters", self.counters(), self.sim_ns())

    def _last_words(self, code: int) -> None:
        if self._wrench_log is not None:
            self._publish_wrench(self.plant.outputs.copy())
        if self._path:
            self.log.scene(self.sim_ns(), list(self._path))
        if self.peer is not None:
            self._heartbeat(force=True, active=False)

    def _end_note(self) -> str:
        return f" at t = {self.k * self.dt:.2f} s"

    def timing_figures(self) -> dict[str, dict[str, float]]:
        """Latency and jitter of the run, ms: state -> command round trip, and how late steps started
        (real time: the jitter of the pacing)."""
        return {"round_trip_ms": spread(self.stats.round_trip_s), "step_lateness_ms": spread(self.stats.step_lateness_s)}

    def _summary_details(self) -> dict:
        return {"steps": self.k, "sim_time_s": self.k * self.dt, "mode": "realtime" if self.realtime else "lockstep",
                "loop_wall_s": time.monotonic() - self._loop_start if self._loop_start else None, "rate": self.rate}
