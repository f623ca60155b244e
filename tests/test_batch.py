"""The batched runner (issue 14.5, controller/batch.py): many runs in one compiled loop, each the run
`simulate` flies alone with kernel = "fast" -- bit for bit, so a sweep's table is the same batched or
not -- with the real FMU, sensors and currents."""

import subprocess
import sys

import numpy as np
import pytest

from bridge.plant import plant_from_scenario
from controller.batch import _fresh_samples, simulate_batch
from controller.closed_loop import simulate
from uuv.core.sensors import Sensor
from uuv.scenario import load_scenario
from uuv.sweep.runner import local_cluster, run_sweep
from uuv.sweep.spec import parse_sweep
from uuv.sweep.table import NOT_COMPARED, ResultsTable

pytest.importorskip("numba")

# Varied on purpose: two laws, 18 and 23 parameters, scaling (runs of different lengths), two dt,
# perfect and imperfect sensors, constant and varying currents, the navigation filter, the attitude filter
# (as shipped) and the attitude prediction in its place, the filter's acceleration bias (12 states beside 9).
VARIED = [
    ("paper_bgf", {"run.duration": 4.0}),
    ("paper_teb", {"run.duration": 4.0, "run.dt": 0.02}),
    ("paper_scaling", {"run.duration": 3.0}),
    ("station_keeping", {"run.duration": 4.0}),
    ("current_spiral", {"run.duration": 4.0, "sensors.seed": 3}),
    ("current_spiral_extended", {"run.duration": 4.0}),
    ("current_spiral_extended", {"run.duration": 4.0, "navigation.attitude_filter": False,
                                 "navigation.attitude_prediction": True}),
    ("current_spiral_extended", {"run.duration": 4.0, "sensors.seed": 7, "current.seed": 8,
                                 "current.mean": [0.1, -0.3, 0.0], "controller.initial_estimate": 1.0}),
    ("current_spiral_extended", {"run.duration": 4.0, "navigation.acceleration_bias": True}),
]


def _scenarios():
    return [load_scenario(name, {**over, "controller.kernel": "fast"}) for name, over in VARIED]


def _alone(scenario):
    with plant_from_scenario(scenario) as plant:
        return simulate(scenario, plant)


@pytest.fixture(scope="module")
def batched():
    scenarios = _scenarios()
    plants = [plant_from_scenario(s) for s in scenarios]
    try:  # a chunk of 37 steps: every sensor's sample period and latency straddles chunk ends
        return scenarios, simulate_batch(scenarios, plants, chunk=37)
    finally:
        for p in plants:
            p.close()


@pytest.mark.slow
def test_each_batched_run_is_the_run_flown_alone(batched):
    scenarios, runs = batched
    for scenario, run in zip(scenarios, runs):
        alone = _alone(scenario)
        assert run.series.keys() == alone.series.keys()
        assert len(run.time) == len(alone.time) > 100
        assert np.abs(run.true_pos - alone.true_pos).max() <= 1e-9  # the issue's bound ...
        for name, values in alone.series.items():  # ... and in fact the same bits, every series
            assert np.array_equal(run.series[name], values), (scenario.name, name)
        assert {**run.summary(), "wall_s": 0} == {**alone.summary(), "wall_s": 0}


def test_a_scaled_run_outlasting_its_room_is_still_the_run_flown_alone(batched):
    """The loop writes a run's rows into arrays sized for its duration; the scaled run slows and
    flies past that, so its arrays grew mid-run (compared to the bit in the test above)."""
    scenarios, runs = batched
    scaled = VARIED.index(("paper_scaling", {"run.duration": 3.0}))
    room = int(scenarios[scaled].run.duration / scenarios[scaled].run.dt) + 2
    assert len(runs[scaled].time) > room + 37  # past the first room, rounded up to the chunk of 37


def test_the_runs_really_differ(batched):
    """Not one run seven times: the varied scenarios fly varied trajectories and lengths."""
    _, runs = batched
    assert len({len(r.time) for r in runs}) >= 3
    ends = [tuple(np.round(r.true_pos[-1], 6)) for r in runs]
    assert len(set(ends)) == len(ends)


def test_a_reference_kernel_scenario_flies_the_fast_kernel():
    """The batch has one kernel: the run equals `simulate` with kernel = "fast", within 1e-9 m of the reference."""
    reference = load_scenario("paper_bgf", {"run.duration": 3.0})
    fast = reference.updated({"controller.kernel": "fast"})
    with plant_from_scenario(reference) as plant:
        run, = simulate_batch([reference], [plant])
    assert np.array_equal(run.true_pos, _alone(fast).true_pos)
    assert np.abs(run.true_pos - _alone(reference).true_pos).max() <= 1e-9


