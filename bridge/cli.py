"""The `uuv` command line: one entry point, one sub-command per job."""

import argparse
import sys


def _fmu_build(args) -> int:
    from .fmu import build_fmu
    path = build_fmu(args.output)
    print(f"wrote {path}")
    return 0


def _bench_fmu(args) -> int:
    from .bench import bench_fmu
    bench_fmu(seconds=args.seconds)
    return 0


def _simulate(args) -> int:
    import json

    from .controller_plugin import load
    from .plant import PlantError, plant_from_scenario
    from .scenario import ScenarioError, load_scenario
    try:
        scenario = load_scenario(args.scenario, {"run.duration": args.duration} if args.duration is not None else None)
        with plant_from_scenario(scenario) as plant:
            summary = load("closed_loop")(scenario, plant).summary()
    except (ScenarioError, PlantError, LookupError) as e:
        print(f"uuv simulate: error: {e}", file=sys.stderr)
        return 2
    _print_summary(summary)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2)
        print(f"wrote {args.json}")
    return 0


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
    for label, part in (("M", a[:6]), ("Dl", a[6:12]), ("Dq", a[12:])):
        print(f"  final a_hat {label:<3}        {row(part)}")


def _bench_controller(args) -> int:
    from .bench import bench_controller
    bench_controller(seconds=args.seconds)
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uuv", description=__doc__.splitlines()[0] + "\n\nCo-simulation of an "
                                "astable underwater vehicle: plant FMU, adaptive controller, MAVLink, MCAP logs.",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    fmu = commands.add_parser("fmu", help="the plant FMU").add_subparsers(dest="fmu_command", metavar="ACTION",
                                                                          required=True)
    build = fmu.add_parser("build", help="write UUVPlant.fmu (FMI 2.0 ME + CS, linux64 binary + sources/)",
                           description="Build UUVPlant.fmu from fmu_src/ with the system C compiler (CC, "
                           "default cc) and write it to OUTPUT. The binary needs glibc >= 2.29.")
    build.add_argument("-o", "--output", default="UUVPlant.fmu", help="file or folder to write (default: %(default)s)")
    build.set_defaults(run=_fmu_build)

    bench = commands.add_parser("bench", help="benchmarks: print measured figures and ratios").add_subparsers(
        dest="bench_command", metavar="WHAT", required=True)
    bench_fmu = bench.add_parser("fmu", help="doSteps per second through the Plant wrapper, C cost per RK4 sub-step")
    bench_fmu.add_argument("--seconds", type=float, default=2.0, help="measuring time per figure (default: %(default)s)")
    bench_fmu.set_defaults(run=_bench_fmu)
    bench_controller = bench.add_parser("controller", help="us per control step for each law, and real-time "
                                        "factor of `uuv simulate paper_bgf`")
    bench_controller.add_argument("--seconds", type=float, default=2.0,
                                  help="measuring time per law (default: %(default)s)")
    bench_controller.set_defaults(run=_bench_controller)

    from .scenario import shipped_scenarios
    simulate = commands.add_parser(
        "simulate", help="run a scenario's closed loop in process (controller + FMU) and print a summary",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run the closed loop of SCENARIO in this process: the controller registered as "
        "`closed_loop` in the entry-point group uuv.controller, and the plant FMU, stepped in lockstep at the "
        "scenario's control period [run] dt. The run ends when the reference time sigma reaches [run] duration "
        "(with trajectory scaling this takes longer than duration) or at [run] time_limit.\n\n"
        f"Shipped scenarios: {', '.join(shipped_scenarios())} (bridge/scenarios/*.toml; copy one and edit it).")
    simulate.add_argument("scenario", metavar="SCENARIO", help="a shipped scenario name or a path to a TOML file")
    simulate.add_argument("--duration", type=float, metavar="S",
                          help="reference seconds to fly, instead of the scenario's [run] duration")
    simulate.add_argument("--json", metavar="FILE", help="also write the summary as JSON to FILE")
    simulate.set_defaults(run=_simulate)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
