"""Post-hoc analysis of real runs: load_run, the metrics, `uuv report`, the animation, the exports and
the Foxglove layout, on logs written by `uuv run` (both processes over MAVLink) and by killed ones."""

import json
import math
import re
from importlib import resources

import numpy as np
import pytest
from cosim import Processes
from matplotlib.image import imread
from PIL import Image
from pymavlink import mavutil

from uuv.analysis.animation import animate
from uuv.analysis.export import csv_name, export_csv, export_tlog
from uuv.analysis.figures import FIGURES
from uuv.analysis.metrics import tracking
from uuv.analysis.report import METRIC_ROWS, number, write_report
from uuv.analysis.runs import load_run
from uuv.cli.launcher import launch
from uuv.cli.main import main
from uuv.core.quaternion import attitude_error_angle
from uuv.runlog.reader import read_run
from uuv.scenario import load_scenario

RAW = "/mavlink/raw"
pytestmark = pytest.mark.slow  # on logs of real runs: the two processes, run once per module


@pytest.fixture(scope="module")
def runs(tmp_path_factory, built_fmu):
    """Two short real runs: the scaled spiral (X limited to 500 N, BGF) and the BGF spiral."""
    folders = {}
    for name, duration in (("paper_scaling", 3.0), ("paper_bgf", 3.0)):
        folders[name] = tmp_path_factory.mktemp(name)
        summary = launch(load_scenario(name), folders[name], duration=duration)
        assert summary["exit_code"] == 0, summary
        (folders[name] / "summary.json").write_text(json.dumps(summary))
    return folders


@pytest.fixture(scope="module")
def scaled(runs):
    return load_run(runs["paper_scaling"])


def raw_metrics(folder) -> dict:
    """The metrics of the markdown table, from the raw MCAP records (no runs / metrics code)."""
    states = [r.message for r in read_run(folder / "controller.mcap").topics["/controller/state"]]
    tau_max = np.array(load_scenario(json.loads((folder / "summary.json").read_text())["scenario"]).actuators.tau_max)
    position = np.array([np.linalg.norm(s["pos_err"]) for s in states])
    attitude = np.array([attitude_error_angle(np.add(s["quat_d"], s["quat_err"]), s["quat_d"]) for s in states])
    tau = np.array([s["tau"] for s in states])
    return {"duration_s": states[-1]["time"], "steps": len(states), "sigma_end_s": states[-1]["sigma"],
            "rms_position_error_m": math.sqrt(np.mean(position**2)), "max_position_error_m": position.max(),
            "rms_attitude_error_rad": math.sqrt(np.mean(attitude**2)), "max_attitude_error_rad": attitude.max(),
            "peak_margin": max(s["margin"] for s in states), "min_sigma_dot": min(s["sigma_dot"] for s in states),
            "peak_requested_wrench": np.abs(tau).max(axis=0).tolist(),
            "peak_applied_wrench": np.abs(np.clip(tau, -tau_max, tau_max)).max(axis=0).tolist(),
            "final_parameter_estimate": states[-1]["a_hat"]}


