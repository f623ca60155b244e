"""One MAVLink endpoint: a transport, a frame splitter that never trusts its input, and counters.

Both processes talk through a `Link`. It splits received bytes into frames itself (UDP datagrams
are parsed whole and never glued to the next one; tcp/serial are streams), decodes each frame with
pymavlink, and counts every rejected datagram or segment once, by reason, instead of raising. Every
frame that passes is handed to `on_frame` byte-exact, as is every frame sent, so the logs can replay
the link losslessly (frames from anyone but the latched peer: the first STRANGER_LOG_LIMIT of them).

Under a flood it stays bounded: one `receive` reads at most PEER_BUDGET datagrams from the peer and
BUDGET from everyone else, so the owner's loop always gets its turn, what a flood sends beyond that
is shed by the kernel (a full socket queue drops), and nothing is held between calls. Once the owner
latches its peer's address (`reply_to`), a UDP link gives that peer a socket of its own: a second
socket on the same port, connected to the peer, to which the kernel delivers the peer's datagrams
and only those, so a flood from anywhere else fills another queue and never delays or drops the
peer's; everyone else then gets at most STRANGER_RATE datagrams a second (STRANGER_BURST at once),
so a flood cannot take the CPU either. The address of every datagram is still checked by the owner
(`from_peer`).
"""

import os
import select
import socket
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable
from urllib.parse import urlparse

from pymavlink.dialects.v20 import ardupilotmega as dialect

from uuv.core.errors import UserError

from . import lean
from .handover import LISTEN_FD_ENV
from .signing import Signing

DIALECT = "ardupilotmega"
MAGIC_V2, MAGIC_V1 = 0xFD, 0xFE
UDP_MAX = 65535
SPIN_S = 0.002  # how long a wait polls before it sleeps
PEER_BUDGET = 64  # datagrams (stream reads) from the latched peer handled per receive()
BUDGET = 64  # datagrams (stream reads) from anyone else per receive(): a flood waits in the kernel, or is shed
STRANGER_RATE, STRANGER_BURST = 2_000, 5_000  # datagrams/s, datagrams: what others get once the peer is apart
# (~5 % of a core at 2000/s; the fuzz tests' bursts of ~3500 fit in the burst, so they are all counted)
IDLE_UNDER_LOAD = 4  # units of the owner's idle work (the log) done per wait when only strangers are waiting
STRANGER_LOG_LIMIT = 2000  # frames from others than the latched peer logged byte-exact; the rest only counted
RCVBUF = 1 << 21
# Linux: the kernel's count of datagrams it dropped on a socket (a full queue), in the ancillary data of
# recvmsg once the option is on; Python names no constant for it (asm-generic/socket.h: 40)
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40 if sys.platform.startswith("linux") else None)
_DROPS_ANCILLARY = socket.CMSG_SPACE(4) if hasattr(socket, "CMSG_SPACE") else 0

FrameHook = Callable[[str, bytes, object], None]  # (direction "in"|"out", frame bytes, message)


class LinkError(UserError, RuntimeError):
    """The endpoint cannot be opened (bad URL, port in use, ...)."""


def _frame_length(data: bytes, i: int) -> int | None:
    """Length of the frame starting at data[i] (a magic byte), or None if its header is cut."""
    if data[i] == MAGIC_V2:
        if len(data) - i < 3:
            return None
        return 10 + data[i + 1] + 2 + (13 if data[i + 2] & dialect.MAVLINK_IFLAG_SIGNED else 0)
    if len(data) - i < 2:
        return None
    return 6 + data[i + 1] + 2


def _reason(error: Exception) -> str:
    text = str(error).lower()
    for key, reason in (("crc", "bad_crc"), ("signature", "bad_signature"), ("length", "bad_length"),
                        ("incompat", "bad_flags")):
        if key in text:
            return reason
    return "undecodable"


