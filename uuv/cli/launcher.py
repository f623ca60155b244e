"""`uuv run`: a scenario flown by two real processes over MAVLink/UDP on loopback, logged to MCAP.

Starts `uuv bridge` (the plant FMU as a vehicle) and `uuv controller` (the law, found through the
`uuv.controller` entry points), waits for both, and merges their summaries: the tracking figures of
`uuv simulate`, plus message counts, wall time, real-time factor and the log files.
"""

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

from uuv.core.signals import PARENT_ENV
from uuv.mavlink import exit_codes
from uuv.mavlink.handover import (
    CONNECTED,
    KEY_FD_ENV,
    LISTEN_FD_ENV,
    LISTENING,
    PROGRESS_ENV,
    REPORT_ENV,
    WRITE_FAILURE,
)
from uuv.scenario import Scenario, ScenarioError, load_scenario

GRACE_S = 30.0  # after one process ends, how long the other may take to notice and stop
# The bridge's wait for the controller's first HEARTBEAT under `uuv run`. The standalone 30 s is too
# short for a controller that first compiles the fast kernel into a cold cache (measured: 73-78 s at a
# load average of 5-10 on 2 cores, 10-20 s quiet); here the launcher watches the controller, and stops
# the bridge within FAILED_GRACE_S of it ending, so the bridge may wait as long as the controller lives.
BRIDGE_CONNECT_TIMEOUT_S = 600.0
FAILED_GRACE_S = 10.0


def default_run_dir(scenario: Scenario, root: str | os.PathLike = "logs") -> Path:
    """logs/<timestamp>-<scenario>, with -2, -3, ... when a run started in the same second has it."""
    base = Path(root) / f"{datetime.now():%Y%m%d-%H%M%S}-{scenario.name}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def scenario_file(scenario: Scenario, out: Path) -> str:
    """The file both processes load: the scenario's own, or, when it was changed in memory (the
    overrides of the Python API or a sweep), the changed scenario written to `out/<name>.toml`."""
    if load_scenario(scenario.source).raw == scenario.raw:
        return scenario.source
    path = out / f"{scenario.name}.toml"
    try:
        path.write_text(scenario.toml())
    except OSError as e:
        raise ScenarioError(f"cannot write the scenario for both processes to {path}: {e.strerror or e}") from None
    return str(path)


def _uuv(*args) -> list[str]:
    return [sys.executable, "-m", "uuv", *map(str, args)]


def launch(scenario: Scenario, out: Path, *, duration: float | None = None, realtime: bool = False,
           rate: float = 1.0, bridge_args=(), controller_args=(), signing_key: bytes | None = None) -> dict:
    """Run both processes to the end; returns the merged summary (its `exit_code` 0 on success).
    Both start at once: the bridge's UDP port is bound here, on a port the system picks, and the
    socket handed to the bridge (`link.LISTEN_FD_ENV`), so the controller knows where to talk and its
    first HEARTBEAT waits in the queue while the bridge loads. A bridge that ends before it listens
    ends the controller too (it has no vehicle to find).
    SIGINT and SIGTERM are forwarded to both (the merged summary's `exit_code` is then 130 / 143),
    and the children die with this process (`signals.die_with_parent`).
    `signing_key`: both sign with it (handed over on pipes; `uuv run` passes a fresh one)."""
    out.mkdir(parents=True, exist_ok=True)
    common = ["--scenario", scenario_file(scenario, out)] + (["--duration", duration] if duration is not None else [])
    files = {name: out / f"{name}.mcap" for name in ("bridge", "controller")}
    summaries = {name: out / f"{name}_summary.json" for name in ("bridge", "controller")}
    start = time.perf_counter()
    with _Children() as children, _bridge_socket() as listening:
        port = listening.getsockname()[1]
        bridge = children.start("bridge", _uuv(
            "bridge", *common, "--mavlink", "udpin:127.0.0.1:0", "--log", files["bridge"], "--summary",
            summaries["bridge"], "--connect-timeout", BRIDGE_CONNECT_TIMEOUT_S, *(["--realtime", "--rate", rate] if realtime else []), *bridge_args), signing_key, listening)
        listening.close()  # the bridge has it now
        controller = None if children.signal is not None else children.start("controller", _uuv(
            "controller", *common, "--mavlink", f"udpout:127.0.0.1:{port}", "--log", files["controller"],
            "--summary", summaries["controller"], *controller_args), signing_key)
        if _wait_for_line(bridge, LISTENING, children) is None and controller is not None:
            controller.terminate()
        if controller is not None:
            _wait_for_line(controller, CONNECTED, children)
        codes = _wait(children.processes)
        for reader in children.readers:
            reader.join(5)  # the last lines a child said (a write failure) are in
    wall = time.perf_counter() - start
    summary = merge(scenario, codes, {n: _read(p) for n, p in summaries.items()}, files, wall)
    if (ended := time_limit_note(scenario, summary, duration)) is not None and summary["exit_code"] == 0:
        summary["exit_code"], summary["ended_by"] = 1, ended
    if children.write_failures:
        summary["exit_code"], summary["write_failures"] = exit_codes.ERROR, children.write_failures
    if children.signal is not None:
        summary["exit_code"] = 128 + children.signal
        summary["interrupted_by"] = signal.Signals(children.signal).name
    return summary


