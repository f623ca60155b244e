"""Helpers for tests that run the bridge and the controller as real processes on loopback UDP."""

import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from uuv.mavlink.handover import CONNECTED, LISTENING
from uuv.runlog.reader import read_run


def uuv(*args) -> list[str]:
    return [sys.executable, "-m", "uuv", *map(str, args)]


def tool(name: str) -> str | None:
    """A console script of the test environment (fmutool, mavproxy.py): beside the running
    interpreter first, so `venv/bin/python -m pytest` finds the venv's without an activated venv;
    else on PATH; None if neither has it."""
    beside = Path(sys.executable).parent / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which(name)


def udp_socket() -> socket.socket:
    """A UDP socket bound to a port of the system's choosing on loopback, handed over open: the port
    is never released and re-bound, so nobody can take it in between (the caller closes it)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def port_of(sock: socket.socket) -> int:
    return sock.getsockname()[1]


def wait_for(condition, what: str, timeout: float = 60.0, every: float = 0.05):
    """Poll `condition()` until it returns something truthy (returned) or `timeout` s pass (an
    AssertionError naming `what`). The deadline is generous: a wait, not a measurement."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(every)


def log_events(path: Path) -> list:
    """The /log records of a (possibly still growing, or not yet created) MCAP log, read to its tear."""
    try:
        return read_run(path).topics.get("/log", [])
    except Exception:  # not written yet, or caught between two writes
        return []


def wait_for_event(path: Path, text: str, timeout: float = 60.0):
    """The first /log record of `path` whose message contains `text`, once the growing log shows it."""
    return wait_for(lambda: next((r for r in log_events(path) if text in r.message["message"]), None),
                    f"{text!r} in {path}", timeout)


def announced_port(process: subprocess.Popen, announcement: str) -> int:
    """The port a `uuv bridge` / `uuv controller` says it bound (it prints `<announcement> URL` first)."""
    line = process.stdout.readline()
    assert line.startswith(announcement), line
    return int(line.rsplit(":", 1)[1])


class Processes:
    """`uuv bridge` and `uuv controller` started by hand, so a test can reach the bridge's port, kill
    either one, or inject datagrams while they run."""

    def __init__(self, out: Path, scenario: str, duration: float, bridge_args=(), controller_args=(),
                 via=None, router=None, controller_env=None):
        """`via(port) -> port`: put something (a lossy proxy) between the controller and the bridge.
        `router(bridge_port, controller_port)`: the same for something that dials both ends (MAVProxy):
        the controller then listens on a port of its choosing too. No port is ever guessed: each
        process binds port 0 and says which port it got. `controller_env`: the controller's environment
        (default: this one)."""
        self.out, self.common = out, ["--scenario", scenario, "--duration", duration]
        self.bridge = subprocess.Popen(uuv("bridge", *self.common, "--mavlink", "udpin:127.0.0.1:0", "--log",
                                           out / "bridge.mcap", "--summary", out / "bridge_summary.json",
                                           *bridge_args), stdout=subprocess.PIPE, text=True)
        self.port = announced_port(self.bridge, LISTENING)
        self.controller_args, self.via, self.router, self.controller_env = controller_args, via, router, controller_env
        self.controller = self.start_controller()

    def start_controller(self, log_name: str = "controller") -> subprocess.Popen:
        if self.router:
            url = "udpin:127.0.0.1:0"
        else:
            url = f"udpout:127.0.0.1:{self.via(self.port) if self.via else self.port}"
        controller = subprocess.Popen(uuv("controller", *self.common, "--mavlink", url,
                                          "--log", self.out / f"{log_name}.mcap", "--summary",
                                          self.out / f"{log_name}_summary.json", *self.controller_args),
                                      stdout=subprocess.PIPE, text=True, env=self.controller_env)
        self.controller_port = announced_port(controller, CONNECTED)
        if self.router:
            self.router(self.port, self.controller_port)
        return controller

    def wait(self, timeout: float = 120.0) -> tuple[int, int]:
        return self.bridge.wait(timeout), self.controller.wait(timeout)

    def kill(self, who: str) -> None:
        os.kill(getattr(self, who).pid, signal.SIGKILL)

    def wait_for_progress(self, sim_seconds: float, timeout: float = 60.0) -> None:
        """Until the controller's log shows it has flown `sim_seconds` (its file grows as it goes)."""
        def reached():
            ended = {who: p.poll() for who, p in (("bridge", self.bridge), ("controller", self.controller))}
            if any(code is not None for code in ended.values()):  # no point waiting: say who ended, how
                raise AssertionError(f"a process ended before the run reached {sim_seconds} s: exit codes {ended}")
            try:
                states = read_run(self.out / "controller.mcap").topics.get("/controller/state", [])
            except Exception:  # the file may not exist yet
                return False
            return bool(states) and states[-1].log_time >= sim_seconds * 1e9
        wait_for(reached, f"the run reaching {sim_seconds} s", timeout, every=0.1)