class FrameSplitter:
    """Bytes in, (messages, rejection reasons) out. Streams keep a partial tail; datagrams don't.

    With `signing`, a frame's signature is checked (our way, see `signing`) before it is decoded;
    the decoder itself never holds the key, so pymavlink's own check never runs. Messages carry
    `signed`: whether a verified signature came with them. With `lean`, the lockstep pair is
    decoded with precompiled layouts (`lean.decode`: the same messages, the same refusals)."""

    def __init__(self, stream: bool, signing: Signing | None = None, lean: bool = True):
        self.mav, self.stream, self.signing, self._tail = dialect.MAVLink(None), stream, signing, b""
        self.lean = lean

    def feed(self, data: bytes) -> tuple[list, list[str]]:
        data = self._tail + data
        self._tail = b""
        messages, reasons, i = [], [], 0
        while i < len(data):
            if data[i] not in (MAGIC_V1, MAGIC_V2):
                j = i + 1
                while j < len(data) and data[j] not in (MAGIC_V1, MAGIC_V2):
                    j += 1
                reasons.append("garbage")
                i = j
                continue
            n = _frame_length(data, i)
            if n is None or i + n > len(data):
                if self.stream:
                    self._tail = data[i:]
                else:
                    reasons.append("truncated")
                break
            frame = data[i:i + n]
            refused = self.signing.check(frame) if self.signing else None
            if refused is None:
                try:
                    message = lean.decode(frame) if self.lean else None
                    if message is None:
                        message = self.mav.decode(bytearray(frame))
                except dialect.MAVError as e:
                    refused = _reason(e)
            if refused is not None:
                reasons.append(refused)
                i += 1  # perhaps a magic byte inside junk: resynchronise on the next one
                continue
            if isinstance(message, dialect.MAVLink_unknown):
                reasons.append("unknown_message")
            else:
                message.signed = self.signing is not None and bool(frame[2] & dialect.MAVLINK_IFLAG_SIGNED)
                messages.append(message)
            i += n
        return messages, reasons


class _KernelDrops:
    """The datagrams the kernel dropped on a link's sockets (their queue was full: a flood), from
    SO_RXQ_OVFL: each datagram read carries its socket's running total. recvmsg with that ancillary
    data, parsed, costs ~0.3 us more than recvfrom (1.13-1.23 against 0.88-0.94 us a datagram,
    `uuv bench link`; decoding a frame costs ~10 us), so every read takes it. Each datagram carries
    the count as it was when the datagram was queued: exact up to the last one read.
    `total` is None where the system has no such count (not Linux)."""

    def __init__(self, sock: socket.socket):
        self._counts: dict[socket.socket, int] = {}
        self._closed = 0  # the counts of sockets closed since (a re-latched peer's)
        self.available = SO_RXQ_OVFL is not None and _DROPS_ANCILLARY > 0
        self.watch(sock)

    def watch(self, sock: socket.socket) -> None:
        if self.available:
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            except OSError:
                self.available = False
                return
            self._counts[sock] = 0

    def forget(self, sock: socket.socket) -> None:
        self._closed += self._counts.pop(sock, 0)

    def receive(self, sock: socket.socket):
        """(datagram, sender) of `sock`; its drop count as of this datagram is kept."""
        if not self.available:
            return sock.recvfrom(UDP_MAX)
        data, ancillary, _, sender = sock.recvmsg(UDP_MAX, _DROPS_ANCILLARY)
        for level, kind, value in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                self._counts[sock] = struct.unpack("=I", value[:4])[0]
        return data, sender

    @property
    def total(self) -> int | None:
        return self._closed + sum(self._counts.values()) if self.available else None


