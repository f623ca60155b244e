"""One side of a run: a MAVLink endpoint, an MCAP log, and a clean end whatever happens.

The bridge and the controller process share this lifetime: open the log (the scenario recorded in
it), open the link, announce where it talks from (`uuv run` and the tests wait for that line), do
the work, and on every way out -- done, a user error, SIGINT/SIGTERM, a bug -- finish the summary,
close the link and finalise the log. A subclass says who it is and does the work in `_main`.
"""

import json
import os
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

from uuv.core.errors import UserError
from uuv.runlog.writer import (
    LogWriteError,
    RunLog,
    install_signal_handlers,
    interrupted_exit_code,
    raise_if_interrupted,
)
from uuv.scenario import Scenario

from . import exit_codes
from .handover import PROGRESS_ENV, REPORT_ENV, WRITE_FAILURE
from .link import Link, exposure_warning
from .signing import Signing
from .timing import timing_record

HEARTBEAT_PERIOD = 1.0  # s wall: MAVLink's customary rate, what ArduSub and GCSs send
PROGRESS_PERIOD = 0.5  # s wall
WIRES = ("lean", "pymavlink")  # how the lockstep pair is coded: precompiled layouts, or pymavlink's objects


class LinkedProcess:
    name: str  # "bridge" | "controller": the log's process, the messages' prefix
    system: int
    component: int
    announcement: str  # printed with the link's local URL once it is open
    profile = "sim"

    def __init__(self, scenario: Scenario, url: str, log_path, *, summary_path=None, signing: Signing | None = None,
                 wire: str = "lean"):
        if wire not in WIRES:
            raise ValueError(f"wire must be one of {', '.join(WIRES)}, not {wire!r}")
        self.scenario, self.url, self.signing, self.wire = scenario, url, signing, wire
        self.log_path, self.summary_path = Path(log_path), summary_path and Path(summary_path)
        self.outcome = "running"
        self.rejected: Counter[str] = Counter()  # messages that parsed but broke the contract, by reason
        self.peer = None  # (sysid, compid) of the process on the other end, once it is attached
        self.peer_address = None  # where it talks from, latched at attach: nothing else is accepted
        self.reattached = 0  # times the peer was re-latched to a new address (each one a logged event)
        self.contested: str | None = None  # why this run cannot report success, if it cannot
        self._former_addresses: set = set()
        self._next_heartbeat = 0.0
        self._working = False  # in `_main`: a recorded SIGINT/SIGTERM stops the work at the next safe point
        self._progress = os.environ.get(PROGRESS_ENV) == self.name  # `uuv run` on a terminal asks the bridge
        self._next_progress = 0.0

    # -- what arrives ------------------------------------------------------------------------------------
    def _dispatch(self, msg):
        """What one received message means to this process (a result its loop understands, or None)."""
        raise NotImplementedError

    def _open_to_anyone(self, msg) -> bool:
        """Whether `msg` may come from a source other than the attached peer (default: nothing may)."""
        return False

    def _handle(self, msg):
        """`_dispatch` of what comes from the peer (anything else is refused as `wrong_source`, unless
        `_open_to_anyone`), except that nothing a peer sends can raise out of the loop: a handler
        error is counted and logged."""
        try:
            if (msg.get_srcSystem(), msg.get_srcComponent()) != self.peer and not self._open_to_anyone(msg):
                return self._refuse("wrong_source")
            return self._dispatch(msg)
        except Exception:
            return self._handler_error(msg.get_type())

    def _handler_error(self, kind: str):
        """In a handler's `except`: the error logged with its traceback and counted, never raised out of
        the loop (`_handle`'s, and the controller's fast path's)."""
        self._event("error", f"error handling {kind}: {traceback.format_exc(limit=3)}")
        return self._refuse("handler_error")

    def _refuse(self, reason: str):
        self.rejected[reason] += 1
        return None

    # -- who the peer is ---------------------------------------------------------------------------------
    def _latch(self, msg) -> None:
        """Attach to the sender of `msg`: its ids and its address; replies go there from now on."""
        self.peer = (msg.get_srcSystem(), msg.get_srcComponent())
        self.peer_address = msg.address
        self.link.reply_to(msg.address)

    def _relatch(self, msg, why: str) -> None:
        """The peer is back at another address (a restarted process): a logged event and a counter.
        Should the old address speak again, the old peer was alive and the run is contested."""
        old = self.peer_address
        self._former_addresses.add(old)
        self._latch(msg)
        self.reattached += 1
        self._event("warning", f"peer {self.peer} re-attached from {_where(old)} to {_where(msg.address)} ({why})")

    def _from_peer(self, msg) -> bool:
        """Whether `msg` came from the attached peer's address; if not it is refused (`wrong_address`),
        and a trusted frame from a former address of the peer marks the run contested: two sources
        with the peer's identity were both alive. Called where a message would take effect, after
        its content was checked, so each refusal keeps the reason of the first check it fails."""
        if self.link.from_peer(msg.address):
            return True
        self._refuse("wrong_address")
        if (msg.address in self._former_addresses and self._trusted(msg) and self.contested is None
                and self._speaks_as_peer(msg)):
            self.contested = (f"{_where(msg.address)}, which the peer left, is still sending as "
                              f"{self.peer}: two sources were accepted")
            self._event("error", f"run contested: {self.contested}")
        return False

    def _speaks_as_peer(self, msg) -> bool:
        """Whether `msg` carries the attached peer's identity (default: its system and component ids)."""
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.peer

    def _trusted(self, msg) -> bool:
        """With signing on, only a verified signature makes a HEARTBEAT count: unsigned ones may be let
        through (routers, radios), but they never attach, detach or end a run."""
        return self.link.signing is None or msg.signed

    def _event(self, level: str, text: str) -> None:
        self.log.text(self.sim_ns(), level, text)

    def counters(self) -> dict[str, int]:
        """Sequence gaps and every refusal by reason: frames (the link's), then contents (ours)."""
        dropped = self.kernel_dropped()
        return {"sequence_gaps": self.link.sequence_gaps, "reattached": self.reattached,
                "unlogged_frames": self.link.unlogged, **({} if dropped is None else {"kernel_dropped": dropped}),
                **{f"rejected_frame_{k}": v for k, v in self.link.rejected.items()},
                **{f"rejected_{k}": v for k, v in self.rejected.items()}}

    def kernel_dropped(self) -> int | None:
        """Datagrams the kernel shed before the link read them (a flood filled the queue); None where
        the system does not count them (not Linux, streams, another protocol's link)."""
        return getattr(self.link, "kernel_dropped", None)

    # -- the lifetime --------------------------------------------------------------------------------------

    def sim_ns(self) -> int:
        raise NotImplementedError

    def _main(self) -> int:
        """The work, with `self.log` and `self.link` open; returns the exit code."""
        raise NotImplementedError

    def _heartbeat_message(self, active: bool):
        raise NotImplementedError

    def _heartbeat(self, force: bool = False, active: bool = True) -> None:
        """A HEARTBEAT once per HEARTBEAT_PERIOD (or now, with `force`): called from the loop's turns."""
        now = time.monotonic()
        if force or now >= self._next_heartbeat:
            self.link.send(self._heartbeat_message(active))
            self._next_heartbeat = now + HEARTBEAT_PERIOD

    def _last_words(self, code: int) -> None:
        """What the process says or logs before its summary (the link is still open)."""

    def _end_note(self) -> str:
        """What the closing log line adds to the outcome."""
        return ""

    def summary(self, code: int, counters: dict, timing: dict) -> dict:
        """The summary JSON: what every process reports, and what `_summary_details` adds."""
        return {"process": self.name, "profile": self.profile, "pid": os.getpid(), "exit_code": code,
                "outcome": self.outcome, "signing": "on" if self.signing else "off",
                "max_rss_mb": _peak_rss_mb(), **self._summary_details(), "messages_sent": dict(self.link.sent),
                "kernel_dropped": "not available" if (dropped := self.kernel_dropped()) is None else dropped,
                "messages_received": dict(self.link.received), "counters": counters, **timing,
                "log_file": str(self.log_path)}

    def _summary_details(self) -> dict:
        return {}

    def timing_figures(self) -> dict:
        raise NotImplementedError

    def _finish(self, code: int) -> None:
        """The last words, counters, the closing line, the timing record and the summary. A log that
        can no longer be written drops these calls (its error is reported once, by `run`)."""
        try:
            self._last_words(code)
            counters = self.counters()
            self.log.publish("/counters", counters, self.sim_ns())
            self.log.text(self.sim_ns(), "info" if code == exit_codes.OK else "error",
                          f"{self.name} ends: {self.outcome} (exit {code}){self._end_note()}")
            timing = self.timing_figures()
            self.log.metadata("timing", timing_record(timing))
        except LogWriteError:
            counters, timing = self.counters(), self.timing_figures()
        if self.summary_path:
            self._write_summary(self.summary(code, counters, timing))

    def _write_summary(self, summary: dict) -> None:
        """The summary JSON, whole or not at all (written beside, then renamed: a full disk leaves no
        empty or half file)."""
        partial = self.summary_path.with_name(f".{self.summary_path.name}.partial")
        try:
            partial.write_text(json.dumps(summary, indent=2))
            os.replace(partial, self.summary_path)
        except OSError as e:
            partial.unlink(missing_ok=True)
            self._summary_error = f"cannot write the summary {self.summary_path}: {e.strerror or e}"
            self._summary_reason = e.strerror or str(e)

    def _compiled_log(self) -> bool:
        """Whether the log renders the per-step JSON in compiled calls (`RunLog`'s `compiled`): where the
        process compiles its own path with numba anyway (the fast kernel)."""
        return False

    def _log_write_every(self) -> int:
        """`RunLog`'s `write_every`: the lockstep steps between two writes of the log's queue, where the
        process flies a lockstep (0: the idle turns write, as where the peer paces the run)."""
        return 0

    def _opened(self) -> None:
        """Just after the link opened, before the announcement: warn when it is reachable unsigned."""
        if exposure := exposure_warning(self.link, self.signing):
            print(f"uuv {self.name}: warning: {exposure}", file=sys.stderr)
            self.log.text(0, "warning", exposure)

    def _open_link(self):
        """The endpoint, once the log is open: a MAVLink `Link` (a profile that speaks another protocol
        returns its own, with the same counters and `local_url`)."""
        return Link(self.url, system=self.system, component=self.component,
                    on_frame=self._frame_hook(), on_idle=self._idle, signing=self.signing,
                    lean=self.wire == "lean")

    # -- signals: acted on only at the link's safe points, never inside a log write ----------------------
    def _stop_point(self) -> None:
        """Where a recorded SIGINT/SIGTERM stops the work: raises KeyboardInterrupt / SystemExit once."""
        if self._working:
            raise_if_interrupted()

    def _idle(self) -> bool:
        """The link's idle hook: a stop point, the progress line, then one unit of the log's writing."""
        self._stop_point()
        if self._progress:
            self._show_progress()
        return self.log.work()

    def _show_progress(self, done: bool = False) -> None:
        """`uuv run` on a terminal: the simulated time so far on one line of stderr, twice a second."""
        now = time.monotonic()
        if done or now >= self._next_progress:
            self._next_progress = now + PROGRESS_PERIOD
            line = "" if done else f"  flying: t = {self.sim_ns() * 1e-9:.1f} s of {self.scenario.run.duration:g} s"
            sys.stderr.write(f"\r\x1b[K{line}")
            sys.stderr.flush()

    def _frame_hook(self):
        """The link's frame hook: the frame to the log (queued, not written), then a stop point."""
        log_frame = self.log.frame_hook(self.sim_ns)

        def on_frame(direction, frame, msg):
            log_frame(direction, frame, msg)
            if self._working:  # `_stop_point`, inlined: two frames a lockstep step come here
                raise_if_interrupted()
        return on_frame

    def run(self) -> int:
        install_signal_handlers()
        self._summary_error = self._summary_reason = None
        try:
            self.log = RunLog(self.log_path, self.name, background="idle", compiled=self._compiled_log(),
                              write_every=self._log_write_every(), link={
                "url": self.url, "profile": self.profile, "signing": "on" if self.signing else "off"})
        except LogWriteError as e:  # the file cannot even be made
            self._say_write_failure(str(e), {
                "process": self.name, "reason": getattr(e.__cause__, "strerror", None) or str(e).rsplit(": ", 1)[-1],
                "log": str(self.log_path), "log_failed": True, "log_bytes": _size(self.log_path),
                "summary_failed": False})
            return exit_codes.ERROR
        code = exit_codes.ERROR
        try:
            self.log.scenario(self.scenario.name, Path(self.scenario.source).read_text(),
                              **{"run.duration": repr(self.scenario.run.duration)})
            self.link = self._open_link()
            self._opened()
            print(f"{self.announcement} {self.link.local_url}", flush=True)
            try:
                self._working = True
                code = self._main()
                if self.contested is not None and code == exit_codes.OK:
                    self.outcome, code = f"contested: {self.contested}", exit_codes.CONTESTED
            except BaseException as e:  # classified first, so that the summary says how the run ended
                code = self._stopped_by(e)
            finally:
                self._working = False  # a signal from here on changes nothing: the summary is written
                if self._progress:
                    self._show_progress(done=True)
                self._finish(code)
                self.link.close()
        except BaseException as e:
            code = self._stopped_by(e)
        finally:
            try:
                self.log.close()
            except LogWriteError:
                pass
        return self._report_write_failures(code)

    def _stopped_by(self, error: BaseException) -> int:
        """The exit code for what ended the work, with its outcome: a signal, a user error (one line
        on stderr and in the log), a log that cannot be written (reported by `run`), a bug (its
        traceback)."""
        if isinstance(error, (KeyboardInterrupt, SystemExit)):
            self.outcome = "interrupted"
            return interrupted_exit_code(error)
        if isinstance(error, LogWriteError):
            self.outcome = f"error: {error}"
            return exit_codes.ERROR
        if not isinstance(error, Exception):
            raise error
        if isinstance(error, UserError):  # the link's, the plant's, the FMU build's (no compiler), ...
            self.outcome = f"error: {error}"
            self._log_line("error", str(error))
            print(f"uuv {self.name}: error: {error}", file=sys.stderr)
        else:  # a bug: say where in the log and on stderr, then stop cleanly
            self.outcome = f"internal error: {error!r}"
            self._log_line("fatal", "".join(traceback.format_exception(error)))
            traceback.print_exception(error)
        return exit_codes.ERROR

    def _log_line(self, level: str, text: str) -> None:
        try:
            self.log.text(self.sim_ns(), level, text)
        except LogWriteError:
            pass  # reported by run

    def _report_write_failures(self, code: int) -> int:
        """One line for a log or summary that could not be written (a full disk, say), and exit 2."""
        problem = self.log.write_error and str(self.log.write_error)
        if problem and self._summary_error:
            problem += f"; nor the summary {self.summary_path}"
        problem = problem or self._summary_error
        if not problem:
            return code
        self._say_write_failure(problem, self._write_failure())
        return exit_codes.ERROR

    def _say_write_failure(self, problem: str, failure: dict) -> None:
        """One line on stderr; under `uuv run`, which says it once for all its processes (a full disk
        hits them all), `failure` on stdout for it instead."""
        if os.environ.get(REPORT_ENV):
            print(WRITE_FAILURE + json.dumps(failure), flush=True)
        else:
            print(f"uuv {self.name}: error: {problem}", file=sys.stderr)

    def _write_failure(self) -> dict:
        """What `uuv run` needs to say it in its own line: why, and how much of the log was kept."""
        error = self.log.write_error
        cause = error is not None and error.__cause__
        return {"process": self.name, "reason": (getattr(cause, "strerror", None) or str(cause)) if error
                else self._summary_reason, "log": str(self.log_path), "log_failed": error is not None,
                "log_bytes": _size(self.log_path), "summary_failed": self._summary_error is not None}


def _size(path: Path) -> int | None:
    try:
        return path.stat().st_size
    except OSError:
        return None


def _where(address) -> str:
    return "the link" if address is None else ":".join(map(str, address))


def _peak_rss_mb() -> float | None:
    """This process's peak resident memory (VmHWM; ru_maxrss would report the forking parent's)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return None
