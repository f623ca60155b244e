"""RunLog: contract 3 topics, schemas, byte-exact frames, times, metadata, back-pressure, errors."""

import io
import json
import math
import time

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.runlog.reader import read_run
from uuv.runlog.topics import TOPICS
from uuv.runlog.writer import BATCH, IDLE_MAX_QUEUE, RunLog, RunLogError

STEPS = 40
DT_NS = 10_000_000
FOXGLOVE = {"/tf": "foxglove.FrameTransform", "/vehicle/pose": "foxglove.PoseInFrame",
            "/reference/pose": "foxglove.PoseInFrame", "/scene": "foxglove.SceneUpdate", "/log": "foxglove.Log"}
CONTRACT = {
    "bridge": FOXGLOVE | {"/plant/state": "uuv.PlantState", "/plant/wrench": "uuv.PlantWrench",
                          "/mavlink/out/ODOMETRY": "mavlink.ODOMETRY", "/mavlink/out/HEARTBEAT": "mavlink.HEARTBEAT",
                          "/mavlink/out/STATUSTEXT": "mavlink.STATUSTEXT",
                          "/mavlink/in/HIL_ACTUATOR_CONTROLS": "mavlink.HIL_ACTUATOR_CONTROLS"},
    "controller": FOXGLOVE | {"/controller/state": "uuv.ControllerState",
                              "/mavlink/in/ODOMETRY": "mavlink.ODOMETRY",
                              "/mavlink/out/HIL_ACTUATOR_CONTROLS": "mavlink.HIL_ACTUATOR_CONTROLS"},
}


def plant_state(step: int, outputs: np.ndarray) -> dict:
    return {"time": step * 0.01, "pos": outputs[0:3], "quat": outputs[3:7], "nu": outputs[7:13],
            "nu_dot": outputs[22:28], "euler": outputs[13:16], "current": [0.0, 0.0, 0.0], "error_code": 0}


def controller_state(step: int) -> dict:
    return {"time": step * 0.01, "sigma": step * 0.01, "sigma_dot": 1.0, "sigma_ddot": 0.0,
            "pos_d": [10.0, 0.0, -0.01 * step], "quat_d": [1.0, 0.0, 0.0, 0.0], "pos_dot_d": [0.0, 4.0, -0.2],
            "omega_d": [0.0, 0.0, 0.4], "nu_r": [4.0, 0.0, -0.2, 0.0, 0.0, 0.4], "pos_err": [0.0, 0.1, 0.0],
            "quat_err": [1.0, 0.0, 0.0, 0.0], "s": [0.1] * 6, "a_hat": list(np.linspace(0, 17, 18)),
            "P_norm": 0.0042, "lambda": 9.9, "e1": [math.nan] + [0.0] * 5, "margin": 0.3, "tau": [100.0] * 6}


