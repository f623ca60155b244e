"""The controller process: a scenario's `Controller` flying a MAVLink vehicle (contract 2, sim profile).

It connects with any pymavlink connection string, announces itself with a GCS HEARTBEAT until the
vehicle's HEARTBEAT (MAV_TYPE_SUBMARINE) arrives, then answers every new ODOMETRY with one
HIL_ACTUATOR_CONTROLS echoing its time_usec (controls[0:6] the wrench over full scale; in thruster
mode controls[0:8] the thrusters' commands, -1..1). Its only clock is the vehicle's time_usec, so a run
over MAVLink computes what `closed_loop.simulate` computes, up to float32 on the wire. A repeated
ODOMETRY (the bridge re-sending after a loss) gets the same answer again without re-running the
law. When the reference has been flown it disarms the vehicle (COMMAND_LONG ARM_DISARM 0), which
ends the run; a vehicle silent for `state_timeout` gets a neutral command and the process stops.
"""

import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.core.metrics import TrackingFigures
from uuv.core.quaternion import Rquat, Rquat_times
from uuv.mavlink import exit_codes, lean, wire
from uuv.mavlink.handover import CONNECTED
from uuv.mavlink.lifetime import LinkedProcess
from uuv.mavlink.signing import Signing
from uuv.mavlink.timing import Intervals, Samples, spread
from uuv.runlog.json_template import F64, ROT, Template
from uuv.runlog.topics import POSE_PERIOD_NS
from uuv.runlog.writer import LOCKSTEP_WRITE_EVERY
from uuv.scenario import Scenario

from .closed_loop import run_summary
from .fast import RowState
from .node import Controller, ControllerInputError

SCENE_POINTS = 400  # reference path samples drawn in /scene
NO_EXTRA = np.empty(0)  # `/controller/state`'s template reads the row only


STATE_FIELDS = ("time", "sigma", "sigma_dot", "sigma_ddot", "pos_desired", "quat_desired", "nu_desired", "nu_r",
                "pos_error", "quat_error", "s", "a_hat", "P_norm", "forgetting", "e1", "margin", "tau_requested")
NAVIGATION_FIELDS = ("time", "pos_raw", "nu_raw", "pos", "nu", "navigation_sigma")
TRACKING_FIELDS = ("time", "pos_error", "attitude_error", "tau_requested", "tau_applied", "margin", "sigma",
                   "sigma_dot", "a_hat")  # what `TrackingFigures.add` takes, in its order


def state_message(sim_ns: int, s) -> dict:
    """`/controller/state` of one step `s` (a ControllerState, or the fast kernel's row by name);
    `pos_dot_d` is `Rquat_times(quat_d, nu_d[:3])`, not the matrix product (see `Rquat_times`)."""
    (time, sigma, sigma_dot, sigma_ddot, pos_d, quat_d, nu_d, nu_r, pos_err, quat_err, s_, a_hat, P_norm, forgetting,
     e1, margin, tau) = s.fields(STATE_FIELDS)
    return {"time": time, "sigma": sigma, "sigma_dot": sigma_dot, "sigma_ddot": sigma_ddot, "pos_d": pos_d,
            "quat_d": quat_d, "pos_dot_d": Rquat_times(quat_d.tolist(), nu_d[:3].tolist()), "omega_d": nu_d[3:], "nu_r": nu_r,
            "pos_err": pos_err, "quat_err": quat_err, "s": s_, "a_hat": a_hat, "P_norm": P_norm, "lambda": forgetting,
            "e1": e1, "margin": margin, "tau": tau}


def state_template(layout: dict) -> Template:
    """`state_message`'s JSON over the fast kernel's row (`fast.row_layout`), key for key: the log renders
    it in one compiled call (`RunLog.publish_rendered`, which checks it against `state_message` once)."""
    template = Template()
    template.begin(b"{")
    for key, name in (("time", "time"), ("sigma", "sigma"), ("sigma_dot", "sigma_dot"), ("sigma_ddot", "sigma_ddot"),
                      ("pos_d", "pos_desired"), ("quat_d", "quat_desired")):
        template.sliced(key, F64, layout[name])
    quat_d, nu_d = layout["quat_desired"], layout["nu_desired"]
    assert nu_d.start == quat_d.stop, "ROT reads v = nu_d[:3] right after q = quat_d"
    template.key("pos_dot_d")
    template.begin(b"[")
    for i in range(3):
        template.value(ROT, quat_d.start, i)
    template.end(b"]")
    template.sliced("omega_d", F64, slice(nu_d.start + 3, nu_d.stop))
    for key, name in (("nu_r", "nu_r"), ("pos_err", "pos_error"), ("quat_err", "quat_error"), ("s", "s"),
                      ("a_hat", "a_hat"), ("P_norm", "P_norm"), ("lambda", "forgetting"), ("e1", "e1"),
                      ("margin", "margin"), ("tau", "tau_requested")):
        template.sliced(key, F64, layout[name])
    template.end(b"}")
    return template


