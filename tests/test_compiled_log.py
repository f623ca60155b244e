"""The per-step log written by compiled calls (`uuv/runlog/compiled_log.py`) against the general path.

Fixed-shape JSON messages as templates (`json_template.py`), rendered in Python and compiled, against
the general path's encoding of the same message: every numeric MAVLink message of the dialect on random
frames, `/controller/state` on the fast kernel's rows, `/plant/state` and `/plant/wrench` on random
outputs; the compiled records in the open chunk against the packed appends of the same messages (read
back through the file's indexes, its statistics); frames that are not whole; the log's check that
drops a wrong template. (The processes' whole per-step logs: tests/test_lean_log.py.)"""

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.vehicle import plant_state_message, plant_state_template, plant_wrench_message, plant_wrench_template
from controller.process import state_message, state_template
from uuv.mavlink import lean
from uuv.runlog import lean_copy
from uuv.runlog.json_template import F64, Template, frame_template
from uuv.runlog.mcap_append import FILL, appender
from uuv.runlog.mavlink_schema import message_fields
from uuv.runlog.writer import RunLog, encode_json
from uuv.scenario import load_scenario

NUMERIC = [cls for cls in mavlink.mavlink_map.values() if frame_template(cls) is not None]


def _renderer(template):
    pytest.importorskip("numba")
    from uuv.runlog.compiled_log import Renderer
    return Renderer(template)


def _frames(cls, rng, count: int) -> list[bytes]:
    """`count` signed-less MAVLink 2 frames of `cls` with random payload bytes (NaNs, infinities, negative
    and huge integers, subnormals); every other one has its second half zero, which MAVLink 2 trims."""
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for i in range(count):
        payload = bytearray(rng.integers(0, 256, size=cls.unpacker.size, dtype=np.uint8).tobytes())
        if i % 2:
            half = len(payload) // 2
            payload[half:] = bytes(len(payload) - half)
        frames.append(lean.pack(sender, cls, bytes(payload)))
    return frames


def test_the_numeric_messages_are_most_of_the_dialect_and_include_the_lockstep_pair():
    assert set(lean.LEAN) <= set(NUMERIC)
    assert frame_template(mavlink.MAVLink_statustext_message) is None  # a char array: the general path's
    assert len(NUMERIC) > 150


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
def test_a_frames_copy_is_the_general_paths_for_every_numeric_message(compiled):
    """The template of each class against `message_fields` of pymavlink's decode, the writer's general path;
    trimmed payloads read as zeros past their end."""
    rng = np.random.default_rng(7)
    decoder = mavlink.MAVLink(None)
    checked = trimmed = 0
    for cls in NUMERIC:
        template = frame_template(cls)
        render = _renderer(template) if compiled else template.render
        for frame in _frames(cls, rng, 6):
            general = encode_json(message_fields(decoder.decode(bytearray(frame))))
            assert render(frame=frame) == general, cls.msgname
            checked, trimmed = checked + 1, trimmed + (frame[1] < cls.unpacker.size)
    assert checked == 6 * len(NUMERIC) and trimmed > 2.5 * len(NUMERIC)  # one-byte payloads keep their byte


def _rows(name: str, seconds: float) -> list:
    """The fast kernel's rows (`Controller.last_step`) of `seconds` of `name` flown in process."""
    pytest.importorskip("numba")
    from bridge.plant import plant_from_scenario
    from controller.closed_loop import simulate
    scenario = load_scenario(name).updated({"controller.kernel": "fast"})
    rows = []
    with plant_from_scenario(scenario, instance_name=f"rows-{name}") as plant:
        simulate(scenario, plant, duration=seconds, on_step=lambda controller: rows.append(controller.last_step()))
    return rows


@pytest.mark.parametrize("name", ["paper_bgf", "paper_teb", "current_spiral_extended"])
def test_controller_state_renders_as_state_message_on_the_fast_kernels_rows(name):
    """Every row of 4 s of flight, pos_dot_d's rotation (`Rquat_times`' operations compiled) to the bit."""
    rows = _rows(name, 4.0)
    template = state_template(rows[0].layout)
    render = _renderer(template)
    for s in rows:
        general = encode_json(state_message(0, s))
        assert template.render(s.row) == general
        assert render(s.row) == general
    assert len(rows) == 401


