"""The real-water evidence of the README: `python -m uuv.analysis.water_evidence [--duration S]`.

Flies in process, on the same seeds, the noise-free current-free BGF (`paper_bgf`), the paper's BGF
in real water (`current_spiral`), the extended law in the same water (`current_spiral_extended`) and
that law with its restoring pair unbounded (the default before their bounds), with the navigation
filter's default acceleration noise (before the scenario's measured one), with the law's drag against
the filter's vertical current too (the default), with a dead zone or with sigma-modification, with the
filter's nominal model (M, Dl, Dq) off the plant's by x0.8 and x1.25 (also with the default
acceleration noise, and one vector at a time x0.8), with the filter's acceleration bias estimated
(its model exact, x0.8 and x1.25), with the drag against the body velocity (the
disturbance d then carries the current's drag), and that without the navigation filter (raw position
and velocity) and without the attitude filter too (every measurement raw), each for `--duration`
seconds of reference (default 600). Prints per run the truth-based RMS errors (and their ratio to
paper_bgf's), the position and velocity the law was given against the truth, each estimate's range
over the last 300 s and its growth, and the disturbance estimate against the true current drag.

The robust variants' values: dead zone delta = 0.1, the RMS of |s| that the sensors alone cause (the
extended law in this scenario without current and restoring forces: |s| RMS 0.10, median 0.09);
leakage sigma = 0.01 1/s, a 100-s time constant, slow next to the 600-s run and to the spiral's
16-s period. The nominal model's factors: the filter predicts with M, Dl, Dq as a designer knows them
([navigation] inertia, linear_drag, quadratic_drag, the plant's own by default); x0.8 and x1.25 (all
three vectors at once) is a designer 20-25 % off. Without the navigation filter the law cannot take
the drag through the water (relative_drag needs the filter's current), so those rows switch it off and
are compared with the relative_drag = false row, the same law with the filter.
"""

import argparse
import json
import math

import numpy as np

from uuv.cli.plugins import simulate
from uuv.scenario import DEFAULT_UPPER_BOUND, NavigationConfig, load_scenario

from . import water

DEAD_ZONE, LEAKAGE = 0.1, 0.01
UNBOUNDED_RESTORING = {"controller.a_min": [0.0] * 18 + [-math.inf] * 4,
                       "controller.a_max": [DEFAULT_UPPER_BOUND] * 18 + [math.inf] * 4}
DEFAULT_ACCELERATION_NOISE = NavigationConfig.acceleration_noise
NOMINAL_FACTORS = (0.8, 1.25)
NOMINAL_KEYS = ("inertia", "linear_drag", "quadratic_drag")
ABSOLUTE_DRAG = {"controller.relative_drag": False}
RAW_NAVIGATION = {**ABSOLUTE_DRAG, "navigation.filter": False}
BIAS = {"navigation.acceleration_bias": True}


SHIPPED_NAVIGATION = load_scenario("current_spiral_extended").navigation


def nominal_model(factor: float) -> dict:
    """The filter's nominal M, Dl, Dq as current_spiral_extended flies them (the plant's) times `factor`."""
    return {f"navigation.{key}": [factor * x for x in getattr(SHIPPED_NAVIGATION, key)] for key in NOMINAL_KEYS}


RUNS = {"paper_bgf": ("paper_bgf", {}), "current_spiral": ("current_spiral", {}),
        "current_spiral_extended": ("current_spiral_extended", {}),
        "current_spiral_extended, W - B and z_GB W unbounded": ("current_spiral_extended", UNBOUNDED_RESTORING),
        f"current_spiral_extended, acceleration_noise = {DEFAULT_ACCELERATION_NOISE} (the default)":
            ("current_spiral_extended", {"navigation.acceleration_noise": DEFAULT_ACCELERATION_NOISE}),
        "current_spiral_extended, vertical_current = true (the default)":
            ("current_spiral_extended", {"navigation.vertical_current": True}),
        f"current_spiral_extended, dead_zone = {DEAD_ZONE}": ("current_spiral_extended", {"controller.dead_zone": DEAD_ZONE}),
        f"current_spiral_extended, leakage = {LEAKAGE}": ("current_spiral_extended", {"controller.leakage": LEAKAGE}),
        **{f"current_spiral_extended, the filter's nominal M, Dl, Dq x {f:g}": ("current_spiral_extended",
                                                                              nominal_model(f))
           for f in NOMINAL_FACTORS},
        **{f"current_spiral_extended, the filter's nominal M, Dl, Dq x {f:g}, acceleration_noise = "
           f"{DEFAULT_ACCELERATION_NOISE} (the default)":
           ("current_spiral_extended", {**nominal_model(f), "navigation.acceleration_noise": DEFAULT_ACCELERATION_NOISE})
           for f in NOMINAL_FACTORS},
        **{f"current_spiral_extended, the filter's nominal {key} only x {NOMINAL_FACTORS[0]:g}":
           ("current_spiral_extended", {f"navigation.{key}": nominal_model(NOMINAL_FACTORS[0])[f"navigation.{key}"]})
           for key in NOMINAL_KEYS},
        "current_spiral_extended, acceleration_bias = true": ("current_spiral_extended", BIAS),
        **{f"current_spiral_extended, acceleration_bias = true, the filter's nominal M, Dl, Dq x {f:g}":
           ("current_spiral_extended", {**BIAS, **nominal_model(f)}) for f in NOMINAL_FACTORS},
        "current_spiral_extended, relative_drag = false": ("current_spiral_extended", ABSOLUTE_DRAG),
        "current_spiral_extended, relative_drag = false, filter = false": ("current_spiral_extended", RAW_NAVIGATION),
        "current_spiral_extended, relative_drag = false, filter = false, attitude_filter = false":
            ("current_spiral_extended", {**RAW_NAVIGATION, "navigation.attitude_filter": False})}