def run_pair(folder):
    """A short lockstep exchange through real pymavlink encoders and parsers, both sides logged."""
    bridge_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    controller_mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frames = {"bridge": [], "controller": []}  # (direction, sim_ns, bytes) as each side logged them
    outputs = np.linspace(0.1, 2.8, 28)
    walls = [time.time_ns()]
    with RunLog(folder / "bridge.mcap", "bridge", link={"local": "127.0.0.1:14560"}) as bridge, \
            RunLog(folder / "controller.mcap", "controller") as controller:
        bridge.scenario("spiral", '[run]\ndt = 0.01\n')
        bridge.fmu("{0c0ffee0-0000-4000-8000-000000000000}")
        bridge.scene(0, [(10.0, 0.0, 0.0), (0.0, 10.0, -1.0), (-10.0, 0.0, -2.0)])
        for step in range(STEPS):
            t = step * DT_NS
            outputs += 0.01  # refreshed in place each step, as Plant.outputs is
            odometry = bridge_mav.odometry_encode(t // 1000, 1, 12, *outputs[0:3], list(outputs[3:7]),
                                                  *outputs[7:13], [math.nan] + [0.0] * 20,
                                                  [math.nan] + [0.0] * 20, 0, 0, 100)
            sent = odometry.pack(bridge_mav)
            bridge.mavlink("out", odometry, t)
            frames["bridge"].append(("out", t, sent))
            (received,) = mavlink.MAVLink(None).parse_buffer(sent)
            controller.mavlink("in", received, t)
            frames["controller"].append(("in", t, sent))
            controller.publish("/controller/state", controller_state(step), t)
            controller.reference_pose(t, [10.0, 0.0, -0.01 * step], [1.0, 0.0, 0.0, 0.0])
            command = controller_mav.hil_actuator_controls_encode(t // 1000, [0.1 * step / STEPS] * 6 + [0.0] * 10,
                                                                  128, 1)
            reply = command.pack(controller_mav)
            controller.mavlink("out", command, t)
            frames["controller"].append(("out", t, reply))
            (got,) = bridge_mav.parse_buffer(reply)
            bridge.mavlink("in", got, t)
            frames["bridge"].append(("in", t, reply))
            bridge.publish("/plant/state", plant_state(step, outputs), t)
            bridge.publish("/plant/wrench", {"time": step * 0.01, "requested": [1.0] * 6, "applied": outputs[16:22]}, t)
            bridge.vehicle_pose(t, outputs[0:3], outputs[3:7])
            if step % 20 == 0:
                heartbeat = bridge_mav.heartbeat_encode(12, 3, 0, 0, 0)
                bridge.mavlink("out", heartbeat, t, frame=heartbeat.pack(bridge_mav))
                frames["bridge"].append(("out", t, heartbeat.get_msgbuf()))
                text = bridge_mav.statustext_encode(4, b"saturated")
                bridge.mavlink("out", text, t, frame=text.pack(bridge_mav))
                frames["bridge"].append(("out", t, bytes(text.get_msgbuf())))
                bridge.text(t, "warning", "saturated")
        walls.append(time.time_ns())
    return frames, walls


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    frames, walls = run_pair(folder)
    return folder, frames, walls


