"""`uuv bench`'s MAVLink figures: the best of several real signed lockstep runs (no timings asserted)."""

import pytest

from uuv.cli.bench_speed import _mavlink_runs
from uuv.core.errors import UserError
from uuv.scenario import load_scenario


@pytest.mark.slow
def test_repeated_mavlink_runs_keep_the_last_in_a_folder_made_for_them(tmp_path):
    """`uuv bench --repeats 3` ended in a traceback: the earlier repeats' temporary folders were made
    inside a folder that did not exist yet (the fast kernel's)."""
    scenario = load_scenario("paper_bgf", {"run.duration": 0.2})
    best = _mavlink_runs(scenario, tmp_path / "not" / "yet", repeats=2, wires=("lean",))
    assert best["lean"]["exit_code"] == 0 and best["lean"]["steps"] == 21
    assert (tmp_path / "not" / "yet" / "lean" / "controller.mcap").stat().st_size > 0
    assert len(list((tmp_path / "not" / "yet").iterdir())) == 2  # the kept run and the earlier one


@pytest.mark.slow
def test_a_failed_mavlink_run_is_one_line_naming_its_logs(tmp_path):
    scenario = load_scenario("paper_bgf", {"run.duration": 0.2, "plant.max_step": 1e-10})  # the plant refuses
    with pytest.raises(UserError, match=r"the MAVLink run \(lean wire, logs in .*\) failed"):
        _mavlink_runs(scenario, tmp_path, repeats=1, wires=("lean",))


def test_the_repeated_batch_figure_still_flies_what_runs_alone_fly(capsys):
    """`uuv bench`'s batched figure, flown `repeats` times (its cheapest kept, as the bench's other figures
    keep their best), still comes from batched trajectories equal to those flown alone, and its x real time
    is the run-step's cost against dt (no timing asserted)."""
    pytest.importorskip("numba")
    from uuv.sweep.bench import bench_batch
    figures = bench_batch(runs=2, duration=0.5, scenarios=("paper_bgf",), seconds=0.05, repeats=3)["paper_bgf"]
    assert figures["identical"] and figures["us_batched"] > 0
    assert figures["real_time_per_core"] == pytest.approx(0.01 * 1e6 / figures["us_batched"])
    assert "trajectories identical" in capsys.readouterr().out


@pytest.mark.slow
def test_the_step_log_figures_replay_the_frames_each_process_received(tmp_path):
    """`uuv bench`'s log-work line: each process's `step_log` entry point replays the frames its log of
    a real fast-kernel run holds as received (ODOMETRY for the controller, the commands for the bridge)
    through its per-step logging, and gives the calls' and the writing's CPU a step."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from uuv.cli.plugins import load
    from uuv.mavlink import lean
    from uuv.runlog.step_log_bench import received_frames

    scenario = load_scenario("paper_bgf", {"run.duration": 0.3, "controller.kernel": "fast"})
    logs = tmp_path / "lean"
    assert _mavlink_runs(scenario, tmp_path, repeats=1, wires=("lean",))["lean"]["exit_code"] == 0
    for process, cls in (("controller", mavlink.MAVLink_odometry_message),
                         ("bridge", mavlink.MAVLink_hil_actuator_controls_message)):
        frames = received_frames(str(logs / f"{process}.mcap"), cls.id, 20)
        assert len(frames) == 20 and {type(lean.decode(f)) for f in frames} == {cls}
        calls, writing = load(process, "step_log")(str(logs / f"{process}.mcap"), steps=20, rounds=1)
        assert 0 < calls < 1e4 and 0 < writing < 1e4, (process, calls, writing)
