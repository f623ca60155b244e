"""The `uuv` command line: one entry point, one sub-command per job."""

import argparse
import json
import sys
from pathlib import Path

from fmu_src.variables import MODEL_IDENTIFIER

from . import checks, paths


def _fmu_build(args) -> int:
    from fmu_src.build import build_fmu
    if Path(args.output).is_dir():
        paths.output_dir(args.output, "-o")
    else:
        paths.output_file(args.output, "-o")
    path = build_fmu(args.output, fmi=args.fmi, platforms=args.platforms)
    print(f"wrote {path}")
    return 0


def _bench_fmu(args) -> int:
    from .bench import bench_fmu
    bench_fmu(seconds=args.seconds)
    return 0


def _scenario(args):
    from uuv.scenario import load_scenario
    return load_scenario(args.scenario, {"run.duration": args.duration} if args.duration is not None else None)


def _write_json(path, summary: dict) -> None:
    if path:
        paths.write_text(path, json.dumps(summary, indent=2), "the summary")
        print(f"wrote {path}")


def _simulate(args) -> int:
    from .plugins import simulate
    scenario = _scenario(args)
    if args.kernel:
        scenario = scenario.updated({"controller.kernel": args.kernel})
    if args.json:
        paths.output_file(args.json, "--json", inputs=[scenario.source])
    summary = simulate(scenario).summary()
    _print_summary(summary)
    from .launcher import time_limit_note
    if note := time_limit_note(scenario, summary):
        print(f"  note: {note}")
    _write_json(args.json, summary)
    return 0


def _rate(args) -> float:
    return 1.0 if args.rate is None else args.rate


def _signing(args):
    """The Signing of `uuv bridge` / `uuv controller`: `--signing-key FILE` (its replay window kept in
    the cache), or the fresh key `uuv run` hands over on an inherited pipe; None: unsigned."""
    import os

    from uuv.mavlink.handover import KEY_FD_ENV
    from uuv.mavlink.signing import (
        ReplayWindow,
        Signing,
        SigningError,
        load_key,
        read_key_fd,
    )
    handed = os.environ.pop(KEY_FD_ENV, None)  # read once; never passed on to what we start
    if args.signing_key:
        key = load_key(args.signing_key)
        window = ReplayWindow(key)
    elif handed is not None:
        if not handed.isdigit():
            raise SigningError(f"{KEY_FD_ENV}={handed!r}: not a file descriptor")
        key, window = read_key_fd(int(handed)), None  # a key for one run: nothing to replay it into
    else:
        return None
    return Signing(key, allow_unsigned_heartbeat=args.allow_unsigned_heartbeat, window=window)


def _live_serve(args, command: str):
    """(host, port) of the live view of `uuv run` / `uuv bridge`, None without --live; warns beyond loopback."""
    from uuv.runlog.live import DEFAULT_HOST, DEFAULT_PORT, exposure_warning
    if not args.live:
        return None
    host = DEFAULT_HOST if args.live_host is None else args.live_host
    if warning := exposure_warning(host):
        print(f"uuv {command}: warning: {warning}", file=sys.stderr)
    return host, DEFAULT_PORT if args.live_port is None else args.live_port


def _process_outputs(args, scenario) -> None:
    """--log and --summary of `uuv bridge` / `uuv controller`: files, not the scenario, not each other."""
    paths.output_file(args.log, "--log", inputs=[scenario.source])
    if args.summary:
        paths.output_file(args.summary, "--summary", inputs=[scenario.source, args.log])


def _bridge(args) -> int:
    from uuv.runlog.live import process_view
    with process_view("bridge", forward=args.live_forward, serve=_live_serve(args, "bridge"),
                      full_rate=args.live_full_rate):
        return _bridge_process(args)


