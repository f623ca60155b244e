"""The live view (README "Live view"): the run's topics on a Foxglove WebSocket while it flies.

Real sockets on loopback only, a real ws-protocol client (`websockets`, subprotocol
`foxglove.sdk.v1`), real processes for the runs; every wait is bounded and polls with a generous
deadline; nothing asserts a wall-clock figure.
"""

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import orjson
import pytest
from websockets.sync.client import connect

from uuv.runlog import live
from uuv.runlog.live import SUBPROTOCOL, Forwarder, LiveHub, LiveViewer
from uuv.runlog.reader import read_run
from uuv.runlog.topics import TOPICS
from uuv.runlog.writer import RunLog

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "uuv" / "runlog" / "foxglove_layout.json"


def _until(predicate, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def _raw(url: str):
    """A bare ws-protocol connection (the test speaks for itself)."""
    return connect(url, subprotocols=[SUBPROTOCOL], open_timeout=30, max_size=None).__enter__()


def _viewer(hub, **options) -> LiveViewer:
    """A viewer of `hub`, once the hub has its subscriptions (a message logged before that is not its)."""
    before = hub.subscriptions
    viewer = LiveViewer(hub.url, **options)
    assert viewer.subscribed.wait(10)
    assert _until(lambda: hub.subscriptions >= before + len(viewer.channels))
    return viewer


@pytest.fixture
def hub():
    with LiveHub(port=0) as h:
        yield h


def _wrench(i: int) -> bytes:
    return orjson.dumps({"time": i * 0.01, "requested": [float(i)] * 6, "applied": [float(i)] * 6})


@pytest.mark.slow
def test_forwarded_messages_reach_a_viewer_with_their_log_time_and_bytes(hub):
    viewer = _viewer(hub, keep=True)
    assert viewer.server_info["op"] == "serverInfo"
    advertised = {c["topic"]: c for c in viewer.channels.values()}
    for name, topic in TOPICS.items():  # every log topic, with the log's schema name and schema
        assert advertised[name]["schemaName"] == topic.schema_name
        assert advertised[name]["encoding"] == "json" and advertised[name]["schemaEncoding"] == "jsonschema"
        assert json.loads(advertised[name]["schema"]) == topic.schema
    forwarder = Forwarder(("127.0.0.1", hub.forward_port), "bridge", full_rate=True)
    sent = [(i * 10_000_000, _wrench(i)) for i in range(200)]
    for log_time, data in sent:
        forwarder.send("/plant/wrench", log_time, data)
    big = orjson.dumps({"deletions": [], "entities": [{"id": str(i), "pad": "x" * 100} for i in range(2000)]})
    assert len(big) > 2 * live.FRAGMENT  # sent in fragments
    forwarder.send("/scene", 2_000_000_000, big)
    forwarder.flush()
    assert _until(lambda: len(viewer.messages.get("/plant/wrench", [])) == 200 and "/scene" in viewer.messages)
    assert viewer.messages["/plant/wrench"] == sent
    assert viewer.messages["/scene"] == [(2_000_000_000, big)]
    assert forwarder.counts() == {"live_sent": 201, "live_dropped": 0, "live_throttled": 0}
    records = sum(len(d) + live.RECORD.size + len("/plant/wrench") for _, d in sent)  # 200 small ones: batched
    assert forwarder.datagrams == -(-records // live.FRAGMENT) + -(-(len(big) + live.RECORD.size + 6) // live.FRAGMENT)
    assert hub.counts()["lost"] == 0
    viewer.close()


class _Caught(live.Pacer):
    """A pacer whose batches are kept (what a Forwarder would send)."""

    def __init__(self, **options):
        super().__init__("bridge", **options)
        self.batches = []

    def emit(self, batch):
        self.batches.append(batch)


def test_the_pacer_sends_streams_at_their_latest_and_every_event_once_a_period():
    pacer, period = _Caught(), 1 / live.VIEW_RATE_HZ
    assert pacer.period == period
    pacer.poll(100.0)  # nothing filed: nothing sent, and the period starts
    for k in range(10):  # 10 steps within one period: /plant/state each step, a /log line at step 3
        pacer.send("/plant/state", k, b"s%d" % k)
        pacer.send("/mavlink/out/ODOMETRY", k, b"o%d" % k)
        if k == 3:
            pacer.send("/log", k, b"line")
            pacer.send("/mavlink/out/STATUSTEXT", k, b"text")
            pacer.send("/tf", k, b"map->ned", every=True)
        pacer.send("/tf", k, b"t%d" % k)
        pacer.poll(100.0 + period * 0.99)  # not due yet
    assert pacer.batches == []
    pacer.poll(100.0 + period)
    assert pacer.batches == [[("/log", 3, b"line"), ("/mavlink/out/STATUSTEXT", 3, b"text"), ("/tf", 3, b"map->ned"),
                              ("/plant/state", 9, b"s9"), ("/mavlink/out/ODOMETRY", 9, b"o9"), ("/tf", 9, b"t9")]]
    assert pacer.throttled == 3 * 9  # three streams, nine messages each skipped
    pacer.poll(100.0 + 2.5 * period)  # due, nothing filed
    pacer.send("/plant/state", 10, b"s10")
    pacer.poll(100.0 + 2.9 * period)  # the period restarted at 2.5
    pacer.poll(100.0 + 3.5 * period)
    assert pacer.batches[1:] == [[("/plant/state", 10, b"s10")]]


def test_full_rate_sends_every_message_in_order():
    pacer = _Caught(full_rate=True)
    sent = [(t, k, b"%d" % k) for k in range(5) for t in ("/plant/state", "/tf")]
    for message in sent:
        pacer.send(*message)
    pacer.flush()
    assert pacer.batches == [sent] and pacer.throttled == 0


def test_which_topics_are_events():
    assert all(live.event(t) for t in ("/log", "/scene", "/counters", "/mavlink/out/STATUSTEXT",
                                       "/mavlink/in/COMMAND_LONG", "/mavlink/out/COMMAND_ACK"))
    assert not any(live.event(t) for t in ("/plant/state", "/plant/wrench", "/controller/state", "/tf",
                                           "/vehicle/pose", "/reference/pose", "/mavlink/out/ODOMETRY"))


def test_decoded_mavlink_comes_from_the_bridge_only_and_raw_frames_not_at_all():
    assert live.carried("/mavlink/out/ODOMETRY", "bridge") and live.carried("/mavlink/in/HEARTBEAT", "bridge")
    assert not live.carried("/mavlink/out/ODOMETRY", "controller")
    assert not live.carried("/mavlink/raw", "bridge")
    assert all(live.carried(t, p) for t in TOPICS for p in ("bridge", "controller"))


@pytest.mark.slow
def test_a_mavlink_channel_gets_the_logs_schema(hub):
    viewer = _viewer(hub, keep=True)
    hub.publish("/mavlink/out/ODOMETRY", 5, b'{"time_usec": 0}')
    assert _until(lambda: any(c["topic"] == "/mavlink/out/ODOMETRY" for c in viewer.channels.values()))
    channel = next(c for c in viewer.channels.values() if c["topic"] == "/mavlink/out/ODOMETRY")
    assert channel["schemaName"] == "mavlink.ODOMETRY"
    assert "time_usec" in json.loads(channel["schema"])["properties"]
    viewer.close()


@pytest.mark.slow
def test_datagrams_that_are_not_ours_are_refused_and_counted(hub):
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    header = live.HEADER.pack(b"UL", live.VERSION, 0, 1, 0, 0, 0, 1, 1)
    for data in (b"", b"garbage", b"UL" + b"\xff" * 40, header + b"short",
                 header + live.RECORD.pack(0, 200, 2) + b"/plant/wrench{}"):  # lengths beyond the datagram
        junk.sendto(data, ("127.0.0.1", hub.forward_port))
    forwarder = Forwarder(("127.0.0.1", hub.forward_port), "bridge")
    forwarder.send("/not/a/log/topic", 0, b"{}")
    forwarder.send("/plant/wrench", 0, _wrench(0))  # and the hub still serves
    forwarder.flush()
    assert _until(lambda: hub.counts()["datagrams_refused"] >= 6 and hub.counts()["messages"] >= 1)
    assert hub.counts()["messages"] == 1


@pytest.mark.slow
def test_sequence_gaps_count_as_lost(hub):
    """Sequence numbers count records: a datagram of 3 records at 1 makes the next one 4."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for seq, records in ((1, 3), (4, 1), (7, 2), (9, 1)):  # 5 and 6 "lost on the way"
        body = b"".join(live.RECORD.pack(seq + i, 13, len(_wrench(seq + i))) + b"/plant/wrench" + _wrench(seq + i)
                        for i in range(records))
        sock.sendto(live.HEADER.pack(b"UL", live.VERSION, 0, seq, 0, 0, 0, 1, records) + body,
                    ("127.0.0.1", hub.forward_port))
    assert _until(lambda: hub.counts()["messages"] == 7)
    assert hub.counts()["lost"] == 2


def test_a_forwarder_without_a_hub_drops_and_counts_and_never_raises():
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()  # nobody listens there now: ECONNREFUSED comes back on later sends
    forwarder = Forwarder(("127.0.0.1", port), "controller", full_rate=True)
    for i in range(50):
        forwarder.send("/controller/state", i, b"{}")
        forwarder.flush()
    assert forwarder.counts()["live_sent"] + forwarder.counts()["live_dropped"] == 50
    assert forwarder.counts()["live_dropped"] > 0


@pytest.mark.slow
def test_a_viewer_that_sends_garbage_gets_refusals_and_the_server_goes_on(hub):
    with _raw(hub.url) as ws:
        assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"
        for junk in ("not json {", json.dumps({"op": "frobnicate"}), b"\x00\x01\x02junk", b"\xff" * 64,
                     json.dumps({"op": "subscribe", "subscriptions": "all"}), json.dumps([1, 2, 3])):
            ws.send(junk)
        statuses = []
        deadline = time.monotonic() + 20
        while len(statuses) < 6 and time.monotonic() < deadline:
            try:
                message = ws.recv(timeout=1)
            except TimeoutError:
                continue
            if isinstance(message, str) and json.loads(message)["op"] == "status":
                statuses.append(json.loads(message))
        assert len(statuses) == 6 and all(s["level"] == 2 for s in statuses)  # 2 = error
    assert _until(lambda: hub.counts()["viewer_refusals"] >= 6), hub.counts()
    viewer = _viewer(hub, keep=True)  # the server still serves the next viewer
    hub.publish("/plant/wrench", 7, _wrench(7))
    assert _until(lambda: viewer.messages.get("/plant/wrench") == [(7, _wrench(7))])
    viewer.close()


@pytest.mark.slow
def test_the_older_subprotocol_is_refused_by_the_sdk_not_crashed_on(hub):
    with pytest.raises(Exception, match="400"):
        connect(hub.url, subprotocols=["foxglove.websocket.v1"], open_timeout=10)
    viewer = LiveViewer(hub.url)
    assert viewer.subscribed.wait(10)
    viewer.close()


@pytest.mark.slow  # 80 MB published: 14 s under load
def test_a_stuck_viewer_never_blocks_publishing(hub):
    """A viewer that subscribes to everything and never reads: its outbox fills and the SDK drops for
    it (counted as an overflow); publishing never waits, and a second viewer still gets everything."""
    stuck = _raw(hub.url)
    json.loads(stuck.recv(timeout=10))
    advert = json.loads(stuck.recv(timeout=10))
    stuck.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": c["id"], "channelId": c["id"]}
                                                               for c in advert["channels"]]}))
    stuck.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # and reads nothing from here on
    # the stuck viewer's subscriptions registered first: else they could stand in for the good viewer's in
    # _viewer's wait, and the first burst would be published before the good viewer had subscribed
    assert _until(lambda: hub.subscriptions >= len(advert["channels"]))
    good = _viewer(hub)
    payload = orjson.dumps({"x": "y" * 4000})
    burst_size = 100  # a burst the good viewer's outbox holds even when a loaded machine delays its reads
    for burst in range(200):  # 80 MB for the stuck viewer: far beyond its outbox and socket buffers
        for i in range(burst_size):
            assert hub.publish("/plant/wrench", burst * burst_size + i, payload)
        assert _until(lambda: good.counts.get("/plant/wrench", 0) == (burst + 1) * burst_size, timeout=60)
    assert _until(lambda: hub.counts()["viewer_overflows"] >= 1)
    good.close()
    stuck.close()


def test_runlog_hands_the_sink_exactly_what_it_logs(tmp_path):
    class Sink:
        def __init__(self):
            self.got = []

        def wants(self, topic):
            return live.carried(topic, "bridge")

        def send(self, topic, log_time, data, every=False):
            self.got.append((topic, log_time, bytes(data)))
            if every:
                self.every.append(json.loads(data)["child_frame_id"])

        def poll(self, now):
            self.polls += 1

    sink = Sink()
    sink.every, sink.polls = [], 0
    from pymavlink.dialects.v20 import ardupilotmega as mavlink
    with RunLog(tmp_path / "bridge.mcap", "bridge", background=False, live=sink) as log:
        log.publish("/plant/wrench", {"time": 0.01, "requested": [1.0] * 6, "applied": [1.0] * 6}, 10_000_000)
        log.vehicle_pose(10_000_000, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0])
        msg = mavlink.MAVLink_heartbeat_message(12, 0, 0, 0, 4, 3)
        msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
        log.mavlink("out", msg, 20_000_000)
        log.text(30_000_000, "info", "hello")
    logged = []
    from mcap.reader import make_reader
    with open(tmp_path / "bridge.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic != "/mavlink/raw":
                logged.append((channel.topic, message.log_time, message.data))
    assert sorted(sink.got) == sorted(logged)
    assert {t for t, _, _ in sink.got} >= {"/plant/wrench", "/tf", "/vehicle/pose", "/mavlink/out/HEARTBEAT", "/log"}
    assert sink.every == ["ned"]  # the static map -> ned goes even when /tf is paced
    assert sink.polls >= 4  # the log polls its sink whenever it may flush


def test_the_live_view_is_off_by_default(tmp_path):
    assert live.current_sink() is None
    with RunLog(tmp_path / "x.mcap", "bridge", background=False) as log:
        assert log._live is None and not log._live_channels


def test_exposure_warning_only_beyond_loopback():
    assert live.exposure_warning("127.0.0.1") is None and live.exposure_warning("localhost") is None
    assert live.exposure_warning("::1") is None
    assert "beyond loopback" in live.exposure_warning("0.0.0.0")


@pytest.mark.slow
@pytest.mark.parametrize("command", [["run", "station_keeping"], ["bridge", "--scenario", "station_keeping"]])
def test_a_port_in_use_is_one_line_naming_it_exit_2(tmp_path, command):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    result = subprocess.run([sys.executable, "-m", "uuv", *command, "--out" if command[0] == "run" else "--log",
                             str(tmp_path / ("run" if command[0] == "run" else "b.mcap")), "--live", "--live-port",
                             str(port)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0] and "in use" in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    taken.close()


@pytest.mark.slow
def test_live_host_beyond_loopback_warns(tmp_path):
    """Listening on all addresses (a test on this machine's loopback all the same) warns first."""
    process = subprocess.Popen([sys.executable, "-m", "uuv", "bridge", "--scenario", "station_keeping", "--log",
                                str(tmp_path / "b.mcap"), "--live", "--live-host", "0.0.0.0", "--live-port", "0",
                                "--connect-timeout", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = process.communicate(timeout=120)
    assert "warning: the live view listens on 0.0.0.0, beyond loopback" in err
    assert "live view: ws://0.0.0.0:" in out


# -- whole runs ------------------------------------------------------------------------------------------
def _start_run(tmp_path, *extra, duration=8):
    process = subprocess.Popen([sys.executable, "-m", "uuv", "run", "station_keeping", "--duration", str(duration),
                                "--out", str(tmp_path), "--live", "--live-port", "0", *extra],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    assert line.startswith("live view: ws://127.0.0.1:"), line + process.stderr.read()
    url = line.split()[2]
    rest = []
    threading.Thread(target=lambda: rest.extend(process.stdout), daemon=True).start()
    return process, url, rest


def _logged(path: Path, topic: str) -> dict[int, bytes]:
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return {m.log_time: m.data for _, c, m in make_reader(f).iter_messages(topics=[topic])}


def _assert_served(got: list, logged: dict, full_rate: bool, topic: str) -> None:
    """What a viewer got of a topic is what the log holds at those log_times; at full rate (nearly)
    all of it -- the viewer came in time --, paced a subset in order that ends with the log's last."""
    assert got, topic
    assert all(json.loads(d) == json.loads(logged[t]) for t, d in got), topic
    if full_rate:
        assert len(got) >= len(logged) // 2, (topic, len(got), len(logged))
    else:
        times = [t for t, _ in got]
        assert times == sorted(set(times)) and times[-1] == max(logged), topic  # the latest always goes


@pytest.mark.slow
@pytest.mark.parametrize("full_rate", [False, True], ids=["paced", "full-rate"])
def test_uuv_run_live_serves_both_processes_topics_as_logged(tmp_path, full_rate):
    process, url, rest = _start_run(tmp_path, *(["--live-full-rate"] if full_rate else []))
    viewer = LiveViewer(url, keep=True)
    assert viewer.subscribed.wait(30)
    assert process.wait(300) == 0, process.stderr.read()
    assert viewer.wait_closed(30)  # the server closes at the end of the run
    received = viewer.messages
    for topic, log in (("/plant/wrench", "bridge"), ("/vehicle/pose", "bridge"), ("/plant/state", "bridge"),
                       ("/controller/state", "controller"), ("/tf", "bridge")):
        got = received.get(topic, [])
        if topic == "/tf":  # two transforms share a log_time (map -> ned, ned -> base_link)
            tf = _tf_messages(tmp_path / "bridge.mcap")
            assert {(t, d) for t, d in got} <= {(m.log_time, m.data) for m in tf}
            statics = [t for t, d in got if json.loads(d)["child_frame_id"] == "ned"]
            assert statics and statics == [m.log_time for m in tf if json.loads(m.data)["child_frame_id"] == "ned"][
                -len(statics):]  # every static transform from the viewer's first on, however /tf is paced
            continue
        _assert_served(got, _logged(tmp_path / f"{log}.mcap", topic), full_rate, topic)
    pose = json.loads(received["/vehicle/pose"][-1][1])
    assert pose["frame_id"] == "ned" and set(pose["pose"]) == {"position", "orientation"}
    wrench = json.loads(received["/plant/wrench"][-1][1])
    assert len(wrench["requested"]) == 6 and len(wrench["applied"]) == 6
    assert any(t.startswith("/mavlink/out/") for t in received)  # the bridge's decoded MAVLink
    assert "/log" in received and "/scene" in received and "/counters" in received
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["live"]["messages"] > 0 and summary["live"]["datagrams_refused"] == 0
    assert summary["live"]["lost"] == 0 and summary["live"]["sender_dropped"] == 0
    assert (summary["live"]["sender_throttled"] == 0) == full_rate
    assert read_run(tmp_path / "bridge.mcap").topics["/plant/wrench"]  # the logs are whole too


def _tf_messages(path):
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return [m for _, c, m in make_reader(f).iter_messages(topics=["/tf"])]


def _layout_topics() -> set[str]:
    """The topics the shipped layout reads (as tests/test_analysis.py reads its panels), and /tf for its frames."""
    topics = {"/tf"}
    for panel_id, panel in json.loads(LAYOUT.read_text())["configById"].items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            topics |= set(panel["topics"])
        elif kind == "Plot":
            topics |= {series["value"].split(".")[0] for series in panel["paths"]}
        else:
            topics.add(panel["topicToRender"])
    return topics


@pytest.mark.slow
def test_the_shipped_layouts_topics_all_come_live_and_a_stuck_viewer_does_not_stall_the_run(tmp_path):
    """Every topic the shipped Foxglove layout reads is on the live view, with messages; a viewer that
    subscribes to everything and never reads stalls nothing (the run ends, exit 0)."""
    layout_topics = _layout_topics()
    assert {"/plant/state", "/controller/state", "/scene", "/log"} <= layout_topics, layout_topics
    process, url, rest = _start_run(tmp_path, duration=20)
    stuck = _raw(url)
    json.loads(stuck.recv(timeout=30))
    advert = json.loads(stuck.recv(timeout=30))
    stuck.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": c["id"], "channelId": c["id"]}
                                                               for c in advert["channels"]]}))
    stuck.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    viewer = LiveViewer(url)
    assert viewer.subscribed.wait(30)
    assert process.wait(300) == 0, process.stderr.read()
    assert viewer.wait_closed(30)
    missing = {t for t in layout_topics if not viewer.counts.get(t)}
    assert not missing, (missing, viewer.counts)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["live"]["viewers"] >= 2
    stuck.close()


@pytest.mark.slow
def test_uuv_bridge_live_hosts_the_view_and_a_controller_forwards_to_it(tmp_path):
    bridge = subprocess.Popen([sys.executable, "-m", "uuv", "bridge", "--scenario", "station_keeping", "--duration",
                               "4", "--mavlink", "udpin:127.0.0.1:0", "--log", str(tmp_path / "bridge.mcap"),
                               "--live", "--live-port", "0"], stdout=subprocess.PIPE, text=True)
    line = bridge.stdout.readline()
    assert line.startswith("live view: ws://127.0.0.1:"), line
    url, forward = line.split()[2], line.rsplit("--live-forward ", 1)[1].strip(" )\n")
    listening = bridge.stdout.readline()
    port = listening.rsplit(":", 1)[1].strip()
    viewer = LiveViewer(url, keep=True)
    assert viewer.subscribed.wait(30)
    controller = subprocess.Popen([sys.executable, "-m", "uuv", "controller", "--scenario", "station_keeping",
                                   "--duration", "4", "--mavlink", f"udpout:127.0.0.1:{port}", "--log",
                                   str(tmp_path / "controller.mcap"), "--live-forward", forward],
                                  stdout=subprocess.PIPE, text=True)
    assert controller.wait(300) == 0 and bridge.wait(300) == 0
    assert viewer.wait_closed(30)
    for topic, log in (("/plant/wrench", "bridge"), ("/controller/state", "controller")):
        _assert_served(viewer.messages.get(topic, []), _logged(tmp_path / f"{log}.mcap", topic), False, topic)
    assert "live view:" in bridge.stdout.read()  # its closing counts line


@pytest.mark.slow
def test_a_live_run_flies_bit_for_bit_as_one_without(tmp_path):
    """The live view only reads what the log writes: the same trajectory, to the bit. The two runs fly
    side by side (lockstep: what they compute does not depend on how they share the cores)."""
    runs = {mode: subprocess.Popen([sys.executable, "-m", "uuv", "run", "paper_scaling", "--duration", "5", "--out",
                                    str(tmp_path / mode), *(["--live", "--live-port", "0"] if mode == "on" else [])],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for mode in ("off", "on")}
    for run in runs.values():
        _, stderr = run.communicate(timeout=300)
        assert run.returncode == 0, stderr
    for log, topic in (("bridge", "/plant/state"), ("bridge", "/plant/wrench"), ("controller", "/controller/state")):
        off, on = _logged(tmp_path / "off" / f"{log}.mcap", topic), _logged(tmp_path / "on" / f"{log}.mcap", topic)
        assert off and on == off, topic
