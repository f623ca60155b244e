"""MAVLink 2 message signing, checked in the order that keeps a forger out.

pymavlink 2.4.50's `check_signature` records a stream's timestamp before it verifies the HMAC, so a
single forged frame with a future timestamp locks out every genuine frame of that (link id,
system, component) stream. `Signing.check` verifies the HMAC first and only then the timestamp, and
only a verified frame moves a stream's timestamp: without the key nobody can lock anybody out.

Signature block (MAVLink 2 spec): link id (1 byte), timestamp (6 bytes, little endian, 10 us units
since 2015-01-01 00:00 UTC), then the first 6 bytes of SHA-256(key + frame up to and including the
timestamp). Replays are frames whose timestamp is not newer than the stream's last one.

Across restarts (the spec asks that the timestamp be kept): a `ReplayWindow` keeps, per key, a
*lease* in one small file in the cache (`$UUV_COSIM_CACHE` or ~/.cache/uuv-cosim, `signing/<hash of
the key>`): a timestamp LEASE_S ahead of anything this machine's processes signed or accepted under
the key. Nothing beyond the lease on disk is ever accepted or signed: the lease is renewed, written
atomically, on a thread of its own once what was seen comes within half a lease of it, and written
by the loop itself (once, ~1-2 ms) should a frame get beyond it first. So a process killed with
SIGKILL at any moment has kept a floor at or beyond everything it accepted, and a process that
starts refuses every frame at or before it and signs its own from beyond it: a capture of an
earlier run cannot be replayed into a fresh one, however that run ended. (Persisting every accepted
timestamp exactly would cost a write per frame; the periodic write this replaces lost the last
0.25 s to a SIGKILL.) The price: a process restarted within LEASE_S of the kill refuses a genuine
peer's frames until the wall clock has passed the lease -- MAVLink's timestamps are the wall clock in
10 us units, so at most LEASE_S of them, and a restart takes longer than that (Python alone ~1 s).
"""

import fcntl
import hashlib
import hmac
import os
import stat
import tempfile
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.core.cache import cache_root
from uuv.core.errors import UserError
from uuv.mavlink import jit

EPOCH_2015 = 1420070400  # s, Unix time of 2015-01-01 00:00 UTC
NEW_STREAM_WINDOW = 60 * 100_000  # a new stream may start at most 60 s behind our clock (10 us units)
UNSIGNED_ALLOWED = frozenset((mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS))
SIGNATURE_LEN = 13
MAX_KEY_FILE = 4096  # bytes: a key or a passphrase; anything larger is not a key file
LEASE_S = 1.0  # how far ahead of what was signed or accepted the kept window runs (see above)
LEASE = int(LEASE_S * 100_000)  # the same in the signing clock's units (10 us)
UNLIMITED = 1 << 48  # beyond every 6-byte timestamp: no kept window to cover
_MAGIC_V2 = 0xFD