def _bridge_process(args) -> int:
    import os

    from uuv.mavlink.handover import LISTEN_FD_ENV
    from uuv.mavlink.link import take_handed_socket

    from .plugins import load
    if (handed := os.environ.pop(LISTEN_FD_ENV, None)) is not None:  # never passed on to what we start
        take_handed_socket(handed)
    scenario = _scenario(args)
    _process_outputs(args, scenario)
    return load("bridge", "process")(scenario, args.mavlink, args.log, summary_path=args.summary,
                                     command_timeout=args.command_timeout, connect_timeout=args.connect_timeout,
                                     failsafe_exit=args.failsafe_exit, realtime=args.realtime, rate=_rate(args),
                                     signing=_signing(args), profile=args.profile, wire=args.wire)


def _controller(args) -> int:
    from uuv.runlog.live import process_view
    with process_view("controller", forward=args.live_forward, full_rate=args.live_full_rate):
        return _controller_process(args)


def _controller_process(args) -> int:
    from .plugins import load
    scenario = _scenario(args)
    _process_outputs(args, scenario)
    return load("controller", "process")(scenario, args.mavlink, args.log, summary_path=args.summary,
                           state_timeout=args.state_timeout, connect_timeout=args.connect_timeout,
                           signing=_signing(args), profile=args.profile, wire=args.wire)


def _run(args) -> int:
    from uuv.scenario import load_scenario

    from .launcher import default_run_dir, launch
    _scenario(args)  # checked with --duration here, once; the processes get the file and --duration
    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else default_run_dir(scenario)
    common = _signing_arguments(args) + ["--profile", args.profile]
    fresh = None if args.no_signing or args.signing_key else _fresh_key()
    json_path = _run_outputs(args, scenario, out)
    from uuv.runlog.live import run_view
    with paths.claim_run_dir(out), run_view(_live_serve(args, "run"), full_rate=args.live_full_rate) as live:
        common += live.arguments
        summary = launch(scenario, out, duration=args.duration, realtime=args.realtime or args.profile == "ardusub",
                         rate=_rate(args), bridge_args=common, controller_args=common, signing_key=fresh)
        summary.update(live.summary())
        _print_run_summary(summary)
        if summary.get("write_failures"):
            return _report_write_failures(summary, json_path, out)
        _write_json(json_path, summary)
    return summary["exit_code"]


def _report_write_failures(summary: dict, json_path: Path, out: Path) -> int:
    """A full disk stops both processes and perhaps our own summary: one line for all, exit 2."""
    from .launcher import write_failure_line
    own = None
    try:
        _write_json(json_path, summary)
    except paths.PathError as e:
        own = str(e).rsplit(": ", 1)[-1]
    print(f"uuv run: error: {write_failure_line(summary['write_failures'], out, own)}", file=sys.stderr)
    return 2  # as every user error of the command line


def _run_outputs(args, scenario, out: Path) -> Path:
    """Every path `uuv run` writes, checked before it flies; the summary JSON's path."""
    paths.output_dir(out, "--out", inputs=[scenario.source])
    if not args.json:
        return out / "summary.json"
    return paths.output_file(args.json, "--json", inputs=[scenario.source, *paths.run_inputs([out])[:2]])


def _signing_arguments(args) -> list[str]:
    """The signing options of `uuv run`, checked here, for both processes (a fresh key travels apart)."""
    if args.no_signing:
        return []
    heartbeats = ["--allow-unsigned-heartbeat"] if args.allow_unsigned_heartbeat else []
    if not args.signing_key:
        return heartbeats
    from uuv.mavlink.signing import load_key
    load_key(args.signing_key)  # a bad key file fails now, not in two processes
    return ["--signing-key", args.signing_key] + heartbeats


def _fresh_key() -> bytes:
    """`uuv run`'s default: a random key for this run only, handed to both processes on a pipe."""
    import secrets
    return secrets.token_bytes(32)