def table(markdown: str, first_header: str) -> tuple[list[str], dict[str, list[str]]]:
    """The Markdown table whose first header cell is `first_header`: (header, {first cell: other cells})."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first_header} |"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip().replace("\\|", "|") for cell in re.split(r"(?<!\\)\|", line)[1:-1]])
    return rows[0], {row[0]: row[1:] for row in rows[2:]}


def assert_figures_drawn(folder) -> None:
    for spec in FIGURES:
        pixels = imread(folder / f"{spec.name}.png")[..., :3].mean(axis=2)
        assert pixels.shape[0] > 400 and pixels.std() > 0.05, spec.name  # not blank: lines on white
        assert np.mean(pixels < 0.9) > 0.01, spec.name  # and more than a frame: at least 1 % ink


def test_load_run_merges_both_processes_on_simulation_time(runs, scaled):
    files = {p: read_run(runs["paper_scaling"] / f"{p}.mcap") for p in ("bridge", "controller")}
    raw = scaled[RAW]
    assert len(raw) == sum(len(f.topics[RAW]) for f in files.values())
    assert np.all(np.diff(raw.log_time) >= 0)
    for process, f in files.items():
        assert list(raw.of(process)["data"]) == [r.message for r in f.topics[RAW]]
        assert set(raw.of(process)["direction"]) == {"in", "out"}
    # every frame one process sent is one the other received, byte for byte
    out = {p: sorted(raw.of(p).rows(raw.of(p)["direction"] == "out")["data"]) for p in files}
    into = {p: sorted(raw.of(p).rows(raw.of(p)["direction"] == "in")["data"]) for p in files}
    assert out["bridge"] == into["controller"] and out["controller"] == into["bridge"]
    state = scaled["/controller/state"]
    assert state["a_hat"].shape == (len(state), 18) and state["pos_d"].shape == (len(state), 3)
    assert np.array_equal(state.log_time, [r.log_time for r in files["controller"].topics["/controller/state"]])
    assert not scaled.torn and scaled.scenario.name == "paper_scaling"


def test_the_metrics_from_the_logs_equal_the_runs_summary(runs):
    for folder in runs.values():
        summary = json.loads((folder / "controller_summary.json").read_text())["tracking"]
        metrics = tracking(load_run(folder))
        assert set(metrics) == set(summary) - {"wall_s"}
        for key, value in metrics.items():
            if isinstance(value, str):  # scenario, law
                assert value == summary[key], key
            else:
                assert value == pytest.approx(summary[key], rel=1e-12, abs=1e-12), key


def test_a_report_of_a_real_run_draws_every_figure_and_tabulates_the_raw_metrics(runs, scaled, tmp_path):
    path = write_report([scaled], tmp_path, progress=lambda line: None)
    assert_figures_drawn(tmp_path)
    markdown = path.read_text()
    for spec in FIGURES:
        assert f"![{spec.title}]({spec.name}.png)" in markdown
    expected = raw_metrics(runs["paper_scaling"])
    written = json.loads((tmp_path / "metrics.json").read_text())[scaled.label]
    for key, value in expected.items():
        assert written[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    header, rows = table(markdown, "metric")
    assert header == ["metric", scaled.label]
    assert [name for name, _ in METRIC_ROWS] == list(rows)
    for name, read in METRIC_ROWS:
        assert rows[name] == [number(read(expected))], name
    assert expected["peak_applied_wrench"][0] <= 500.0 < expected["peak_requested_wrench"][0] * 1.05  # the limit


def test_a_comparison_report_lists_both_runs_and_their_differences(runs, scaled, tmp_path):
    bgf = load_run(runs["paper_bgf"])
    markdown = write_report([scaled, bgf], tmp_path, progress=lambda line: None).read_text()
    assert_figures_drawn(tmp_path)
    _, listed = table(markdown, "run")
    assert list(listed) == [scaled.label, bgf.label]
    assert listed[bgf.label][:2] == ["paper_bgf", "bgf"] and listed[scaled.label][0] == "paper_scaling"
    header, rows = table(markdown, "metric")
    assert header == ["metric", scaled.label, bgf.label, f"{bgf.label} − {scaled.label}"]
    a, b = raw_metrics(runs["paper_scaling"]), raw_metrics(runs["paper_bgf"])
    for name, read in METRIC_ROWS:
        assert rows[name] == [number(read(a)), number(read(b)), number(read(b) - read(a))], name
    assert float(rows["min σ̇"][2]) > 0  # the scaled run slowed its reference, the unscaled one did not


def test_a_log_whose_writers_were_killed_still_loads_and_reports(tmp_path, built_fmu):
    run = Processes(tmp_path, "paper_bgf", 200.0)
    run.wait_for_progress(1.5)
    run.kill("controller")
    run.kill("bridge")
    run.wait(30)
    logged = load_run(tmp_path)
    assert set(logged.torn) == {"bridge", "controller"} and logged.summary is None
    states = read_run(tmp_path / "controller.mcap").topics["/controller/state"]
    assert len(logged["/controller/state"]) == len(states) > 100
    report = tmp_path / "report"
    assert main(["report", str(tmp_path), "--out", str(report)]) == 0
    markdown = (report / "report.md").read_text()
    assert "bridge.mcap torn" in markdown and "controller.mcap torn" in markdown and "no summary.json" in markdown
    _, rows = table(markdown, "metric")
    assert rows["control steps"] == [str(len(states))]
    assert_figures_drawn(report)


@pytest.mark.parametrize("process", ["bridge", "controller"])
def test_the_tlog_rereads_with_pymavlink_as_exactly_the_logged_frames(runs, scaled, tmp_path, process):
    path = tmp_path / f"{process}.tlog"
    records = read_run(runs["paper_scaling"] / f"{process}.mcap").topics[RAW]
    assert export_tlog(scaled, path, process) == len(records)
    connection = mavutil.mavlink_connection(str(path))
    frames, stamps = [], []
    while (message := connection.recv_msg()) is not None:
        frames.append(bytes(message.get_msgbuf()))
        stamps.append(message._timestamp)
    assert frames == [r.message for r in records]
    assert stamps == pytest.approx([r.publish_time // 1000 / 1e6 for r in records], abs=1e-6)
    assert path.stat().st_size == sum(8 + len(r.message) for r in records)


def test_the_csv_export_has_a_file_per_topic_with_the_logged_values(scaled, tmp_path):
    paths = export_csv(scaled, tmp_path, progress=lambda line: None)
    assert sorted(p.name for p in paths) == sorted(csv_name(t) for t in scaled.topics)
    rows = np.genfromtxt(tmp_path / "plant.state.csv", delimiter=",", names=True, dtype=None, encoding=None)
    plant = scaled["/plant/state"]
    assert len(rows) == len(plant)
    assert np.array_equal(rows["pos2"], plant["pos"][:, 2]) and np.array_equal(rows["log_time_ns"], plant.log_time)


def test_the_export_command_names_what_is_missing(runs, tmp_path, capsys):
    assert main(["export", str(runs["paper_bgf"])]) == 2
    assert "--csv DIR and/or --tlog FILE" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nothing"), "--csv", str(tmp_path)]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_the_animation_shows_the_vehicle_moving_along_its_reference(scaled, tmp_path):
    path = tmp_path / "run.gif"
    frames = animate(scaled, path, fps=10, speed=2.0, progress=lambda line: None)
    duration = scaled["/plant/state"].t[-1]
    assert frames == len(np.arange(0.0, duration + 1e-9, 0.2))
    with Image.open(path) as gif:
        assert gif.n_frames == frames
        first = np.asarray(gif.convert("L"), dtype=float)
        gif.seek(frames - 1)
        last = np.asarray(gif.convert("L"), dtype=float)
    assert first.std() > 10 and np.mean(np.abs(first - last) > 30) > 0.002  # drawn, and it moved


def _resolve(run_files, path: str):
    """The values a Foxglove message path (`/topic.field.sub[2]`) takes in the logs, one per message."""
    topics = {t for f in run_files for t, records in f.topics.items() if records}
    topic = max((t for t in topics if path == t or path.startswith(t + ".")), key=len)
    values = []
    for f in run_files:
        for record in f.topics.get(topic, []):
            value = record.message
            for part in re.findall(r"\.(\w+)|\[(\d+)\]", path[len(topic):]):
                value = value[part[0]] if part[0] else value[int(part[1])]
            values.append(value)
    return topic, values


def test_the_foxglove_layout_refers_to_what_the_logs_hold(scaled):
    """Not opened in Foxglove here: the layout's panels, topics, frames and plot paths are checked
    against a real run's logs instead."""
    layout = json.loads(resources.files("uuv.runlog").joinpath("foxglove_layout.json").read_text())
    config = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(config)
    bridge, controller = scaled.files["bridge"], scaled.files["controller"]
    frames = {frame for r in bridge.topics["/tf"] for frame in (r.message["parent_frame_id"], r.message["child_frame_id"])}
    schemas = {c.topic: c.schema_name for c in bridge.channels.values()}
    for panel_id, panel in config.items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            assert panel["followTf"] in frames
            assert {key.removeprefix("frame:") for key in panel["transforms"]} <= frames
            for topic in panel["topics"]:  # the 3D panel draws these from the bridge's log alone
                assert schemas[topic] in ("foxglove.SceneUpdate", "foxglove.PoseInFrame") and bridge.topics[topic]
        elif kind == "Plot":
            for series in panel["paths"]:
                topic, values = _resolve((bridge, controller), series["value"])
                assert values and all(isinstance(v, (int, float)) for v in values), series["value"]
                assert series["timestampMethod"] == "receiveTime"  # log time: simulation time
        else:
            assert kind == "RosOut" and scaled["/log"]["message"].size > 0 and panel["topicToRender"] == "/log"


