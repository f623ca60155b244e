"""The bridge as ArduPilot SITL's physics (sitl-json profile): the plant FMU behind SIM_JSON's UDP port.

An ArduPilot SITL binary started with `--model JSON:127.0.0.1` sends a servo packet per physics frame
and waits for the state it produces (lockstep: its clock is our `timestamp`). Per packet
(`json_physics` has the wire format):

- a new frame (frame_count one past the last): its SERVO1..n pulses are the frame's n thrusters'
  ESC commands (`uuv.core.thruster.command_from_pwm`: c = (pwm - 1500) / 400, 0 us = no pulse = 0,
  out of 1100..1900 us clamped and counted), the FMU's thrust_cmd inputs for one step of
  1/frame_rate -- the FMU in thruster mode is the one source of the physics (thrust table, lag,
  B f; `thruster_scenario`) -- and the new state goes back as JSON to the sender's address and port;
- a gap in frame_count: the frames in between are counted lost and this one is stepped (with a real
  SITL a gap means it took an extra reply for a frame, and it advanced no time on it);
- the same frame_count again: SITL did not get our reply and sent the frame again (after 1 s); the
  cached reply goes back and the plant is not stepped twice;
- frame_count going back to 0, or back at all from a new sender: a restarted SITL -- the plant is
  reset to its initial state and time 0, and the frame is stepped; back from the same sender
  otherwise: a stale frame, refused;
- anything that is not a servo packet (wrong size or magic, frame_rate 0 or out of range), or from
  another sender mid-session: refused and counted by reason, never a traceback or a stall.

There is no MAVLink here: the controller's ardusub profile talks to the ArduPilot firmware itself
(docs/HIL.md). The run ends when SITL has been silent for `command_timeout + failsafe_exit` after its
last frame (exit 0: SITL stopped), at the scenario's time limit of plant time (exit 5), without a first
frame within `connect_timeout` (exit 4), or on SIGINT/SIGTERM. The MCAP log has /plant/state and
/plant/wrench and /plant/thrusters per step as in the other profiles' thruster mode (log time runs on
across SITL restarts), /sitl/servo with every datagram received (hex bytes, decoded fields, verdict)
and /sitl/state with every reply sent, byte-exact.
"""

import collections
import dataclasses
import socket
import sys
import time
from collections import Counter

import numpy as np

from fmu_src.variables import (
    OUT_NU,
    OUT_NU_DOT,
    OUT_POS,
    OUT_QUAT,
    OUT_TAU_APPLIED,
    OUT_THRUST,
)
from uuv.core.errors import UserError
from uuv.core.mixer import FRAMES
from uuv.core.thruster import CURVES, command_from_pwm, pwm_out_of_range
from uuv.mavlink import exit_codes, wire
from uuv.mavlink.handover import LISTENING
from uuv.mavlink.lifetime import LinkedProcess
from uuv.mavlink.link import LinkError
from uuv.mavlink.timing import spread
from uuv.runlog.topics import POSE_PERIOD_NS

from .json_physics import DEFAULT_PORT, PacketError, decode_servo_packet, state_json
from .plant import plant_from_scenario
from .vehicle import COUNTERS_PERIOD_NS, VehicleTimeouts, plant_state_message

DEFAULT_URL = f"udpin:127.0.0.1:{DEFAULT_PORT}"
NED_VELOCITY = ("der(pos_N)", "der(pos_E)", "der(pos_D)")
LOGGED_BYTES = 256  # of a datagram, in /sitl/servo
TIMING_SAMPLES = 100_000  # the newest, for the latency figures (a SITL session may run for hours)


class SitlJsonError(UserError, ValueError):
    """An option the sitl-json profile cannot honour; the message says what to do instead."""


def _address(url: str) -> tuple[str, int]:
    """Where to listen: `udpin:HOST:PORT` (or `udp:`); the MAVLink default of `uuv bridge` means 9002."""
    if url == wire.DEFAULT_BRIDGE_URL:
        url = DEFAULT_URL
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpin", "udp") or not host or not port.isdigit() or int(port) > 65535:
        raise SitlJsonError(f"the sitl-json profile listens for ArduPilot's servo packets on UDP: --mavlink "
                            f"udpin:HOST:PORT (default {DEFAULT_URL}), not {url!r}")
    return host, int(port)