MAVLINK2_MAGIC, HIL_ACTUATOR_CONTROLS_ID = 0xFD, (93).to_bytes(3, "little")  # a v2 frame's magic, msgid at bytes 7-9


class Relay:
    """Between the controller and the bridge (`Processes(..., via=Relay.via(relays))`): forwards both
    ways and keeps, off the air, every datagram that went to the bridge.

    `hold_after(n)` makes a lockstep run wait at a known step: after the controller's n-th lockstep
    command (HIL_ACTUATOR_CONTROLS: the answer to step n - 1, n dt into the run) what it sends on is
    held, so the bridge keeps re-sending one state and is certain to be mid-run.
    Whatever a test injects into either process then is read before the run goes on: `release()` sends
    the held datagrams only after it, and each socket's queue is first in, first out. (Waiting for the
    growing log instead races the run: it is flushed every 0.25 s of wall time, in which a fast machine
    flies the rest of a short run before the test has sent anything -- CI's did, for a 5-s run.)"""

    def __init__(self, bridge_port: int):
        self.front, self.back = udp_socket(), udp_socket()
        self.port, self.bridge, self.controller = port_of(self.front), ("127.0.0.1", bridge_port), None
        self.to_bridge: list[bytes] = []
        self.commands = 0
        self._hold_after, self._held, self.holding = None, [], threading.Event()
        self._lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @staticmethod
    def via(relays: list) -> "callable":
        """For `Processes(via=...)`: a relay in front of the bridge's port, appended to `relays`."""
        def start(bridge_port: int) -> int:
            relays.append(Relay(bridge_port))
            return relays[-1].port
        return start

    def _run(self) -> None:
        while self.running:
            for s in select.select([self.front, self.back], [], [], 0.05)[0]:
                data, sender = s.recvfrom(65535)
                if s is self.back:
                    if self.controller is not None:
                        self.front.sendto(data, self.controller)
                    continue
                self.controller = sender
                with self._lock:
                    if self.holding.is_set():
                        self._held.append(data)
                        continue
                    self.to_bridge.append(data)
                    self.back.sendto(data, self.bridge)
                    self.commands += data[0] == MAVLINK2_MAGIC and data[7:10] == HIL_ACTUATOR_CONTROLS_ID
                    if self._hold_after is not None and self.commands >= self._hold_after:
                        self.holding.set()

    def hold_after(self, commands: int, timeout: float = 60.0) -> None:
        """Return once the controller's `commands`-th lockstep command has gone to the bridge and what
        follows it is held. (Call it before the run gets there.)"""
        with self._lock:
            assert self.commands < commands, f"the run is past command {commands} already ({self.commands})"
            self._hold_after = commands
        if not self.holding.wait(timeout):
            raise AssertionError(f"the controller sent fewer than {commands} commands within {timeout} s")

    def release(self) -> None:
        with self._lock:
            for data in self._held:
                self.to_bridge.append(data)
                self.back.sendto(data, self.bridge)
            self._held.clear()
            self._hold_after = None
            self.holding.clear()

    def stop(self) -> list[bytes]:
        """Close the relay; every datagram that went to the bridge, in order."""
        self.running = False
        self.thread.join(5)
        self.front.close(), self.back.close()
        return self.to_bridge


def plant_trajectory(run_dir: Path) -> np.ndarray:
    """Rows [t, pos(3), quat(4), nu(6)] of the bridge's /plant/state ground truth."""
    return np.array([[r.message["time"], *r.message["pos"], *r.message["quat"], *r.message["nu"]]
                     for r in read_run(run_dir / "bridge.mcap").topics["/plant/state"]])