class _UdpTransport:
    """udpin:HOST:PORT listens and answers the peer its owner chose; udpout:HOST:PORT sends there (and
    that destination is the only address that can become its peer)."""

    stream = False

    def __init__(self, kind: str, host: str, port: int):
        handed = _handed_over(host, port) if kind == "udpin" else None
        self.sock = handed or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        try:
            if kind == "udpin":
                if handed is None:
                    self.sock.bind((host, port))
                self.peer = None
            else:
                self.sock.bind(("127.0.0.1" if host in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
                self.peer = (socket.gethostbyname(host), port)
        except OSError as e:
            self.sock.close()
            raise LinkError(f"cannot open {kind}:{host}:{port}: {e.strerror}") from e
        self.sock.setblocking(False)
        self.listening = kind == "udpin"
        self.last_sender = None
        self._peer_sock: socket.socket | None = None  # the latched peer's own queue
        self._peer_poll = None  # a poll object on it: `peer_waiting`
        self._early_peer, self._early_others = [], []  # (data, sender) read at the latch: `_sort_early`
        self.drops = _KernelDrops(self.sock)

    def fileno(self) -> int:
        return self.sock.fileno()

    def readers(self) -> list:
        return [self.sock] if self._peer_sock is None else [self._peer_sock, self.sock]

    @property
    def isolated(self) -> bool:
        return self._peer_sock is not None

    @property
    def kernel_dropped(self) -> int | None:
        return self.drops.total

    @property
    def local_url(self) -> str:
        host, port = self.sock.getsockname()
        return f"{'udpin' if self.listening else 'udpout'}:{host}:{port}"

    @property
    def exposed(self) -> bool:
        """Reachable from beyond loopback (bound to another address than 127.x)."""
        return not self.sock.getsockname()[0].startswith("127.")

    def may_be_peer(self, address) -> bool:
        """udpout: only the destination may become the peer; udpin: any sender."""
        return self.listening or address == self.peer

    def read(self) -> bytes | None:
        """One whole datagram from anyone (the peer's too, until it is latched), or None."""
        if self._early_others:
            return self._early(self._early_others)
        return self._read(self.sock)

    def read_peer(self) -> bytes | None:
        """One whole datagram from the latched peer's own queue, or None."""
        if self._early_peer:
            return self._early(self._early_peer)
        return None if self._peer_sock is None else self._read(self._peer_sock)

    @property
    def peer_early(self) -> bool:
        """The peer's datagrams read off the shared queue at the latch are waiting (`_sort_early`)."""
        return bool(self._early_peer)

    @property
    def others_early(self) -> bool:
        """Others' datagrams read off the shared queue at the latch are waiting (`_sort_early`)."""
        return bool(self._early_others)

    def _early(self, queue: list) -> bytes:
        data, self.last_sender = queue.pop(0)
        return data

    def _read(self, sock: socket.socket) -> bytes | None:
        try:
            data, self.last_sender = self.drops.receive(sock)
        except (BlockingIOError, ConnectionRefusedError):
            return None
        return data

    def peer_waiting(self) -> bool:
        """Whether the latched peer's queue holds a datagram: a poll object made once, 1.7 us against
        3.7 for `select` and 4.9 for the read that fails with EAGAIN (side by side, loaded), which the
        lockstep loop would otherwise make after each datagram of the peer's."""
        return bool(self._early_peer) or (self._peer_poll is not None and bool(self._peer_poll.poll(0)))

    def reply_to(self, address) -> None:
        """Latch `address` as the peer: replies go there, and its datagrams get a queue of their own."""
        if not self.may_be_peer(address) or (address == self.peer and self._peer_sock is not None):
            return
        self.peer = address
        self._isolate(address)

    def _isolate(self, address) -> None:
        """A second socket on our port, connected to `address`: the kernel delivers that sender's
        datagrams to it (a connected socket matches better) and everyone else's to `sock`. Port
        sharing is allowed only while the second socket binds: nobody else can join afterwards.
        Where the system refuses, everything stays on the one queue (safe, only less fair)."""
        if self._peer_sock is not None:
            self.drops.forget(self._peer_sock)
            self._peer_sock.close()
            self._peer_sock = self._peer_poll = None
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            peer.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
            peer.bind(self.sock.getsockname())
            peer.connect(address)
            peer.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 0)
            peer.setblocking(False)
            self.drops.watch(peer)
            self._peer_sock = peer
            self._peer_poll = select.poll()
            self._peer_poll.register(peer, select.POLLIN)
        except (OSError, AttributeError):
            peer.close()
        finally:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 0)
            except (OSError, AttributeError):
                pass
        if self._peer_sock is not None:
            self._sort_early(address)

    def _sort_early(self, address) -> None:
        """What the peer sent before its socket was connected waits on the shared queue, ahead of all
        its socket will get: read it now (up to PEER_BUDGET datagrams), so `read_peer` gives it first.
        Without this, a datagram sent just before the latch came after one sent just after it (the
        bridge's STATUSTEXT after its first ODOMETRY, seen once in a full suite). The others' datagrams
        read on the way keep their turn on the general path (`read`, budgeted as before)."""
        pending = self._early_peer + self._early_others
        for _ in range(PEER_BUDGET):
            try:
                pending.append(self.drops.receive(self.sock))
            except (BlockingIOError, ConnectionRefusedError):
                break
        self._early_peer = [item for item in pending if item[1] == address]
        self._early_others = [item for item in pending if item[1] != address]

    def write(self, data: bytes) -> None:
        """To the peer: through its own socket once latched (connected, the same address and port as
        `sock`, so the peer sees the same source). Why: a connected `send` skips the route lookup of each
        `sendto`, 4.6-4.9 against 5.3-5.7 us a 258-byte datagram on loopback (back to back, one run); the
        bare ping-pong that `uuv bench` sets the loop against sends on a connected socket too."""
        if self.peer is not None:
            try:
                if self._peer_sock is not None:
                    self._peer_sock.send(data)
                else:
                    self.sock.sendto(data, self.peer)
            except (BlockingIOError, ConnectionRefusedError):
                pass  # loopback peer not yet up or buffer full: the lockstep retry covers it

    def close(self) -> None:
        if self._peer_sock is not None:
            self._peer_sock.close()
        self.sock.close()


