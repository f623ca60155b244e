"""Scenario files: shipped ones load, start where their trajectory starts, say which values are ours,
and bad input is refused with an error naming the culprit."""

import math
import re
import tomllib

import numpy as np
import pytest

from controller.node import Controller, trajectory_from
from fmu_src.variables import PAPER_INERTIA, PAPER_LINEAR_DRAG, PAPER_QUADRATIC_DRAG
from uuv.scenario import SCENARIO_DIR, ScenarioError, load_scenario, shipped_scenarios

PAPER_PARAMETERS = np.array(PAPER_INERTIA + PAPER_LINEAR_DRAG + PAPER_QUADRATIC_DRAG)  # a, paper eq. 20
SPIRALS = ("paper_teb", "paper_bgf", "paper_scaling")


def test_the_shipped_scenarios():
    assert set(shipped_scenarios()) >= {*SPIRALS, "station_keeping"}
    laws = {name: load_scenario(name).controller.law for name in shipped_scenarios()}
    assert laws["paper_teb"] == "teb" and laws["paper_bgf"] == laws["paper_scaling"] == "bgf"


@pytest.mark.parametrize("name", SPIRALS)
def test_spiral_scenarios_start_at_rest_exactly_at_the_trajectory_start_pose(name):
    scenario = load_scenario(name)
    start = trajectory_from(scenario).sample(0.0)
    assert scenario.plant.initial_position == tuple(start.pos)
    assert scenario.plant.initial_quaternion == tuple(start.quat)
    values = scenario.fmu_start_values()
    assert [values[n] for n in ("u", "v", "w", "p", "q", "r")] == [0.0] * 6


def test_paper_values_of_the_paper_scenarios():
    teb, bgf, scaling = (load_scenario(n) for n in SPIRALS)
    assert np.array_equal(bgf.plant.parameters, PAPER_PARAMETERS)  # the FMU defaults are the paper's a
    assert teb.controller.gamma == 50.0 and teb.controller.estimate0(PAPER_PARAMETERS) == (0.0,) * 18
    c = bgf.controller
    assert (c.P0, c.lambda0, c.k0) == (0.001, 10.0, 10000.0)
    assert (bgf.trajectory.x_m, bgf.trajectory.y_m, bgf.trajectory.b) == (10.0, 10.0, 2.0)
    assert bgf.actuators.tau_max == (1e6,) * 6 and not bgf.scaling.enabled
    assert scaling.actuators.tau_max[0] == 500.0 and scaling.scaling.enabled
    assert np.allclose(scaling.controller.estimate0(PAPER_PARAMETERS), PAPER_PARAMETERS / 4)
    assert scaling.trajectory == bgf.trajectory and scaling.run.duration == bgf.run.duration


@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_value_in_a_shipped_file_says_whose_choice_it_is(name):
    """Every key of [controller], [trajectory], [scaling], [run] carries a [paper] or [ours] comment,
    except the switches that only say which law or trajectory (law, kind, attitude, enabled)."""
    section, untagged = None, []
    for line in (SCENARIO_DIR / f"{name}.toml").read_text().splitlines():
        if header := re.match(r"\[(\w+)\]", line):
            section = header.group(1)
        elif (key := re.match(r"(\w+)\s*=", line)) and section in ("controller", "trajectory", "scaling", "run"):
            if key.group(1) not in ("law", "kind", "attitude", "enabled") and not re.search(r"#.*\[(paper|ours)", line):
                untagged.append(f"[{section}] {key.group(1)}")
    assert not untagged, f"{name}: no [paper]/[ours] comment on {untagged}"


