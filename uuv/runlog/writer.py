"""`RunLog`: one process's MCAP log of a run, written off the control loop's thread.

Contract 3 of ARCHITECTURE.md: `log_time` is simulation time (ns, given by the caller),
`publish_time` the wall clock at the call. Every MAVLink frame goes to `/mavlink/raw` byte-exact (one
channel per direction) with a decoded JSON copy on `/mavlink/<in|out>/<MSGNAME>`; project and Foxglove
topics follow `log_topics.TOPICS`. A frame logged without its message (the lean wire's sends) is
decoded by the writer, off the loop, into the copy the message would have given (the lockstep
pair's straight from the frame's layout: `lean_copy.py`; every other frame's through `lean.unpacked`
or pymavlink).

Why a writer thread: JSON encoding and `add_message` cost ~10-15 us a call, the lockstep loop logs
~4 messages per step at > 2000 steps/s. A call on the caller's thread only checks its arguments,
snapshots numpy arrays and appends to a queue (~2-3 us); the thread encodes and writes. The queue
is bounded (`max_queue` entries): when it is full the caller blocks until the writer has caught up --
nothing is ever dropped; the waits are counted (`stats`, and the `log_stats` metadata record at
close). Every access to the mcap Writer is on that one thread.

Why the idle mode's queue is short (IDLE_MAX_QUEUE): what a queue once held stays resident after it
drains (Python's allocator and glibc's heap keep the pages), so the deepest backlog of a run is memory
the process keeps. A lockstep controller whose log work outpaces its idle time queued up to 4096
entries (~1 KB each, a decoded message or a state dict): with its allocations traced
(PYTHONTRACEMALLOC=1, which puts its log behind), its RSS grew x1.32 and x1.43 from 10 s to 50 s of a
60-s run (backlogs 3625, 4096); a loaded machine did the same by chance (x1.0001-x1.028). Its normal
backlog is 15-40 entries; at 64 the caller writes the oldest entry itself, one for one, so the work
it owes is paid as it goes and the backlog holds ~64 KB (`tests/test_memory.py`: x1.0003-x1.0007).
The bound counts messages (64), the queue holds batches: in idle mode a call appends its message to
the open batch, which the loop's next idle turn (`work`) closes and writes as one entry -- a lockstep
step's 4-8 messages, their records appended at once (`mcap_append`'s `append_many`), one wall clock
for them as publish_time; past the bound the caller writes the oldest batch itself.

Why `write_every` (the lockstep pair, issue 14): in plain idle mode each process writes a step's
messages while it waits for its peer's next datagram, but that datagram comes ~60 us after the
answer, and a step's writing (~40 us of compiled records, lz4 and Python) is not cut short when it
arrives: the answer waits for it, step after step. With `write_every=N` the idle turns write
nothing; on every N-th lockstep step (`stepped`) the bridge, which owns the lockstep, writes its
whole queue at once before it waits, and the controller writes its own in the idle turns of that
step's wait, which the bridge's writing makes long, and of the waits after it until its queue is
empty. Both processes write at the same time, and the steps between cost only the answers. The
controller's turns end when the next state comes, so a controller paced by the wall clock answers
on time. Measured (signed 20-s fast-kernel paper_bgf runs through `uuv.cli.launcher.launch`,
alternated): medians 179-181 us a step in plain idle mode, 161-165 us with N = 25 or 50 (10 rounds,
a noisy spell), 162 -> 156 us at 25 on a quiet host (8 rounds), 105-117 us with nothing written
during the loop at all. At 25 the bridge writes ~114 messages in ~1.0 ms each time, 2.7 ms at most:
well inside the 20 ms before it re-sends a state. The lockstep processes ask for it with the fast
kernel only (the reference kernel's Python logs are too uneven to share a wait: README).
The queue holds up to N steps' messages (`max_queue` is N * STEP_MESSAGES), and the idle turns
also write once `flush_interval` has passed without a write, so a stalled lockstep (a silent peer)
keeps its log on disk as before. A live view turns this off (it wants each message as it comes).

Why `compiled` (the fast kernel's logs, issue 14): a lockstep step's frames and state topics are then
written by compiled calls straight into the open chunk (`compiled_log.py`: a frame's two records in one
call, a state topic's in another), each template checked once against the general path's encoding;
with a live view attached every message takes the general path (the view wants the bytes).

Why it survives a crash: chunks are small and the writer flushes at least every `flush_interval`
seconds, so a killed process loses at most that, plus what is still queued. mcap's Writer keeps
schema and channel records in the open chunk, and writes no chunk without a message: the log writes
a first `/log` entry at open and flushes, so even an early crash keeps the channel list.
`close()` (or leaving the `with` block) drains the queue and writes the summary and footer;
`install_signal_handlers` (handlers that only record the signal, acted on by the owner's loop) and an
atexit hook make SIGINT, SIGTERM and a normal exit finalise too.
"""

import atexit
import collections
import importlib
import os
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Callable, Iterable, Mapping
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np
import orjson
from mcap.data_stream import RecordBuilder
from mcap.writer import CompressionType, Writer

from uuv.core import signals
from uuv.core.errors import UserError

from . import foxglove
from . import live as live_view
from .lean_copy import LeanCopies
from .mavlink_schema import fields_of, message_fields, message_schema
from .mcap_append import FILL, MESSAGE_HEAD, appender
from .topics import CONTRACT_VERSION, TOPICS

