"""The controller flying an ArduSub (contract 2, ardusub profile): a real one, or the bridge emulating one.

ArduSub takes no force or torque: in MANUAL mode it takes pilot input, six normalised axis demands.
So before the first command the controller reads the vehicle's joystick gains (PARAM_REQUEST_READ
JS_GAIN_DEFAULT, JS_THR_GAIN; a gain below 1 halves authority, which it says), asks for its state
streams (SET_MESSAGE_INTERVAL), selects MANUAL and arms, each confirmed by COMMAND_ACK: without a
HEARTBEAT from the vehicle and an accepted arm it never commands. Then every new state
(ODOMETRY when the vehicle streams it, else ATTITUDE_QUATERNION with the latest LOCAL_POSITION_NED)
gets the law's wrench, inverted through ArduSub's joystick transform (`bridge.ardusub.Joystick`) into
MANUAL_CONTROL (or RC_CHANNELS_OVERRIDE), repeated at least at [ardusub] command_rate so ArduSub's
pilot-input failsafe stays quiet. Its clock is the vehicle's time_boot_ms. On the way out -- reference
flown, error, signal, or a silent vehicle -- it sends neutral sticks and disarms. With an [envelope]
(`envelope.py`) a state or a command outside it aborts the flight the same way, logged, exit 8.
"""

import time
from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.core.mixer import FRAMES
from uuv.core.quaternion import Rquat
from uuv.core.thruster import CURVES
from uuv.mavlink import ardusub, exit_codes, wire

from .envelope import Envelope
from .node import Controller
from .process import ControllerProcess

POSITION_MAX_AGE_US = 100_000  # LOCAL_POSITION_NED older than this (vehicle time) makes no state
STATE_STALE_S = 0.5  # wall: no state this long and the repeated command turns neutral
REPLY_TIMEOUT_S = 1.0  # wall, per request (ACK, PARAM_VALUE)
REQUEST_TRIES = 3  # each request is sent this often before it counts as unanswered
NEUTRAL_REPEATS = 3  # neutral sticks sent this often on the way out: datagrams get lost
GAIN_PARAMS = ("JS_GAIN_DEFAULT", "JS_THR_GAIN")


def joystick_from(scenario) -> ardusub.Joystick:
    """The joystick transform the controller inverts. With a thruster plant and [ardusub] inverse =
    "chain" (the default) it inverts the thruster chain instead of one capacity per axis.

    Per axis first: the ESC deadband (a demand of d0 = 25/400 gives no thrust yet) and the T200's
    two senses (the Heavy's heave up is 161 N, down 206 N), from the frame and the curve. Exact for a
    single-axis wrench: ArduSub's mixer gives every motor of that axis +-d (the Heavy's factors are
    +-1), so the wrench is capacity(sense) (|d| - d0) / (1 - d0). Not for a mixed one: the sticks
    are per axis, the deadband and the asymmetry per thruster -- a motor fed by two axes gets both
    offsets d0, and a roll moment from two forward and two reverse verticals comes with a heave
    force. Measured on random mixed wrenches within 30 % of the limits, the per-axis rule misses by
    10 % of the limits (RMS over the axes), worse than the old linear inverse (7 %). So from that
    guess the mixer and curve are solved for the demands (`Frame.ardusub_demands`, Newton steps):
    0.04 % (tests/test_ardusub_thrusters.py), before the sticks' microsecond quantisation. On a real
    ArduSub it is as good as the frame and curve describe the vehicle.

    A given [ardusub] capacity is the user's vehicle, not the frame's: then the per-axis rule on that
    capacity (both senses) and the curve's deadband, no solve; inverse = "linear" is the plain
    wrench / capacity of before."""
    config, plant = scenario.ardusub, scenario.plant
    if not plant.thrusters or config.inverse == "linear":
        return ardusub.Joystick(scenario.ardusub_capacity, config.gain, config.throttle_gain)
    frame, curve = FRAMES[plant.frame], CURVES[plant.thrust_curve]
    deadband = frame.demand_deadband(curve)
    if config.capacity is not None:
        return ardusub.Joystick(config.capacity, config.gain, config.throttle_gain, config.capacity, deadband)
    positive, negative = frame.capacities(curve)
    return ardusub.Joystick(positive, config.gain, config.throttle_gain, negative, deadband,
                            lambda wrench, guess: frame.ardusub_demands(wrench, curve, guess))