def _log_repair(args) -> int:
    from uuv.runlog.reader import repair_log
    paths.input_file(args.file, "FILE")
    if args.output:
        if Path(args.output).resolve() == Path(args.file).resolve():
            raise paths.PathError(f"-o {args.output}: that is the input; use --in-place to replace it")
        paths.output_file(args.output, "-o", inputs=[args.file])
    path = repair_log(args.file, out=args.file if args.in_place else args.output)
    print(f"wrote {path}")
    return 0


def _print_run_summary(s: dict) -> None:
    if "rms_position_error_m" in s:
        _print_summary(s)
    rtf = s["real_time_factor"]
    print(f"  over MAVLink ({s['mode']}): {s['wall_s']:.2f} s wall for the run, loop {s['loop_wall_s']:.2f} s"
          + (f" = {rtf:.1f}x real time" if rtf else ""))
    for who in ("bridge", "controller"):
        sent, received = s["messages_sent"][who], s["messages_received"][who]
        print(f"  {who:<10} exit {s['exit_codes'][who]} ({s['outcome'][who]}): sent {sum(sent.values())}, "
              f"received {sum(received.values())} messages; log {s['log_files'][who]}")
        problems = {k: v for k, v in s["counters"][who].items() if v}
        if problems:
            print(f"  {'':<10} counters: {problems}")
    if (s.get("round_trip_ms") or {}).get("median") is not None:
        rtt = s["round_trip_ms"]
        print(f"  state -> command round trip: median {rtt['median']:.3f} ms, p99 {rtt['p99']:.3f} ms, "
              f"max {rtt['max']:.3f} ms")
    print("run " + _run_verdict(s))


def _run_verdict(s: dict) -> str:
    if s.get("interrupted_by"):
        return f"interrupted ({s['interrupted_by']}): the logs and summaries hold the run up to then"
    if s.get("ended_by"):
        return f"FAILED: {s['ended_by']}"
    return "succeeded" if s["exit_code"] == 0 else "FAILED"


def _print_summary(summary: dict) -> None:
    """The summary of `uuv simulate` as aligned lines, wrenches and estimates as rows of numbers."""
    def row(values):
        return " ".join(f"{v:9.2f}" for v in values)
    s = summary
    print(f"scenario {s['scenario']} (law {s['law']}, dt {s['dt_s'] * 1e3:g} ms): {s['steps']} steps, "
          f"{s['duration_s']:.2f} s simulated in {s['wall_s']:.2f} s wall "
          f"({s['duration_s'] / s['wall_s']:.0f}x real time)")
    print(f"  reference time reached sigma_end  {s['sigma_end_s']:10.2f} s   (min sigma_dot {s['min_sigma_dot']:.3f})")
    print(f"  position error  rms / max         {s['rms_position_error_m']:10.4f} / {s['max_position_error_m']:.4f} m")
    print(f"  attitude error  rms / max         {s['rms_attitude_error_rad']:10.4f} / "
          f"{s['max_attitude_error_rad']:.4f} rad")
    print(f"  peak |wrench|          {'X':>9} {'Y':>9} {'Z':>9} {'K':>9} {'M':>9} {'N':>9}   (N, N.m)")
    print(f"    requested            {row(s['peak_requested_wrench'])}")
    print(f"    applied              {row(s['peak_applied_wrench'])}   (peak margin mu {s['peak_margin']:.3f})")
    a = s["final_parameter_estimate"]
    for label, part in (("M", a[:6]), ("Dl", a[6:12]), ("Dq", a[12:18])):
        print(f"  final a_hat {label:<3}        {row(part)}")
    if len(a) > 18:  # the law's extensions: restoring (W-B, z_GB W) and/or the disturbance d (N, E (, D))
        print(f"  final a_hat ext        {row(a[18:])}")
    if "truth_rms_position_error_m" in s:
        print(f"  true errors rms        {s['truth_rms_position_error_m']:10.4f} m, "
              f"{s['truth_rms_attitude_error_rad']:.4f} rad   (the true state against the reference)")