RAW_TOPIC = "/mavlink/raw"
BURST, BURST_PAUSE, IDLE_PAUSE = 8, 50e-6, 1e-3  # entries, s, s: see RunLog._drain
MAX_QUEUE, IDLE_MAX_QUEUE = 4096, 64  # the writer thread's queue (entries), the idle mode's (messages: see above)
BATCH = 16  # idle mode: messages per queue entry at most (a lockstep step puts 4-8)
STEP_MESSAGES = 8  # a lockstep step's messages at most: `write_every`'s bound is that many steps of them
LOCKSTEP_WRITE_EVERY = 25  # steps: the lockstep processes' `write_every` (see above)
DIRECTIONS = ("in", "out")
_OPEN: "weakref.WeakSet[RunLog]" = weakref.WeakSet()


class _NoRenderer:
    """`_write_step`'s fourth message when a step has three: no ops."""
    ops, literals = np.zeros((0, 3), dtype=np.int64), np.zeros(1, dtype=np.uint8)


_NO_RENDERER, _EMPTY = _NoRenderer(), np.zeros(0)


def _floats(extra):
    """`publish_rendered`'s extra values as the compiled renderer reads them (a tuple is made an array)."""
    return np.array(extra, dtype=float) if type(extra) is tuple else extra


class RunLogError(RuntimeError):
    """The log cannot take more messages: it is closed, or its writer thread failed (the cause)."""


class LogWriteError(RunLogError, UserError):
    """The log's file cannot be written (disk full, I/O error). Raised once, to the next call (or
    `close`); from then on the log takes calls and drops them, so the process can end its run
    cleanly. The file keeps what was written before: read it as it is, or `uuv log repair` it."""


def install_signal_handlers() -> None:
    """Make SIGINT and SIGTERM requests that the owner's loop acts on (`uuv.core.signals`): the
    handlers only record the signal, so a signal can never land inside a write of this log. The
    loop calls `raise_if_interrupted()` where stopping is safe, which raises KeyboardInterrupt
    (SIGINT) or SystemExit(143) (SIGTERM); `with RunLog(...)` and `finally:` blocks then close
    the logs; any RunLog still open at interpreter exit is closed by an atexit hook. Call from the
    main thread."""
    signals.install()


def raise_if_interrupted() -> None:
    """Act on a SIGINT or SIGTERM recorded by the handlers above (see `uuv.core.signals`)."""
    signals.raise_if_requested()


def interrupted_exit_code(stop: BaseException) -> int:
    """The conventional status of a process those handlers stopped: SIGINT 130, SIGTERM 143."""
    return 128 + signal.SIGINT if isinstance(stop, KeyboardInterrupt) else stop.code


@atexit.register
def _close_open_logs():
    for log in list(_OPEN):
        log.close()


def _frozen(value):
    """A copy the caller may not mutate under the writer: numpy arrays (often views refreshed in place,
    like `Plant.outputs`) become lists."""
    return value.tolist() if isinstance(value, np.ndarray) else value


def _plain(value):
    if isinstance(value, np.ndarray):  # orjson takes contiguous arrays only
        return value.tolist()
    raise TypeError(type(value).__name__)  # orjson reports "Type is not JSON serializable"


def encode_json(message) -> bytes:
    """Compact JSON of a message; NaN and +-inf are written as null (JSON has neither)."""
    return orjson.dumps(message, default=_plain, option=orjson.OPT_SERIALIZE_NUMPY)