class _MavutilTransport:
    """Any other pymavlink connection string (tcp:, tcpin:, serial device): a byte stream."""

    stream = True

    def __init__(self, url: str):
        # imported here: ~0.1 s of imports (its v1 dialect) that a UDP link does not need
        from pymavlink import mavutil
        try:
            self.conn = mavutil.mavlink_connection(url, dialect=DIALECT, autoreconnect=True)
        except Exception as e:  # pymavlink raises bare exceptions for bad devices
            raise LinkError(f"cannot open {url}: {e}") from e
        self.url = url

    def fileno(self) -> int:
        return self.conn.fd

    def readers(self) -> list:
        return [self]

    isolated = peer_early = others_early = False

    @property
    def local_url(self) -> str:
        """The URL, with the port the system chose for tcpin:HOST:0."""
        listen = getattr(self.conn, "listen", None)
        if self.url.startswith("tcpin:") and listen is not None:
            host, port = listen.getsockname()[:2]
            return f"tcpin:{host}:{port}"
        return self.url

    @property
    def exposed(self) -> bool:
        """A tcpin listening beyond loopback (tcp: and serial links listen to nobody)."""
        listen = getattr(self.conn, "listen", None)
        return listen is not None and not listen.getsockname()[0].startswith("127.")

    def may_be_peer(self, address) -> bool:
        return True

    kernel_dropped = None  # a byte stream: the kernel drops no datagrams of it

    def read_peer(self) -> bytes | None:
        return None

    def peer_waiting(self) -> bool:
        return False

    def read(self) -> bytes | None:
        data = self.conn.recv(4096)
        return bytes(data) if data else None

    last_sender = None

    def reply_to(self, address) -> None:
        pass

    def write(self, data: bytes) -> None:
        self.conn.write(data)

    def close(self) -> None:
        self.conn.close()


# `uuv run` binds the bridge's port itself and hands the socket over on an inherited file descriptor
# (LISTEN_FD_ENV), so both processes start at once: the controller's first HEARTBEAT waits in the
# queue until the bridge reads it, and nobody can take the port in between.
_handed: list[socket.socket] = []