def _bench_cosim(args) -> int:
    from .bench import bench_cosim, bench_signing
    if args.live:
        from .bench import bench_live
        bench_live(args.scenario, repeats=args.repeats or 3, full_rate=args.live_full_rate)
    elif args.signing:
        bench_signing(args.scenario, repeats=args.repeats or 1)
    else:
        bench_cosim(args.scenario, repeats=args.repeats or 1)
    return 0


def _bench_speed(args) -> int:
    from .bench_speed import bench_speed
    bench_speed(repeats=args.repeats)
    return 0


def _bench_log(args) -> int:
    from .bench_log import bench_logging
    bench_logging(seconds=args.seconds)
    return 0


def _bench_link(args) -> int:
    from .bench_link import bench_receive
    bench_receive(seconds=args.seconds)
    return 0


def _bench_controller(args) -> int:
    from .bench import bench_controller
    bench_controller(seconds=args.seconds)
    return 0


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `uuv` command line; with `command`, only that command's part, which is all `main` needs:
    the other commands' options import what `uuv run` and its two processes never use (the FMU
    build, the sweep, the reports), tens of ms of each process's start."""
    p = checks.OneLineParser(
        prog="uuv",
        description="uuv-cosim: co-simulation of an astable underwater vehicle. The plant is an FMI 2.0 FMU, "
        "the adaptive controller (TEB or BGF composite adaptation, online trajectory scaling) runs in its own "
        "process and talks MAVLink to the plant's bridge or to a real ArduSub, and every exchange is logged to "
        "MCAP. Start with `uuv run` (the paper's BGF spiral over MAVLink), then `uuv report` on its logs.",
        epilog="`uuv COMMAND --help` explains each command.")
    commands = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    for names, add in _COMMANDS:
        if command is None or command in names:
            add(commands)
    return p


def _add_analysis_commands(commands) -> None:
    """report, paper, animate, export: the tools that read a run's logs."""
    from .analysis import add_commands
    add_commands(commands)


def _add_fmu_command(commands) -> None:
    """`uuv fmu build`."""
    fmu = commands.add_parser("fmu", help="the plant FMU").add_subparsers(dest="fmu_command", metavar="ACTION",
                                                                          required=True)
    build = fmu.add_parser("build", help="write UUVPlant.fmu (FMI 2.0 or 3.0 ME + CS, binaries + sources/)",
                           description="Build UUVPlant.fmu from fmu_src/ with the system C compiler (CC, "
                           "default cc) and write it to OUTPUT. The linux64 binary needs glibc >= 2.29; other "
                           "platforms are cross-compiled with Zig (pip install 'uuv-cosim[cross]').")
    build.add_argument("-o", "--output", default=f"{MODEL_IDENTIFIER}.fmu", help="file or folder to write (default: %(default)s)")
    from fmu_src.build import PLATFORMS
    build.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default: %(default)s)")
    build.add_argument("--platforms", metavar="LIST", help=f"binaries to include: all, or a comma list of "
                       f"{', '.join(PLATFORMS)} (default: linux64 only, cached)")
    build.set_defaults(run=_fmu_build)