CLEAN = "paper_bgf"  # the run the others' errors are a ratio of


def evidence(duration: float = 600.0, kernel: str | None = None, labels=None) -> dict[str, dict]:
    """The figures of each run of RUNS (or of those `labels`); `kernel` = "fast" flies them with the
    compiled kernel (equal to the reference to round-off, ~10x quicker)."""
    results = {}
    for label in RUNS if labels is None else labels:
        name, overrides = RUNS[label]
        overrides = {**overrides, "run.duration": duration, **({"controller.kernel": kernel} if kernel else {})}
        scenario = load_scenario(name, overrides)
        run = simulate(scenario)
        truth = water.from_simulation(run)
        figures = water.summary(truth, scenario)
        if scenario.controller.disturbance:
            figures["disturbance_error_rms"] = disturbance_error_rms(truth, scenario)
        figures["names"] = water.parameter_names(scenario)
        figures["truths"] = water.truths(scenario)
        figures["wall_s"] = run.wall_s
        figures.update(law_errors(run))
        results[label] = figures
    return results


def law_errors(run) -> dict[str, float]:
    """RMS of what the law was given (the navigation filter's estimate, else the measurement) against
    the truth: 3-D position (m) and body velocity u, v, w (m/s)."""
    def rms(error):
        return float(np.sqrt(np.mean(np.sum(error ** 2, axis=1))))
    return {"law_position_error_m": rms(run.pos - run.true_pos),
            "law_velocity_error_m_s": rms(run.nu[:, :3] - run.true_nu[:, :3])}


def disturbance_error_rms(truth: water.Truth, scenario) -> list[float]:
    """RMS of d_hat - the true current drag over the window, per estimated axis (N, E (, D); N)."""
    end, axes = water.window(truth), scenario.controller.disturbance_axes
    error = truth.a_hat[end][:, -axes:] - water.true_drag(truth, scenario)[end][:, :axes]
    return np.sqrt(np.mean(error ** 2, axis=0)).tolist()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m uuv.analysis.water_evidence", description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=600.0, help="reference seconds to fly (default 600)")
    parser.add_argument("--kernel", choices=("reference", "fast"), help="the controller's kernel (default: the "
                        "scenarios', the reference)")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    results = evidence(args.duration, args.kernel)
    clean = results[CLEAN]
    for name, r in results.items():
        position, attitude = r["truth_rms_position_error_m"], r["truth_rms_attitude_error_rad"]
        print(f"{name}: RMS position error (truth) {position:.4f} m ({position / clean['truth_rms_position_error_m']:.2f}"
              f"x {CLEAN}'s), RMS attitude error (truth) {attitude:.4f} rad "
              f"({attitude / clean['truth_rms_attitude_error_rad']:.2f}x), max position error "
              f"{r['truth_max_position_error_m']:.3f} m ({r['wall_s']:.0f} s wall)")
        print(f"  the law's position and velocity against the truth (RMS): {r['law_position_error_m']:.4f} m, "
              f"{r['law_velocity_error_m_s']:.4f} m/s")
        print(f"  estimates over the last {r['window_s']:.0f} s: range / growth")
        print("   " + "; ".join(f"{n} {span:.3g} / {g:.2f}" for n, span, g in
                                zip(r["names"], r["estimate_range"], r["estimate_growth"])))
        drifting = [n for n, d in zip(r["names"], r["estimate_drifting"]) if d]
        print(f"  drifting (|a_hat - a| rising over the last half): {', '.join(drifting) or 'none'}")
        print("  final estimates / truth: " + ", ".join(f"{n} {x:.4g}" + (f" / {t:.4g}" if not math.isnan(t) else "")
                                                       for n, x, t in zip(r["names"], r["final_estimate"], r["truths"])))
        if "disturbance_estimate_mean" in r:
            print("  disturbance d (N, E (, D); N), mean over the window: estimate "
                  + ", ".join(f"{x:.1f}" for x in r["disturbance_estimate_mean"]) + "; true current drag "
                  + ", ".join(f"{x:.1f}" for x in r["true_current_drag_mean"]) + " (RMS "
                  + ", ".join(f"{x:.1f}" for x in r["true_current_drag_rms"]) + "); RMS of d_hat - drag "
                  + ", ".join(f"{x:.1f}" for x in r["disturbance_error_rms"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
