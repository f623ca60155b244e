"""Many closed-loop runs flown at once in one process (issue 14.5): `simulate_batch(scenarios, plants)`.

Each run is what `closed_loop.simulate` flies with `kernel = "fast"` -- the same sensors, current,
control step and FMU, in the same order, so the same bits -- but the step of every run is taken in
one compiled loop (`_batch_kernel.fly_chunk`): the fast kernel called from compiled code, the FMU's
fmi2SetReal / fmi2DoStep / fmi2GetReal called by address (`Plant.c_step`, `uuv.core.native.c_call`), the sensors and the current
transliterated. Python comes back once per chunk of steps to draw the random numbers (the models' own
numpy generators, in their order). The loop writes each run's rows, truth and allocation straight
into arrays that hold its whole run (a scaled run's grow when it outlasts its duration): keeping
each chunk's rows as copies and joining them was ~0.5 us a run-step (fresh pages, two copies).
Why batched: one run alone pays 10-30 us of Python a step around its 5-18 us of arithmetic
(measured: `uuv bench batch`).

The plant is anything with `c_step()`, `time`, `messages` and `failure(function, status, mark)`
(bridge.plant.Plant), so this module never touches fmpy. In thruster mode the kernel allocates and the
loop writes the thrusters' commands (clamped to -1..1 as `Plant.set_thrust_commands` does); each step's
allocation is kept as `simulate` keeps it (`closed_loop.THRUSTER_SERIES`).
"""

import time

import numpy as np

from uuv.core.disturbance import current_from
from uuv.core.errors import UserError
from uuv.core.sensors import sensors_from
from uuv.scenario import load_scenario

from .closed_loop import THRUSTER_SERIES, TRUTH, Run
from .fast import (
    A_COMMAND,
    A_REQUESTED,
    A_THRUST,
    I_ALLOCATE,
    row_length,
    series_from_rows,
)
from .node import Controller

CHUNK = 500  # steps between the loop's returns to Python: 5 s at dt = 10 ms


class BatchError(UserError):
    """Runs the batched runner cannot fly together (named in the message)."""


def _fresh_samples(k0: int, steps: int, latency: int, period: int) -> int:
    """How many of steps k0 .. k0 + steps - 1 take a new sample (`sensors.Sensor.update`): k = 0, and
    every k > latency with (k - latency) divisible by period."""
    first = max(k0, latency + 1)
    count = int(k0 == 0)
    if first < k0 + steps:
        count += (k0 + steps - 1 - latency) // period - (first - 1 - latency) // period
    return count


def _typed(arrays):
    from numba.typed import List
    typed = List()
    for a in arrays:
        typed.append(a)
    return typed


def simulate_batch(scenarios, plants, duration: float | None = None, chunk: int = CHUNK) -> list:
    """Fly every scenario with its plant (each already at its scenario's initial state), all at once;
    a `Run` per scenario as `simulate` returns it with kernel = "fast" (whatever the scenario's
    kernel), or the exception its run raised (its controller's or its plant's), in order."""
    if len(plants) != len(scenarios):
        raise BatchError(f"simulate_batch: {len(scenarios)} scenarios but {len(plants)} plants")
    results, flying = [None] * len(scenarios), []
    for i, scenario in enumerate(scenarios):
        try:  # what simulate would raise before its first step is this run's result
            scenario = load_scenario(scenario, {"run.duration": duration} if duration is not None else None)
            if scenario.controller.kernel != "fast":
                scenario = scenario.updated({"controller.kernel": "fast"})
            flying.append((i, scenario, Controller(scenario), plants[i]))
        except Exception as e:
            results[i] = e
    if flying:
        indices, scenarios, controllers, chosen = zip(*flying)
        for i, result in zip(indices, _fly(scenarios, controllers, chosen, chunk)):
            results[i] = result
    return results


