"""The real-water evidence of the README: `python -m uuv.analysis.water_evidence [--duration S]`.

Flies in process, on the same seeds, the noise-free current-free BGF (`paper_bgf`), the paper's BGF
in real water (`current_spiral`), the extended law in the same water (`current_spiral_extended`) and
that law with its restoring pair unbounded (the default before their bounds), with the navigation
filter's default acceleration noise (before the scenario's measured one), with the law's drag against
the filter's vertical current too (the default), with a dead zone or with sigma-modification, each for `--duration` seconds of reference
(default 600), and prints per run the truth-based RMS errors, each estimate's range over the last
300 s and its growth, and the disturbance estimate against the true current drag.

The robust variants' values: dead zone delta = 0.1, the RMS of |s| that the sensors alone cause (the
extended law in this scenario without current and restoring forces: |s| RMS 0.10, median 0.09);
leakage sigma = 0.01 1/s, a 100-s time constant, slow next to the 600-s run and to the spiral's
16-s period.
"""

import argparse
import json
import math

from uuv.cli.plugins import simulate
from uuv.scenario import DEFAULT_UPPER_BOUND, NavigationConfig, load_scenario

from . import water

DEAD_ZONE, LEAKAGE = 0.1, 0.01
UNBOUNDED_RESTORING = {"controller.a_min": [0.0] * 18 + [-math.inf] * 4,
                       "controller.a_max": [DEFAULT_UPPER_BOUND] * 18 + [math.inf] * 4}
DEFAULT_ACCELERATION_NOISE = NavigationConfig.acceleration_noise
RUNS = {"paper_bgf": ("paper_bgf", {}), "current_spiral": ("current_spiral", {}),
        "current_spiral_extended": ("current_spiral_extended", {}),
        "current_spiral_extended, W - B and z_GB W unbounded": ("current_spiral_extended", UNBOUNDED_RESTORING),
        f"current_spiral_extended, acceleration_noise = {DEFAULT_ACCELERATION_NOISE} (the default)":
            ("current_spiral_extended", {"navigation.acceleration_noise": DEFAULT_ACCELERATION_NOISE}),
        "current_spiral_extended, vertical_current = true (the default)":
            ("current_spiral_extended", {"navigation.vertical_current": True}),
        f"current_spiral_extended, dead_zone = {DEAD_ZONE}": ("current_spiral_extended", {"controller.dead_zone": DEAD_ZONE}),
        f"current_spiral_extended, leakage = {LEAKAGE}": ("current_spiral_extended", {"controller.leakage": LEAKAGE})}


def evidence(duration: float = 600.0, kernel: str | None = None) -> dict[str, dict]:
    """The figures of each run of RUNS; `kernel` = "fast" flies them with the compiled kernel (equal
    to the reference to round-off, ~10x quicker)."""
    results = {}
    for label, (name, overrides) in RUNS.items():
        overrides = {**overrides, "run.duration": duration, **({"controller.kernel": kernel} if kernel else {})}
        scenario = load_scenario(name, overrides)
        run = simulate(scenario)
        figures = water.summary(water.from_simulation(run), scenario)
        figures["names"] = water.parameter_names(scenario)
        figures["truths"] = water.truths(scenario)
        figures["wall_s"] = run.wall_s
        results[label] = figures
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m uuv.analysis.water_evidence", description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=600.0, help="reference seconds to fly (default 600)")
    parser.add_argument("--kernel", choices=("reference", "fast"), help="the controller's kernel (default: the "
                        "scenarios', the reference)")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    results = evidence(args.duration, args.kernel)
    for name, r in results.items():
        print(f"{name}: RMS position error (truth) {r['truth_rms_position_error_m']:.4f} m, RMS attitude error "
              f"(truth) {r['truth_rms_attitude_error_rad']:.4f} rad, max position error "
              f"{r['truth_max_position_error_m']:.3f} m ({r['wall_s']:.0f} s wall)")
        print(f"  estimates over the last {r['window_s']:.0f} s: range / growth")
        print("   " + "; ".join(f"{n} {span:.3g} / {g:.2f}" for n, span, g in
                                zip(r["names"], r["estimate_range"], r["estimate_growth"])))
        drifting = [n for n, d in zip(r["names"], r["estimate_drifting"]) if d]
        print(f"  drifting (|a_hat - a| rising over the last half): {', '.join(drifting) or 'none'}")
        print("  final estimates / truth: " + ", ".join(f"{n} {x:.4g}" + (f" / {t:.4g}" if t == t else "")
                                                       for n, x, t in zip(r["names"], r["final_estimate"], r["truths"])))
        if "disturbance_estimate_mean" in r:
            print("  disturbance d (N, E (, D); N), mean over the window: estimate "
                  + ", ".join(f"{x:.1f}" for x in r["disturbance_estimate_mean"]) + "; true current drag "
                  + ", ".join(f"{x:.1f}" for x in r["true_current_drag_mean"]) + " (RMS "
                  + ", ".join(f"{x:.1f}" for x in r["true_current_drag_rms"]) + ")")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