class ArduSubControllerProcess(ControllerProcess):
    profile = "ardusub"

    def __init__(self, scenario, url, log_path, **options):
        super().__init__(scenario, url, log_path, **options)
        config = scenario.ardusub
        self.joystick = joystick_from(scenario)
        self.command_period = 1.0 / config.command_rate
        self.position = None  # the latest LOCAL_POSITION_NED
        self.odometry_seen = False
        self.envelope = Envelope(scenario.envelope, scenario.ardusub_capacity)

    def _is_vehicle(self, heartbeat) -> bool:
        return heartbeat.type == mavlink.MAV_TYPE_SUBMARINE and heartbeat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    # -- before the first command --------------------------------------------------------------------------
    def _request(self, message, accept) -> object | None:
        """Send `message` until a reply that `accept` takes arrives (REQUEST_TRIES tries); the reply or None."""
        for _ in range(REQUEST_TRIES):
            self.link.send(message)
            deadline = time.monotonic() + REPLY_TIMEOUT_S
            while time.monotonic() < deadline:
                for msg in self.link.receive(0.05):
                    if ((msg.get_srcSystem(), msg.get_srcComponent()) == self.peer
                            and self.link.from_peer(msg.address) and accept(msg)):
                        return msg
                self._heartbeat()
        return None

    def _command_long(self, command: int, *params) -> int | None:
        """A COMMAND_LONG to the vehicle; its COMMAND_ACK result, or None if none came."""
        params = (list(params) + [0.0] * 7)[:7]
        ack = self._request(mavlink.MAVLink_command_long_message(*self.peer, command, 0, *params),
                            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
        return None if ack is None else ack.result

    def _prepare(self) -> bool:
        self._read_gains()
        for message_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                           mavlink.MAVLINK_MSG_ID_ODOMETRY):
            result = self._command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id,
                                        1e6 / self.scenario.ardusub.state_rate)
            if result != mavlink.MAV_RESULT_ACCEPTED and message_id != mavlink.MAVLINK_MSG_ID_ODOMETRY:
                self._event("warning", f"the vehicle did not accept a {self.scenario.ardusub.state_rate:g} Hz "
                                       f"interval for message {message_id} (result {result})")
        steps = ((mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ardusub.MANUAL_MODE),
                  "select MANUAL"), (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "arm"))
        for command, params, what in steps:
            result = self._command_long(command, *params)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                self._event("error", f"the vehicle would not {what} (COMMAND_ACK result {result}): not commanding")
                return False
        self._event("info", f"vehicle in MANUAL and armed; commanding by {self.scenario.ardusub.command} at "
                            f">= {self.scenario.ardusub.command_rate:g} Hz")
        return True

    def _read_gains(self) -> None:
        """The vehicle's own joystick gains, where it reports them; a gain below 1 limits authority."""
        gains = {}
        for name in GAIN_PARAMS:
            reply = self._request(mavlink.MAVLink_param_request_read_message(*self.peer, name.encode(), -1),
                                  lambda m, n=name: m.get_type() == "PARAM_VALUE" and m.param_id == n)
            if reply is not None:
                gains[name] = reply.param_value
        joystick = self.joystick
        self.joystick = replace(joystick, gain=gains.get("JS_GAIN_DEFAULT", joystick.gain),
                                throttle_gain=gains.get("JS_THR_GAIN", joystick.throttle_gain))
        source = "reported by the vehicle" if gains else "assumed ([ardusub] gain): the vehicle did not report it"
        self._event("info", f"joystick gain {self.joystick.gain:g}, throttle gain {self.joystick.throttle_gain:g} "
                            f"({source})")
        if self.joystick.authority < 1.0:
            self._event("warning", f"the autopilot's joystick gain limits authority to {self.joystick.authority:.0%} "
                                   "of the thrust capacity: set JS_GAIN_DEFAULT = JS_GAIN_MAX = 1 for full authority")
        # The law saturates (and its BGF filter and the scaler's margin see) what the sticks can reach;
        # the autopilot mixes the sticks to its thrusters, so the law's output stays a wrench.
        limits = np.minimum(self.scenario.actuators.tau_max, self.joystick.limits())
        self.controller = Controller(self.scenario, allocate=False, tau_max=limits)

    # -- flying --------------------------------------------------------------------------------------------
    def _dispatch(self, msg):
        kind = msg.get_type()
        if kind == "ODOMETRY":
            self.odometry_seen = True
            return self._on_state(msg)
        if kind == "LOCAL_POSITION_NED":
            if self._from_peer(msg):
                self.position = msg
            return None
        if kind == "ATTITUDE_QUATERNION":
            return None if self.odometry_seen else self._timed(msg, self._on_attitude(msg))
        if kind in ("HEARTBEAT", "STATUSTEXT", "COMMAND_ACK"):
            return super()._dispatch(msg)
        if kind in ("PARAM_VALUE", "TIMESYNC", "SYS_STATUS"):
            return None  # replies and telemetry a vehicle sends anyway
        return self._refuse("unexpected_message")

    def _on_attitude(self, msg):
        """ATTITUDE_QUATERNION with the latest LOCAL_POSITION_NED (if recent) is a state."""
        t_usec = msg.time_boot_ms * 1000
        if self.position is None or abs(t_usec - self.position.time_boot_ms * 1000) > POSITION_MAX_AGE_US:
            return None
        quat = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        pos = np.array([self.position.x, self.position.y, self.position.z], dtype=float)
        velocity_ned = np.array([self.position.vx, self.position.vy, self.position.vz], dtype=float)
        omega = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
        try:
            wire.check_state("ATTITUDE_QUATERNION + LOCAL_POSITION_NED", pos, quat, velocity_ned, omega)
        except wire.WireError as e:
            return self._refuse(e.reason)
        quat /= np.linalg.norm(quat)
        nu = np.concatenate([Rquat(quat).T @ velocity_ned, omega])
        return self._state(t_usec, pos, quat, nu, msg)

    def _outside_envelope(self, t_usec: int, wrench) -> int | None:
        """The measured state and the wrench about to be sent against [envelope]: the first violation
        leaves the vehicle neutral and disarmed, and ends the flight."""
        if not self.envelope.enabled:
            return None
        s = self.controller.state
        violation = self.envelope.violation(t_usec * 1e-6, s.pos_raw, s.quat, wrench)
        if violation is None:
            return None
        self.outcome = f"envelope: {violation.partition(':')[0]}"
        self._event("error", f"outside the safety envelope at t = {t_usec * 1e-6:.2f} s, aborting: {violation}")
        self._send_neutral()
        return exit_codes.ENVELOPE

    def _command(self, t_usec: int, wrench):
        if self.scenario.ardusub.command == "rc_override":
            return self.joystick.rc_override(*self.peer, wrench)
        return self.joystick.manual_control(self.peer[0], wrench)

    def _report_reference(self, t_usec: int, s) -> None:
        pass  # a real autopilot has no use for it

    def _poll_interval(self) -> float:
        return self.command_period / 2

    def _keep_alive(self, state_age: float) -> None:
        """ArduSub wants pilot input at 10 Hz or more whatever the state rate: repeat the last command,
        neutral once the state is stale."""
        if self._last_command is None or time.monotonic() - self.last_command_wall < self.command_period:
            return
        if state_age > STATE_STALE_S:
            self._last_command = self._neutral()
        self._send(self._last_command)

    def _neutral(self):
        if self.scenario.ardusub.command == "rc_override":
            return self.joystick.rc_override(*self.peer, np.zeros(6))
        return ardusub.neutral_manual_control(self.peer[0])

    # -- on the way out ------------------------------------------------------------------------------------
    def _send_neutral(self) -> None:
        """Neutral sticks a few times (datagrams get lost), then disarm."""
        for _ in range(NEUTRAL_REPEATS):
            self._send(self._neutral())
        result = self._command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        self._event("info" if result == mavlink.MAV_RESULT_ACCEPTED else "warning",
                    "neutral sent; vehicle disarmed" if result == mavlink.MAV_RESULT_ACCEPTED else
                    f"neutral sent; the disarm was not acknowledged (result {result})")
        self.commanding = False

    def _disarm(self) -> int:
        self.outcome = "complete"
        self._event("info", f"reference flown (sigma = {self.controller.sigma:.2f} s)")
        self._send_neutral()
        return exit_codes.OK