def take_handed_socket(fd_text: str) -> None:
    """Keep the bound UDP socket on descriptor `fd_text` (LISTEN_FD_ENV's value) for the next udpin
    link on its address; a LinkError names the variable if it is no such socket."""
    if not fd_text.isdigit():
        raise LinkError(f"{LISTEN_FD_ENV}={fd_text!r}: not a file descriptor")
    try:
        sock = socket.socket(fileno=int(fd_text))
    except OSError as e:
        raise LinkError(f"{LISTEN_FD_ENV}={fd_text}: not an open socket ({e.strerror or e})") from None
    if sock.family != socket.AF_INET or sock.type != socket.SOCK_DGRAM:
        sock.detach()
        raise LinkError(f"{LISTEN_FD_ENV}={fd_text}: not a UDP socket")
    _handed.append(sock)


def _handed_over(host: str, port: int) -> socket.socket | None:
    """The handed-over socket bound to host:port (port 0: any port, as a bind would pick), taken."""
    for sock in _handed:
        bound_host, bound_port = sock.getsockname()
        if port in (0, bound_port) and socket.gethostbyname(host) == bound_host:
            _handed.remove(sock)
            return sock
    return None


def _transport(url: str):
    scheme = url.split(":", 1)[0]
    if scheme in ("udpin", "udpout", "udp"):
        parsed = urlparse("//" + url.split(":", 1)[1])
        if not parsed.hostname or parsed.port is None:
            raise LinkError(f"{url}: a UDP link needs HOST:PORT, e.g. udpin:127.0.0.1:14560")
        return _UdpTransport("udpin" if scheme == "udp" else scheme, parsed.hostname, parsed.port)
    return _MavutilTransport(url)


