"""The MAVLink endpoint and the sim-profile wire contract, on real loopback UDP sockets."""

import math
import os
import re
import sys
import socket
import time

import numpy as np
import pytest
from cosim import wait_for
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.mavlink import wire
from uuv.mavlink.handover import LISTEN_FD_ENV
from uuv.mavlink.link import FrameSplitter, Link, LinkError, take_handed_socket


def listening(**kwargs) -> tuple[Link, int]:
    """A udpin link on a port the system picks (bound once, never released), and that port."""
    link = Link("udpin:127.0.0.1:0", system=1, component=1, **kwargs)
    return link, int(link.local_url.rsplit(":", 1)[1])


@pytest.fixture
def pair():
    frames = []
    vehicle, port = listening(on_frame=lambda d, data, msg: frames.append(("vehicle", d, data, msg.get_type())))
    controller = Link(f"udpout:127.0.0.1:{port}", system=255, component=190,
                      on_frame=lambda d, data, msg: frames.append(("controller", d, data, msg.get_type())))
    yield vehicle, controller, port, frames
    vehicle.close()
    controller.close()


def receive_one(link, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        messages = link.receive(0.05)
        if messages:
            return messages
    raise AssertionError("nothing arrived")


def packed(message, system=255, component=190) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return bytes(message.pack(mav))


def test_state_and_command_round_trip_in_float32(pair):
    vehicle, controller, _, frames = pair
    controller.send(wire.heartbeat(vehicle=False))
    hello = receive_one(vehicle)
    assert [m.get_type() for m in hello] == ["HEARTBEAT"]
    vehicle.reply_to(hello[0].address)  # the vehicle answers only where its owner says
    pos, quat, nu = np.array([10.0, -3.25, 1.5]), np.array([0.6, 0.0, 0.0, 0.8]), np.array([1.1, 0, -0.2, 0, 0.01, 0.4])
    vehicle.send(wire.odometry(wire.usec(12.34), pos, quat, nu))
    time_usec, pos2, quat2, nu2 = wire.state_from_odometry(receive_one(controller)[0])
    assert time_usec == 12_340_000
    assert np.allclose(pos2, pos, rtol=1e-7) and np.allclose(quat2, quat, rtol=1e-7) and np.allclose(nu2, nu, rtol=1e-7)
    full_scale = np.array([500, 500, 500, 50, 50, 50.0])
    wrench = np.array([499.0, -12.5, 0.0, 3.0, -50.0, 1e-3])
    controller.send(wire.actuator_controls(time_usec, wrench, full_scale))
    command = receive_one(vehicle)[0]
    assert command.time_usec == time_usec and command.flags & mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    assert np.allclose(wire.wrench_from_actuator_controls(command, full_scale), wrench, rtol=1e-7, atol=1e-9)
    # every frame was seen once on each side, byte-exact
    sent = [(data, t) for who, d, data, t in frames if d == "out"]
    got = [(data, t) for who, d, data, t in frames if d == "in"]
    assert sent == got and [t for _, t in sent] == ["HEARTBEAT", "ODOMETRY", "HIL_ACTUATOR_CONTROLS"]
    assert vehicle.sequence_gaps == controller.sequence_gaps == 0


def test_junk_is_counted_once_per_datagram_by_reason_and_valid_frames_survive(pair):
    vehicle, controller, port, _ = pair
    good = packed(wire.heartbeat(vehicle=False))
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")  # an id no dialect knows
    datagrams = {
        "garbage": b"not mavlink at all",
        "truncated": good[:-4],
        "bad_crc": bytes(corrupt),
        "unknown_message": bytes(unknown),
    }
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for data in datagrams.values():
            s.sendto(data, ("127.0.0.1", port))
        s.sendto(b"\x00\x01junk" + good, ("127.0.0.1", port))  # junk before a good frame: both counted
    messages = []

    def all_five_read():  # however long loopback takes to deliver them
        messages.extend(vehicle.receive(0.05))
        return sum(vehicle.rejected.values()) + len(messages) >= 6
    wait_for(all_five_read, "the five datagrams", timeout=10.0)
    messages.extend(vehicle.receive(0.05))  # and nothing more than that arrives
    assert [m.get_type() for m in messages] == ["HEARTBEAT"]
    assert dict(vehicle.rejected) == {"garbage": 2, "truncated": 1, "bad_crc": 1, "unknown_message": 1}


def test_a_stream_transport_keeps_a_frame_split_across_reads():
    frame = packed(wire.odometry(1, [0, 0, 0], [1, 0, 0, 0], [0] * 6))
    splitter = FrameSplitter(stream=True)
    assert splitter.feed(frame[:7]) == ([], [])
    messages, reasons = splitter.feed(frame[7:] + frame[:3])
    assert [m.get_type() for m in messages] == ["ODOMETRY"] and reasons == []
    assert [m.get_type() for m in splitter.feed(frame[3:])[0]] == ["ODOMETRY"]
    datagram = FrameSplitter(stream=False)
    assert datagram.feed(frame[:7]) == ([], ["truncated"])
    assert datagram.feed(frame[7:]) == ([], ["garbage"])  # never glued to the previous datagram


def test_sequence_gaps_are_counted_but_duplicates_and_late_frames_are_not():
    splitter = FrameSplitter(stream=False)
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frames = []
    for _ in range(6):
        frames.append(bytes(wire.heartbeat(vehicle=False).pack(sender)))
        sender.seq = (sender.seq + 1) % 256
    link, _ = listening()
    try:
        for i in (0, 1, 1, 3, 2, 5):  # duplicate 1, lose 4, 2 late
            for message in splitter.feed(frames[i])[0]:
                link._count(message)
        assert link.sequence_gaps == 2  # seq 2 seemed lost when 3 came, then 4 really was
    finally:
        link.close()


@pytest.mark.parametrize("controls, reason", [
    ([math.nan, 0, 0, 0, 0, 0], "non_finite"),
    ([0, math.inf, 0, 0, 0, 0], "non_finite"),
    ([0, 0, 1.5, 0, 0, 0], "out_of_range"),
    ([math.inf, -math.inf, 0, 0, 0, 0], "non_finite"),  # infinities that cancel in a sum: still refused
    ([1e308, 1e308, 0, 0, 0, 0], "out_of_range"),  # finite, though their sum overflows: out of range, as before
])
def test_bad_commands_raise_wire_errors_with_a_reason(controls, reason):
    message = mavlink.MAVLink_hil_actuator_controls_message(5, controls + [0.0] * 10,
                                                            mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 1)
    with pytest.raises(wire.WireError) as error:
        wire.wrench_from_actuator_controls(message, [100.0] * 6)
    assert error.value.reason == reason


def test_a_disarmed_command_means_zero_wrench():
    message = mavlink.MAVLink_hil_actuator_controls_message(5, [0.5] * 16, 0, 1)
    assert np.array_equal(wire.wrench_from_actuator_controls(message, [100.0] * 6), np.zeros(6))


def test_a_corrupt_odometry_is_refused():
    good = wire.odometry(7, [1, 2, 3], [1, 0, 0, 0], [0] * 6)
    assert wire.state_from_odometry(good)[0] == 7
    for field, value, reason in (("x", math.nan, "non_finite"), ("q", [0.5, 0, 0, 0], "out_of_range"),
                                 ("frame_id", mavlink.MAV_FRAME_BODY_FRD, "bad_frame")):
        bad = wire.odometry(7, [1, 2, 3], [1, 0, 0, 0], [0] * 6)
        setattr(bad, field, value)
        with pytest.raises(wire.WireError) as error:
            wire.state_from_odometry(bad)
        assert error.value.reason == reason


@pytest.mark.parametrize("values, reason", [
    ({"vx": math.inf, "vy": -math.inf}, "non_finite"),  # their sum is NaN, the check's shortcut must not pass them
    ({"x": 1e308, "y": 1e308}, "out_of_range"),  # finite terms whose sum overflows: judged by the bounds, as before
    ({"rollspeed": -math.inf}, "non_finite"),
])
def test_the_finite_check_of_a_state_refuses_what_the_term_by_term_check_did(values, reason):
    bad = wire.odometry(7, [1, 2, 3], [1, 0, 0, 0], [0] * 6)
    for field, value in values.items():
        setattr(bad, field, value)
    with pytest.raises(wire.WireError) as error:
        wire.state_from_odometry(bad)
    assert error.value.reason == reason
    with pytest.raises(wire.WireError) as error:  # the ArduSub profile's check, with its conversions
        wire.check_state("test", [bad.x, bad.y, bad.z], bad.q, [bad.vx, bad.vy, bad.vz],
                         np.array([bad.rollspeed, bad.pitchspeed, bad.yawspeed]))
    assert error.value.reason == reason


def test_a_state_from_odometry_is_its_fields_as_float64_vectors():
    message = wire.odometry(7, [1, 2, 3], [0.6, 0, 0, 0.8], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    t_usec, pos, quat, nu = wire.state_from_odometry(message)
    assert t_usec == 7 and all(v.dtype == np.float64 and v.flags.c_contiguous for v in (pos, quat, nu))
    assert (pos.tolist(), quat.tolist(), nu.tolist()) == ([1, 2, 3], [0.6, 0, 0, 0.8], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])


def test_one_receive_reads_every_datagram_the_peer_has_queued(pair):
    """The peer's queue is read while it holds datagrams (its poll says so), then left: a burst
    comes in one receive, and nothing is lost or left behind."""
    vehicle, controller, _, _ = pair
    controller.send(wire.heartbeat(vehicle=False))
    vehicle.reply_to(receive_one(vehicle)[0].address)
    assert vehicle.transport.isolated and not vehicle.transport.peer_waiting()
    for k in range(5):
        controller.send(wire.actuator_controls(k, np.zeros(6), np.ones(6)))
    wait_for(vehicle.transport.peer_waiting, "the first of the burst", timeout=5.0)
    time.sleep(0.05)  # all five queued
    assert [m.time_usec for m in vehicle.receive(0.05)] == [0, 1, 2, 3, 4]
    assert not vehicle.transport.peer_waiting() and vehicle.receive(0.01) == []


def test_a_datagram_on_the_general_path_leaves_what_follows_to_the_next_calls_fast_path(pair):
    """With a fast path (`answer`), a datagram it declines ends the call: the caller handles it, and the
    next call's fast path tries what came behind it, in order. (Read in the same call, the next command
    went to the general path behind the controller's 10-Hz report, in ~5-8 % of a fast run's steps.)"""
    vehicle, controller, _, _ = pair
    controller.send(wire.heartbeat(vehicle=False))
    vehicle.reply_to(receive_one(vehicle)[0].address)
    tried = []

    def answer(data):
        tried.append(data[7])  # the message id's low byte
        return "answered" if data[7] == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS else None

    controller.send(wire.heartbeat(vehicle=False))  # the general path's
    controller.send(wire.actuator_controls(1, np.zeros(6), np.ones(6)))  # the fast path's
    wait_for(vehicle.transport.peer_waiting, "the heartbeat", timeout=5.0)
    time.sleep(0.05)  # both queued
    first = vehicle.receive(0.05, answer)
    assert [m.get_type() for m in first] == ["HEARTBEAT"]
    assert vehicle.receive(0.05, answer) == ["answered"]
    assert tried == [mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS]


def test_what_the_peer_sent_just_before_the_latch_comes_before_what_it_sent_after(pair):
    """At the latch the peer gets a socket of its own, and what it sends from then on goes there; what it
    sent just before still waits on the shared queue. That comes first: once, in a full suite, the
    bridge's STATUSTEXT (sent just before the controller latched it) came after its first ODOMETRY.
    A stranger's datagram read on the way is still handled, on the general path."""
    vehicle, controller, port, _ = pair
    controller.send(wire.heartbeat(vehicle=False))
    peer = receive_one(vehicle)[0].address
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        controller.send(wire.actuator_controls(1, np.zeros(6), np.ones(6)))
        stranger.sendto(packed(wire.heartbeat(vehicle=False), system=7), ("127.0.0.1", port))
        controller.send(wire.actuator_controls(2, np.zeros(6), np.ones(6)))
        time.sleep(0.05)  # all three on the shared queue
        vehicle.reply_to(peer)
        assert vehicle.transport.isolated and vehicle.transport.peer_waiting()
        controller.send(wire.actuator_controls(3, np.zeros(6), np.ones(6)))  # to the peer's own socket
        time.sleep(0.05)
        handled = sum(vehicle.rejected.values()) + sum(vehicle.received.values())
        got = vehicle.receive(0.05)  # one call: the shared queue is empty now, the stranger's is read all the same
        assert [m.time_usec for m in got if m.get_type() == "HIL_ACTUATOR_CONTROLS"] == [1, 2, 3]
        assert sum(vehicle.rejected.values()) + sum(vehicle.received.values()) == handled + 4  # the stranger's too
        assert not (vehicle.transport.peer_early or vehicle.transport.others_early or vehicle.transport.peer_waiting())
        assert vehicle.receive(0.05) == []  # and nothing is left to spin on: the wait waits again
    finally:
        stranger.close()


def test_once_latched_the_link_sends_from_the_address_the_peer_knows_and_a_gone_peer_costs_nothing(pair):
    """The latched peer's datagrams go out through its own connected socket (a `send`, no route lookup a
    datagram) from the address the peer latched; once the peer is gone, loopback answers with ICMP port
    unreachable, which a connected socket reports on its next send: refused, not raised."""
    vehicle, controller, port, _ = pair
    controller.send(wire.heartbeat(vehicle=False))
    vehicle.reply_to(receive_one(vehicle)[0].address)
    assert vehicle.transport.isolated
    vehicle.send(wire.heartbeat(vehicle=True))
    assert [m.get_type() for m in receive_one(controller)] == ["HEARTBEAT"]
    assert controller.transport.last_sender == ("127.0.0.1", port)  # the address the controller knows
    controller.close()  # gone: its port answers with ICMP port unreachable
    for _ in range(3):
        vehicle.send(wire.heartbeat(vehicle=True))  # refused, not raised
        time.sleep(0.01)
    assert vehicle.receive(0.05) == []


def test_bad_urls_and_busy_ports_give_clear_errors():
    with pytest.raises(LinkError, match="needs HOST:PORT"):
        Link("udpin:nowhere", system=1, component=1)
    first, port = listening()  # the port is held: a second link cannot have it
    try:
        with pytest.raises(LinkError, match=f"cannot open udpin:127.0.0.1:{port}"):
            Link(f"udpin:127.0.0.1:{port}", system=1, component=1)
    finally:
        first.close()


def _drain(link) -> int:
    """Datagrams the link handled until its queue stayed empty for 0.2 s."""
    def handled():
        return sum(link.rejected.values()) + sum(link.received.values())
    before, last = handled(), None
    while last != handled():
        last = handled()
        link.receive(0.2)
    return handled() - before


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_RXQ_OVFL is Linux's")
def test_datagrams_the_kernel_dropped_are_counted_exactly():
    """A queue that cannot hold what is sent: the kernel drops the rest, and says how many. Every
    datagram sent is then either handled (counted once, by reason or type) or dropped."""
    link, port = listening()
    try:
        link.transport.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a few dozen datagrams
        frame = packed(wire.heartbeat(vehicle=False))
        sent = 3000
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i in range(sent):
                s.sendto(frame if i % 2 else b"junk", ("127.0.0.1", port))
            handled = _drain(link)
            s.sendto(frame, ("127.0.0.1", port))  # each datagram carries the drops before it was queued
            handled += _drain(link)
        assert link.kernel_dropped > 0 and handled + link.kernel_dropped == sent + 1, (handled, link.kernel_dropped)
    finally:
        link.close()


def test_a_stream_link_says_its_kernel_drops_are_not_available():
    link = Link("tcpin:127.0.0.1:0", system=1, component=1)
    try:
        assert link.kernel_dropped is None  # "not available" in the summary, never a 0 that means nothing
    finally:
        link.close()


def test_a_handed_over_socket_keeps_what_came_before_the_link_opened():
    """`uuv run` binds the bridge's port and starts both processes at once (issue 14, start-up): the
    controller's first HEARTBEAT, sent while the bridge still loads, must wait in the socket's
    queue for the bridge's udpin link, which takes that socket instead of binding one."""
    handed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    handed.bind(("127.0.0.1", 0))
    port = handed.getsockname()[1]
    controller = Link(f"udpout:127.0.0.1:{port}", system=255, component=190)
    controller.send(wire.heartbeat(vehicle=False))  # before the vehicle's link exists
    take_handed_socket(str(handed.detach()))
    vehicle = Link("udpin:127.0.0.1:0", system=1, component=1)  # port 0: "any", and the handed one is
    try:
        assert vehicle.local_url == f"udpin:127.0.0.1:{port}"
        assert [m.get_type() for m in receive_one(vehicle)] == ["HEARTBEAT"]
        other = Link("udpin:127.0.0.1:0", system=1, component=1)  # taken once: the next link binds its own
        assert other.local_url != vehicle.local_url
        other.close()
    finally:
        vehicle.close()
        controller.close()


def test_a_bad_handed_over_socket_is_a_link_error_naming_the_variable():
    read, write = os.pipe()
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        for value, message in (("x", f"{LISTEN_FD_ENV}='x': not a file descriptor"),
                               (str(read), f"{LISTEN_FD_ENV}={read}: not an open socket"),
                               (str(tcp.fileno()), f"{LISTEN_FD_ENV}={tcp.fileno()}: not a UDP socket")):
            with pytest.raises(LinkError, match=re.escape(message)):
                take_handed_socket(value)
        assert tcp.fileno() >= 0  # refused, and left to its owner
    finally:
        os.close(read)
        os.close(write)
        tcp.close()