class SigningError(UserError, ValueError):
    """A key file that cannot be used; the message names it."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key of `path`: a file of exactly 32 bytes is the key itself; anything else is
    a passphrase (one trailing newline dropped) whose SHA-256 is the key. Only a small regular file
    is read: a device, a FIFO or a large file is refused unread (opening does not block)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise SigningError(f"signing key {path}: {e.strerror}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise SigningError(f"signing key {path}: not a regular file")
        if info.st_size > MAX_KEY_FILE:
            raise SigningError(f"signing key {path}: {info.st_size} bytes; a key file has at most {MAX_KEY_FILE}")
        data = os.read(fd, MAX_KEY_FILE + 1)
    except OSError as e:
        raise SigningError(f"signing key {path}: {e.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_KEY_FILE:
        raise SigningError(f"signing key {path}: more than {MAX_KEY_FILE} bytes; not a key file")
    if len(data) == 32:
        return data
    passphrase = data[:-1] if data.endswith(b"\n") else data
    if not passphrase:
        raise SigningError(f"signing key {path}: the file is empty")
    return hashlib.sha256(passphrase).digest()


def read_key_fd(fd: int) -> bytes:
    """The 32-byte key handed over on an inherited pipe (`uuv run`'s fresh key); the pipe is closed."""
    try:
        data = b""
        while len(data) < 33 and (chunk := os.read(fd, 33 - len(data))):
            data += chunk
    except OSError as e:
        raise SigningError(f"signing key pipe (fd {fd}): {e.strerror}") from None
    finally:
        try:
            os.close(fd)
        except OSError:
            pass
    if len(data) != 32:
        raise SigningError(f"signing key pipe (fd {fd}): {len(data)} bytes, not a 32-byte key")
    return data


class ReplayWindow:
    """The lease on one key's signing timestamps, kept across restarts (see the module's docstring).

    The file is named by a hash of the key (never the key), holds one decimal number, and is only
    ever raised: writers take a lock, merge with what is there and replace it atomically. `floor` is
    the value when this process started: nothing at or before it is accepted. `leased` is what is
    known to be on disk now."""

    def __init__(self, key: bytes, directory: str | Path | None = None):
        directory = Path(directory) if directory is not None else cache_root() / "signing"
        name = hashlib.sha256(b"uuv-cosim replay window\0" + key).hexdigest()[:32]
        self.path = directory / name
        self.floor = self._read()
        self.leased = self._asked = self.floor
        self.broken = False  # the cache cannot be written: the protection across restarts is lost, not the run
        self._pending: int | None = None
        self._wake = threading.Condition()
        self._writer: threading.Thread | None = None

    def _read(self) -> int:
        try:
            return max(0, int(self.path.read_text().strip() or 0))
        except (OSError, ValueError):
            return 0

    def cover(self, timestamp: int) -> None:
        """Before `timestamp` is accepted or signed: the lease on disk reaches beyond it (written now
        if it does not), and is renewed ahead, off the loop, when it is within half a lease."""
        if self.broken:
            return
        if timestamp > self.leased:
            self.save(timestamp + LEASE)  # the loop waits for this one: never accept beyond the disk
        elif timestamp + LEASE // 2 > self._asked:
            self.save_soon(timestamp + LEASE)

    def save_soon(self, value: int) -> None:
        """`save(value)` on a thread of its own: a write costs ~1-2 ms, which the loop must not wait for."""
        with self._wake:
            self._asked = max(self._asked, value)
            self._pending = max(value, self._pending or 0)
            if self._writer is None:
                self._writer = threading.Thread(target=self._write_pending, name="replay-window", daemon=True)
                self._writer.start()
            self._wake.notify()

    def _write_pending(self) -> None:
        while True:
            with self._wake:
                while self._pending is None:
                    self._wake.wait()
                value, self._pending = self._pending, None
            self.save(value)

    def save(self, value: int) -> None:
        """Raise the kept timestamp to `value` (if it is higher). Never raises: a cache that cannot be
        written costs the protection across restarts (`broken`), not the run."""
        self._asked = max(self._asked, value)
        if value <= self.leased:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path.with_name(self.path.name + ".lock"), "a") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                value = max(value, self._read())
                fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=self.path.name + ".")
                with os.fdopen(fd, "w") as f:
                    f.write(f"{value}\n")
                os.replace(tmp, self.path)  # atomic for every reader; no fsync: it stalled the loop ~1 ms
            self.leased = max(self.leased, value)
        except OSError:
            self.broken = True


def wall_timestamp() -> int:
    """Now, in the signing clock's units (10 us since 2015)."""
    return int((time.time() - EPOCH_2015) * 100_000)


