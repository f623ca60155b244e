"""Public contract 2, sim profile: what the bridge and a controller say to each other.

bridge -> controller: HEARTBEAT (MAV_TYPE_SUBMARINE), ODOMETRY with `time_usec` = simulation time,
LOCAL_NED pose and BODY_FRD twist, quaternion w x y z; STATUSTEXT for warnings.
controller -> bridge: HEARTBEAT (MAV_TYPE_GCS), HIL_ACTUATOR_CONTROLS echoing `time_usec`,
`controls[0:6]` = wrench / full scale per axis in [-1, 1] (a plant in thruster mode, [plant]
input_mode = "thrusters": `controls[0:8]` = the eight thruster commands, normalised -1..1 as ArduSub's
(pwm - 1500) / 400), `mode` armed, `flags` LOCKSTEP; and,
for the logs only, its reference as POSITION_TARGET_LOCAL_NED + ATTITUDE_TARGET (reports, not
setpoint commands) at TARGET_PERIOD_S, so the vehicle's log shows what it was asked to follow.

Decoders validate and raise `WireError(reason)`; the reason is the counter the caller bumps.
"""

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fmu_src.variables import N_THRUSTERS

VEHICLE_SYSTEM, VEHICLE_COMPONENT = 1, mavlink.MAV_COMP_ID_AUTOPILOT1
CONTROLLER_SYSTEM, CONTROLLER_COMPONENT = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER  # a GCS, as ArduSub expects
DEFAULT_BRIDGE_URL = "udpin:127.0.0.1:14560"
DEFAULT_CONTROLLER_URL = "udpout:127.0.0.1:14560"
# What each process prints on stdout once its endpoint is open (uuv run and the tests wait for it):
NAN_COVARIANCE = [math.nan] + [0.0] * 20  # NaN first element: covariance unknown
CONTROL_SLACK = 1e-6  # |controls| may exceed 1 by float32 rounding only
QUATERNION_SLACK = 1e-3  # a float32 unit quaternion is unit to ~1e-7; more means corruption
TARGET_PERIOD_S = 0.1  # the controller reports its reference at 10 Hz of simulated time
MAX_TIME_JUMP_S = 1.0  # a vehicle's time_usec advances by a step at a time; a leap larger than this is refused
# what a real underwater vehicle's state can be; beyond it an ODOMETRY is corrupt, not a state
MAX_POSITION_M, MAX_SPEED_M_S, MAX_RATE_RAD_S = 1e5, 100.0, 100.0
_POSITION_ONLY = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                  | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                  | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


class WireError(ValueError):
    """A message that parsed but breaks the contract; `reason` names the counter."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def usec(t: float) -> int:
    """Simulation time in whole microseconds, as it travels in `time_usec`."""
    return int(round(t * 1e6))


def heartbeat(vehicle: bool, active: bool = True) -> mavlink.MAVLink_message:
    """The vehicle's (sim profile) or the controller's (a GCS) HEARTBEAT; POWEROFF when not `active`."""
    if vehicle:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_GENERIC,
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_HIL_ENABLED, 0,
            mavlink.MAV_STATE_ACTIVE if active else mavlink.MAV_STATE_POWEROFF, 3)
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE if active else mavlink.MAV_STATE_POWEROFF, 3)


def statustext(text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_statustext_message(severity, text[:50].encode())


def odometry(time_usec: int, pos, quat, nu) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_odometry_message(
        time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, pos[0], pos[1], pos[2],
        [quat[0], quat[1], quat[2], quat[3]], nu[0], nu[1], nu[2], nu[3], nu[4], nu[5],
        NAN_COVARIANCE, NAN_COVARIANCE, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def state_from_odometry(msg) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(time_usec, pos NED, quat wxyz, nu uvwpqr) as float64, or WireError."""
    if msg.frame_id != mavlink.MAV_FRAME_LOCAL_NED or msg.child_frame_id != mavlink.MAV_FRAME_BODY_FRD:
        raise WireError("bad_frame", f"ODOMETRY frames {msg.frame_id}/{msg.child_frame_id}, expected LOCAL_NED/BODY_FRD")
    pos, quat = [msg.x, msg.y, msg.z], list(msg.q)
    velocity, omega = [msg.vx, msg.vy, msg.vz], [msg.rollspeed, msg.pitchspeed, msg.yawspeed]
    _check_numbers("ODOMETRY", pos, quat, velocity, omega)  # a decoded message's fields are numbers already
    state = np.array(pos + quat + velocity + omega, dtype=float)  # one array, viewed as three
    return msg.time_usec, state[:3], state[3:7], state[7:]