def _git_revision() -> dict[str, str] | None:
    """Revision and dirty flag of the checkout the package runs from, None outside a git checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        revision = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                  text=True, timeout=5)
        if revision.returncode != 0:
            return None
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return {"revision": revision.stdout.strip(), "dirty": str(bool(status.stdout.strip())).lower(),
            "root": str(root)}


def _versions() -> dict[str, str]:
    versions = {"python": platform.python_version(), "platform": platform.platform()}
    for package in ("uuv-cosim", "numpy", "pymavlink", "mcap", "orjson", "fmpy"):
        try:
            versions[package] = importlib_metadata.version(package)
        except importlib_metadata.PackageNotFoundError:
            pass
    return versions


class _PackedChunkIndexes:
    """Where mcap's Writer keeps its chunk indexes until `finish`: each as the bytes of its record
    (~170 bytes) instead of a ChunkIndex object (~1.3 KB measured). A real-time run closes a chunk
    every `flush_interval` (4 a second): as objects, ~19 MB an hour of HIL; as records, ~2.4 MB."""

    def __init__(self):
        self._records = bytearray()

    def append(self, index) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self._records += builder.end()

    def __iter__(self):
        yield self  # finish() writes every index of the list: here, all the records at once

    def write(self, builder: RecordBuilder) -> None:
        builder.write(bytes(self._records))


def _packed_indexes(writer: Writer) -> Writer:
    """`writer`, its chunk indexes kept packed (mcap 1.6's private list; left as it is elsewhere)."""
    if isinstance(getattr(writer, "_Writer__chunk_indices", None), list):
        writer._Writer__chunk_indices = _PackedChunkIndexes()
    return writer


class RunLog:
    """The MCAP log of one process (`process` = "bridge" or "controller") for one run.

    `dialect` and `mavlink_version` name the MAVLink dialect of the frames (channel metadata, and the
    message classes of `mavlink_topics`: (direction, MSGNAME) pairs registered at open; other message
    types get their channel on first use). `link` adds channel metadata to both `/mavlink/raw`
    channels (e.g. local and remote addresses).

    `background` says who writes: True, the writer thread; False, the caller at each call (tools,
    benchmarks); "idle", the caller, but later: calls only queue, and the owner's loop calls `work()`
    whenever it would otherwise wait (the lockstep processes do, from `Link.receive`). That keeps the
    writing off the critical path without a second thread contending for the GIL, which costs a
    waking loop up to a whole writer burst (measured: a UDP round trip of 0.8 ms instead of 0.3).
    `max_queue`: the entries queued before the caller waits (default MAX_QUEUE with the writer
    thread), in idle mode the messages (IDLE_MAX_QUEUE, or `write_every` * STEP_MESSAGES: see the
    module's docstring). `write_every`: idle mode only, the lockstep steps between two writes of the
    queue (`stepped`; 0: the idle turns write). `compiled`: the lockstep pair and `publish_rendered`'s
    topics written by compiled calls (needs numba; see above).
    """

    def __init__(self, path: str | os.PathLike, process: str, *, dialect: str = "ardupilotmega",
                 mavlink_version: int = 2, link: Mapping[str, str] | None = None,
                 mavlink_topics: Iterable[tuple[str, str]] = (), chunk_size: int = 256 * 1024,
                 flush_interval: float = 0.25, max_queue: int | None = None, background: bool | str = True,
                 live=None, compiled: bool = False, write_every: int = 0):
        if background not in (True, False, "idle"):
            raise ValueError(f"background must be True, False or 'idle', not {background!r}")
        if write_every and (background != "idle" or not isinstance(write_every, int) or write_every < 0):
            raise ValueError(f"write_every must be a step count >= 0, in idle mode only, not {write_every!r} "
                             f"(background={background!r})")
        if mavlink_topics:  # resolved first: a misspelt name fails before a file is made
            module = importlib.import_module(f"pymavlink.dialects.v{mavlink_version}0.{dialect}")
            classes = {cls.msgname: cls for cls in module.mavlink_map.values()}
            mavlink_topics = [(direction, classes[name]) for direction, name in mavlink_topics]
        self.path = Path(path)
        self.process = process
        self._dialect, self._decoder = f"pymavlink.dialects.v{mavlink_version}0.{dialect}", None
        self._lean = None  # uuv.mavlink.lean once a frame is logged (ardupilotmega v2), else False
        # the lockstep pair's copies from their fixed layout (`lean_copy.py`), ardupilotmega v2 only
        self._lean_copies = (LeanCopies(compiled) if self._dialect == "pymavlink.dialects.v20.ardupilotmega"
                             else None)
        self.compiled = compiled  # the per-step JSON rendered in compiled calls (`publish_rendered`, LeanCopies)
        self.flush_interval = flush_interval
        idle_bound = max(IDLE_MAX_QUEUE, write_every * STEP_MESSAGES)
        self._max_queue = max_queue or (idle_bound if background == "idle" else MAX_QUEUE)
        self._write_every = self._every_asked = write_every  # 0 while a live view is attached (attach_live)
        self._window = False  # write_every: the idle turns write until the queue is empty (`stepped`)
        self._queue: collections.deque = collections.deque()
        self._stopped = False  # closing, closed or failed: refuse new messages
        self._queuing = False  # idle mode, open and writable: `_put` queues without its other checks
        self._batch: list = []  # idle mode: the messages put since the loop last idled (one queue entry)
        self._batch_wall = 0  # the wall clock at its first message: its messages' publish_time
        self._backlog = 0  # idle mode: messages put and not yet written (the open batch's too)
        self._records: list | None = None  # while a batch is written: its records, appended at its end
        self._error: BaseException | None = None
        self._write_error: LogWriteError | None = None  # the file cannot be written (see LogWriteError)
        self._write_error_raised = False
        self.stats = {"messages": 0, "queue_waits": 0, "queue_wait_s": 0.0, "max_backlog": 0, "lockstep_writes": 0}

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as e:
            raise LogWriteError(f"cannot write the log {self.path}: {e.strerror or e}") from None
        # lz4, not mcap's default zstd: closing a chunk then costs well under a millisecond of the loop
        self._writer = _packed_indexes(Writer(self._file, chunk_size=chunk_size, compression=CompressionType.LZ4))
        # add_message's bytes, one packed record (mcap_append.py), or a batch's records at once; the open
        # chunk compiled writers append to (None on mcap's own path)
        self._append, self._append_many, self._chunk = appender(self._writer)
        self._compiled = None  # compiled_log, where the per-step messages are written by compiled calls
        if compiled and self._chunk is not None:
            from . import compiled_log
            self._compiled = compiled_log
        try:
            self._start(process, dialect, mavlink_version, link, mavlink_topics, live)
        except OSError as e:
            self._write_failed(e, started=False)
            self._raise_write_error()
        self._thread = None
        self._idle = background == "idle"
        self._queuing = self._idle
        if background is True:
            self._thread = threading.Thread(target=self._run, name=f"RunLog {self.path.name}", daemon=True)
            self._thread.start()
        _OPEN.add(self)

    def _start(self, process, dialect, mavlink_version, link, mavlink_topics, live) -> None:
        """The header, channels and first records, flushed."""
        self._writer.start(library=f"uuv-cosim {_versions().get('uuv-cosim', '?')} {process}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[object, int] = {}
        self._live, self._live_channels, self._json_topics = None, {}, {}  # see attach_live
        self._frame_records: dict = {}  # (direction, message id): `_compiled_frame`'s
        self._step_channels: dict = {}  # `_write_step`'s channels by (topic, topic or None)
        self._step_times = np.zeros(5, dtype=np.int64)
        self.attach_live(live if live is not None else live_view.current_sink())
        self._next_static_tf = 0
        base = {"dialect": dialect, "mavlink_version": str(mavlink_version), "process": process,
                "framing": "one whole frame per message, bytes as on the wire (signature included)"}
        for direction in DIRECTIONS:
            self._channels[("raw", direction)] = self._writer.register_channel(
                RAW_TOPIC, "mavlink", 0, base | {"direction": direction} | dict(link or {}))
        for direction, cls in mavlink_topics:
            self._mavlink_channel(direction, cls)
        for topic in TOPICS.values():
            if process in topic.processes:
                self._json_channel(topic.name)
        self._write_metadata("run", {"process": process, "pid": os.getpid(), "host": socket.gethostname(),
                                     "argv": orjson.dumps(sys.argv).decode(),
                                     "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        self._write_metadata("contract", {"version": str(CONTRACT_VERSION)})
        self._write_metadata("versions", _versions())
        if (git := _git_revision()) is not None:
            self._write_metadata("git", git)
        self._publish(0, time.time_ns(), ("/log", foxglove.log(0, "info", f"{process} log opened", process)))
        self._writer.flush()
        self._last_flush = time.monotonic()

    # -- a file that cannot be written ----------------------------------------------------------------
    def _write_failed(self, error: OSError, started: bool = True) -> None:
        """Stop writing for good after `error`: drop the queue, close the file as it is (torn: it
        holds every record written before). A log that could not start (its header, channels and
        first record, flushed at open) is removed: that file is empty or a stub no reader opens,
        and a disk too full to start a log left a 0-byte one beside the run's other files."""
        if self._write_error is None:
            try:
                written = f" after {self.path.stat().st_size} bytes"
            except OSError:
                written = ""
            kept = ("the file holds the run up to there (read it as it is, or `uuv log repair` it)" if started
                    else "the log could not start, no file is left")
            self._write_error = LogWriteError(f"cannot write the log {self.path}: {error.strerror or error}"
                                              f"{written if started else ''}; {kept}")
            self._write_error.__cause__ = error
        self._stopped, self._queuing = True, False
        self._queue.clear()
        self._batch, self._backlog = [], 0
        try:
            self._file.close()
        except OSError:  # what is still buffered cannot be written either
            pass
        if not started:
            self.path.unlink(missing_ok=True)

    def _raise_write_error(self) -> None:
        if self._write_error is not None and not self._write_error_raised:
            self._write_error_raised = True
            raise self._write_error

    @property
    def write_error(self) -> "LogWriteError | None":
        """Why the file can no longer be written, or None."""
        return self._write_error

    # -- the caller's side: snapshot and enqueue ---------------------------------------------
    def _put(self, handler, sim_ns: int, payload) -> None:
        if self._queuing:  # idle mode, open and writable: the common case, as few steps as can be
            batch = self._batch
            if not batch:
                self._batch_wall = time.time_ns()
            batch.append((handler, sim_ns, payload))
            self._backlog += 1
            if self._backlog > self._max_queue or len(batch) >= BATCH:
                self._close_batch()
            return
        if self._write_error is not None:
            self._raise_write_error()
            return  # raised once already: dropped
        if self._stopped:
            raise RunLogError(f"{self.path}: log is closed" if self._error is None else
                              f"{self.path}: log writer failed: {self._error!r}") from self._error
        try:
            if self._thread is None and not self._idle:
                handler(sim_ns, time.time_ns(), payload)
                self._maybe_flush()
                return
            if len(self._queue) >= self._max_queue:
                self._wait_for_room()
            self._queue.append((handler, sim_ns, time.time_ns(), payload))
        except OSError as e:
            self._write_failed(e)
            self._raise_write_error()

    def _queue_batch(self) -> None:
        """Idle mode: the open batch queued as one entry (a lockstep step's messages: the loop idles
        between steps)."""
        if self._batch:
            self._queue.append((self._write_batch, 0, self._batch_wall, self._batch))
            self._batch = []

    def _close_batch(self) -> None:
        """`_queue_batch`, then, past the bound, the oldest entries written by the caller."""
        self._queue_batch()
        if self._backlog > self._max_queue:
            try:
                self._wait_for_room()
            except OSError as e:
                self._write_failed(e)
                self._raise_write_error()

    def work(self) -> bool:
        """Idle mode: write one queued entry -- the messages of one batch -- (and flush when due); True
        while more are queued. With `write_every`, only in a window: from a `stepped` due step, or once
        `flush_interval` has passed, until the queue is empty. LogWriteError (once) if the file cannot
        be written."""
        if self._write_error is not None:
            self._raise_write_error()
            return False
        try:
            if self._batch:  # closed at the first idle turn, held or not: one entry (one publish_time) a step
                self._close_batch()
            if self._write_every and not self._window:
                if time.monotonic() - self._last_flush < self.flush_interval:
                    return False
                self._window = True  # a stalled lockstep, or a run paced by the wall clock: written as it idles
            if self._queue:
                if self._backlog > self.stats["max_backlog"]:  # the backlog grows between two calls only
                    self.stats["max_backlog"] = self._backlog
                handler, sim_ns, wall_ns, payload = self._queue.popleft()
                handler(sim_ns, wall_ns, payload)
            self._maybe_flush()
        except OSError as e:
            self._write_failed(e)
            self._raise_write_error()
        if not self._queue:
            self._window = False
        return bool(self._queue)

    def stepped(self, k: int, wait: bool) -> None:
        """With `write_every`: lockstep step `k`'s messages are all put, and closed as one queue entry. Why:
        the bridge often finds the next command waiting, with no idle turn to close the batch, so its
        batches ran over ~3 steps (673 entries for 2,000 steps, a 20-s run), stamped with the first step's
        wall clock as publish_time, and only that step got `_write_step`'s one call (the due writing
        1.03-1.05 -> 0.99-1.08 ms, 3 runs each, alternated: about the same). On every
        `write_every`-th step the queue is written: now, by the caller (`wait`: the bridge, before it waits
        for the next command), or in the idle turns until it is empty (the controller, while the bridge
        writes)."""
        if self._write_every <= 0:
            return
        self._queue_batch()  # one entry a step, which `_write_step` writes in one compiled call
        if k % self._write_every == 0:
            self.stats["lockstep_writes"] += 1
            if wait:
                self._write_queued()
            else:
                self._window = True

    def _write_queued(self) -> None:
        """Idle mode: every queued message written now (and flushed when due). LogWriteError (once) if
        the file cannot be written."""
        if self._write_error is not None:
            self._raise_write_error()
            return
        self._queue_batch()
        self.stats["max_backlog"] = max(self.stats["max_backlog"], self._backlog)
        try:
            while self._queue:
                self._work_raw()
            self._maybe_flush()
        except OSError as e:
            self._write_failed(e)
            self._raise_write_error()

    def _wait_for_room(self) -> None:
        """Block (never drop) until there is room: in idle mode the caller writes the oldest entries
        until the backlog is back within its bound (a batch at a time: the loop pays a step's writing
        now and then instead of a burst); the writer thread is waited for until it has drained a
        quarter of the queue."""
        start = time.perf_counter()
        self.stats["queue_waits"] += 1
        if self._idle:
            self.stats["max_backlog"] = max(self.stats["max_backlog"], min(self._backlog, self._max_queue))
            while self._backlog > self._max_queue and self._queue:
                self._work_raw()
        else:
            self.stats["max_backlog"] = max(self.stats["max_backlog"], len(self._queue))
        while len(self._queue) > self._max_queue * 3 // 4 and self._thread is not None and self._thread.is_alive():
            time.sleep(0.0005)
        self.stats["queue_wait_s"] += time.perf_counter() - start

    def mavlink(self, direction: str, msg, sim_ns: int, frame: bytes | None = None) -> None:
        """A MAVLink frame sent (`direction` "out") or received ("in"): the bytes to `/mavlink/raw`, the
        decoded fields to `/mavlink/<direction>/<MSGNAME>`. `frame` defaults to `msg.get_msgbuf()`
        (packed or decoded); with `msg` None the writer decodes `frame` itself (bytes that do not
        decode, BAD_DATA and unknown messages get the raw copy only). Do not change `msg` after the call."""
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be 'in' or 'out', not {direction!r}")
        frame = bytes(msg.get_msgbuf() if frame is None else frame)
        if not frame:
            raise ValueError(f"{msg.get_type()}: no frame bytes; pack the message before logging it")
        self._put(self._write_mavlink, sim_ns, (direction, msg, frame))

    def frame_hook(self, clock: Callable[[], int]):
        """A `link.Link` `on_frame` hook that logs each frame at simulation time `clock()` (ns): `mavlink`
        without its checks of the arguments, which a link's frames pass (a direction, whole frames)."""
        put, write = self._put, self._write_mavlink
        return lambda direction, frame, msg: put(write, clock(), (direction, msg, bytes(frame)))

    def publish(self, topic: str, message: Mapping, sim_ns: int) -> None:
        """A message on a topic of `log_topics.TOPICS` (project topics: a dict with exactly the table's
        fields; numpy arrays are copied, plain lists are not -- do not change them after the call)."""
        if topic not in TOPICS:
            raise KeyError(f"{topic!r} is not a logged topic (see bridge.log_topics.TOPICS)")
        TOPICS[topic].check(message)
        self._put(self._publish, sim_ns, (topic, {k: _frozen(v) for k, v in message.items()}))

    def publish_built(self, topic: str, sim_ns: int, build: Callable[..., Mapping], *args) -> None:
        """A message on a topic of `log_topics.TOPICS` made by `build(sim_ns, *args)` when it is written,
        not at the call: the caller pays for a queue entry only (in idle mode the message is built while
        its loop waits). `args` are not copied: they must not change after the call. The message's
        fields are checked when it is built."""
        if topic not in TOPICS:
            raise KeyError(f"{topic!r} is not a logged topic (see bridge.log_topics.TOPICS)")
        self._put(self._build, sim_ns, (topic, build, args))

    def publish_rendered(self, topic: str, sim_ns: int, renderer, main, extra, build: Callable[..., Mapping],
                         *args) -> None:
        """`publish_built(topic, sim_ns, build, *args)`'s message, its JSON rendered by `renderer(main, extra)`
        (`compiled_log.Renderer`: one compiled call) when it is written; `main` a float64 array, `extra` one
        or a tuple of numbers (made an array when written: the caller pays for the tuple only). The
        renderer's first message is also built and encoded the general way; if the two differ, that
        renderer is dropped for good (`renderer.on`) and every message of it takes the general path (a
        `/log` warning says so)."""
        if topic not in TOPICS:
            raise KeyError(f"{topic!r} is not a logged topic (see bridge.log_topics.TOPICS)")
        self._put(self._render, sim_ns, (topic, renderer, main, extra, build, args))

    def vehicle_pose(self, sim_ns: int, pos, quat_wxyz) -> None:
        """The vehicle pose (NED, body-to-NED quaternion w, x, y, z) to `/vehicle/pose` and `/tf`
        (`ned -> base_link`); the static `map -> ned` goes to `/tf` once per simulated second."""
        self._put(self._write_vehicle_pose, sim_ns, (_frozen(pos), _frozen(quat_wxyz)))

    def reference_pose(self, sim_ns: int, pos, quat_wxyz) -> None:
        """The desired pose to `/reference/pose`."""
        self._put(self._build, sim_ns, ("/reference/pose", foxglove.pose_in_frame, (_frozen(pos), _frozen(quat_wxyz))))

    def scene(self, sim_ns: int, path_ned, hull_size=foxglove.HULL_SIZE) -> None:
        """The hull and the reference path (N x 3 NED points) to `/scene`; publish once, again on change."""
        self._put(self._build, sim_ns, ("/scene", foxglove.scene_update, (_frozen(path_ned), tuple(hull_size))))

    def text(self, sim_ns: int, level: str | int, message: str) -> None:
        """A line to `/log` (`level`: debug, info, warning, error, fatal), named after the process."""
        if isinstance(level, str) and level not in foxglove.LOG_LEVELS:
            raise ValueError(f"log level {level!r} is not one of {', '.join(foxglove.LOG_LEVELS)}")
        self._put(self._build, sim_ns, ("/log", foxglove.log, (level, message, self.process)))

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (string keys and values)."""
        self._put(self._write_metadata_item, 0, (name, dict(data)))

    def scenario(self, name: str, toml_text: str, **overrides: str) -> None:
        """The `scenario` record: the scenario's name, its full TOML text and what the command line
        changed in it (e.g. run.duration)."""
        self.metadata("scenario", {"name": name, "toml": toml_text, **overrides})

    def fmu(self, guid: str, **extra: str) -> None:
        """The `fmu` record: the plant FMU's GUID (and e.g. its path)."""
        self.metadata("fmu", {"guid": guid, **extra})

    # -- the writer's side -------------------------------------------------------------------------
    def _work_raw(self) -> None:
        handler, sim_ns, wall_ns, payload = self._queue.popleft()
        handler(sim_ns, wall_ns, payload)
        self._maybe_flush()

    def _write_batch(self, sim_ns, wall_ns, batch) -> None:
        """Idle mode: a batch's messages, each by its handler, their records appended at once (one
        `append_many` of mcap_append: the same bytes as one append each). A handler that raises (a
        builder's bug) costs its own message only: the rest of the batch is written, then its error
        raised to the owner's loop; a file that cannot be written (OSError) stops the batch there."""
        self._backlog -= len(batch)
        records, failed = [], None
        self._records = records
        try:
            if self._compiled is not None and len(batch) > 2 and (written := self._write_step(batch, wall_ns)):
                batch = batch[written:]
            for handler, log_ns, payload in batch:
                try:
                    handler(log_ns, wall_ns, payload)
                except OSError:
                    raise
                except Exception as e:
                    failed = failed or e
        finally:
            self._records = None
            self._append_many(records, wall_ns)
        if failed is not None:
            raise failed

    def _run(self) -> None:
        try:
            self._drain()
        except OSError as e:  # reported to the caller by its next call or close()
            self._write_failed(e)
        except Exception as e:  # reported to the caller by its next call or close(); the file is still finished
            self._error = e
            self._stopped, self._queuing = True, False
        self._finish()

    def _drain(self) -> None:
        """Write what is queued in bursts of BURST entries with a real sleep between them: a thread
        that wakes from a wait on the socket gets the GIL within one burst (~0.1 ms), where a busy
        writer would otherwise keep it for the whole 5 ms switch interval."""
        queue = self._queue
        while True:
            for _ in range(BURST):
                try:
                    handler, sim_ns, wall_ns, payload = queue.popleft()
                except IndexError:
                    break
                handler(sim_ns, wall_ns, payload)
            self.stats["max_backlog"] = max(self.stats["max_backlog"], len(queue))
            if self._stopped and not queue:
                return
            self._maybe_flush()
            time.sleep(BURST_PAUSE if queue else IDLE_PAUSE)

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if self._live is not None:
            self._live.poll(now)
        if now - self._last_flush >= self.flush_interval:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def _add(self, channel: int, sim_ns: int, wall_ns: int, data: bytes, every: bool = False) -> None:
        if self._records is not None:  # a batch's: appended with the others (`_write_batch`)
            self._records.append((channel, sim_ns, data))
        else:
            self._append(channel, sim_ns, data, wall_ns)
        self.stats["messages"] += 1
        if self._live is not None and channel in self._live_channels:
            self._live.send(self._live_channels[channel], sim_ns, data, every)

    def attach_live(self, sink) -> None:
        """Hand every message of a topic `sink.wants(topic)` to `sink.send(topic, log_time, data,
        every)` as well, the bytes the log writes, on the writer's side, and call `sink.poll(now)`
        whenever the log may flush (`live.py`: the live view; `every`: a message the viewer needs
        even if it paces the topic, the static /tf). A sink must neither block nor raise. None: the
        live view is off (the default: it costs one test per message and per poll). A live view
        turns `write_every` off: it wants each message as it comes."""
        self._live = sink
        self._write_every = self._every_asked if sink is None else 0
        self._frame_records.clear()  # the compiled frame records skip the live view: off while it is on
        self._live_channels = {c: t for c, t in self._json_topics.items() if sink is not None and sink.wants(t)}

    def _live_channel(self, topic: str, channel: int) -> int:
        self._json_topics[channel] = topic
        if self._live is not None and self._live.wants(topic):
            self._live_channels[channel] = topic
        return channel

    def _schema(self, name: str, schema: dict) -> int:
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name, "jsonschema", orjson.dumps(schema))
        return self._schemas[name]

    def _json_channel(self, topic: str) -> int:
        if topic not in self._channels:
            t = TOPICS[topic]
            self._channels[topic] = self._live_channel(topic, self._writer.register_channel(
                topic, "json", self._schema(t.schema_name, t.schema)))
        return self._channels[topic]

    def _mavlink_channel(self, direction: str, cls) -> int:
        key = (direction, cls.msgname)
        if key not in self._channels:
            schema = self._schema(f"mavlink.{cls.msgname}", message_schema(cls))
            topic = f"/mavlink/{direction}/{cls.msgname}"
            self._channels[key] = self._live_channel(topic, self._writer.register_channel(
                topic, "json", schema,
                {"direction": direction, "dialect": cls.__module__.rsplit(".", 1)[-1], "msgid": str(cls.id)}))
        return self._channels[key]

    def _write_mavlink(self, sim_ns, wall_ns, payload) -> None:
        direction, msg, frame = payload
        if self._compiled is not None and len(frame) > 9 and (
                (known := self._known_frame(direction, frame)) or (known := self._compiled_frame(direction, frame))):
            records, size, _ = known  # the lockstep pair: both records in one compiled call
            chunk = self._compiled_room(wall_ns)
            while (written := self._compiled.frame_records(chunk.data, chunk.meta, chunk.marks, frame, *records,
                                                           sim_ns, wall_ns)) == self._compiled.FULL:
                chunk.grow(2 * MESSAGE_HEAD.size + len(frame) + size, 2)
            if written == self._compiled.WRITTEN:
                self._compiled_written(2)
                return
        self._add(self._channels[("raw", direction)], sim_ns, wall_ns, frame)
        if self._lean_copies is not None and (copy := self._lean_copies.copy(frame)) is not None:
            self._add(self._mavlink_channel(direction, copy[0]), sim_ns, wall_ns, copy[1])  # the lockstep pair
            return
        copy = self._copy(msg, frame, decoded=direction == "in")
        if copy is not None:
            cls, fields = copy
            self._add(self._mavlink_channel(direction, cls), sim_ns, wall_ns, encode_json(fields))

    def _write_step(self, batch: list, wall_ns: int) -> int:
        """A lockstep step's first messages -- its two frames, then one or two rendered messages (the
        controller's /controller/state; the bridge's /plant/wrench and /plant/state) -- in one compiled call
        (`compiled_log.step_records`) once each of them has its own compiled write; returns how many of the
        batch's entries it wrote, in order (0: none). Why: one handler, one set of lookups and one chunk
        check a step instead of one a message: the bridge's writing 53.9-82.8 -> 49.1-76.1 us a step
        (`bench_step_log` replays, 4 rounds alternated in one process; the controller's not resolved)."""
        first, second, (render_c, ns_c, state_c) = batch[0], batch[1], batch[2]
        write, render = self._write_mavlink, self._render
        if first[0] != write or second[0] != write or render_c != render or self._live is not None:
            return 0
        (_, ns_a, (direction_a, _, frame_a)), (_, ns_b, (direction_b, _, frame_b)) = first, second
        a = self._known_frame(direction_a, frame_a) if len(frame_a) > 9 else None
        b = self._known_frame(direction_b, frame_b) if len(frame_b) > 9 else None
        if a is None or b is None or not state_c[1].checked:
            return 0
        d = batch[3] if len(batch) > 3 and batch[3][0] == render and batch[3][2][1].checked else None
        topic_c, renderer_c, main_c, extra_c = state_c[:4]
        topic_d, renderer_d, main_d, extra_d = d[2][:4] if d is not None else (None, _NO_RENDERER, _EMPTY, _EMPTY)
        channels = self._step_channels.get((topic_c, topic_d))
        if channels is None:
            channels = self._step_channels[(topic_c, topic_d)] = np.array(
                (self._json_channel(topic_c), 0 if d is None else self._json_channel(topic_d)), dtype=np.int64)
        times = self._step_times
        times[0], times[1], times[2], times[3], times[4] = ns_a, ns_b, ns_c, ns_c if d is None else d[1], wall_ns
        chunk = self._compiled_room(wall_ns)
        done = self._compiled.step_records(
            chunk.data, chunk.meta, chunk.marks, frame_a, a[2], *a[0][5:], frame_b, b[2], *b[0][5:], channels,
            renderer_c.ops, renderer_c.literals, main_c, _floats(extra_c), renderer_d.ops, renderer_d.literals, main_d,
            _floats(extra_d), times)
        written = done if done < 3 or d is not None else 3  # without d, 4 says only that none is left
        if written:
            self._compiled_written((0, 2, 4, 5, 6)[written])  # records: a frame's two, a message's one
        return written

    def _known_frame(self, direction: str, frame: bytes) -> tuple | None:
        """`_compiled_frame`'s answer kept for the frame's (direction, message id), or None (frame[9] exists)."""
        return self._frame_records.get((direction, frame[7] | frame[8] << 8 | frame[9] << 16))

    def _compiled_frame(self, direction: str, frame: bytes) -> tuple | None:
        """(`compiled_log.frame_records`' arguments after the frame, the copy's size at most) for a lockstep
        frame's class and `direction` once its renderer is checked, then kept (`_frame_records`: one
        lookup a frame instead of the checks and lookups, 15.8-16.6 -> 13.1-14.0 us an ODOMETRY's two
        records, 6 rounds alternated in one process); None: the general path's. A live view, which must
        see every message, turns it off (`attach_live`)."""
        if self._live is not None or self._lean_copies is None or not (copy := self._lean_copies.renderer(frame)):
            return None
        cls, renderer = copy
        numbers = (cls.id, cls.unpacker.size, cls.crc_extra, self._channels[("raw", direction)],
                   self._mavlink_channel(direction, cls))
        known = self._frame_records[(direction, cls.id)] = ((*numbers, renderer.ops, renderer.literals), renderer.size,
                                                             np.array(numbers, dtype=np.int64))  # `_write_step`'s
        return known

    def _copy(self, msg, frame: bytes, decoded: bool = False):
        """(class, fields) of a frame's decoded copy, or None (raw only). The lockstep pair is read
        straight from the frame (`lean.unpacked`: ~3 us, where decoding and `message_fields` cost
        ~15 us for an ODOMETRY), or, `decoded` (a received frame, its message what the link decoded
        from it), from the message's fields, which are the frame's values as unpacked; every other
        frame through its message (decoded here if not given)."""
        if self._lean is None:
            self._lean = self._dialect == "pymavlink.dialects.v20.ardupilotmega" and importlib.import_module(
                "uuv.mavlink.lean")
        if self._lean and decoded and type(msg) in self._lean.LEAN:
            cls = type(msg)
            return cls, fields_of(cls, frame, [getattr(msg, name) for name in cls.fieldnames])
        if self._lean and (msg is None or type(msg) in self._lean.LEAN):
            try:
                unpacked = self._lean.unpacked(frame)
            except Exception:  # refused as pymavlink refuses it (MAVError; struct or index errors on junk)
                unpacked = False
            if unpacked:
                return unpacked[0], fields_of(unpacked[0], frame, unpacked[1])
            if unpacked is False and msg is None:
                return None
        if msg is None:
            msg = self._decode(frame)
        if msg is None or not type(msg).msgname:  # BAD_DATA and unknown ids have no field table
            return None
        return type(msg), message_fields(msg)

    def _decode(self, frame: bytes):
        """The message a frame logged without one carries, as pymavlink decodes it (the signature is
        not checked: the link did that), or None."""
        if self._decoder is None:
            self._decoder = importlib.import_module(self._dialect).MAVLink(None)
        try:
            return self._decoder.decode(bytearray(frame))
        except Exception:  # pymavlink raises MAVError, and struct or index errors on junk
            return None

    def _publish(self, sim_ns, wall_ns, payload, every: bool = False) -> None:
        topic, message = payload
        self._add(self._json_channel(topic), sim_ns, wall_ns, encode_json(message), every)

    def _build(self, sim_ns, wall_ns, payload) -> None:
        topic, builder, args = payload
        message = builder(sim_ns, *args)
        TOPICS[topic].check(message)
        self._add(self._json_channel(topic), sim_ns, wall_ns, encode_json(message))

    def _render(self, sim_ns, wall_ns, payload) -> None:
        topic, renderer, main, extra, build, args = payload
        extra = _floats(extra)
        if renderer.checked and self._compiled is not None and self._live is None:
            channel = self._json_channel(topic)
            chunk = self._compiled_room(wall_ns)
            while not self._compiled.rendered_record(chunk.data, chunk.meta, chunk.marks, channel, renderer.ops,
                                                     renderer.literals, main, extra, sim_ns, wall_ns):
                chunk.grow(MESSAGE_HEAD.size + renderer.size)
            self._compiled_written(1)
        elif renderer.checked:
            self._add(self._json_channel(topic), sim_ns, wall_ns, renderer(main, extra))
        elif not renderer.on:
            self._build(sim_ns, wall_ns, (topic, build, args))
        else:  # its first message: the general path's bytes, compared
            message = build(sim_ns, *args)
            TOPICS[topic].check(message)
            general = encode_json(message)
            renderer.on = renderer.checked = renderer(main, extra) == general
            if not renderer.on:
                self._publish(sim_ns, wall_ns, ("/log", foxglove.log(sim_ns, "warning", f"{topic}: the compiled "
                              "JSON differs from the general path's; every message takes the general path",
                              self.process)))
            self._add(self._json_channel(topic), sim_ns, wall_ns, general)

    def _compiled_room(self, wall_ns: int):
        """The open chunk, for a compiled write: the batch's records so far appended first, so the
        file keeps the order of the calls."""
        if self._records:
            self._append_many(self._records, wall_ns)
            self._records.clear()
        return self._chunk

    def _compiled_written(self, messages: int) -> None:
        self.stats["messages"] += messages
        self._chunk.written(int(self._chunk.meta[FILL]))

    def _write_vehicle_pose(self, sim_ns, wall_ns, payload) -> None:
        pos, quat = payload
        if sim_ns >= self._next_static_tf:
            self._publish(sim_ns, wall_ns, ("/tf", foxglove.map_to_ned(sim_ns)), every=True)
            self._next_static_tf = sim_ns + 1_000_000_000
        self._publish(sim_ns, wall_ns, ("/tf", foxglove.ned_to_base_link(sim_ns, pos, quat)))
        self._publish(sim_ns, wall_ns, ("/vehicle/pose", foxglove.pose_in_frame(sim_ns, pos, quat)))

    def _write_metadata(self, name: str, data: dict) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def _write_metadata_item(self, sim_ns, wall_ns, payload) -> None:
        self._write_metadata(*payload)

    def _finish(self) -> None:
        if self._write_error is not None:
            return  # the file is closed as it was
        try:
            self._write_metadata("log_stats", self.stats)
            self._writer.finish()
            self._file.close()
        except OSError as e:
            self._write_failed(e)
        except Exception as e:
            self._error = self._error or e
        finally:
            if not self._file.closed:
                self._write_failed(OSError("the file could not be closed"))

    @property
    def backlog(self) -> int:
        """Messages put but not yet written (idle mode), entries queued (the writer thread's)."""
        return self._backlog if self._idle else len(self._queue)

    # -- lifetime ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Drain the queue, write the summary and footer, close the file. Idempotent; raises
        RunLogError (once) if the writer thread had failed."""
        if self._file.closed and (self._thread is None or not self._thread.is_alive()):
            self._report_failure()
            return
        self._stopped, self._queuing = True, False
        self._queue_batch()
        if self._thread is None:
            try:
                while self._queue and self._write_error is None:
                    self._work_raw()
            except OSError as e:
                self._write_failed(e)
            except Exception as e:  # reported below; the file is still finished
                self._error = e
            self._finish()
        else:
            self._thread.join()
        _OPEN.discard(self)
        self._report_failure()

    def _report_failure(self) -> None:
        self._raise_write_error()
        error, self._error = self._error, None
        if error is not None:
            raise RunLogError(f"{self.path}: log writer failed: {error!r}") from error

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