def thruster_scenario(scenario):
    """The scenario with its plant in thruster mode, whatever its input_mode: SITL sends ESC pulses, so
    the FMU's thrusters are the physics -- [plant] frame, thrust_curve and thruster_time_constant
    (defaults bluerov2_heavy, t200, 0.05 s; a wrench-mode file has only the defaults, and its
    [actuators] tau_max does not apply: thruster mode's wrench is B f)."""
    return dataclasses.replace(scenario, plant=dataclasses.replace(scenario.plant, input_mode="thrusters"))


def _name(address) -> str:
    return f"{address[0]}:{address[1]}"


class JsonLink:
    """The UDP endpoint SIM_JSON talks to, with the counters `LinkedProcess` reports like a MAVLink
    link's: `received`/`sent` by kind, `rejected` (empty: every refusal is the process's, by reason)
    and `sequence_gaps` (frames lost)."""

    signing = None

    def __init__(self, url: str, on_idle):
        host, port = _address(url)
        self.on_idle = on_idle
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise LinkError(f"cannot listen on udpin:{host}:{port}: {e.strerror or e}") from None
        self.sock.setblocking(False)
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.sequence_gaps = 0
        self.unlogged = 0  # (a MAVLink link's frames not logged under a flood; here every datagram is logged)

    @property
    def local_url(self) -> str:
        host, port = self.sock.getsockname()
        return f"udpin:{host}:{port}"

    def receive(self, timeout: float):
        """The next datagram and its sender, or None after `timeout` s; the log writes while we wait."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.sock.recvfrom(65536)  # larger than any servo packet: a long one is seen whole
            except BlockingIOError:
                pass
            if self.on_idle():
                if time.monotonic() < deadline:
                    continue
                return None
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self.sock.settimeout(min(remaining, 0.05))  # wake now and then to let the log flush
            try:
                return self.sock.recvfrom(65536)
            except TimeoutError:
                pass
            finally:
                self.sock.setblocking(False)

    def send(self, data: bytes, address) -> None:
        self.sock.sendto(data, address)
        self.sent["json_state"] += 1

    def close(self) -> None:
        self.sock.close()


class SitlJsonVehicle(LinkedProcess):
    """One session (or several, across SITL restarts) of the plant as SIM_JSON's physics."""

    name, system, component, announcement = "bridge", wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT, LISTENING
    profile = "sitl-json"

    def __init__(self, scenario, url, log_path, *, realtime: bool = False, rate: float = 1.0,
                 timing: VehicleTimeouts | None = None, summary_path=None, signing=None, wire: str = "lean"):
        if realtime:
            raise SitlJsonError("--realtime does not apply to sitl-json: ArduPilot SITL paces the physics "
                                "(sim_vehicle.py --speedup), the bridge answers each of its frames")
        if signing is not None:
            raise SitlJsonError("SIM_JSON's protocol has no signing; sign the MAVLink link between the "
                                "controller and ArduPilot instead (--signing-key on `uuv controller`)")
        _address(url)  # a wrong URL fails before the log is made
        super().__init__(scenario, url, log_path, summary_path=summary_path, signing=None)
        self.timing = timing or VehicleTimeouts()
        self.physics = thruster_scenario(scenario)
        self.frame, self.curve = FRAMES[self.physics.plant.frame], CURVES[self.physics.plant.thrust_curve]
        self.current = [scenario.plant.value(f"current_{c}") for c in "NED"]
        self.time_s = 0.0  # plant time of this SITL session
        self.offset_s = 0.0  # log time at which this session started (log time runs on across restarts)
        self.source = None  # the SITL's address
        self.last_count: int | None = None
        self.reply: bytes | None = None
        self.frame_rate: int | None = None
        self.last_frame_wall: float | None = None
        self.silence_reported = False
        self.stats = Counter()  # frames, lost_frames, duplicate_frames, resets, frame_rate_changes, pwm_clamped
        self.latency_s = collections.deque(maxlen=TIMING_SAMPLES)  # packet in -> reply out
        self.interval_s = collections.deque(maxlen=TIMING_SAMPLES)  # between successive stepped frames
        self._next_pose_ns = self._next_counters_ns = 0
        self._loop_start = None

    # -- time ------------------------------------------------------------------------------------------
    def log_time(self) -> float:
        return self.offset_s + self.time_s

    def sim_ns(self) -> int:
        return round(self.log_time() * 1e9)

    # -- the lifetime's hooks ----------------------------------------------------------------------------
    def _open_link(self):
        return JsonLink(self.url, self._idle)  # the lifetime's idle hook: signals stop the loop here

    def _opened(self) -> None:
        host = self.link.local_url.split(":")[1]
        if not (host.startswith("127.") or host == "localhost"):
            warning = (f"listening on {self.link.local_url}: SIM_JSON's protocol has no authentication, anyone "
                       "who can reach this port can drive the simulated vehicle; listen on 127.0.0.1")
            print(f"uuv bridge: warning: {warning}", file=sys.stderr)
            self.log.text(0, "warning", warning)

    def _main(self) -> int:
        with plant_from_scenario(self.physics, instance_name="bridge") as self.plant:
            self.log.fmu(self.plant.guid, path=str(self.plant.fmu_files.fmu))
            self._initial = self.plant.get_fmu_state()
            try:
                return self._serve()
            finally:
                self.plant.free_fmu_state(self._initial)

    def _serve(self) -> int:
        self._loop_start = time.monotonic()
        connect_deadline = self._loop_start + self.timing.connect_timeout
        while True:
            got = self.link.receive(0.1)
            if got is not None:
                self._datagram(*got)
                if self.time_s > self.scenario.run.time_limit:
                    self.outcome = "time limit"
                    self._event("error", f"time limit {self.scenario.run.time_limit} s of plant time reached")
                    return exit_codes.TIME_LIMIT
            now = time.monotonic()
            if self.last_frame_wall is None:
                if now > connect_deadline:
                    self.outcome = "no sitl"
                    self._event("error", f"no servo packet from ArduPilot SITL on {self.link.local_url} within "
                                         f"{self.timing.connect_timeout:g} s")
                    return exit_codes.NO_PEER
                continue
            silent = now - self.last_frame_wall
            if silent > self.timing.command_timeout and not self.silence_reported:
                self.silence_reported = True
                self._event("warning", f"SITL silent for {self.timing.command_timeout:g} s at t = {self.time_s:.3f} s; "
                                       f"waiting {self.timing.failsafe_exit:g} s more for it (or a restart)")
            if silent > self.timing.command_timeout + self.timing.failsafe_exit:
                self.outcome = "sitl stopped"
                return exit_codes.OK

    # -- one datagram ------------------------------------------------------------------------------------
    def _datagram(self, data: bytes, address) -> None:
        received = time.monotonic()
        try:
            packet = decode_servo_packet(data)
        except PacketError as e:
            return self._refused(data, address, e.reason, None)
        self.link.received[f"servo_{len(packet.pwm)}"] += 1
        verdict = self._classify(packet, address)
        if verdict in ("wrong_source", "stale_frame"):
            return self._refused(data, address, verdict, packet)
        if verdict == "duplicate":
            self.stats["duplicate_frames"] += 1
            self._log_servo(data, address, verdict, packet)
            self._send(address, packet.frame_count, resent=True)
            self.last_frame_wall = received
            return None
        if verdict == "reset":
            self._reset(packet, address)
        elif verdict == "first":
            self._event("info", f"ArduPilot SITL attached from {_name(address)}: frame {packet.frame_count} at "
                                f"{packet.frame_rate} Hz, {len(packet.pwm)} channels; flying {self.scenario.name}")
            self._publish_state()
        elif verdict == "lost":
            lost = packet.frame_count - self.last_count - 1
            self.stats["lost_frames"] += lost
            self.link.sequence_gaps += lost
        self._log_servo(data, address, verdict, packet)
        if self.last_frame_wall is not None and verdict in ("stepped", "lost"):
            self.interval_s.append(received - self.last_frame_wall)
        self._step(packet)
        self.source, self.last_count, self.last_frame_wall = address, packet.frame_count, received
        self.silence_reported = False
        self._send(address, packet.frame_count, resent=False)
        self.latency_s.append(time.monotonic() - received)
        self._publish_state()
        return None

    def _classify(self, packet, address) -> str:
        """first, stepped, lost, duplicate, reset, or a refusal (wrong_source, stale_frame)."""
        count = packet.frame_count
        if self.last_count is None:
            return "first"
        if count < self.last_count:
            return "reset" if address != self.source or count == 0 else "stale_frame"
        if address != self.source:
            return "wrong_source"
        if count == self.last_count:
            return "duplicate"
        return "stepped" if count == self.last_count + 1 else "lost"

    def _refused(self, data: bytes, address, reason: str, packet) -> None:
        self._refuse(reason)
        self._log_servo(data, address, f"refused:{reason}", packet)

    def _reset(self, packet, address) -> None:
        """A restarted SITL: the plant back to its initial state at plant time 0; log time runs on."""
        self.stats["resets"] += 1
        self.offset_s += self.time_s
        self.plant.set_fmu_state(self._initial)
        self.time_s, self.reply = self.plant.time, None
        self._event("warning", f"ArduPilot SITL restarted ({_name(self.source)} frame {self.last_count} -> "
                               f"{_name(address)} frame {packet.frame_count}): plant reset to its initial state")
        self._publish_state()

    # -- the physics ---------------------------------------------------------------------------------------
    def _step(self, packet) -> None:
        if packet.frame_rate != self.frame_rate:
            if self.frame_rate is not None:
                self.stats["frame_rate_changes"] += 1
            self.frame_rate = packet.frame_rate
        motors = packet.pwm[:self.frame.motors]  # SERVO1..8 = motors 1..8 (ArduSub's default SERVOn_FUNCTION)
        if pwm_out_of_range(motors):
            self.stats["pwm_clamped"] += 1
        commands = command_from_pwm(motors)
        start = self.log_time()
        self.plant.set_thrust_commands(commands)
        self.plant.step(packet.dt)
        self.time_s = self.plant.time
        self.stats["frames"] += 1
        out, start_ns = self.plant.outputs, round(start * 1e9)
        self.log.publish("/plant/wrench", {"time": start, "requested": self.frame.settled_wrench(commands, self.curve),
                                           "applied": out[OUT_TAU_APPLIED].copy()}, start_ns)
        self.log.publish("/plant/thrusters", {"time": start, "commands": commands, "thrust": out[OUT_THRUST].copy()},
                         start_ns)
        self.reply = state_json(self.time_s, out[OUT_POS], out[OUT_QUAT], out[OUT_NU], out[OUT_NU_DOT],
                                self.plant.get(NED_VELOCITY))

    def _send(self, address, frame_count: int, resent: bool) -> None:
        if self.reply is None:
            return
        self.link.send(self.reply, address)
        self.log.publish("/sitl/state", {"time": self.log_time(), "destination": _name(address),
                                         "frame_count": frame_count, "resent": resent,
                                         "text": self.reply.decode("ascii")}, self.sim_ns())

    # -- logging -------------------------------------------------------------------------------------------
    def _log_servo(self, data: bytes, address, verdict: str, packet) -> None:
        self.log.publish("/sitl/servo", {
            "time": self.log_time(), "source": _name(address), "size": len(data),
            "bytes": data[:LOGGED_BYTES].hex(), "verdict": verdict,
            "frame_count": None if packet is None else packet.frame_count,
            "frame_rate": None if packet is None else packet.frame_rate,
            "pwm": None if packet is None else list(packet.pwm)}, self.sim_ns())

    def _publish_state(self) -> None:
        """This step's ground truth, as the other profiles log it (log time, not plant time)."""
        out, sim_ns = self.plant.outputs, self.sim_ns()
        self.log.publish_built("/plant/state", sim_ns, plant_state_message, self.log_time(), out.copy(), self.current,
                               self.plant.error_code)
        if sim_ns >= self._next_pose_ns:
            self.log.vehicle_pose(sim_ns, out[OUT_POS], out[OUT_QUAT])
            self._next_pose_ns = sim_ns + POSE_PERIOD_NS
        if sim_ns >= self._next_counters_ns:
            self.log.publish("/counters", self.counters(), sim_ns)
            self._next_counters_ns = sim_ns + COUNTERS_PERIOD_NS

    # -- reporting -----------------------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        names = ("frames", "lost_frames", "duplicate_frames", "resets", "frame_rate_changes", "pwm_clamped")
        return {**{name: self.stats[name] for name in names}, **super().counters()}

    def _end_note(self) -> str:
        return f" at t = {self.time_s:.3f} s after {self.stats['frames']} frames"

    def timing_figures(self) -> dict:
        """Wall time per frame, ms: ours (packet in -> reply out) and the whole lockstep turn (between
        successive frames: ours plus SITL's)."""
        return {"backend_latency_ms": spread(np.array(self.latency_s)),
                "frame_interval_ms": spread(np.array(self.interval_s))}

    def _summary_details(self) -> dict:
        loop = time.monotonic() - self._loop_start if self._loop_start else None
        return {"steps": self.stats["frames"], "sim_time_s": self.log_time(), "mode": "lockstep (ArduPilot SITL)",
                "loop_wall_s": loop, "frame_rate_hz": self.frame_rate, "input_mode": "thrusters",
                "frame": self.frame.name, "thrust_curve": self.curve.name,
                "thruster_time_constant_s": self.physics.plant.thruster_time_constant}