def _message_id(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16


class Signing:
    """The key, the policy for unsigned frames, each stream's last accepted timestamp, and (for a key
    that outlives a run) the replay window kept across restarts."""

    def __init__(self, key: bytes, allow_unsigned_heartbeat: bool = False, window: ReplayWindow | None = None):
        if len(key) != 32:
            raise SigningError(f"a MAVLink signing key has 32 bytes, not {len(key)}")
        self.key = key
        self.allow_unsigned = UNSIGNED_ALLOWED if allow_unsigned_heartbeat else frozenset()
        self.streams: dict[tuple[int, int, int], int] = {}
        self.window = window
        self.floor = window.floor if window is not None else 0  # nothing at or before it is accepted

    def check(self, frame: bytes) -> str | None:
        """None if `frame` may pass (then its stream's timestamp advances), else the reason to drop it:
        "unsigned", "bad_signature" or "replayed". Only frames whose HMAC verifies are looked at further."""
        verdict = self.verdict(frame)
        if isinstance(verdict, str):
            return verdict
        if verdict is not None:
            self.accept(*verdict)
        return None

    def verdict(self, frame: bytes) -> str | tuple | None:
        """`check` without its effect: the reason to drop `frame`, or the (stream, timestamp) that
        `accept` records, or None (an unsigned frame that may pass). Why apart: the controller's fast
        path answers a state before it records it, and a state it cannot answer goes on to the
        general path, whose `check` must then see the stream as it was."""
        signed = frame[0] == _MAGIC_V2 and frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
        if not signed:
            return None if frame[0] == _MAGIC_V2 and _message_id(frame) in self.allow_unsigned else "unsigned"
        digest = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            return "bad_signature"
        timestamp = int.from_bytes(frame[-12:-6], "little")
        if timestamp <= self.floor:
            return "replayed"  # at or before what this key had seen when we started: an earlier run's
        stream = (frame[-SIGNATURE_LEN], frame[5], frame[6])  # link id, system, component
        last = self.streams.get(stream)
        if last is None:
            if timestamp + NEW_STREAM_WINDOW < wall_timestamp():
                return "replayed"
        elif timestamp <= last:
            return "replayed"
        return stream, timestamp

    def accept(self, stream: tuple, timestamp: int) -> None:
        """Record a frame `verdict` let pass: the kept window covers it, its stream's timestamp advances."""
        self.cover(timestamp)
        self.streams[stream] = timestamp

    def cover(self, timestamp: int) -> None:
        """Before a frame of `timestamp` takes effect: the kept window reaches beyond it (a SIGKILL from
        here on loses nothing)."""
        if self.window is not None:
            self.window.cover(timestamp)

    def prepare_compiled(self, frame: bytes, mav: mavlink.MAVLink, io, at: int) -> tuple:
        """For a compiled path that checks signed `frame` and signs its answer in one call (`jit.signature`,
        `jit.verified`): io[at:at + 4] = the last timestamp of the frame's stream (-1: not seen yet, left to
        `verdict`), the floor, the timestamp the kept window covers (`cover` writes nothing up to it) and
        the answer's (`keep_near_wall_clock`'s, not yet applied): the slots `jit.SIGN_*`. Returns the
        stream, for `accept_compiled`."""
        stream = (frame[-SIGNATURE_LEN], frame[5], frame[6])
        io[at + jit.SIGN_LAST] = self.streams.get(stream, -1)
        io[at + jit.SIGN_FLOOR] = self.floor
        self.prepare_outgoing(mav, io, at)
        return stream

    def prepare_outgoing(self, mav: mavlink.MAVLink, io, at: int) -> None:
        """For a compiled path that signs frames of its own: io[at + SIGN_LIMIT] = the timestamp the kept
        window covers (beyond it the general path must sign: `cover` writes first), io[at + SIGN_OUT] = the
        first frame's timestamp (`keep_near_wall_clock`'s, not yet applied); the next frames take +1 each."""
        window = self.window
        io[at + jit.SIGN_LIMIT] = window.leased if window is not None and not window.broken else UNLIMITED
        io[at + jit.SIGN_OUT] = max(mav.signing.timestamp, wall_timestamp())

    def accept_compiled(self, stream: tuple, mav: mavlink.MAVLink, io, at: int) -> None:
        """The compiled path took the frame: `accept` it (at its timestamp, `jit.verified`'s), then
        `signed_compiled`: as `verdict`, `accept`, `keep_near_wall_clock` and `cover_outgoing` do on the
        general path."""
        self.accept(stream, int(io[at + jit.SIGN_IN]))
        self.signed_compiled(mav, io, at)

    def signed_compiled(self, mav: mavlink.MAVLink, io, at: int) -> None:
        """The compiled path signed from io[at + SIGN_OUT] on: `mav`'s timestamp kept there (`lean.advance`
        moves it past each frame sent) and the window renewed ahead of it."""
        mav.signing.timestamp = timestamp = int(io[at + jit.SIGN_OUT])
        self.cover(timestamp)

    def sign_outgoing(self, mav: mavlink.MAVLink, link_id: int = 0) -> None:
        """Make `mav` sign what it packs (pymavlink's packing is sound; only its checking is not),
        from beyond the replay window: a peer that kept it must not take us for a replay."""
        mav.signing.secret_key = self.key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = max(wall_timestamp(), self.floor + 1)

    @staticmethod
    def keep_near_wall_clock(mav: mavlink.MAVLink) -> None:
        """pymavlink adds 1 per message; a long-idle link would fall behind and a restarted peer would
        take its frames for replays. Never lets the timestamp go backwards."""
        mav.signing.timestamp = max(mav.signing.timestamp, wall_timestamp())

    def cover_outgoing(self, mav: mavlink.MAVLink) -> None:
        """Before `mav` signs its next frame: the kept window reaches beyond its timestamp."""
        if self.window is not None:
            self.window.cover(mav.signing.timestamp)