def _bridge_socket() -> socket.socket:
    """The bridge's UDP socket, bound to a loopback port the system picks (the bridge is still told
    udpin:127.0.0.1:0, so its log records the link as before)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
    except OSError as e:
        sock.close()
        from uuv.mavlink.link import LinkError
        raise LinkError(f"cannot open a UDP port on 127.0.0.1 for the bridge: {e.strerror or e}") from None
    return sock


def _on_terminal() -> bool:
    """Progress is for a person at a terminal: never in pipes, files or --json output."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class _Children:
    """The processes of one run, and the stop signal this process got: SIGINT and SIGTERM are
    recorded and forwarded to every child still running (the handler only signals: it writes
    nothing), the old handlers restored on leaving. Each child starts with both signals blocked and
    unblocks them once its own handlers are in (`uuv/__main__.py`): a signal in between waits for
    them. Outside the main thread no handler can be installed: the children still die with us."""

    def __init__(self):
        self.processes: dict[str, subprocess.Popen] = {}
        self.signal: int | None = None
        self.write_failures: list[dict] = []  # what the children could not write (`handover.WRITE_FAILURE`)
        self.readers: list[threading.Thread] = []  # pass the children's stdout on
        self._previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._forward) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _forward(self, signum, frame) -> None:
        if self.signal is None:
            self.signal = signum
        for p in self.processes.values():
            if p.returncode is None:
                try:
                    os.kill(p.pid, signum)
                except ProcessLookupError:
                    pass

    def start(self, name: str, argv: list[str], signing_key: bytes | None = None,
              listening: socket.socket | None = None) -> subprocess.Popen:
        """A child; with `signing_key`, the key on a pipe it inherits, its fd number in KEY_FD_ENV:
        never on a command line (which `ps` shows and the logs record) and never in a file; with
        `listening`, that socket inherited, its fd number in LISTEN_FD_ENV."""
        env = {**os.environ, PARENT_ENV: str(os.getpid()), REPORT_ENV: "1"}
        inherited = ()
        if listening is not None:
            env[LISTEN_FD_ENV] = str(listening.fileno())
            inherited = (listening.fileno(),)
        env.pop(PROGRESS_ENV, None)
        if name == "bridge" and _on_terminal():
            env[PROGRESS_ENV] = "bridge"  # the bridge knows the simulated time; it writes to our terminal
        key_fd = None
        if signing_key is not None:
            key_fd, write = os.pipe()
            try:
                os.write(write, signing_key)  # 32 bytes: a pipe takes them without a reader
            finally:
                os.close(write)
            env[KEY_FD_ENV] = str(key_fd)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))
        try:
            process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, env=env,
                                       pass_fds=inherited + (() if key_fd is None else (key_fd,)))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            if key_fd is not None:
                os.close(key_fd)
        self.processes[name] = process
        if self.signal is not None:  # it came while this one was being started
            self._forward(self.signal, None)
        return process


def time_limit_note(scenario: Scenario, summary: dict, duration: float | None = None) -> str | None:
    """What to say when the scenario's [run] time_limit, not the end of the reference, ended the
    run (the controller stops there too, and disarms as if it were done); None otherwise."""
    target = scenario.run.duration if duration is None else duration
    sigma = summary.get("sigma_end_s")
    if sigma is None or sigma >= target - scenario.run.dt / 2:
        return None
    return (f"the time limit ({scenario.run.time_limit:g} s) ended the run before the reference was flown "
            f"(sigma reached {sigma:.2f} of {target:g} s)")


