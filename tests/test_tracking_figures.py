"""The controller's summary from running figures equals the one from every state, bit for bit
(issue 11, item 8: memory flat, figures unchanged), for each shipped scenario."""

import subprocess
import sys

import numpy as np
import pytest

from controller.closed_loop import simulate
from uuv.core.metrics import TrackingFigures
from uuv.mavlink.timing import Intervals, Samples, spread
from uuv.scenario import load_scenario, shipped_scenarios


def _compare(name, overrides=None):
    from bridge.plant import plant_from_scenario
    scenario = load_scenario(name, overrides)
    figures = TrackingFigures(block=700)  # several spills to the file, and a partial block at the end

    def add(controller):
        s = controller.state
        figures.add(time=s.time, pos_error=s.pos_error, attitude_error=s.attitude_error,
                    tau_requested=s.tau_requested, tau_applied=s.tau_applied, margin=s.margin, sigma=s.sigma,
                    sigma_dot=s.sigma_dot, a_hat=s.a_hat)

    with plant_from_scenario(scenario) as plant:
        run = simulate(scenario, plant, on_step=add)
    whole = run.summary()
    running = figures.summary()
    assert running == {k: v for k, v in whole.items() if k in running}  # == on floats: bit for bit
    assert list(running) == [k for k in whole if k in running]  # and in the same order
    assert running["steps"] > 1000


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_scenarios())
def test_running_figures_equal_the_whole_run_figures_exactly(built_fmu, name):
    _compare(name, {"run.duration": 12.0})


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_scenarios())
def test_running_figures_equal_the_whole_run_figures_exactly_over_the_shipped_runs(built_fmu, name):
    """The whole runs (60,000 steps for the 600-s ones: many spills, numpy's pairwise sums deep) on the
    fast kernel (thruster mode included, it allocates too): TrackingFigures sees only the states, and the
    reference's states pass the test above. Measured at a load average of 2.2: the nine 95 -> 39 s,
    [current_spiral_extended] 48 -> 10 s."""
    pytest.importorskip("numba")
    _compare(name, {"controller.kernel": "fast"})


def test_bounded_samples_give_the_list_figures_until_full_and_stay_bounded():
    rng = np.random.default_rng(3)
    values = rng.exponential(1e-3, 5000).tolist()
    samples = Samples(capacity=10_000)
    for v in values:
        samples.append(v)
    assert spread(samples) == spread(values)
    times = np.cumsum(values).tolist()
    intervals = Intervals()
    for t in times:
        intervals.append(t)
    assert spread(intervals) == spread(np.diff(times))
    small = Samples(capacity=100)
    for v in values:
        small.append(v)
    assert len(small.reservoir) == 100 and small.count == 5000 and spread(small)["max"] == max(values) * 1e3


def test_the_spread_is_numpys_median_and_percentile_without_loading_numpy_ma(tmp_path):
    """Start-up (issue 14, part 3): np.median and np.percentile import numpy.ma (their masked-array
    check), ~30 ms at the end of every run in each process. `spread` computes the same figures
    from the sorted values by their arithmetic: equal to the last bit, ties and even lengths too."""
    rng = np.random.default_rng(7)
    for n in [*range(1, 60), 99, 100, 101, 999, 1000, 1001, 20_000]:
        for values in (rng.exponential(1e-3, n), rng.integers(0, 4, n) * 1e-3):
            ms = values * 1e3
            assert spread(values) == {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                                      "max": float(ms.max())}, n
    code = ("import sys\nfrom uuv.mavlink.timing import spread\nspread([1e-3, 2e-3, 4e-3, 5e-3])\n"
            "assert 'numpy.ma' not in sys.modules, 'numpy.ma was imported'")
    child = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, cwd=tmp_path)
    assert child.returncode == 0, child.stderr