_POSITION_TARGET = mavlink.MAVLink_position_target_local_ned_message
_ATTITUDE_TARGET = mavlink.MAVLink_attitude_target_message


def reference_report(time_usec: int, pos, pos_dot, quat, omega) -> tuple:
    """`wire.reference_report`, packed with the two messages' layouts (`lean.Outgoing`: pymavlink's
    frames without its message objects, ~25 us of the controller's every tenth step; their log copies
    are the frames' decoded values, as for a pymavlink message). The velocity keeps `Rquat`'s matrix
    product: the frame's float32 values stay the bits they were."""
    ms = time_usec // 1000
    return (lean.Outgoing(_POSITION_TARGET, _POSITION_TARGET.unpacker.pack(
                ms, *pos, *pos_dot, 0.0, 0.0, 0.0, 0.0, 0.0, wire._POSITION_ONLY, mavlink.MAV_FRAME_LOCAL_NED)),
            lean.Outgoing(_ATTITUDE_TARGET, _ATTITUDE_TARGET.unpacker.pack(
                ms, *quat, *omega, 0.0, mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)))


def navigation_message(sim_ns: int, s) -> dict:
    """`/controller/navigation` of one step `s`: the measurement as given against the filter's."""
    time, pos_raw, nu_raw, pos, nu, sigma = s.fields(NAVIGATION_FIELDS)
    return {"time": time, "pos_raw": pos_raw, "nu_raw": nu_raw, "pos": pos, "nu": nu, "pos_sigma": sigma[:3],
            "velocity_sigma": sigma[3:]}


@dataclass
class ControllerTimeouts:
    """Wall-clock limits of the link (s)."""
    connect_timeout: float = 30.0  # waiting for the vehicle's HEARTBEAT
    state_timeout: float = 10.0  # no ODOMETRY for this long: neutral, stop
    ack_timeout: float = 2.0  # waiting for the ACK of the final disarm


