"""`uuv bench` (issue 14): every speed figure of the issue measured side by side in one run, with its
target as a ratio. Printed, never asserted: on a shared 2-core machine absolute figures swing by
tens of percent between runs, ratios measured together much less. `uptime` is printed with them.
"""

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from uuv.core.errors import UserError
from uuv.runlog.writer import LOCKSTEP_WRITE_EVERY

from .plugins import load, simulate

WIRES = ("lean", "pymavlink")


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5, check=False).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return "uptime: unavailable"


def _mavlink_runs(scenario, folder: Path, repeats: int, wires=WIRES) -> dict:
    """Per wire, the fastest of `repeats` signed lockstep runs (as `uuv run`: a fresh key, full logs),
    the wires interleaved, with the CPU time both processes used (`cpu_s`, start-up included: on a
    loaded machine wall time measures the scheduler, CPU time the work); each wire's last run is
    kept in `folder`/<wire> (the lean wire's for `load_run`)."""
    from .launcher import launch

    best = {}
    folder.mkdir(parents=True, exist_ok=True)  # the earlier repeats' runs go to temporary folders in it
    for k in range(repeats):
        for wire in wires:
            out = folder / wire if k == repeats - 1 else Path(tempfile.mkdtemp(dir=folder))
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            summary = launch(scenario, out, bridge_args=["--wire", wire], controller_args=["--wire", wire],
                             signing_key=os.urandom(32))
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            summary["cpu_s"] = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
            if summary["exit_code"] != 0:
                raise UserError(f"uuv bench: the MAVLink run ({wire} wire, logs in {out}) failed: "
                                f"{summary['outcome']}; `uuv run` of the same scenario shows why")
            if wire not in best or summary["loop_wall_s"] < best[wire]["loop_wall_s"]:
                best[wire] = summary
    return best


def _wire_costs(seconds: float) -> dict:
    """us per lockstep step of MAVLink coding alone, signed, on each wire: pack an ODOMETRY, split,
    verify and parse it, check the state; the same for the HIL_ACTUATOR_CONTROLS (both processes'
    coding, no sockets). The best of rounds, the wires alternating, so load slows both alike."""
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    from uuv.mavlink import lean, wire
    from uuv.mavlink.link import FrameSplitter
    from uuv.mavlink.signing import Signing

    key, full_scale = os.urandom(32), np.full(6, 1000.0)
    pos, quat, nu = np.array([1.0, 2.0, -3.0]), np.array([0.6, 0.0, 0.0, 0.8]), np.linspace(-0.5, 0.5, 6)
    steps = {}
    for name, coder in (("lean", lean), ("pymavlink", wire)):
        vehicle, controller = (dialect.MAVLink(None, srcSystem=s, srcComponent=1) for s in (1, 255))
        for mav in (vehicle, controller):
            Signing(key).sign_outgoing(mav)
        at_vehicle, at_controller = (FrameSplitter(False, Signing(key), lean=name == "lean") for _ in range(2))

        def step(k, coder=coder, vehicle=vehicle, controller=controller, at_vehicle=at_vehicle,
                 at_controller=at_controller):
            (odometry,), _ = at_controller.feed(bytes(coder.odometry(k, pos, quat, nu).pack(vehicle)))
            velocity = wire.state_from_odometry(odometry)[3]
            command = coder.actuator_controls(k, velocity * 100, full_scale)
            (actuators,), _ = at_vehicle.feed(bytes(command.pack(controller)))
            wire.wrench_from_actuator_controls(actuators, full_scale)
        steps[name] = step
    best, k, end = dict.fromkeys(steps, float("inf")), 0, time.perf_counter() + 2 * seconds
    while time.perf_counter() < end:
        for name, step in steps.items():
            start = time.perf_counter()
            for _ in range(200):
                k += 1
                step(k)
            best[name] = min(best[name], (time.perf_counter() - start) / 200 * 1e6)
    return best