def test_a_path_works_wherever_a_name_does(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text((SCENARIO_DIR / "station_keeping.toml").read_text())
    by_path, by_name = load_scenario(str(path)), load_scenario("station_keeping")
    assert by_path.name == "mine" and by_path.trajectory == by_name.trajectory
    assert Controller(path).scenario.trajectory == Controller("station_keeping").scenario.trajectory
    assert Controller(by_name).scenario is by_name


def test_overrides_are_checked_like_the_file():
    scenario = load_scenario("paper_bgf", {"run.dt": 0.005, "controller.law": "teb"})
    assert scenario.run.dt == 0.005 and scenario.controller.law == "teb"
    assert scenario.updated({"run.duration": 3}).run.duration == 3.0
    with pytest.raises(ScenarioError, match=r"\[run\] dt: -1.0 is out of range, must be > 0"):
        scenario.updated({"run.dt": -1})


def write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, message", [
    ("[controller]\nlaw = 'bgf'\nlamda0 = 5\n", r"\[controller\]: unknown key 'lamda0' \(did you mean 'lambda0'\?\)"),
    ("[contoller]\nlaw = 'bgf'\n", r"unknown key 'contoller' \(did you mean 'controller'\?\)"),
    ("[controller]\nlaw = 'pid'\n", r"\[controller\] law: 'pid' is not one of known, teb, bgf"),
    ("[controller]\ngamma = 'fifty'\n", r"\[controller\] gamma: expected a number \(got 'fifty'\)"),
    ("[controller]\nK_D = [1, 2, 3]\n", r"\[controller\] K_D: expected a list of 6 numbers"),
    ("[controller]\nk0 = 0\n", r"\[controller\] k0: 0.0 is out of range, must be > 0"),
    ("[controller]\ngain_check_every = 0\n", r"\[controller\] gain_check_every: 0 is out of range, must be >= 1"),
    ("[controller]\ngain_check_every = 2.5\n", r"\[controller\] gain_check_every: expected an integer"),
    ("[controller]\nlambda0 = 200\n", r"lambda0 \* \[run\] dt = 2 must be <= 1"),
    ("[controller]\ninitial_estimate = [1, 2]\n", r"initial_estimate: expected a number or expected a list of 18"),
    ("[scaling]\nenabled = 1\n", r"\[scaling\] enabled: expected true or false"),
    ("[scaling]\nspeed_up_below = 0.95\n", r"speed_up_below: 0.95 must be < slow_down_above \(0.9\)"),
    ("[trajectory]\nkind = 'circle'\n", r"kind: 'circle' is not one of spiral, station_keeping"),
    ("[trajectory]\nkind = 'station_keeping'\nx_m = 3\n", r"\(kind = 'station_keeping'\): unknown key 'x_m'"),
    ("[plant]\nM_X = -5\n", r"\[plant\] M_X: -5.0 is out of range, must be > 0"),
    ("[plant]\nDq_N = -1\n", r"\[plant\] Dq_N: -1.0 is out of range, must be >= 0"),
    ("[plant]\nM_Q = 5\n", r"\[plant\]: unknown key 'M_Q' \(did you mean 'M_[A-Z]'\?\)"),
    ("[plant]\ntauMax_X = 500\n", r"\[plant\] tauMax_X: actuator limits go in \[actuators\] tau_max"),
    ("[plant]\ninitial_quaternion = [1, 1, 0, 0]\n", r"initial_quaternion: norm 1.414\d* is not 1"),
    ("[plant]\ninitial_yaw_deg = 3\ninitial_quaternion = [1, 0, 0, 0]\n", r"initial_yaw_deg or initial_quaternion"),
    ("[actuators]\ntau_max = [500, 1, 1, 1, 1, 1]\nfull_scale = [400, 1, 1, 1, 1, 1]\n", r"full_scale: every axis"),
    ("[run]\ndt = nan\n", r"\[run\] dt: expected a finite number"),
    ("[run\n", r"not valid TOML"),
])
def test_bad_input_names_the_culprit(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, text))


def test_unknown_scenario_name_or_missing_file():
    with pytest.raises(ScenarioError, match=r"no shipped scenario 'paper_bfg' \(did you mean 'paper_bgf'\?\)"):
        load_scenario("paper_bfg")
    with pytest.raises(ScenarioError, match="no scenario file"):
        load_scenario("/nonexistent/x.toml")


def test_fmu_start_values_carry_the_plant_limits_and_pose(tmp_path):
    scenario = load_scenario(write(tmp_path, "[plant]\nM_X = 300\ncurrent_E = -1.5\ninitial_yaw_deg = 370\n"
                                             "[actuators]\ntau_max = [500, 2, 3, 4, 5, 6]\n"))
    values = scenario.fmu_start_values()
    assert values["M_X"] == 300.0 and values["current_E"] == -1.5 and values["tauMax_X"] == 500.0
    assert values["quat_w"] == pytest.approx(np.cos(np.radians(185)))  # the unwrapped heading: q(370 deg) = -q(10 deg)
    assert scenario.plant.parameters[0] == 300.0 and scenario.full_scale == (500.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert tomllib.loads((SCENARIO_DIR / "paper_bgf.toml").read_text())  # shipped files are plain TOML
    written = load_scenario(write(tmp_path, "[plant]\ninitial_quaternion = [0.7071, 0, 0, 0.7071]\n"))
    assert math.hypot(*written.plant.initial_quaternion) == pytest.approx(1.0, abs=1e-15)  # normalised