def _fly(scenarios, controllers, plants, chunk: int) -> list:
    """simulate_batch for runs whose controllers are built: the loop, chunk by chunk."""
    from . import _batch_kernel as bk  # numba, compiled or loaded from the cache
    R = len(scenarios)
    laws = [c._fast for c in controllers]
    raw = [p.c_step() for p in plants]
    address = {(r.set_real, r.do_step, r.get_real) for r in raw}
    if len(address) != 1:
        raise BatchError("simulate_batch: the plants are not all instances of one loaded FMU")
    set_real, do_step, get_real = address.pop()
    oceans = [current_from(s) for s in scenarios]
    suites = [sensors_from(s) for s in scenarios]

    law_lists = [_typed(arrays) for arrays in zip(*(law._arrays for law in laws))]
    vr_taus, taus, currents, outputs = (_typed(getattr(x, name) for x in raw)
                                        for name in ("vr_tau", "tau", "current", "outputs"))
    fmu = np.array([x.component for x in raw], dtype=np.uint64)
    fmu_time = np.array([p.time for p in plants], dtype=float)
    dt = np.array([s.run.dt for s in scenarios])
    run_duration = np.array([s.run.duration for s in scenarios])
    time_limit = np.array([s.run.time_limit for s in scenarios])
    status, code = np.zeros(R, dtype=np.int64), np.zeros(R, dtype=np.int64)
    refused, done = np.zeros((R, 13)), np.zeros(R, dtype=np.int64)
    # each run's series, written by the loop where they stay: room for its whole run when unscaled
    capacity = [chunk * -(-(int(s.run.duration / s.run.dt) + 2) // chunk) for s in scenarios]
    rows = _typed(np.zeros((c, row_length(law.n))) for c, law in zip(capacity, laws))
    truth = _typed(np.zeros((c, bk.TRUTH_WIDTH)) for c in capacity)
    allocated = _typed(np.zeros((c if law.ci[I_ALLOCATE] else 0,) + law.allocation.shape)  # thruster mode: each
                       for c, law in zip(capacity, laws))                                   # step's table
    varying = np.array([o.varying for o in oceans])
    mean = np.array([o.mean for o in oceans])
    phi = np.array([o.phi for o in oceans])
    drive = np.array([o.drive for o in oceans])
    current = np.array([o.value for o in oceans])
    perfect = np.array([s.perfect for s in suites])
    sensors = [s.sensors for s in suites]
    sigma = np.array([[q.sigma for q in s] for s in sensors], dtype=float)
    period = np.array([[q.period for q in s] for s in sensors], dtype=np.int64)
    latency = np.array([[q.latency for q in s] for s in sensors], dtype=np.int64)
    walk = np.array([[q.walk for q in s] for s in sensors], dtype=float)
    bias = np.zeros((R, 4, 3))
    cursor = np.zeros((R, 4), dtype=np.int64)
    held = np.zeros((R, 13))
    ring = np.zeros((R, 1 + int(latency.max()), 13))
    vr_current, vr_out = raw[0].vr_current, raw[0].vr_out
    functions = (set_real, do_step, get_real)  # addresses: `uuv.core.native.c_call`

    flown = np.zeros(R, dtype=np.int64)
    marks = [0] * R
    current_draws, sensor_draws = np.zeros((R, chunk, 3)), np.zeros((R, 4, 1, 6))
    start, cpu_start = time.perf_counter(), time.process_time()
    k0 = 0
    while (status == bk.RUNNING).any():
        running = np.flatnonzero(status == bk.RUNNING)
        counts = np.array([[_fresh_samples(k0, chunk, latency[r, j], period[r, j]) for j in range(4)] for r in range(R)])
        if counts.max() > sensor_draws.shape[2]:
            sensor_draws = np.zeros((R, 4, int(counts.max()), 6))
        for r in running:
            if capacity[r] < k0 + chunk:  # a scaled run past its duration's room: twice the room
                capacity[r] = max(2 * capacity[r], k0 + chunk)
                for series in (rows, truth, allocated):
                    grown = np.zeros((capacity[r] if len(series[r]) else 0,) + series[r].shape[1:])
                    grown[:len(series[r])] = series[r]
                    series[r] = grown
            if varying[r]:
                current_draws[r] = oceans[r].rng.standard_normal((chunk, 3))
            if not perfect[r]:
                for j, q in enumerate(sensors[r]):
                    sensor_draws[r, j, :counts[r, j]] = q.rng.standard_normal((counts[r, j], 6))
            marks[r] = len(plants[r].messages)
        cursor[:] = 0
        bk.fly_chunk(chunk, k0, *functions, fmu, vr_taus, vr_current, vr_out, taus, currents, outputs, fmu_time, dt,
                     run_duration, time_limit, *law_lists, status, code, refused, done, rows, truth, allocated, varying, mean,
                     phi, drive, current, current_draws, perfect, ring, sigma, period, latency, walk, bias,
                     sensor_draws, cursor, held)
        flown += done
        k0 += chunk
    wall_s, cpu_s = time.perf_counter() - start, time.process_time() - cpu_start
    for plant, t in zip(plants, fmu_time):
        plant.time = float(t)

    share = flown / max(1, flown.sum())
    return [_outcome(bk, scenarios[r], controllers[r], plants[r], int(status[r]), int(code[r]), refused[r], marks[r],
                     rows[r][:flown[r]], truth[r][:flown[r]], allocated[r][:flown[r]], wall_s * share[r],
                     cpu_s * share[r])
            for r in range(R)]


def _outcome(bk, scenario, controller, plant, status, code, refused, mark, rows, truth, allocated, wall_s, cpu_s):
    """One run's `Run` from its recorded steps, or the exception `simulate` would have raised where it stopped."""
    if status == bk.CONTROL_FAILED:
        t = len(rows) * scenario.run.dt  # the step refused: the first not recorded
        return controller.fast_failure(t, refused[0:3], refused[3:7], refused[7:13], code)
    if status == bk.PLANT_FAILED:
        call, fmi_status = divmod(code, 8)
        return plant.failure(("fmi2SetReal", "fmi2SetReal", "fmi2DoStep", "fmi2GetReal")[call], fmi_status, mark)
    series = series_from_rows(rows, controller.n_parameters)
    for name, at in zip(TRUTH, (slice(0, 3), slice(3, 7), slice(7, 13), slice(13, 16))):
        series[name] = truth[:, at].copy()
    if controller.allocator is not None:
        for name, column in zip(THRUSTER_SERIES, (A_REQUESTED, A_THRUST, A_COMMAND)):
            series[name] = allocated[:, :, column].copy()
    return Run(scenario.name, scenario.controller.law, scenario.run.dt, wall_s, series, cpu_s=cpu_s)