def _start_up(repeats: int) -> float:
    """`uuv run`'s fixed cost: a whole `python -m uuv run` of one step (three interpreters, imports,
    FMU load, attach, closing the logs) less its loop; the best of `repeats`."""
    costs = []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(repeats):
            out, summary = Path(folder, f"run{k}"), Path(folder, f"run{k}.json")
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "uuv", "run", "paper_bgf", "--duration", "0.01", "--out", str(out),
                            "--json", str(summary)], check=True, capture_output=True)
            wall = time.perf_counter() - start
            costs.append(wall - json.loads(summary.read_text())["loop_wall_s"])
    return min(costs)


def _load_run_costs(folder: Path, repeats: int) -> dict:
    """`load_run` of a run folder with today's record-by-record reader (`read_run`) and with the
    chunk cutter (`open_run`), each alone and followed by `metrics` (which decodes what it needs)."""
    from uuv.analysis.metrics import tracking
    from uuv.analysis.runs import PROCESSES, LoggedRun, load_run
    from uuv.runlog.reader import read_run

    def old():
        return LoggedRun(folder, {p: read_run(folder / f"{p}.mcap") for p in PROCESSES}, None)

    figures = {}
    for name, reader in (("old", old), ("new", lambda: load_run(folder))):
        loads, totals = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            run = reader()
            loads.append(time.perf_counter() - start)
            tracking(run)
            totals.append(time.perf_counter() - start)
        figures[name], figures[f"{name}_with_metrics"] = min(loads), min(totals)
    return figures