def seek(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return summary, messages, metadata


@pytest.mark.parametrize("process", ["bridge", "controller"])
def test_every_contract_topic_is_present_with_its_exact_schema_and_validates(run, process):
    folder, _, _ = run
    summary, messages, _ = seek(folder / f"{process}.mcap")
    topics = {c.topic: summary.schemas[c.schema_id].name if c.schema_id else "" for c in summary.channels.values()}
    assert {t: topics.get(t) for t in CONTRACT[process]} == CONTRACT[process]
    assert topics["/mavlink/raw"] == ""
    validators = {}
    for schema, channel, message in messages:
        assert channel.message_encoding == ("mavlink" if channel.topic == "/mavlink/raw" else "json")
        if schema is not None:
            assert schema.encoding == "jsonschema"
            check = validators.setdefault(schema.id, jsonschema.Draft202012Validator(json.loads(schema.data)))
            check.validate(json.loads(message.data))
    for topic in ("/plant/state", "/plant/wrench", "/vehicle/pose") if process == "bridge" else (
            "/controller/state", "/reference/pose"):
        assert sum(c.topic == topic for _, c, _ in messages) == STEPS


def test_foxglove_channels_carry_foxglove_s_schemas(run):
    folder, _, _ = run
    summary, _, _ = seek(folder / "bridge.mcap")
    for channel in summary.channels.values():
        if channel.topic in FOXGLOVE:
            assert json.loads(summary.schemas[channel.schema_id].data) == TOPICS[channel.topic].schema


@pytest.mark.parametrize("process", ["bridge", "controller"])
def test_raw_frames_are_byte_exact_and_reparse_to_the_json_copy(run, process):
    folder, frames, walls = run
    summary, messages, _ = seek(folder / f"{process}.mcap")
    raw = [(c.metadata["direction"], m.log_time, m.data) for _, c, m in messages if c.topic == "/mavlink/raw"]
    assert sorted(raw) == sorted(frames[process])
    for channel in summary.channels.values():
        if channel.topic == "/mavlink/raw":
            assert channel.metadata["dialect"] == "ardupilotmega" and channel.metadata["mavlink_version"] == "2"
    copies = {(c.topic, m.log_time): json.loads(m.data) for _, c, m in messages if c.topic.startswith("/mavlink/")
              and c.topic != "/mavlink/raw"}
    parser = mavlink.MAVLink(None)
    for direction, log_time, data in raw:
        (msg,) = parser.parse_buffer(data)
        copy = copies[(f"/mavlink/{direction}/{msg.get_type()}", log_time)]
        for name in msg.fieldnames:
            value = getattr(msg, name)
            expected = [None if isinstance(v, float) and math.isnan(v) else v for v in value] \
                if isinstance(value, list) else value
            assert copy[name] == expected, name
        assert copy["header"]["sysid"] == msg.get_srcSystem()
    if process == "bridge":
        assert any(c.metadata.get("local") == "127.0.0.1:14560" for c in summary.channels.values())


def test_log_time_is_simulation_time_and_publish_time_the_wall_clock(run):
    folder, _, (wall_start, wall_end) = run
    _, messages, _ = seek(folder / "bridge.mcap")
    states = [(m.log_time, json.loads(m.data)) for _, c, m in messages if c.topic == "/plant/state"]
    assert [t for t, _ in states] == [step * DT_NS for step in range(STEPS)]
    assert all(math.isclose(s["time"] * 1e9, t, abs_tol=1) for t, s in states)
    assert all(wall_start <= m.publish_time <= wall_end for _, _, m in messages)


def test_project_values_are_snapshots_and_nan_is_null(run):
    folder, _, _ = run
    _, messages, _ = seek(folder / "bridge.mcap")
    positions = [json.loads(m.data)["pos"] for _, c, m in messages if c.topic == "/plant/state"]
    assert positions[0] != positions[-1]  # the in-place refreshed array was copied at each call
    np.testing.assert_allclose(np.diff(np.array(positions), axis=0), 0.01)
    _, controller, _ = seek(folder / "controller.mcap")
    state = json.loads(next(m.data for _, c, m in controller if c.topic == "/controller/state"))
    assert state["e1"][0] is None


def test_metadata_records(run):
    folder, _, _ = run
    _, _, metadata = seek(folder / "bridge.mcap")
    assert metadata["scenario"] == {"name": "spiral", "toml": "[run]\ndt = 0.01\n"}
    assert metadata["fmu"]["guid"] == "{0c0ffee0-0000-4000-8000-000000000000}"
    assert {"python", "numpy", "pymavlink", "mcap", "uuv-cosim"} <= metadata["versions"].keys()
    assert metadata["run"]["process"] == "bridge"
    assert int(metadata["log_stats"]["messages"]) > 6 * STEPS
    if "git" in metadata:
        assert len(metadata["git"]["revision"]) == 40 and metadata["git"]["dirty"] in ("true", "false")


def test_a_full_queue_blocks_the_caller_and_loses_nothing(tmp_path):
    with RunLog(tmp_path / "small.mcap", "controller", max_queue=8) as log:
        for n in range(2000):
            log.publish("/counters", {"n": n}, n)
    assert log.stats["queue_waits"] > 0
    counts = [r.message["n"] for r in read_run(tmp_path / "small.mcap").topics["/counters"]]
    assert counts == list(range(2000))


def test_an_idle_log_whose_owner_never_idles_holds_its_bound_and_loses_nothing(tmp_path):
    # issue 11 item 8: a loop whose log work outpaces its idle time kept up to 4096 entries queued
    depths = []
    with RunLog(tmp_path / "idle.mcap", "controller", background="idle") as log:
        for n in range(1000):  # work() never called: the caller alone writes, a batch whenever the bound is passed
            log.publish("/counters", {"n": n}, n)
            depths.append(log.backlog)
    assert max(depths) == IDLE_MAX_QUEUE and log.stats["max_backlog"] == IDLE_MAX_QUEUE
    # the caller writes the oldest batch (up to BATCH messages) each time the bound is passed
    assert math.ceil((1000 - IDLE_MAX_QUEUE) / BATCH) <= log.stats["queue_waits"] <= 1000 - IDLE_MAX_QUEUE
    counts = [r.message["n"] for r in read_run(tmp_path / "idle.mcap").topics["/counters"]]
    assert counts == list(range(1000))


def test_wrong_fields_unknown_topics_and_closed_logs_are_refused(tmp_path):
    log = RunLog(tmp_path / "bad.mcap", "bridge")
    with pytest.raises(KeyError, match="/plant/stat"):
        log.publish("/plant/stat", {}, 0)
    with pytest.raises(ValueError, match=r"missing \['applied'\], unexpected \['apllied'\]"):
        log.publish("/plant/wrench", {"time": 0.0, "requested": [0.0] * 6, "apllied": [0.0] * 6}, 0)
    with pytest.raises(ValueError, match="log level"):
        log.text(0, "warn", "not a level")
    log.publish("/plant/wrench", {"time": 0.0, "requested": [0.0] * 6, "applied": [0.0] * 6}, 0)
    log.publish("/counters", {"frames": object()}, 1)  # fails on the writer thread: not JSON
    with pytest.raises(RunLogError, match="not JSON serializable"):
        log.close()
    log.close()  # idempotent
    with pytest.raises(RunLogError, match="closed"):
        log.text(0, "info", "too late")
    run = read_run(tmp_path / "bad.mcap")
    assert not run.tail.torn  # finished, with what came before the failure
    assert len(run.topics["/plant/wrench"]) == 1 and run.topics["/counters"] == []


def test_synchronous_mode_writes_the_same_file(tmp_path):
    with RunLog(tmp_path / "sync.mcap", "bridge", background=False) as log:
        log.publish("/plant/wrench", {"time": 0.5, "requested": [1.0] * 6, "applied": [0.5] * 6}, 500_000_000)
    (record,) = read_run(tmp_path / "sync.mcap").topics["/plant/wrench"]
    assert record.log_time == 500_000_000 and record.message["applied"] == [0.5] * 6


def test_frame_hook_logs_a_link_s_frames_at_simulation_time(tmp_path):
    sim_ns = [0]
    wire = io.BytesIO()
    mav = mavlink.MAVLink(wire, srcSystem=1, srcComponent=1)
    with RunLog(tmp_path / "hook.mcap", "bridge") as log:
        hook = log.frame_hook(lambda: sim_ns[0])
        for step in range(3):  # as link.Link.send does it
            sim_ns[0] = step * DT_NS
            heartbeat = mav.heartbeat_encode(12, 3, 0, 0, 0)
            mav.send(heartbeat)
            hook("out", bytes(heartbeat.get_msgbuf()), heartbeat)
    run = read_run(tmp_path / "hook.mcap")
    assert [r.log_time for r in run.topics["/mavlink/raw"]] == [0, DT_NS, 2 * DT_NS]
    assert b"".join(r.message for r in run.topics["/mavlink/raw"]) == wire.getvalue()
    assert [r.message["header"]["seq"] for r in run.topics["/mavlink/out/HEARTBEAT"]] == [0, 1, 2]


def _json_like(rng, size: int) -> bytes:
    """`size` bytes that compress as a log's JSON does (numbers among repeated keys)."""
    record = b'{"time": %d, "pos": [%.17g, %.17g], "ok": true}'
    text = b"".join(record % (rng.randrange(10**6), rng.random(), rng.gauss(0, 1)) for _ in range(size // 40 + 1))
    return text[:size]


@pytest.mark.parametrize("chunk_size, sizes, flush_every", [
    (1, [0, 3, 900], 97), (700, [0, 3, 900], 97), (1 << 20, [0, 3, 900], 97),
    # chunks of several lz4 blocks, closed by size and by flush: the split close's frames and CRCs
    (256 * 1024, [0, 50, 400, 1500, 5000], 450), (256 * 1024, [100, 70_000, 200_000], 7), (96 * 1024, [1500], 10**9)])
@pytest.mark.slow
def test_the_packed_message_append_writes_mcaps_own_bytes(chunk_size, sizes, flush_every):
    """`mcap_append.appender` against mcap's `Writer.add_message`: the same messages (channels first
    seen mid-chunk, log times out of order and repeated, empty and long payloads, chunks closed by
    size and by flush, of one lz4 block and of many, payloads longer than a block) give the same
    file, byte for byte -- records, message indexes, chunk indexes and statistics -- one append a
    message or a batch's in one call (the idle log's), and it reads back to what was added."""
    import random

    from mcap.writer import CompressionType, Writer

    from uuv.runlog.mcap_append import appender

    rng = random.Random(chunk_size + len(sizes))
    batches, at = [], 0
    while at < 600:  # batches of 1-9 messages sharing a publish time, as the idle log writes them
        size, publish_time = rng.randrange(1, 10), rng.randrange(2**63)
        batches.append([(at + k, rng.randrange(6), rng.choice([rng.randrange(10**12), 5, 0]),
                         (rng.randbytes if rng.random() < 0.2 else lambda n: _json_like(rng, n))(rng.choice(sizes)),
                         publish_time) for k in range(size)])
        at += size
    messages = [m[1:] for batch in batches for m in batch]
    files, used = {}, {}
    for how in ("mcap", "packed", "batched"):
        out = io.BytesIO()
        writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.LZ4)
        writer.start(library="test")
        schema = writer.register_schema("s", "jsonschema", b"{}")
        channels = [writer.register_channel(f"/t{i}", "json", schema) for i in range(4)]
        add, add_many, _ = appender(writer) if how != "mcap" else (writer.add_message, None, None)
        assert (add == writer.add_message) == (how == "mcap")  # mcap 1.6: the packed path is taken
        for batch in batches:
            if any(i in (150, 420) for i, *_ in batch):  # a channel registered inside an open chunk: in the chunk
                channels.append(writer.register_channel(f"/late{batch[0][0]}", "json", schema))
            for i, channel, *_ in batch:
                used[i] = channels[min(channel, len(channels) - 1)]
            if how == "batched":
                add_many([(used[i], log_time, data) for i, _, log_time, data, _ in batch], batch[0][4])
            else:
                for i, _, log_time, data, publish_time in batch:
                    add(used[i], log_time, data, publish_time)
            if any(i % flush_every == 0 for i, *_ in batch):
                writer.flush()
        writer.finish()
        files[how] = out.getvalue()
    assert files["packed"] == files["mcap"] and files["batched"] == files["mcap"]
    read = [(m.channel_id, m.log_time, m.data, m.publish_time)
            for _, _, m in make_reader(io.BytesIO(files["packed"])).iter_messages(log_time_order=False)]
    assert sorted(read) == sorted((used[i], t, d, p) for i, (_, t, d, p) in enumerate(messages))


def test_a_builder_that_raises_in_a_batch_costs_its_own_message_only(tmp_path):
    """Idle mode: a step's batch whose middle message's builder raises (a bug). The loop gets that error
    from `work`, the batch's other messages are written, and the log closes readable with them."""
    def broken(sim_ns):
        raise ZeroDivisionError("a builder's bug")

    path = tmp_path / "controller.mcap"
    log = RunLog(path, "controller", background="idle")
    log.publish("/controller/state", controller_state(1), 1 * DT_NS)
    log.publish_built("/controller/state", 2 * DT_NS, broken)
    log.publish("/controller/state", controller_state(3), 3 * DT_NS)
    with pytest.raises(ZeroDivisionError, match="a builder's bug"):
        while log.work():
            pass
    log.publish("/controller/state", controller_state(4), 4 * DT_NS)
    log.close()
    with open(path, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/controller/state"])]
    assert times == [1 * DT_NS, 3 * DT_NS, 4 * DT_NS]