def test_a_failing_run_is_its_error_and_the_others_fly():
    bad = load_scenario("paper_bgf", {"run.duration": 2.0, "plant.max_step": 1e-10, "controller.kernel": "fast"})
    good = load_scenario("paper_bgf", {"run.duration": 2.0, "controller.kernel": "fast"})
    with pytest.raises(Exception) as alone:
        _alone(bad)
    plants = [plant_from_scenario(s) for s in (good, bad, good)]
    try:
        first, failed, last = simulate_batch([good, bad, good], plants)
    finally:
        for p in plants:
            p.close()
    assert type(failed) is alone.type and str(failed) == str(alone.value)
    assert "too many sub-steps" in str(failed)
    assert np.array_equal(first.true_pos, last.true_pos)
    assert np.array_equal(first.true_pos, _alone(good).true_pos)


def test_thruster_mode_runs_fly_batched_as_alone_beside_wrench_runs():
    """Thruster mode batched (the kernel allocates, the loop writes the eight commands): each run the
    run flown alone to the bit, the allocation's series included, beside a wrench-mode run; the
    scaled Heavy saturates its thrusters (its commands reach full scale)."""
    scenarios = [load_scenario(name, {"run.duration": 3.0, "controller.kernel": "fast", **over}) for name, over in
                 (("bluerov2_heavy_scaling", {}), ("paper_bgf", {}),
                  ("bluerov2_heavy", {"controller.initial_estimate": 1.0, "plant.initial_position": [0.5, 0.3, 0.2]}))]
    plants = [plant_from_scenario(s) for s in scenarios]
    try:
        runs = simulate_batch(scenarios, plants, chunk=37)
    finally:
        for p in plants:
            p.close()
    for scenario, run in zip(scenarios, runs):
        alone = _alone(scenario)
        assert run.series.keys() == alone.series.keys()
        for name, values in alone.series.items():
            assert np.array_equal(run.series[name], values), (scenario.name, name)
    heavy, wrench, _ = runs
    assert heavy.command.shape == (len(heavy.time), 8) and "command" not in wrench.series
    assert heavy.margin.max() > 1.0 and np.abs(heavy.command).max() == 1.0


@pytest.mark.parametrize("latency", [0, 1, 2, 5, 10])
@pytest.mark.parametrize("period", [1, 2, 3, 20])
def test_fresh_sample_counts_are_the_sensors_own(latency, period):
    """The draws per chunk: counted by Sensor.update itself, step by step."""

    class Config:
        sigma, bias_walk = 0.0, 0.0
        rate = 1.0 / (period * 0.01)
        latency = 0.0

    Config.latency = latency * 0.01
    sensor = Sensor(Config, 0.01, np.random.default_rng(0))
    assert (sensor.period, sensor.latency) == (period, latency)
    fresh = []
    for k in range(200):
        sensor.update(k, [np.zeros(3)] * (latency + 1), lambda state: state, lambda x, e: x)
        fresh.append(sensor.fresh)
    for k0, steps in ((0, 1), (0, 37), (37, 37), (5, 1), (150, 50), (3, 17)):
        assert _fresh_samples(k0, steps, latency, period) == sum(fresh[k0:k0 + steps])


SWEEP = {"sweep": {"scenario": "current_spiral_extended", "runs": 6, "seed": 3, "duration": 2.0},  # every metric
         "set": {"controller.kernel": "fast"},
         "axis": [{"key": "controller.initial_estimate", "draw": "uniform", "low": 0.0, "high": 2.0, "size": 18,
                   "scale": "truth"},
                  {"key": "current.mean", "draw": "polar", "low": 0.0, "high": 0.5},
                  {"key": "sensors.seed", "draw": "index", "start": 1},
                  {"key": "plant.max_step", "values": [1e-3, 1e-10]}]}  # the second: every run fails


@pytest.mark.slow
def test_a_sweep_table_is_the_same_batched_or_not(tmp_path, batched):
    """`batched` first: its loop compiled here, in the cache the two workers load (cold, each compiled it)."""
    from dask.distributed import Client
    tables = {}
    with local_cluster(2) as cluster, Client(cluster) as client:
        for batch in (1, 4):
            sweep = parse_sweep({**SWEEP, "sweep": {**SWEEP["sweep"], "batch": batch}}, name="batched")
            result = run_sweep(sweep, tmp_path / str(batch), client=client, progress=False)
            assert result["flown"] == 12 and result["tasks"] == 12 // batch
            table = ResultsTable(tmp_path / str(batch)).read()
            tables[batch] = table.drop_columns(list(NOT_COMPARED)).sort_by("run_id")
    assert tables[1].equals(tables[4])
    rows = tables[4].to_pylist()
    assert sum(r["status"] == "ok" for r in rows) == 6
    assert all("too many sub-steps" in r["error"] for r in rows if r["status"] != "ok")
    assert len({r["truth_rms_position_error_m"] for r in rows if r["status"] == "ok"}) == 6


def test_a_fast_sweep_without_numba_is_one_line(tmp_path):
    code = ("import sys; sys.modules['numba'] = None\n"
            "from uuv.cli.main import main\n"
            f"sys.exit(main(['sweep', 'monte_carlo_bgf', '--runs', '2', '--out', {str(tmp_path / 'out')!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert len(lines) == 1 and "needs numba" in lines[0] and "uuv-cosim[fast]" in lines[0]
    assert not (tmp_path / "out").exists()