def bench_speed(scenario_name: str = "paper_bgf", seconds: float = 1.0, repeats: int = 2) -> dict:
    from uuv.mavlink.pingpong import COMMAND_BYTES, STATE_BYTES, round_trips
    from uuv.scenario import load_scenario

    print(f"uuv bench: {scenario_name}, measured in this one run; {_uptime()}")
    scenario = load_scenario(scenario_name)
    steps = round(scenario.run.duration / scenario.run.dt) + 1
    figures = {}

    costs = load("controller", "step_costs")(seconds, kernels=("reference", "fast"))
    figures.update(reference_step_us=costs["bgf"], fast_step_us=costs["bgf_fast"])
    print(f"  control step (BGF, no plant)     : reference {costs['bgf']:6.1f} us, fast {costs['bgf_fast']:6.1f} us: "
          f"{costs['bgf'] / costs['bgf_fast']:5.1f}x cheaper (target >= 8x)")

    trips = np.array(round_trips(2 * seconds)) * 1e6
    figures["ping_pong_us"] = float(np.median(trips))
    print(f"  bare UDP ping-pong (busy-polled) : median {figures['ping_pong_us']:6.1f} us, p99 "
          f"{np.percentile(trips, 99):6.1f} us ({len(trips)} round trips, {STATE_BYTES}/{COMMAND_BYTES}-byte datagrams)")

    fast = scenario.updated({"controller.kernel": "fast"})
    for label, flown, suffix in (("uuv simulate", scenario, ""), ("kernel = fast", fast, "_fast")):
        wall = min(simulate(flown).wall_s for _ in range(repeats))
        figures[f"in_process_step_us{suffix}"] = wall / steps * 1e6
        figures[f"in_process_real_time{suffix}"] = scenario.run.duration / wall
        print(f"  {'in process (' + label + ')':<33}: {wall / steps * 1e6:6.1f} us a step = "
              f"{scenario.run.duration / wall:6.1f}x real time" + (
                  " (the default kernel)" if not suffix else " (target >= 300x)"))
    in_process = figures["in_process_step_us"]

    coding = _wire_costs(seconds)
    figures.update({f"coding_us_{wire}": cost for wire, cost in coding.items()})
    print(f"  MAVLink coding a step, signed    : lean {coding['lean']:6.1f} us, pymavlink {coding['pymavlink']:6.1f} us: "
          f"{coding['pymavlink'] / coding['lean']:4.1f}x cheaper (pack, verify, parse, check: both messages)")

    with tempfile.TemporaryDirectory() as folder:
        runs = _mavlink_runs(scenario, Path(folder), repeats)
        for wire in WIRES:
            loop = runs[wire]["loop_wall_s"] / steps * 1e6
            ratio = loop / (figures["ping_pong_us"] + in_process)
            figures.update({f"mavlink_step_us_{wire}": loop, f"mavlink_ratio_{wire}": ratio})
            print(f"  over MAVLink, signed, {wire:<9} : {loop:6.1f} us a step = "
                  f"{scenario.run.duration / runs[wire]['loop_wall_s']:5.1f}x real time; "
                  f"{ratio:4.2f}x (ping-pong + in-process step) (target <= 2x); round trip median "
                  f"{runs[wire]['round_trip_ms']['median'] * 1e3:6.1f} us")
            figures[f"mavlink_cpu_us_{wire}"] = cpu = runs[wire]["cpu_s"] / steps * 1e6
            print(f"    CPU of both processes          : {cpu:6.1f} us a step (start-up included)")
        print(f"  lean wire against pymavlink's    : {figures['mavlink_step_us_pymavlink'] / figures['mavlink_step_us_lean']:5.2f}x "
              f"cheaper a step by wall time, {figures['mavlink_cpu_us_pymavlink'] / figures['mavlink_cpu_us_lean']:5.2f}x "
              "by CPU time; the same bytes")
        run = _mavlink_runs(fast, Path(folder) / "fast", repeats, wires=("lean",))["lean"]
        loop = figures["mavlink_step_us_fast"] = run["loop_wall_s"] / steps * 1e6
        baseline = figures["ping_pong_us"] + figures["in_process_step_us_fast"]  # the <= 2x's unit
        ratio = figures["mavlink_ratio_fast"] = loop / baseline
        figures["mavlink_cpu_us_fast"] = run["cpu_s"] / steps * 1e6
        print(f"  over MAVLink, kernel = fast, lean: {loop:6.1f} us a step = {scenario.run.duration / run['loop_wall_s']:5.1f}x "
              f"real time (target >= 100x); {ratio:4.2f}x (ping-pong + fast in-process step) (target <= 2x); round trip "
              f"median {run['round_trip_ms']['median'] * 1e3:6.1f} us; CPU of both {figures['mavlink_cpu_us_fast']:6.1f} us a step")
        median = figures["mavlink_step_median_us_fast"] = run["state_interval_ms"]["median"] * 1e3
        print(f"    a step, median (the controller's state interval): {median:6.1f} us = {median / baseline:4.2f}x; the "
              f"mean's {loop - median:.1f} us more is mostly the logs' every-{LOCKSTEP_WRITE_EVERY}-step writes")
        fast_logs = Path(folder) / "fast" / "lean"
        logs = {p: load(p, "step_log")(str(fast_logs / f"{p}.mcap"), rounds=repeats) for p in ("controller", "bridge")}
        figures["step_log_us"] = {p: sum(cost) for p, cost in logs.items()}
        print("    log work a lockstep step      : " + ", ".join(
            f"{p} {sum(cost):5.1f} us (calls {cost[0]:.1f} + idle-time writing {cost[1]:.1f})" for p, cost in logs.items())
            + f"; each process does its own within a step, beside its answer: at the <= 2x step, "
              f"{2 * baseline:.1f} us, it has that step less "
              "its own read-to-send and calls for it")
        reads = _load_run_costs(Path(folder) / "lean", repeats)
    figures["load_run"] = reads
    print(f"  load_run, {scenario.run.duration:.0f}-s run             : old {reads['old']:6.2f} s, new {reads['new']:6.2f} s: "
          f"{reads['old'] / reads['new']:5.1f}x faster (target >= 5x); with the metrics: old {reads['old_with_metrics']:.2f} s, "
          f"new {reads['new_with_metrics']:.2f} s: {reads['old_with_metrics'] / reads['new_with_metrics']:.1f}x")

    figures["start_up_s"] = _start_up(repeats + 1)
    print(f"  uuv run's fixed cost             : {figures['start_up_s']:6.2f} s (three interpreters, imports, FMU "
          "load, attach, closing the logs; target <= 1.0 s)")

    from uuv.sweep.bench import bench_batch  # the batched runner's own benchmark, one scenario of it
    print("  batched, per run-step (uuv bench batch, paper_bgf):")
    figures["batch"] = bench_batch(runs=4, duration=10.0, scenarios=("paper_bgf",), seconds=seconds, repeats=repeats)
    return figures