def check_state(source: str, pos, quat, velocity, omega) -> None:
    """The one check of a received state, whichever messages carried it (ODOMETRY, or the ArduSub
    profile's ATTITUDE_QUATERNION + LOCAL_POSITION_NED), so both profiles refuse the same states:
    WireError unless all is finite, the quaternion is unit and the motion is a vehicle's. The
    bounds are on norms, so a velocity given in NED or in body axes is judged alike. Plain floats
    and `math` (these are 3- and 4-vectors): ~2 us, where numpy's calls cost ~25 us a state."""
    _check_numbers(source, *(list(map(float, x)) for x in (pos, quat, velocity, omega)))


def _check_numbers(source: str, pos: list, quat: list, velocity: list, omega: list) -> None:
    """`check_state` of lists of Python numbers. A finite sum says every term is finite (a NaN or an
    infinity makes any sum NaN or infinite), so only a state that fails it is looked at term by term
    (an overflowing sum of finite terms then passes on to the bounds, as before); with the conversions
    `check_state` makes, which a decoded ODOMETRY does not need, it cost 2.4x as much (side by side)."""
    if not math.isfinite(sum(pos) + sum(quat) + sum(velocity) + sum(omega)) and not all(
            map(math.isfinite, pos + quat + velocity + omega)):
        raise WireError("non_finite", f"{source} carries NaN or Inf")
    if abs(math.hypot(*quat) - 1.0) > QUATERNION_SLACK:
        raise WireError("out_of_range", f"{source} quaternion norm {math.hypot(*quat):.6f} is not 1")
    if (max(map(abs, pos)) > MAX_POSITION_M or math.hypot(*velocity) > MAX_SPEED_M_S
            or math.hypot(*omega) > MAX_RATE_RAD_S):
        raise WireError("out_of_range", f"{source} position {list(pos)}, velocity {list(velocity)} or rates "
                                        f"{list(omega)} beyond any vehicle")


def actuator_controls(time_usec: int, wrench, full_scale, mode: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
    """The command for `wrench`; `mode` 0 (disarmed) is the neutral command."""
    return _actuator_controls(time_usec, [float(w / s) for w, s in zip(wrench, full_scale)], mode)


def thruster_actuator_controls(time_usec: int, commands, mode: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
    """HIL_ACTUATOR_CONTROLS for a plant in thruster mode: the eight commands (-1..1) in controls[0:8]."""
    return _actuator_controls(time_usec, [float(c) for c in commands], mode)


def _actuator_controls(time_usec: int, controls: list[float], mode: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_hil_actuator_controls_message(time_usec, controls + [0.0] * (16 - len(controls)), mode,
                                                         mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)


def commands_from_actuator_controls(msg, n: int = N_THRUSTERS) -> np.ndarray:
    """controls[0:n] of a HIL_ACTUATOR_CONTROLS, each in [-1, 1] (zero when disarmed), or WireError.
    Its time is checked by the caller, who knows which step it waits for."""
    controls = msg.controls[:n]
    if not math.isfinite(sum(controls)) and not all(map(math.isfinite, controls)):  # see _check_numbers
        raise WireError("non_finite", f"HIL_ACTUATOR_CONTROLS controls {[float(c) for c in controls]}")
    if max(map(abs, controls), default=0.0) > 1.0 + CONTROL_SLACK:
        raise WireError("out_of_range", f"HIL_ACTUATOR_CONTROLS controls {[float(c) for c in controls]} outside [-1, 1]")
    if not msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
        return np.zeros(n)  # a disarmed controller asks for the actuators to stop
    return np.array(controls, dtype=float)


def wrench_from_actuator_controls(msg, full_scale) -> np.ndarray:
    """The wrench a HIL_ACTUATOR_CONTROLS asks for: controls[0:6] times full scale (zero when disarmed)."""
    return commands_from_actuator_controls(msg, 6) * full_scale


def reference_report(time_usec: int, pos, pos_dot, quat, omega) -> tuple:
    """The controller's desired pose and velocity at `time_usec` as (POSITION_TARGET_LOCAL_NED,
    ATTITUDE_TARGET), both stamped time_boot_ms = simulation time in ms."""
    ms = time_usec // 1000
    position = mavlink.MAVLink_position_target_local_ned_message(
        ms, mavlink.MAV_FRAME_LOCAL_NED, _POSITION_ONLY, pos[0], pos[1], pos[2], pos_dot[0], pos_dot[1], pos_dot[2],
        0.0, 0.0, 0.0, 0.0, 0.0)
    attitude = mavlink.MAVLink_attitude_target_message(
        ms, mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, [quat[0], quat[1], quat[2], quat[3]],
        omega[0], omega[1], omega[2], 0.0)
    return position, attitude