def test_plant_state_and_wrench_render_as_their_messages():
    rng = np.random.default_rng(3)
    state, wrench = plant_state_template(), plant_wrench_template()
    render_state, render_wrench = _renderer(state), _renderer(wrench)
    for k in range(2000):
        outputs = rng.normal(size=64) * 10.0 ** rng.integers(-12, 12, size=64)
        outputs[rng.integers(0, 64, size=2)] = [np.nan, np.inf][k % 2]
        current, requested, error_code = (rng.normal(size=3) * 0.3).tolist(), rng.normal(size=6), int(k % 3)
        t = k * 0.01
        extra = np.array((t, *current, error_code), dtype=float)
        assert render_state(outputs, extra) == encode_json(plant_state_message(0, t, outputs, current, error_code))
        extra = np.array((t, *requested), dtype=float)
        assert render_wrench(outputs, extra) == encode_json(plant_wrench_message(0, t, requested, outputs))


def _log_messages(path, topic: str) -> list[bytes]:
    with open(path, "rb") as f:
        return [bytes(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def test_a_template_that_differs_from_the_general_path_is_dropped_after_its_first_message(tmp_path):
    """A renderer whose bytes are not the general path's: its first message is written the general way,
    a /log warning names the topic, and it is never used again (the log's content is the general path's)."""
    wrong = Template()
    wrong.begin(b"{")
    wrong.field("time", F64, 0)  # plant_wrench_message has "requested" and "applied" too
    wrong.end(b"}")
    renderer = _renderer(wrong)
    path = tmp_path / "bridge.mcap"
    with RunLog(path, "bridge", background=False, compiled=True) as log:
        for k in range(3):
            requested, outputs = np.full(6, float(k)), np.arange(64.0)
            log.publish_rendered("/plant/wrench", k, renderer, np.array([k * 0.01]), np.empty(0),
                                 plant_wrench_message, k * 0.01, requested, outputs)
    assert not renderer.on
    written = _log_messages(path, "/plant/wrench")
    assert written == [encode_json(plant_wrench_message(0, k * 0.01, np.full(6, float(k)), np.arange(64.0)))
                       for k in range(3)]
    assert any(b"/plant/wrench: the compiled JSON differs" in m for m in _log_messages(path, "/log"))


def test_a_right_template_is_checked_once_then_rendered(tmp_path):
    renderer = _renderer(plant_wrench_template())
    path = tmp_path / "bridge.mcap"
    with RunLog(path, "bridge", background=False, compiled=True) as log:
        for k in range(3):
            requested, outputs = np.full(6, k + 0.1), np.arange(64.0) / 7
            log.publish_rendered("/plant/wrench", k, renderer, outputs, np.array((k * 0.01, *requested)),
                                 plant_wrench_message, k * 0.01, requested, outputs)
    assert renderer.on and renderer.checked
    assert _log_messages(path, "/plant/wrench") == [
        encode_json(plant_wrench_message(0, k * 0.01, np.full(6, k + 0.1), np.arange(64.0) / 7)) for k in range(3)]
    assert not any(b"differs" in m for m in _log_messages(path, "/log"))


def _compiled():
    pytest.importorskip("numba")
    from uuv.runlog import compiled_log
    return compiled_log


def _file(how: str, frames: list, rows: list, chunk_size: int) -> bytes:
    """A log of each frame's raw bytes and copy, then a state row, by the packed appends or compiled."""
    from mcap.writer import CompressionType, Writer
    compiled = _compiled()
    out = io.BytesIO()
    writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.LZ4)
    writer.start(library="test")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    raw, copy, state = (writer.register_channel(topic, "json", schema) for topic in ("/raw", "/copy", "/state"))
    append, _, chunk = appender(writer)
    state_renderer = compiled.Renderer(state_template(rows[0].layout))
    for k, (frame, s) in enumerate(zip(frames, rows)):
        cls = mavlink.mavlink_map[frame[7] | frame[8] << 8]
        renderer, log_time, publish_time = compiled.Renderer(frame_template(cls)), k * 10_000_000, 2**62 + k
        if how == "packed":
            for channel, data in ((raw, frame), (copy, renderer(frame=frame)), (state, state_renderer(s.row))):
                append(channel, log_time, data, publish_time)
            continue
        assert compiled.frame_records(chunk.data, chunk.meta, chunk.marks, frame, cls.id, cls.unpacker.size,
                                      cls.crc_extra, raw, copy, renderer.ops, renderer.literals, log_time,
                                      publish_time) == compiled.WRITTEN
        assert compiled.rendered_record(chunk.data, chunk.meta, chunk.marks, state, state_renderer.ops,
                                        state_renderer.literals, s.row, np.empty(0), log_time, publish_time)
        chunk.written(int(chunk.meta[FILL]))
    writer.finish()
    return out.getvalue()


def test_the_compiled_records_are_the_packed_appends_messages_indexed_and_counted():
    """The same frames and rows: the same messages read back through the summary's chunk and message
    indexes (`iter_messages` in log-time order uses them), the same statistics; chunks close at their
    size either way (a compiled frame's two records go in together, so a boundary may move by one)."""
    rng = np.random.default_rng(11)
    rows = _rows("paper_bgf", 3.0)
    frames = [frame for cls in (mavlink.MAVLink_odometry_message, mavlink.MAVLink_hil_actuator_controls_message)
              for frame in _frames(cls, rng, len(rows) // 2 + 1)][:len(rows)]
    files = {how: _file(how, frames, rows, 16 * 1024) for how in ("packed", "compiled")}
    read, statistics = {}, {}
    for how, data in files.items():
        reader = make_reader(io.BytesIO(data))
        summary = reader.get_summary()
        statistics[how] = (summary.statistics.message_count, summary.statistics.message_start_time,
                           summary.statistics.message_end_time, dict(summary.statistics.channel_message_counts))
        read[how] = [(channel.topic, m.log_time, m.publish_time, bytes(m.data))
                     for _, channel, m in reader.iter_messages()]
        assert len(summary.chunk_indexes) > 10
    assert read["compiled"] == read["packed"] and len(read["packed"]) == 3 * len(rows)
    assert statistics["compiled"] == statistics["packed"]


def test_a_frame_that_is_not_whole_is_logged_raw_only(tmp_path):
    """A lockstep frame whose CRC is wrong, or cut short: `frame_records` writes nothing, and the log
    keeps its bytes on /mavlink/raw without a copy, as the general path does (`lean.unpacked` refuses it)."""
    _compiled()
    good = _frames(mavlink.MAVLink_odometry_message, np.random.default_rng(5), 1)[0]
    bad_crc, short = good[:-1] + bytes([good[-1] ^ 1]), good[:-3]
    path = tmp_path / "controller.mcap"
    with RunLog(path, "controller", background="idle", compiled=True) as log:
        for k, frame in enumerate((good, bad_crc, short, good)):
            log.mavlink("in", None, k * 10_000_000, frame)
            while log.work():
                pass
    assert _log_messages(path, "/mavlink/raw") == [good, bad_crc, short, good]
    assert len(_log_messages(path, "/mavlink/in/ODOMETRY")) == 2
    assert log._lean_copies._renderers is not None  # compiled all along


def test_a_compiled_log_of_another_dialect_writes_its_frames_the_general_way(tmp_path):
    """The lean copies are ardupilotmega's: with another dialect a compiled log has none, and a lockstep
    frame still gets its raw record and its decoded copy (pymavlink's), as in a log that is not compiled."""
    _compiled()
    frame = _frames(mavlink.MAVLink_odometry_message, np.random.default_rng(2), 1)[0]
    path = tmp_path / "bridge.mcap"
    with RunLog(path, "bridge", dialect="common", background="idle", compiled=True) as log:
        log.mavlink("out", None, 0, frame)
        while log.work():
            pass
    assert _log_messages(path, "/mavlink/raw") == [frame]
    assert len(_log_messages(path, "/mavlink/out/ODOMETRY")) == 1


class _Sink:
    """What the log hands a live view (`RunLog.attach_live`'s interface: `live.py`'s sink), recorded."""

    def __init__(self):
        self.sent = []

    def wants(self, topic: str) -> bool:
        return topic.startswith("/mavlink/")

    def send(self, channel, log_time, data, every) -> None:
        self.sent.append((channel, log_time, bytes(data)))

    def poll(self, now) -> None:
        pass


def test_a_live_view_attached_mid_run_gets_every_frame_the_compiled_records_would_skip(tmp_path):
    """Compiled frame records bypass the live view; once a view is attached, the frames take the path
    that hands it each copy (`_frame_records` cleared), and the file has every frame either way."""
    _compiled()
    frames = _frames(mavlink.MAVLink_odometry_message, np.random.default_rng(9), 6)
    path, sink = tmp_path / "controller.mcap", _Sink()
    with RunLog(path, "controller", background="idle", compiled=True) as log:
        for k, frame in enumerate(frames):
            if k == 3:
                log.attach_live(sink)
            log.mavlink("in", None, k * 10_000_000, frame)
            while log.work():
                pass
        assert log._frame_records == {}
    copies = _log_messages(path, "/mavlink/in/ODOMETRY")
    assert _log_messages(path, "/mavlink/raw") == frames and len(copies) == 6
    live = [data for _, _, data in sink.sent if data.startswith(b"{")]
    assert live == copies[3:]


@pytest.mark.parametrize("direction", ["in", "out"])
def test_the_reference_reports_copies_are_rendered_compiled_as_the_general_path_writes_them(tmp_path, direction):
    """The 10-Hz report's POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET, received (decoded by the link)
    or sent (frames only): a compiled log's copies are a general log's, and its renderers were checked."""
    _compiled()
    rng, decoder = np.random.default_rng(17), mavlink.MAVLink(None)
    frames = [frame for cls in (mavlink.MAVLink_position_target_local_ned_message, mavlink.MAVLink_attitude_target_message)
              for frame in _frames(cls, rng, 8)]
    logs = {}
    for how in ("compiled", "general"):
        path = tmp_path / f"{how}.mcap"
        with RunLog(path, "bridge", background="idle", compiled=how == "compiled") as log:
            for k, frame in enumerate(frames):
                log.mavlink(direction, decoder.decode(bytearray(frame)) if direction == "in" else None, k, frame)
                while log.work():
                    pass
            if how == "compiled":
                assert all(log._lean_copies._renderers[cls].checked for cls in lean_copy.REPORT)
        logs[how] = {topic: _log_messages(path, topic) for topic in (
            f"/mavlink/{direction}/POSITION_TARGET_LOCAL_NED", f"/mavlink/{direction}/ATTITUDE_TARGET")}
    assert logs["compiled"] == logs["general"] and all(len(copies) == 8 for copies in logs["general"].values())


def test_a_steps_messages_written_in_one_call_are_the_file_their_calls_make_one_by_one(tmp_path, monkeypatch):
    """A bridge's lockstep steps (command in, state out, /plant/wrench, /plant/state): written by one
    compiled call a step (`RunLog._write_step`) or message by message, the same messages in the same
    order; the first step (renderers not yet checked) and a step whose state frame is not whole (its
    raw record only) are written message by message from where the call stopped."""
    _compiled()
    rng = np.random.default_rng(23)
    commands = _frames(mavlink.MAVLink_hil_actuator_controls_message, rng, 40)
    states = _frames(mavlink.MAVLink_odometry_message, rng, 40)
    states[17] = states[17][:-1] + bytes([states[17][-1] ^ 1])  # a bad CRC: not whole
    values = [(rng.normal(size=64), rng.normal(size=6)) for _ in states]
    renderers = {}
    fused = []
    write_step = RunLog._write_step
    for how in ("fused", "one by one"):
        if how == "one by one":
            monkeypatch.setattr(RunLog, "_write_step", lambda self, batch, wall_ns: 0)
        else:
            monkeypatch.setattr(RunLog, "_write_step", lambda self, batch, wall_ns: fused.append(
                write_step(self, batch, wall_ns)) or fused[-1])
        renderers[how] = (_renderer(plant_state_template()), _renderer(plant_wrench_template()))
        with RunLog(tmp_path / f"{how}.mcap", "bridge", background="idle", compiled=True) as log:
            for k, (command, state, (outputs, requested)) in enumerate(zip(commands, states, values)):
                sim_ns, t = k * 10_000_000, k * 0.01
                log.mavlink("in", None, sim_ns, command)
                log.mavlink("out", None, sim_ns + 10_000_000, state)
                state_renderer, wrench_renderer = renderers[how]
                log.publish_rendered("/plant/wrench", sim_ns, wrench_renderer, outputs, (t, *requested),
                                     plant_wrench_message, t, requested, outputs)
                log.publish_rendered("/plant/state", sim_ns + 10_000_000, state_renderer, outputs, (t, 0.1, 0.2, 0.3, 0),
                                     plant_state_message, t, outputs, [0.1, 0.2, 0.3], 0)
                while log.work():
                    pass
    with open(tmp_path / "fused.mcap", "rb") as f, open(tmp_path / "one by one.mcap", "rb") as g:
        assert [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)] == [
            (c.topic, m.log_time, m.data) for _, c, m in make_reader(g).iter_messages(log_time_order=False)]
    assert fused.count(4) >= 35 and 0 in fused and 1 in fused  # all four; the first steps; the frame not whole
