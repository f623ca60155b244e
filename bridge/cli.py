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
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
