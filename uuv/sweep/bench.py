"""`uuv bench sweep`: the same small sweep flown on 1 and on 2 local workers; `uuv bench batch`: the
cost of a run-step flown alone and batched.

`bench sweep` prints runs per second for each (cluster start-up excluded, printed apart), the
speed-up, and the scheduling overhead per run: the workers' time not spent inside a run, (elapsed x
workers - the runs' own wall times) / runs -- task dispatch, pickling, the first import on each
worker, and the client writing parts.
"""

import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .runner import run_sweep
from .spec import parse_sweep


def bench_sweep(runs: int = 24, duration: float = 10.0, scenario: str = "paper_bgf") -> dict:
    raw = {"sweep": {"scenario": scenario, "runs": runs, "duration": duration, "seed": 1,
                     "metrics": ["rms_position_error_m", "truth_rms_position_error_m"]},
           "axis": [{"key": "controller.initial_estimate", "draw": "uniform", "low": 0.0, "high": 2.0, "size": 18,
                     "scale": "truth"}]}
    sweep = parse_sweep(raw, name="bench")
    print(f"{runs} runs of {scenario}, {duration:g} s of reference each, in process")
    figures = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            r = run_sweep(sweep, Path(out), workers=workers, progress=False)
        rate = r["flown"] / r["elapsed_s"]
        overhead = (r["elapsed_s"] * r["workers"] - r["run_wall_s"]) / r["flown"]
        figures[workers] = {"runs_per_s": rate, "overhead_s": overhead, **r}
        print(f"  {workers} worker{'s' if workers > 1 else ' '}: {rate:6.2f} runs/s ({r['elapsed_s']:.1f} s, "
              f"{r['tasks']} tasks, mean run {r['run_wall_s'] / r['flown']:.3f} s); cluster start {r['setup_s']:.1f} s;"
              f" overhead {overhead * 1e3:.0f} ms per run")
    speedup = figures[2]["runs_per_s"] / figures[1]["runs_per_s"]
    slowdown = (figures[2]["run_wall_s"] / figures[2]["flown"]) / (figures[1]["run_wall_s"] / figures[1]["flown"])
    print(f"  speed-up 2 workers / 1: {speedup:.2f}x (target >= 1.7)")
    print(f"  a run took {slowdown:.2f}x as long with 2 workers as with 1 (the cores are shared: load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores); the best 2 workers could do here is "
          f"{2 / slowdown:.2f}x, so the scheduling keeps {speedup / (2 / slowdown):.0%} of it")
    figures["run_slowdown"] = slowdown
    figures["speedup"] = speedup
    return figures


BATCH_SCENARIOS = ("paper_teb", "paper_bgf", "current_spiral_extended")


def bench_batch(runs: int = 8, duration: float = 20.0, scenarios=BATCH_SCENARIOS, seconds: float = 0.5,
                overrides=None, repeats: int = 1) -> dict:
    """CPU microseconds per run-step (the loops' process time, so other jobs on the machine count
    less than in wall time) of `runs` runs of each scenario with kernel = "fast": flown one by one
    with `simulate`, then all at once with the batched runner; the x real time per core that makes;
    and the floor, the FMU's own C step at h = 10 ms (from long steps, where the call costs nothing).
    `overrides`: scenario keys set in every run (e.g. {"controller.gain_check_every": 10}). `repeats`: the
    batch flown that many times, the cheapest kept, as `uuv bench` keeps its best of each figure (a batch of 4
    runs x 10 s is 40 ms of CPU: one read of it varied 10.8-17.7 us a run-step on a noisy host)."""
    from uuv.cli.plugins import simulate, simulate_batch
    from uuv.scenario import load_scenario
    figures = {}
    print(f"{runs} runs of each scenario, {duration:g} s of reference, kernel = fast; CPU time per run-step")
    for name in scenarios:
        loaded = [load_scenario(name, {"run.duration": duration, "controller.kernel": "fast", "sensors.seed": i + 1,
                                       "current.seed": i + 1, **(overrides or {})}) for i in range(runs)]
        simulate_batch(loaded[:1], duration=0.1)  # the compiled code loaded before the clock starts
        alone = [simulate(s) for s in loaded]
        batched = min((simulate_batch(loaded) for _ in range(repeats)),
                      key=lambda flown: sum(getattr(r, "cpu_s", math.inf) for r in flown))
        failed = [r for r in batched if isinstance(r, Exception)]
        if failed:
            raise RuntimeError(f"{name}: a batched run failed: {failed[0]}")
        dt, steps = loaded[0].run.dt, sum(len(r.time) for r in batched)
        us_alone = sum(r.cpu_s for r in alone) / sum(len(r.time) for r in alone) * 1e6
        us_batch = sum(r.cpu_s for r in batched) / steps * 1e6
        wall_batch = sum(r.wall_s for r in batched) / steps * 1e6
        same = all(np.array_equal(a.true_pos, b.true_pos) for a, b in zip(alone, batched))
        figures[name] = {"us_alone": us_alone, "us_batched": us_batch, "us_batched_wall": wall_batch,
                         "real_time_per_core": dt * 1e6 / us_batch, "identical": same}
        print(f"  {name:<24} alone {us_alone:6.1f} us, batched {us_batch:5.1f} us ({wall_batch:5.1f} us wall): "
              f"{us_alone / us_batch:4.1f}x cheaper, {dt * 1e6 / us_batch:6.0f}x real time per core (target >= 1000)"
              f"; trajectories {'identical' if same else 'DIFFER'}")
    floor = _fmu_step_us(load_scenario(scenarios[0]), seconds)
    figures["fmu_c_us_per_step"] = floor
    print(f"  the floor: the FMU's C step at h = 10 ms (10 RK4 sub-steps), {floor:.1f} us CPU; the rest is the "
          "control step, the sensors and the loop")
    print(f"  load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return figures


def _fmu_step_us(scenario, seconds: float) -> float:
    """CPU us of the FMU's C step at h = 10 ms: 1-s steps (1000 sub-steps of max_step = 1 ms) amortise
    the call, so a hundredth of one is the C code's own cost."""
    from uuv.cli.plugins import load
    with load("bridge", "plant")(scenario) as plant:
        n, start = 0, time.process_time()
        while time.process_time() - start < seconds or n < 3:
            plant.step(1.0)
            n += 1
        return (time.process_time() - start) / n / 100 * 1e6