def _add_bench_command(commands) -> None:
    """`uuv bench` and its parts."""
    speed = commands.add_parser("bench", help="benchmarks: print measured figures and ratios",
                                description="Without WHAT: every figure of issue 14 in one run (control step, "
                                "ping-pong, the MAVLink loop on both wires, in process, load_run, start-up, batched).")
    speed.add_argument("--repeats", type=checks.count, default=2, help="runs of each, the best is reported "
                       "(default: %(default)s)")
    speed.set_defaults(run=_bench_speed)
    bench = speed.add_subparsers(dest="bench_command", metavar="WHAT")
    bench_fmu = bench.add_parser("fmu", help="doSteps per second through the Plant wrapper, C cost per RK4 sub-step")
    bench_fmu.add_argument("--seconds", type=checks.seconds, default=2.0, help="measuring time per figure (default: %(default)s)")
    bench_fmu.set_defaults(run=_bench_fmu)
    bench_controller = bench.add_parser("controller", help="us per control step for each law, and real-time "
                                        "factor of `uuv simulate paper_bgf`")
    bench_controller.add_argument("--seconds", type=checks.seconds, default=2.0,
                                  help="measuring time per law (default: %(default)s)")
    bench_controller.set_defaults(run=_bench_controller)
    bench_log = bench.add_parser("log", help="the MCAP logger: cost per call on the loop's thread, sustained rate, "
                                 "and how long it can stall a loop that logs a lockstep step's messages")
    bench_log.add_argument("--seconds", type=checks.seconds, default=2.0, help="measuring time per figure (default: %(default)s)")
    bench_log.set_defaults(run=_bench_log)
    bench_link = bench.add_parser("link", help="the link's receive path: recvfrom against recvmsg with the kernel's "
                                  "drop count (SO_RXQ_OVFL)")
    bench_link.add_argument("--seconds", type=checks.seconds, default=2.0, help="measuring time (default: %(default)s)")
    bench_link.set_defaults(run=_bench_link)
    bench_cosim = bench.add_parser("cosim", help="a scenario over MAVLink with full logging vs in process: wall "
                                   "times and their ratio")
    bench_cosim.add_argument("--scenario", default="paper_bgf", help="scenario to fly (default: %(default)s)")
    bench_cosim.add_argument("--repeats", type=checks.count, help="runs of each, the best is reported "
                             "(default: 1; 3 with --live)")
    bench_cosim.add_argument("--signing", action="store_true", help="instead: the overhead of MAVLink 2 signing, "
                             "signed vs unsigned runs side by side")
    bench_cosim.add_argument("--live", action="store_true", help="instead: the cost of --live with a viewer "
                             "subscribed to every channel, runs with and without it side by side")
    bench_cosim.add_argument("--live-full-rate", action="store_true", help="with --live: the view at full rate "
                             "(every message; default: paced, as `uuv run --live`)")
    bench_cosim.set_defaults(run=_bench_cosim)
    _add_sweep_bench(bench)


def _add_simulate_command(commands) -> None:
    """`uuv simulate`: the closed loop in process."""
    from uuv.scenario import shipped_scenarios
    simulate = commands.add_parser(
        "simulate", help="run a scenario's closed loop in process (controller + FMU) and print a summary",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run the closed loop of SCENARIO in this process: the controller registered as "
        "`closed_loop` in the entry-point group uuv.controller, and the plant FMU, stepped in lockstep at the "
        "scenario's control period [run] dt. The run ends when the reference time sigma reaches [run] duration "
        "(with trajectory scaling this takes longer than duration) or at [run] time_limit.\n\n"
        f"Shipped scenarios: {', '.join(shipped_scenarios())} (uuv/scenario/shipped/*.toml; copy one and edit it).")
    simulate.add_argument("scenario", metavar="SCENARIO", help="a shipped scenario name or a path to a TOML file")
    simulate.add_argument("--duration", type=checks.duration, metavar="S",
                          help="reference seconds to fly, instead of the scenario's [run] duration")
    simulate.add_argument("--json", metavar="FILE", help="also write the summary as JSON to FILE")
    simulate.add_argument("--kernel", choices=("reference", "fast"), help="the control step's kernel, instead of "
                          "the scenario's [controller] kernel (fast: compiled with numba, equal to the reference "
                          "to round-off)")
    simulate.set_defaults(run=_simulate)