class Link:
    """A MAVLink 2 endpoint with our system/component ids.

    `receive(timeout)` waits up to `timeout` seconds for data, then reads what is waiting -- the
    latched peer's datagrams first, then at most BUDGET others -- and returns the valid messages,
    each tagged with the `address` it came from and when it was `received` (monotonic); `rejected`
    counts the rest by reason, `received`/`sent` by type, `sequence_gaps` the frames a peer's
    sequence numbers say were lost. A listening (udpin) link sends nowhere until its owner calls
    `reply_to(address)` for a sender it trusts: a stray datagram cannot divert the vehicle's telemetry.
    `lean` (the default): the lockstep pair is parsed with precompiled layouts (`lean.decode`);
    False: pymavlink's object path for every frame received (`--wire pymavlink`).
    """

    def __init__(self, url: str, *, system: int, component: int, on_frame: FrameHook | None = None,
                 on_idle: Callable[[], bool] | None = None, signing: Signing | None = None, lean: bool = True):
        self.url, self.lean = url, lean
        self.on_idle = on_idle  # called while waiting, one unit of work a call; True while work remains
        self.signing = signing
        self.transport = _transport(url)
        self.mav = dialect.MAVLink(self.transport, srcSystem=system, srcComponent=component)
        if signing is not None:
            signing.sign_outgoing(self.mav)
        self.splitter = FrameSplitter(self.transport.stream, signing, lean)
        self.on_frame = on_frame
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.sequence_gaps = 0
        self.unlogged = 0  # frames from strangers past STRANGER_LOG_LIMIT: counted, not logged
        self._strangers_logged = 0
        self._allowance, self._allowance_at = float(STRANGER_BURST), time.monotonic()
        self._last_seq: dict[tuple[int, int], int] = {}
        self.last_receive_wall: float | None = None

    def send(self, message) -> bytes:
        """Send a pymavlink message, or a `lean.Outgoing` (framed here without a message object: the
        log decodes its copy off the loop); count it and hand the frame to `on_frame`."""
        if self.signing is not None:
            self.signing.keep_near_wall_clock(self.mav)
            self.signing.cover_outgoing(self.mav)
        if isinstance(message, lean.Outgoing):
            frame = message.pack(self.mav)
            self.transport.write(frame)
            logged = None
        else:
            self.mav.send(message)
            frame, logged = bytes(message.get_msgbuf()), message
        self.count_out(message.get_type(), frame, logged)
        return frame

    def count_out(self, kind: str, frame: bytes, message=None) -> None:
        """A frame of type `kind` sent: counted, and handed to `on_frame` (`message` None: the log
        decodes its copy off the loop). `send`'s, and both processes' fast paths' after their `sendto`."""
        self.sent[kind] += 1
        if self.on_frame:
            self.on_frame("out", frame, message)

    def receive(self, timeout: float = 0.0, answer: Callable[[bytes], object] | None = None) -> list:
        """The messages waiting (after up to `timeout` s). `answer`: a process's fast path
        (`controller/fast_answer.py`, `bridge/fast_answer.py`), tried on each datagram of the latched
        peer's own queue until one takes the general path (nothing read before a datagram may wait
        unhandled behind its answer); what it returns (not None: it has handled the datagram,
        counting and logging included) is put in the list in the message's place, None sends the
        datagram on the general path. A handled datagram ends the peer's reads: the bridge's fast path
        answers one command a step, and a command that came during its work after the send would
        otherwise go to the general path (about half of them with a fast controller). With an `answer`,
        a datagram on the general path ends them too, for the same reason: the controller's 10-Hz
        reference report came right behind a command, and the next command, read in the same call
        behind it, took the general path in 105-155 of 2,000 steps (a fast-kernel run)."""
        transport = self.transport
        # the peer's datagrams read at the latch need no wait; the others' are read on their path, budgeted
        quiet = (self._wait(timeout) if timeout > 0 and not transport.peer_early else False) and not transport.others_early
        messages, general = [], False
        for _ in range(PEER_BUDGET):
            if (data := transport.read_peer()) is None:
                break
            if answer is None or general or (handled := answer(data)) is None:
                self._take(data, messages)
                general = True  # what follows waits its turn: the fast path would answer it first
                if answer is not None:
                    break  # handled by the caller first, then the next call's fast path tries what follows
            else:
                messages.append(handled)
                break  # what comes next is the next step's: read by the owner's next call, which its fast path can take
            if not transport.peer_waiting():
                break  # its queue is empty: no read that can only fail with EAGAIN (~3 us a receive)
        if quiet:
            return messages  # nobody else had written: no read that can only fail (~3 us a step, both ends)
        budget = min(BUDGET, self._strangers_allowed()) if transport.isolated else BUDGET
        for i in range(budget):
            if i and transport.peer_waiting():
                break  # the peer goes first: the caller comes back for the rest
            if (data := transport.read()) is None:
                break
            self._take(data, messages)
            if transport.isolated:
                self._allowance -= 1
        return messages

    def _strangers_allowed(self) -> int:
        """How many datagrams from others than the peer may be handled now: STRANGER_RATE a second on
        average, STRANGER_BURST at once. Once the peer has its own queue, this caps the CPU a flood
        can take from the loop (and from the peer on the same machine); the kernel sheds the rest."""
        now = time.monotonic()
        self._allowance = min(float(STRANGER_BURST), self._allowance + (now - self._allowance_at) * STRANGER_RATE)
        self._allowance_at = now
        return int(self._allowance)

    def _take(self, data: bytes, messages: list) -> None:
        valid, reasons = self.splitter.feed(data)
        if reasons:  # Counter.update of nothing still costs ~0.6 us, twice a lockstep step
            self.rejected.update(reasons[:1] if not self.transport.stream else reasons)
        if not valid:
            return
        self.last_receive_wall = time.monotonic()
        address = self.transport.last_sender
        for message in valid:
            message.address = address
            message.received = self.last_receive_wall
            self._count(message, stranger=not self.from_peer(address))
            messages.append(message)

    def from_peer(self, address) -> bool:
        """Whether `address` is the latched peer's (streams have one peer, the other end: always)."""
        return self.transport.stream or address == self.transport.peer

    def may_be_peer(self, address) -> bool:
        """Whether a sender at `address` may be latched as the peer (udpout: only its destination)."""
        return self.transport.may_be_peer(address)

    @property
    def exposed(self) -> bool:
        """Whether this end can be reached from beyond loopback."""
        return self.transport.exposed

    @property
    def kernel_dropped(self) -> int | None:
        """Datagrams the kernel dropped before we could read them (a full socket queue), as of the
        last count read; None where the system does not say (not Linux; tcp and serial links)."""
        return self.transport.kernel_dropped

    def _wait(self, timeout: float) -> bool:
        """Until data arrives or `timeout` passes: the owner's idle work first, then a short spin,
        then sleep. The spin keeps a lockstep peer's answer from paying for a wake-up: on this
        kind of VM a cross-CPU wake-up costs ~40 us and leaves the caches cold. Each idle turn of
        the spin yields the core (`sched_yield`): on a machine with more runnable processes than
        cores, the peer (or anyone) waiting for this core runs first, so the spin never holds off
        the answer it waits for. When only strangers are waiting (a flood), a little idle work
        still gets done, so the log keeps up. Returns True when the peer has a queue of its own and
        the others' queue was watched and found empty: the caller need not try it."""
        now = time.monotonic()
        deadline, spin_until = now + timeout, now + min(timeout, SPIN_S)
        fds = self.transport.readers()
        if self.transport.isolated and self._strangers_allowed() < BUDGET // 2:
            fds = fds[:1]  # the peer's queue only: the others wait for a batch's allowance, or are shed
        while not (ready := select.select(fds, [], [], 0)[0]):
            if self.on_idle is not None and self.on_idle():
                continue
            now = time.monotonic()
            if now >= spin_until:
                if deadline > now:
                    ready = select.select(fds, [], [], deadline - now)[0]
                break
            os.sched_yield()
        else:
            if self.on_idle is not None and self.transport.isolated and ready == [self.transport.sock]:
                for _ in range(IDLE_UNDER_LOAD):
                    if not self.on_idle():
                        break
        others = self.transport.sock if self.transport.isolated else None
        return others is not None and others in fds and others not in ready

    @property
    def local_url(self) -> str:
        """This end as a URL; for udpin:HOST:0 (and tcpin:HOST:0) it names the port the system chose."""
        return self.transport.local_url

    def reply_to(self, address) -> None:
        """Latch `address` as the peer: where a listening link sends from now on, and whose datagrams
        get a queue of their own (udpout: only its destination; streams: nothing to do)."""
        self.transport.reply_to(address)

    def _count(self, message, stranger: bool = False) -> None:
        self.count_in(message.get_type(), (message.get_srcSystem(), message.get_srcComponent()), message.get_seq(),
                      stranger, message=message)

    def count_in(self, kind: str, source: tuple, seq: int, stranger: bool = False, frame: bytes | None = None,
                 message=None) -> None:
        """A frame of type `kind` received and passed: counted, its sequence number followed (the
        peer's), and handed to `on_frame` (`frame` None: `message`'s bytes; `message` None: the log
        decodes its copy off the loop, as for a frame sent). The general path's, and both processes'
        fast paths' after their `sendto`."""
        self.received[kind] += 1
        if not stranger:
            last = self._last_seq.get(source)
            if last is None:
                self._last_seq[source] = seq
            elif 0 < (ahead := (seq - last) % 256) < 128:  # a duplicate (0) or a late frame (>= 128) is no gap
                if ahead > 1:
                    self.sequence_gaps += ahead - 1
                self._last_seq[source] = seq
        if self.on_frame:
            if stranger:
                if self._strangers_logged >= STRANGER_LOG_LIMIT:
                    self.unlogged += 1
                    return
                self._strangers_logged += 1
            self.on_frame("in", bytes(message.get_msgbuf()) if frame is None else frame, message)

    def close(self) -> None:
        self.transport.close()


def exposure_warning(link: Link, signing: Signing | None) -> str | None:
    """What to tell the user when a link can be reached from beyond loopback and is unsigned: a UDP
    link bound to another address than 127.x (udpin, or udpout towards another host), a tcpin."""
    if signing is not None or not link.exposed:
        return None
    return (f"reachable on {link.local_url} without signing: anyone who can reach this host can command the "
            "vehicle; use --signing-key FILE, or 127.0.0.1")