def _wait_for_line(process: subprocess.Popen, prefix: str, children: _Children) -> str | None:
    """The first line of the process's stdout that starts with `prefix` (None if it ends first); the
    lines before and after it are passed through to ours, but for write failures: to
    `children.write_failures`."""
    found, failures = None, children.write_failures
    for line in process.stdout:
        if line.startswith(prefix):
            found = line
            break
        _pass_on(line, failures)
    reader = threading.Thread(target=lambda: [_pass_on(line, failures) for line in process.stdout], daemon=True)
    reader.start()
    children.readers.append(reader)
    return found


def _pass_on(line: str, failures: list) -> None:
    if not line.startswith(WRITE_FAILURE):
        sys.stdout.write(line)
        return
    try:
        failures.append(json.loads(line[len(WRITE_FAILURE):]))
    except ValueError:
        failures.append({"reason": line[len(WRITE_FAILURE):].strip()})


def write_failure_line(failures: list[dict], out: Path, own: str | None = None) -> str:
    """The one line `uuv run` says when its processes (and perhaps its own summary, `own`) could not
    write: a full disk stops them all, and one cause deserves one line, not three."""
    reasons = sorted({f.get("reason") or "write error" for f in failures} | ({own} if own else set()))
    kept = [f"{Path(f['log']).name} {f['log_bytes'] or 0} bytes" for f in failures if f.get("log_failed")]
    lost = [f["process"] for f in failures if f.get("summary_failed")] + (["run"] if own else [])
    return (f"cannot write to {out}: {', '.join(reasons)}; "
            + (f"the logs hold the run up to there ({', '.join(kept)}; read them as they are, or `uuv log repair` "
               "them)" if kept else "the logs are complete")
            + (f"; summaries not written: {', '.join(lost)}" if lost else ""))


def _wait(processes: dict[str, subprocess.Popen]) -> dict[str, int]:
    """Both exit codes; once one has ended the other gets GRACE_S (FAILED_GRACE_S if the first
    failed: it has its own timeouts, but nothing to wait for), then SIGTERM, then SIGKILL."""
    _wait_for_first(processes.values())
    grace = GRACE_S if all(p.poll() in (None, 0) for p in processes.values()) else FAILED_GRACE_S
    for p in processes.values():
        try:
            p.wait(grace)
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return {name: p.returncode for name, p in processes.items()}


def _wait_for_first(processes) -> None:
    """Until one of `processes` has ended: woken by its exit where the system has pidfds (Linux),
    else polled every 50 ms (which kept the end of every run waiting 25 ms on average)."""
    handles, woken = [], True
    try:
        for p in processes:
            handles.append(os.pidfd_open(p.pid))
    except (AttributeError, OSError):  # no pidfd_open here
        woken = False
    try:
        while all(p.poll() is None for p in processes):
            select.select(handles, [], [], 1.0) if woken else time.sleep(0.05)
    finally:
        for handle in handles:
            os.close(handle)


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def merge(scenario: Scenario, codes: dict[str, int], summaries: dict[str, dict], files: dict[str, Path],
          wall: float) -> dict:
    bridge, controller = summaries["bridge"], summaries["controller"]
    tracking = controller.get("tracking", {})
    sim_time = bridge.get("sim_time_s", 0.0)
    ok = codes == {"bridge": 0, "controller": 0} and bridge.get("outcome") == "complete"
    codes = {"controller": None, **codes}  # None: never started
    loop_wall = bridge.get("loop_wall_s") or wall
    return {
        **tracking,
        "scenario": scenario.name,
        "wall_s": wall,
        "loop_wall_s": loop_wall,
        "real_time_factor": sim_time / loop_wall if loop_wall else None,
        "mode": bridge.get("mode"),
        "exit_code": 0 if ok else exit_codes.ERROR if exit_codes.ERROR in codes.values() else 1,
        "exit_codes": codes,
        "outcome": {"bridge": bridge.get("outcome", "no summary"), "controller": controller.get("outcome", "no summary")},
        "messages_sent": {"bridge": bridge.get("messages_sent", {}), "controller": controller.get("messages_sent", {})},
        "messages_received": {"bridge": bridge.get("messages_received", {}),
                              "controller": controller.get("messages_received", {})},
        "counters": {"bridge": bridge.get("counters", {}), "controller": controller.get("counters", {})},
        "round_trip_ms": bridge.get("round_trip_ms"),
        "state_interval_ms": controller.get("state_interval_ms"),
        "step_lateness_ms": bridge.get("step_lateness_ms"),
        "log_files": {name: str(path) for name, path in files.items()},
    }
