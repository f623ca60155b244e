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