class ControllerProcess(LinkedProcess):
    """One run of the scenario's controller against a vehicle, sim profile. A profile subclass
    (`ardusub_client.ArduSubControllerProcess`) changes what is said on the wire, not the loop."""

    name, system, component = "controller", wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT
    announcement = CONNECTED

    def __init__(self, scenario: Scenario, url: str, log_path, *, timing: ControllerTimeouts | None = None, summary_path=None,
                 signing: Signing | None = None, wire: str = "lean"):
        super().__init__(scenario, url, log_path, summary_path=summary_path, signing=signing, wire=wire)
        self.timing = timing or ControllerTimeouts()
        self.controller = Controller(scenario)
        if self.controller.kernel == "fast" and self.profile == "sim":
            from .fast_answer import compiled
            compiled(), compiled(report=True)  # the fast path's compiled calls, ready before the link opens (as the kernel)
        self.full_scale = np.array(scenario.full_scale)
        self.t_usec = 0
        self._dt_ns = round(scenario.run.dt * 1e9)  # a state's step: its time over this (`_log_state`)
        self.tracking = TrackingFigures()  # the summary's figures, step by step (memory stays flat)
        self._last_usec = None
        self._last_command = None
        self._wall_start = None
        self._next_report_usec = 0
        self._next_pose_ns = 0
        self._renderer = None  # `_state_renderer`
        self.commanding = False  # true once the vehicle may be commanded: from then on, neutral on exit
        self.last_command_wall = None
        self.compute_s = Samples()
        self.state_wall = Intervals()  # between the states answered

    def sim_ns(self) -> int:
        return self.t_usec * 1000

    def _main(self) -> int:
        return self._fly()

    def _fly(self) -> int:
        pending = self._wait_for_vehicle()
        if pending is None:
            self.outcome = "no vehicle"
            return exit_codes.NO_PEER
        if not self._prepare():
            self.outcome = "vehicle refused"
            return exit_codes.REFUSED
        self.commanding = True
        self._draw_reference()
        answer = self._fast_answer()
        answered = answer and answer.answered  # the type of what it handled
        self._wall_start = time.perf_counter()
        last_state = time.monotonic()
        while True:
            for msg in pending or self.link.receive(self._poll_interval(), answer):
                result = msg.result() if type(msg) is answered else self._handle(msg)
                if result == "state":
                    last_state = time.monotonic()
                elif result is not None:
                    return result
            pending = None
            self._heartbeat()
            self._keep_alive(time.monotonic() - last_state)
            if time.monotonic() - last_state > self.timing.state_timeout:
                self._stop_on_silence()
                return exit_codes.OK

    def _fast_answer(self):
        """The fast path from a lockstep ODOMETRY's datagram to its answer (`fast_answer.py`), or None
        where it does not apply (the reference kernel, another profile, another wire)."""
        if self.controller.kernel != "fast":
            return None
        from .fast_answer import FastAnswer  # numba: loaded already by the fast kernel
        return FastAnswer(self) if FastAnswer.applies(self) else None

    def _prepare(self) -> bool:
        """What must be agreed with the vehicle before the first command (sim profile: nothing)."""
        return True

    def _poll_interval(self) -> float:
        return min(0.5, self.timing.state_timeout)

    def _keep_alive(self, state_age: float) -> None:
        """Called between messages (sim profile: the lockstep needs nothing)."""

    def _wait_for_vehicle(self) -> list | None:
        """The messages that came after the vehicle's first HEARTBEAT, or None if none came."""
        deadline = time.monotonic() + self.timing.connect_timeout
        while time.monotonic() < deadline:
            self._heartbeat()
            messages = self.link.receive(0.1)
            for i, msg in enumerate(messages):
                if msg.get_type() == "HEARTBEAT" and self._is_vehicle(msg) and self._trusted(msg):
                    if not self.link.may_be_peer(msg.address):  # udpout: only the vehicle we talk to
                        self._refuse("wrong_address")
                        continue
                    self._latch(msg)  # its address is the only one heard from now on
                    self._event("info", f"vehicle {self.peer} found on {self.url}; flying {self.scenario.name}")
                    return messages[i + 1:]
        self._event("error", f"no vehicle HEARTBEAT on {self.url} within {self.timing.connect_timeout} s")
        return None

    def _is_vehicle(self, heartbeat) -> bool:
        return heartbeat.type == mavlink.MAV_TYPE_SUBMARINE

    def _dispatch(self, msg):
        kind = msg.get_type()
        if kind == "ODOMETRY":
            return self._on_state(msg)
        if kind == "HEARTBEAT":
            if msg.system_status == mavlink.MAV_STATE_POWEROFF and self._trusted(msg) and self._from_peer(msg):
                if self.outcome != "complete":
                    self.outcome = "vehicle ended the run"
                    self._event("warning", "the vehicle ended the run (HEARTBEAT POWEROFF)")
                return exit_codes.OK
            return None
        if kind == "STATUSTEXT":
            if self._from_peer(msg):
                self.log.text(self.sim_ns(), "warning", f"vehicle: {msg.text}")
            return None
        if kind == "COMMAND_ACK":
            if msg.target_system not in (0, wire.CONTROLLER_SYSTEM):
                return self._refuse("wrong_target")
            self._from_peer(msg)
            return None
        return self._refuse("unexpected_message")

    def _on_state(self, msg):
        try:
            t_usec, pos, quat, nu = wire.state_from_odometry(msg)
        except wire.WireError as e:
            return self._refuse(e.reason)
        return self._timed(msg, self._state(t_usec, pos, quat, nu, msg))

    def _timed(self, msg, result):
        """Record, for a state answered, how long the answer took and when the state came."""
        if result == "state":
            self.compute_s.append(time.monotonic() - msg.received)
            self.state_wall.append(msg.received)
        return result

    def timing_figures(self) -> dict:
        """Latency and jitter: state received -> command sent, and the interval between states."""
        return {"compute_ms": spread(self.compute_s), "state_interval_ms": spread(self.state_wall)}

    def _state(self, t_usec: int, pos, quat, nu, msg):
        """A state measured at vehicle time t_usec (carried by `msg`): the law's answer, sent ("state"),
        or a refusal. Only the attached vehicle's address is answered."""
        if self._last_usec is not None and t_usec <= self._last_usec:
            if t_usec == self._last_usec and self._last_command is not None:
                if not self._from_peer(msg):
                    return None
                self._send(self._last_command)  # a re-sent state: our answer was lost
                return "state"
            return self._refuse("stale_time")
        if self._last_usec is not None and t_usec > self._last_usec + wire.usec(wire.MAX_TIME_JUMP_S):
            return self._refuse("future_time")  # a vehicle clock does not leap: one that does would lock us out
        if not self._from_peer(msg):
            return None
        self.t_usec = t_usec
        try:
            wrench = self.controller.update(t_usec * 1e-6, pos, quat, nu)
        except ControllerInputError as e:
            self._event("error", f"state refused by the control law: {e}")
            return self._refuse("refused_by_law")
        self._last_usec = t_usec
        if self.controller.finished:
            return self._flown()
        if (aborted := self._outside_envelope(t_usec, wrench)) is not None:
            self._log_state(self.controller.last_step())
            return aborted
        self._last_command = self._command(t_usec, wrench)
        self._send(self._last_command)
        self._logged_step(t_usec)
        return "state"

    def _flown(self) -> int:
        """The step that flew the reference to its end: logged, then the vehicle disarmed."""
        self._log_state(self.controller.last_step())
        return self._disarm()

    def _logged_step(self, t_usec: int) -> None:
        """After a step's answer (off the lockstep's critical path): its log, the reference report."""
        step = self.controller.last_step()
        self._log_state(step)
        self._report_reference(t_usec, step)

    def _outside_envelope(self, t_usec: int, wrench) -> int | None:
        """Before each command: an exit code if the flight must stop here (sim profile: no envelope)."""
        return None

    def _command(self, t_usec: int, wrench):
        """The message that asks the vehicle for `wrench` (sim profile: HIL_ACTUATOR_CONTROLS, packed
        with the lean wire's layout unless the link is on pymavlink's path); in thruster mode `wrench`
        is the eight commands themselves, controls[0:8]."""
        if self.controller.allocator is not None:
            return self._coder().thruster_actuator_controls(t_usec, wrench)
        return self._coder().actuator_controls(t_usec, wrench, self.full_scale)

    def _coder(self):
        return lean if self.link.lean else wire

    def _send(self, command) -> None:
        self.link.send(command)
        self.last_command_wall = time.monotonic()

    def _report_reference(self, t_usec: int, s) -> None:
        """Sim profile: the reference at 10 Hz, for the vehicle's log (a real autopilot is spared it).
        `s`: the step's fields by name (`Controller.last_step`: with the fast kernel, its row; building
        the whole ControllerState for the three fields read here cost ~50 us every tenth step). The fast
        kernel's velocity is rotated as its compiled report rotates it (`fast_answer.FastAnswer.report`:
        `Rquat_times`), the reference kernel's by `Rquat`'s matrix, whose float32 bits the wire kept."""
        if t_usec >= self._next_report_usec:
            report = reference_report if self.link.lean else wire.reference_report
            quat, nu = s.quat_desired, s.nu_desired
            pos_dot = Rquat_times(quat.tolist(), nu[:3].tolist()) if type(s) is RowState else Rquat(quat) @ nu[:3]
            for message in report(t_usec, s.pos_desired, pos_dot, quat, nu[3:]):
                self.link.send(message)
            self._next_report_usec = t_usec + wire.usec(wire.TARGET_PERIOD_S)

    def _disarm(self) -> int:
        """The reference is flown: disarm the vehicle, which ends the run; stay until its ACK and its
        last HEARTBEAT (POWEROFF), so nothing the vehicle says at the end goes unheard."""
        self.outcome = "complete"
        command = mavlink.MAVLink_command_long_message(*self.peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                       0, 0, 0, 0, 0, 0, 0)
        deadline, acknowledged = time.monotonic() + self.timing.ack_timeout, False
        self.link.send(command)
        while time.monotonic() < deadline:
            for msg in self.link.receive(0.2):
                if (msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                        and (msg.get_srcSystem(), msg.get_srcComponent()) == self.peer
                        and self.link.from_peer(msg.address)):
                    acknowledged = True
                    self._event("info", f"reference flown (sigma = {self.controller.sigma:.2f} s); vehicle disarmed")
                elif self._handle(msg) == exit_codes.OK:  # the vehicle's POWEROFF HEARTBEAT
                    return exit_codes.OK
            if not acknowledged:
                self.link.send(command)
        self._event("warning", "reference flown, but the vehicle did not " +
                    ("end the run" if acknowledged else "acknowledge the disarm"))
        return exit_codes.OK

    def _stop_on_silence(self) -> None:
        self.outcome = "vehicle silent"
        self._event("warning", f"no state from the vehicle for {self.timing.state_timeout:g} s: "
                               "neutral command sent, stopping")
        self._send_neutral()

    def _send_neutral(self) -> None:
        """Sim profile: a disarmed HIL_ACTUATOR_CONTROLS, which the bridge applies as zero wrench."""
        self.link.send(self._coder().actuator_controls(self.t_usec, np.zeros(6), self.full_scale, mode=0))

    # -- logging -----------------------------------------------------------------------------------------
    def _draw_reference(self) -> None:
        trajectory, end = self.controller.trajectory, self.scenario.run.duration
        path = [trajectory.sample(end * i / (SCENE_POINTS - 1)).pos for i in range(SCENE_POINTS)]
        self.log.scene(0, np.array(path))

    def _log_state(self, s) -> None:
        """One step's `/controller/state` (and `/controller/navigation`), built by the log when it writes
        (`state_message`: off the loop, while it waits), the reference pose at 25 Hz, and the tracking
        figures. `s`: the step's ControllerState, or the fast kernel's row read by name; either is new
        each step, so the log can keep it unchanged until it writes."""
        sim_ns = self.sim_ns()
        if self.log.compiled and type(s) is RowState:
            self.log.publish_rendered("/controller/state", sim_ns, self._state_renderer(s), s.row, NO_EXTRA,
                                      state_message, s)
        else:
            self.log.publish_built("/controller/state", sim_ns, state_message, s)
        if self.controller.navigation is not None:  # raw against filtered (README "Real water")
            self.log.publish_built("/controller/navigation", sim_ns, navigation_message, s)
        if sim_ns >= self._next_pose_ns:  # as the bridge's /vehicle/pose: 25 Hz is plenty for the 3D view
            self.log.reference_pose(sim_ns, s.pos_desired, s.quat_desired)
            self._next_pose_ns = sim_ns + POSE_PERIOD_NS
        self.tracking.add(*s.fields(TRACKING_FIELDS))
        self.log.stepped(round(sim_ns / self._dt_ns), wait=False)  # the bridge's cadence: see `_log_write_every`

    def _compiled_log(self) -> bool:
        return self.controller.kernel == "fast"

    def _log_write_every(self) -> int:
        """Sim profile, the fast kernel: every LOCKSTEP_WRITE_EVERY-th state, the bridge writes its log's
        queue before it waits, and this process writes its own in the idle turns of its wait for the next
        state, which that makes long (`RunLog`'s `write_every`; the bridge's docstring says where not).
        Safe in real time too: the next state ends the turns. A real autopilot (the ArduSub profile)
        paces the run: its idle turns write as they come."""
        return LOCKSTEP_WRITE_EVERY if self.profile == "sim" and self._compiled_log() else 0

    def _state_renderer(self, s):
        """The compiled `/controller/state` of rows laid out as `s`'s (made at the first)."""
        if self._renderer is None:
            from uuv.runlog.compiled_log import Renderer
            self._renderer = Renderer(state_template(s.layout))
        return self._renderer

    def _heartbeat_message(self, active: bool):
        return wire.heartbeat(vehicle=False, active=active)

    def _last_words(self, code: int) -> None:
        if self.commanding and self.outcome != "complete":
            self._send_neutral()  # whatever stopped us, the vehicle is left with nothing to do

    def summary(self, code: int, counters: dict, timing: dict) -> dict:
        summary = super().summary(code, counters, timing)
        if self.tracking.steps:
            wall = time.perf_counter() - self._wall_start
            summary["tracking"] = run_summary(self.scenario, wall, self.tracking.summary())
            self.tracking.close()
        return summary