def _same_column(new: np.ndarray, old: np.ndarray) -> bool:
    if new.dtype != old.dtype or new.shape != old.shape:
        return False
    if new.dtype == object:
        return repr(new.tolist()) == repr(old.tolist())  # NaN-safe for nested values
    return np.array_equal(new, old, equal_nan=new.dtype.kind == "f")


def test_load_run_gives_every_series_the_record_by_record_reader_gives(runs):
    """`load_run` (chunks cut with struct, topics decoded when asked for) against today's reader
    (`read_run`: mcap's StreamReader, every message decoded) on real logs: every table's times and
    columns, every file's channels, metadata and tail."""
    from uuv.analysis.runs import LoggedRun
    for folder in runs.values():
        new = load_run(folder)
        old = LoggedRun(folder, {p: read_run(folder / f"{p}.mcap") for p in ("bridge", "controller")}, new.summary)
        assert new.topics == old.topics and len(new.topics) > 15
        for process in ("bridge", "controller"):
            a, b = new.files[process], old.files[process]
            assert (a.tail, a.channels, a.metadata, a.attachments) == (b.tail, b.channels, b.metadata, b.attachments)
        for topic in old.topics:
            ours, theirs = new[topic], old[topic]
            assert np.array_equal(ours.log_time, theirs.log_time) and np.array_equal(ours.publish_time,
                                                                                      theirs.publish_time), topic
            assert list(ours.columns) == list(theirs.columns), topic
            for name, column in theirs.columns.items():
                assert _same_column(ours.columns[name], column), (topic, name)