def _add_run_command(commands) -> None:
    """`uuv run`: the main job."""
    from uuv.scenario import shipped_scenarios
    run = commands.add_parser(
        "run", help="the main job: fly a scenario with the bridge and the controller as two processes over MAVLink",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Start `uuv bridge` (the plant FMU as a MAVLink vehicle) and `uuv controller` (the adaptive "
        "controller) as two processes on loopback UDP, fly SCENARIO to its end in lockstep (or in real time), "
        "and print a summary: tracking errors, peak wrench, wall time, real-time factor, message counts, log "
        "files. Each process writes an MCAP log of every message it sent and received.\n\n"
        f"Shipped scenarios: {', '.join(shipped_scenarios())}.")
    run.add_argument("scenario", metavar="SCENARIO", nargs="?", default="paper_bgf",
                     help="a shipped scenario name or a path to a TOML file (default: %(default)s)")
    run.add_argument("--duration", type=checks.duration, metavar="S",
                     help="reference seconds to fly; longer than the scenario's keeps flying (the spiral "
                     "continues, station keeping holds)")
    run.add_argument("--out", metavar="DIR", help="folder for the logs and summaries (default: "
                     "logs/<timestamp>-<scenario>/)")
    run.add_argument("--json", metavar="FILE", help="write the summary as JSON to FILE (default: DIR/summary.json)")
    _add_realtime(run)
    _add_signing(run, default_on=True)
    _add_profile(run)
    _add_live(run, serve=True, forward=False)
    run.set_defaults(run=_run)


def _add_bridge_command(commands) -> None:
    """`uuv bridge`: the plant as a MAVLink vehicle."""
    from uuv.mavlink import wire
    bridge = commands.add_parser(
        "bridge", help="serve the plant FMU as a MAVLink vehicle for one run",
        description="Load the plant FMU of SCENARIO and serve it as a MAVLink vehicle. Sim profile: HEARTBEAT "
        "(submarine), ODOMETRY with time_usec = simulation time, HIL_ACTUATOR_CONTROLS in; in lockstep step k "
        "waits for the command stamped with step k's time. Ardusub profile: an ArduSub-like vehicle in real "
        "time (MANUAL_CONTROL or RC override in MANUAL mode, arm/mode/stream commands, the pilot-input "
        "failsafe). The run ends when the controller disarms the vehicle. Exit codes: 0 complete, 2 error, "
        "3 failsafe, 4 no controller, 5 time limit, 7 contested (a second source was accepted while the "
        "controller lived); 130/143 on SIGINT/SIGTERM.")
    _add_process_arguments(bridge, wire.DEFAULT_BRIDGE_URL, "bridge.mcap")
    bridge.add_argument("--command-timeout", type=checks.seconds, default=5.0, metavar="S",
                        help="no valid command for S seconds: failsafe (zero wrench) (default: %(default)s)")
    bridge.add_argument("--failsafe-exit", type=checks.seconds, default=10.0, metavar="S",
                        help="in real time, a failsafe that lasts S more seconds ends the run (default: %(default)s)")
    _add_realtime(bridge)
    _add_signing(bridge)
    _add_profile(bridge, ("sitl-json",), "; sitl-json: the physics of an ArduPilot SITL started with --model "
                 "JSON:127.0.0.1, on UDP --mavlink udpin:127.0.0.1:9002 (docs/HIL.md)")
    _add_live(bridge, serve=True, forward=True)
    bridge.set_defaults(run=_bridge)


def _add_controller_command(commands) -> None:
    """`uuv controller`: the law against a MAVLink vehicle."""
    from uuv.mavlink import wire
    controller = commands.add_parser(
        "controller", help="run the adaptive controller against a MAVLink vehicle",
        description="Connect to a vehicle with any pymavlink connection string (udpout:HOST:PORT, udpin:HOST:PORT, "
        "tcp:HOST:PORT, a serial device), wait for its HEARTBEAT, and answer each state with the wrench of "
        "SCENARIO's law and trajectory scaler: HIL_ACTUATOR_CONTROLS (sim profile) or, for a real or emulated "
        "ArduSub, MANUAL_CONTROL / RC override after reading its gains, selecting MANUAL and arming (ardusub "
        "profile; see docs/HIL.md). Its clock is the vehicle's time. When the reference is flown it disarms the "
        "vehicle; if the vehicle falls silent, or on any error or signal, it leaves it neutral. Exit codes: "
        "0 done, 2 error, 4 no vehicle, 6 the vehicle refused (mode or arm); 130/143 on SIGINT/SIGTERM.")
    _add_process_arguments(controller, wire.DEFAULT_CONTROLLER_URL, "controller.mcap")
    controller.add_argument("--state-timeout", type=checks.seconds, default=10.0, metavar="S",
                            help="no state for S seconds: neutral command and stop (default: %(default)s)")
    _add_signing(controller)
    _add_profile(controller)
    _add_live(controller, serve=False, forward=True)
    controller.set_defaults(run=_controller)


def _add_log_command(commands) -> None:
    """`uuv log repair`."""
    log = commands.add_parser("log", help="MCAP log tools").add_subparsers(dest="log_command", metavar="ACTION",
                                                                          required=True)
    repair = log.add_parser("repair", help="rewrite a torn MCAP log (killed writer) into a valid indexed one",
                            description="Stream every complete record of FILE (a log whose writer was killed has "
                            "no summary or footer and ends in a partial record) into a new, finished MCAP file "
                            "with indexes, so any MCAP tool opens it. Default output: FILE.repaired.mcap.")
    repair.add_argument("file", metavar="FILE", help="the MCAP file to repair")
    where = repair.add_mutually_exclusive_group()
    where.add_argument("-o", "--output", metavar="OUT", help="where to write the repaired file")
    where.add_argument("--in-place", action="store_true", help="replace FILE (atomically)")
    repair.set_defaults(run=_log_repair)



def _add_sweep(commands) -> None:
    """`uuv sweep`: many runs on Dask (uuv/sweep/)."""
    from uuv.sweep.cli import add_commands
    add_commands(commands)


def _add_sweep_bench(bench) -> None:
    """`uuv bench sweep`: runs per second with 1 and 2 workers."""
    from uuv.sweep.cli import add_bench
    add_bench(bench)


def _add_process_arguments(p, url: str, log: str) -> None:
    p.add_argument("--scenario", required=True, help="a shipped scenario name or a path to a TOML file")
    p.add_argument("--mavlink", default=url, type=checks.mavlink_url, metavar="URL", help="MAVLink connection (default: %(default)s)")
    p.add_argument("--log", default=log, metavar="FILE", help="MCAP log to write (default: %(default)s)")
    p.add_argument("--summary", metavar="FILE", help="write this process's summary as JSON to FILE")
    p.add_argument("--duration", type=checks.duration, metavar="S", help="reference seconds to fly (default: the scenario's)")
    p.add_argument("--connect-timeout", type=checks.seconds, default=30.0, metavar="S",
                   help="how long to wait for the peer's first HEARTBEAT (default: %(default)s)")
    p.add_argument("--wire", choices=("lean", "pymavlink"), default="lean",
                   help="how ODOMETRY and HIL_ACTUATOR_CONTROLS are packed and parsed: precompiled layouts, or "
                   "pymavlink's message objects (the same bytes; for comparison) (default: %(default)s)")


def _add_profile(p, extra: tuple[str, ...] = (), extra_help: str = "") -> None:
    p.add_argument("--profile", choices=("sim", "ardusub", *extra), default="sim",
                   help="sim: ODOMETRY / HIL_ACTUATOR_CONTROLS, lockstep possible; ardusub: what a real ArduSub "
                   f"offers in MANUAL mode (MANUAL_CONTROL or RC override, wall-clock paced){extra_help} "
                   "(default: %(default)s)")


def _add_signing(p, default_on: bool = False) -> None:
    choice = p.add_mutually_exclusive_group() if default_on else p
    choice.add_argument("--signing-key", metavar="FILE", help="sign every frame sent and accept only frames signed "
                        "with this MAVLink 2 key: a file of exactly 32 bytes is the key, any other small file a "
                        "passphrase (SHA-256 of it is the key); the last timestamp seen under it is kept in the "
                        "cache, so nothing of an earlier run can be replayed" + (
                            " (default: a fresh random key for this run, handed to both processes on a pipe, "
                            "never on a command line or in the logs)" if default_on else ""))
    if default_on:
        choice.add_argument("--no-signing", action="store_true", help="fly unsigned (interop debugging): each "
                            "process still only hears the peer it attached to, by address")
    p.add_argument("--allow-unsigned-heartbeat", action="store_true",
                   help="when signing: let unsigned HEARTBEAT and RADIO_STATUS through (routers, radios); "
                   "they are never trusted to attach, detach or end a run")


def _add_live(p, serve: bool, forward: bool) -> None:
    from uuv.runlog.live import DEFAULT_HOST, DEFAULT_PORT
    if serve:
        p.add_argument("--live", action="store_true", help="serve the run on a Foxglove WebSocket while it flies "
                       "(open ws://HOST:PORT in Foxglove; the log's topics and schemas; README \"Live view\")")
        p.add_argument("--live-host", metavar="HOST",  # None: not given (refused without --live)
                       help=f"with --live: address to listen on (default: {DEFAULT_HOST}; beyond loopback: a warning)")
        p.add_argument("--live-port", type=checks.port, metavar="N",
                       help=f"with --live: WebSocket port, 0 = any free one (default: {DEFAULT_PORT})")
    if forward:
        p.add_argument("--live-forward", metavar="HOST:PORT", help="also send this process's log topics, as UDP "
                       "datagrams, to the live view listening there (`uuv run --live` passes it)")
    p.add_argument("--live-full-rate", action="store_true", help="the live view gets every message of every topic "
                   "(default: the per-step and pose topics at their latest, 60 times a wall second; the log has all)")


def _add_realtime(p) -> None:
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock instead of lockstep")
    p.add_argument("--rate", type=checks.rate, metavar="R",
                   help="with --realtime: simulated seconds per wall second (default: 1)")


class _Stdout:
    """Our stdout, surviving its reader going away (`uuv report RUN | head -2`): the command still
    finishes its work (the report is written) and the rest of its output goes nowhere."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._divert()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._divert()

    def _divert(self) -> None:
        import os
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self._stream.fileno())  # what is still buffered goes there too, at exit
        os.close(devnull)

    def __getattr__(self, name):
        return getattr(self._stream, name)


# Who adds which command, in `uuv --help`'s order (the analysis tools name theirs: they come only
# with the whole parser).
_COMMANDS = (
    (("fmu",), _add_fmu_command),
    (("bench",), _add_bench_command),
    (("simulate",), _add_simulate_command),
    (("run",), _add_run_command),
    (("bridge",), _add_bridge_command),
    (("controller",), _add_controller_command),
    ((), _add_analysis_commands),
    (("sweep",), _add_sweep),
    (("log",), _add_log_command),
)


def main(argv=None) -> int:
    from uuv.core.errors import UserError
    if sys.stdout is sys.__stdout__ and sys.stdout is not None:
        sys.stdout = _Stdout(sys.stdout)
    words = sys.argv[1:] if argv is None else list(argv)
    own = {name for names, _ in _COMMANDS for name in names}
    args = parser(words[0] if words and words[0] in own else None).parse_args(words)
    if args.command in ("run", "bridge"):
        checks.require_realtime_for_rate(args, f"uuv {args.command}")
    if hasattr(args, "live_full_rate"):  # run, bridge, controller, bench cosim
        checks.require_live_for_live_options(args, _command_name(args))
    try:
        return args.run(args)
    except (UserError, LookupError) as e:  # FmuBuildError, PlantError, ScenarioError, ...
        print(f"{_command_name(args)}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a Ctrl-C in an in-process command (simulate, paper, report, ...)
        print(f"{_command_name(args)}: interrupted", file=sys.stderr)
        return 130


def _command_name(args) -> str:
    """`uuv log repair`, `uuv fmu build`, `uuv run`: the command as the user typed it, for messages."""
    action = getattr(args, f"{args.command}_command", None)
    return " ".join(["uuv", args.command] + ([action] if action else []))