def test_the_lean_wire_logs_the_copy_pymavlink_decodes_from_each_raw_frame(runs):
    """Contract 3 on a real run flown with the lean wire (the default): each `/mavlink/<dir>/<MSG>`
    message is what pymavlink's path would have logged for the raw frame beside it."""
    import orjson
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    from uuv.runlog.mavlink_schema import message_fields
    from uuv.runlog.writer import encode_json
    for process in ("bridge", "controller"):
        run = read_run(runs["paper_bgf"] / f"{process}.mcap")
        for direction in ("in", "out"):
            frames = [r.message for r in run.topics[RAW] if r.channel.metadata["direction"] == direction]
            decoded = [dialect.MAVLink(None).decode(bytearray(frame)) for frame in frames]
            expected = {}
            for message in decoded:
                expected.setdefault(message.get_type(), []).append(orjson.loads(encode_json(message_fields(message))))
            logged = {topic.rsplit("/", 1)[1]: [r.message for r in records] for topic, records in run.topics.items()
                      if topic.startswith(f"/mavlink/{direction}/") and records}
            assert repr(logged) == repr(expected), (process, direction)
            assert {"ODOMETRY", "HIL_ACTUATOR_CONTROLS"} & set(logged)


def test_a_run_on_either_wire_logs_the_same_lockstep(runs, tmp_path):
    """The lean wire (the module's paper_bgf run: the default wire) and pymavlink's, the same 3-s run:
    the same topics, and the same lockstep exchange in both logs (what depends on the wall clock --
    heartbeats, sequence numbers -- aside)."""
    summary = launch(load_scenario("paper_bgf"), tmp_path, duration=3.0, bridge_args=["--wire", "pymavlink"],
                     controller_args=["--wire", "pymavlink"])
    assert summary["exit_code"] == 0, summary
    lean, pymavlink = load_run(runs["paper_bgf"]), load_run(tmp_path)
    assert lean.topics == pymavlink.topics
    for topic in ("/mavlink/out/ODOMETRY", "/mavlink/in/ODOMETRY", "/mavlink/out/HIL_ACTUATOR_CONTROLS",
                  "/mavlink/in/HIL_ACTUATOR_CONTROLS", "/plant/state", "/plant/wrench", "/controller/state"):
        a, b = _first_per_step(lean[topic]), _first_per_step(pymavlink[topic])  # re-sends depend on the wall clock
        assert len(a) == len(b) > 290, topic
        for name, column in b.columns.items():
            if name != "header.seq" and column.dtype != object:
                assert np.array_equal(a[name], column, equal_nan=True), (topic, name)


def _first_per_step(table):
    """A table's first row per (process, simulation time)."""
    keys = [(process, t) for process, t in zip(table["process"], table.log_time)]
    first = sorted({key: i for i, key in reversed(list(enumerate(keys)))}.values())
    return table.rows(np.array(first))
