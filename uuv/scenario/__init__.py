"""Scenario files: one TOML file says what a run is (ARCHITECTURE.md, "Scenario file").

Pure Python (tomllib; no fmpy), so the bridge process and the controller process read the same
file without importing each other's code. `load_scenario` takes a shipped name (`paper_bgf`, the
file `uuv/scenario/shipped/paper_bgf.toml`) or a path to a TOML file, checks every key, type and range
with an error naming the culprit (with a did-you-mean for unknown keys), and returns a frozen
`Scenario`. Defaults marked [paper] are the paper's values; [ours] are our choices.
"""

import dataclasses
import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import UnionType
from typing import Any, get_args, get_origin

import tomli_w

from fmu_src.variables import AXES, INPUT_MODES, NO_LIMIT, T200_TIME_CONSTANT, TWIST, VARIABLES, thruster_values
from uuv.core.errors import UserError
from uuv.core.mixer import FRAMES
from uuv.core.parameters import N_PARAMETERS
from uuv.core.thruster import CURVES

SCENARIO_DIR = resources.files(__package__) / "shipped"
# FMU variables a scenario may set in [plant]: the physical parameters and the ocean current.
# The limits tauMax_* belong to [actuators] (the controller reads them too); states to initial_*;
# the thruster parameters come from the names input_mode, frame, thrust_curve (`thruster_values`).
_THRUSTER_PARAMETERS = set(thruster_values(FRAMES["bluerov2_heavy"], CURVES["t200"], 0.0)) | {"input_mode"}
PLANT_VARIABLES = {v.name: v for v in VARIABLES
                   if (v.causality == "parameter" and not v.name.startswith("tauMax_")
                       and v.name not in _THRUSTER_PARAMETERS) or v.name.startswith("current_")}


class ScenarioError(UserError, ValueError):
    """A scenario that cannot be run; the message names the file, section and key."""


MAX_FILE_BYTES = 1 << 20  # a scenario is a few KB; its text is copied into every log
MAX_MAGNITUDE = 1e9  # |any number| in a scenario: beyond it the arithmetic of a run overflows
MAX_POSITION_M = 1e5  # positions and amplitudes: the wire refuses states beyond this (wire.MAX_POSITION_M)
MIN_DT_S = 1e-6  # the wire's clock counts microseconds: dt must be a whole number of them
QUOTE_CHARS = 60  # how much of a bad value an error quotes


def _quote(value) -> str:
    """A value as an error message shows it: its repr, cut short."""
    text = repr(value)
    return text if len(text) <= QUOTE_CHARS else f"{text[:QUOTE_CHARS]}... ({len(text)} characters)"


def _field(default, doc: str, *, gt=None, ge=None, le=None, choices=None, length=None, magnitude=MAX_MAGNITUDE,
           infinite=False):
    """A scenario key: its default, a one-line doc (tagged [paper] or [ours]) and its allowed values
    (every number also within +-`magnitude`; `infinite`: +-inf is a value too, e.g. an open bound)."""
    meta = dict(doc=doc, gt=gt, ge=ge, le=le, choices=choices, length=length, magnitude=magnitude,
                infinite=infinite)
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda: tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class PlantConfig:
    """[plant]: FMU parameters and ocean current by FMU name, and the initial pose (the vehicle starts at rest)."""
    values: Mapping[str, float] = field(default_factory=dict)  # only what the file sets; the rest = FMU defaults
    initial_position: tuple[float, ...] = _field((0.0, 0.0, 0.0), "NED (m)", length=3, magnitude=MAX_POSITION_M)
    initial_quaternion: tuple[float, ...] = _field((1.0, 0.0, 0.0, 0.0), "w x y z, body -> NED (or give "
                                                 "initial_yaw_deg, the unwrapped heading)", length=4)
    input_mode: str = _field("wrench", "what the plant takes: wrench (tau, the paper's) | thrusters (eight "
                             "commands -1..1 through the frame's thrusters) [paper: wrench]", choices=tuple(INPUT_MODES))
    frame: str = _field("bluerov2_heavy", "thrusters: the frame, a name in uuv.core.mixer.FRAMES (geometry and "
                        "ArduSub's factors) [ours]", choices=tuple(FRAMES))
    thrust_curve: str = _field("t200", "thrusters: the thrust curve, a name in uuv.core.thruster.CURVES [ours]",
                               choices=tuple(CURVES))
    thruster_time_constant: float = _field(T200_TIME_CONSTANT, "thrusters: first-order lag of each thrust (s; "
                                           "0 = none) [ours: no published T200 figure]", ge=0.0)

    def value(self, name: str) -> float:
        return self.values.get(name, PLANT_VARIABLES[name].start)

    @property
    def thrusters(self) -> bool:
        return self.input_mode == "thrusters"

    def thruster_values(self) -> dict[str, float]:
        """The FMU's thruster parameters (input_mode, geometry, table, lag); none in wrench mode."""
        if not self.thrusters:
            return {}
        return {"input_mode": INPUT_MODES["thrusters"],
                **thruster_values(FRAMES[self.frame], CURVES[self.thrust_curve], self.thruster_time_constant)}

    @property
    def parameters(self) -> tuple[float, ...]:
        """The plant's true a = [M_X..M_N | Dl_X..Dl_N | Dq_X..Dq_N] (paper eq. 20 by default)."""
        return tuple(self.value(f"{group}_{axis}") for group in ("M", "Dl", "Dq") for axis in AXES)

    @property
    def restoring_parameters(self) -> tuple[float, float]:
        """The plant's true (W - B, z_GB W), the restoring pair of the extended law (0, 0 by default)."""
        return self.value("W_minus_B"), self.value("z_GB") * self.value("W")


@dataclass(frozen=True)
class ActuatorsConfig:
    tau_max: tuple[float, ...] = _field((NO_LIMIT,) * 6, "per-axis limit |tau_i| <= tau_max_i, X Y Z (N) K M N (N.m); "
                                      "1e6 = none [paper runs: no saturation]", gt=0.0, length=6)
    full_scale: tuple[float, ...] | None = _field(None, "wrench that maps to +-1 on the MAVLink wire, per axis "
                                                "(>= tau_max); default tau_max [ours]", gt=0.0, length=6)


DEFAULT_CAPACITY = (2500.0, 2500.0, 2500.0, 250.0, 500.0, 500.0)  # [ardusub] capacity of a wrench-mode plant [ours]
DEFAULT_UPPER_BOUND = 1e4  # inertia (kg, kg.m2) and drag (N.s/m, N.s2/m2, ...) bounds of the projection [ours]


@dataclass(frozen=True)
class ControllerConfig:
    law: str = _field("bgf", "known (true parameters, the baseline) | teb | bgf", choices=("known", "teb", "bgf"))
    lambda_p: float = _field(1.0, "Lambda, position gain (1/s) [ours]", gt=0.0)
    lambda_q: float = _field(1.0, "Lambda, quaternion gain (1/s; a scalar times I4) [ours]", gt=0.0)
    K_D: tuple[float, ...] = _field((400.0, 500.0, 500.0, 80.0, 160.0, 160.0),
                                  "velocity-error gain K_D = diag(...), about 2 M per axis [ours]", gt=0.0, length=6)
    gamma: float = _field(50.0, "TEB gain, Gamma = gamma I [paper]", gt=0.0)
    P0: float = _field(0.001, "BGF initial gain, P(0) = P0 I [paper]", gt=0.0)
    lambda0: float = _field(10.0, "BGF maximum forgetting rate (1/s) [paper]", gt=0.0)
    k0: float = _field(10000.0, "BGF bound on ||P||_F [paper]", gt=0.0)
    lambda_f: float = _field(10.0, "BGF regressor filter bandwidth (rad/s), above the closed loop's [ours]", gt=0.0)
    gain_check_every: int = _field(1, "BGF: ||P||_F measured every this many steps, between measurements bounded "
                                   "by ||P||_F e^(lambda h) a step, lambda from the bound, which still keeps "
                                   "||P||_F <= k0 at every step (docs/CONTROL.md) [ours; paper: measured always]",
                                   ge=1, le=1000)
    initial_estimate: float | tuple[float, ...] = _field(0.0, "a_hat(0): a fraction of the plant's true a, or 18 "
                                                       "values [paper: 0]", length=N_PARAMETERS)
    attitude: str = _field("paper", "paper (q_d's sign chosen once at the start) | sign_aware (re-chosen "
                         "with hysteresis) [paper]", choices=("paper", "sign_aware"))
    sign_hysteresis: float = _field(0.1, "sign_aware: switch to -q_d when q^T q_d < -this [ours]", gt=0.0, le=1.0)
    # Extensions of the law (docs/CONTROL.md "Extensions"); every default is the paper's law.
    restoring: bool = _field(False, "estimate W - B and z_GB W as two more parameters, columns of g(q) [ours; "
                             "paper: g = 0]")
    disturbance: bool = _field(False, "estimate an earth-fixed disturbance force d (N, E, D), three more "
                               "parameters, rotated into the body: -R^T d (after Antonelli); with restoring, "
                               "d = (N, E) only: the down force's column is W - B's [ours]")
    relative_drag: bool = _field(False, "the drag columns at the velocity through the water, nu - [R^T c; 0], "
                                 "c the navigation filter's current estimate (needs [navigation] filter) [ours; "
                                 "paper: no current]")
    projection: bool = _field(False, "project a_hat onto [a_min, a_max] (TEB: per axis; BGF: in the metric of "
                              "P^-1; an override to false drops the file's bounds) [ours; paper: none]")
    a_min: tuple[float, ...] | None = _field(None, "lower bounds, one per parameter (-inf allowed); default "
                                             "0 for inertia and drag, -inf for the restoring pair and the disturbance "
                                             "[ours]", infinite=True)
    a_max: tuple[float, ...] | None = _field(None, "upper bounds, one per parameter (inf allowed); default "
                                             "1e4 for inertia and drag, inf for the restoring pair and the disturbance "
                                             "[ours]", infinite=True)
    dead_zone: float = _field(0.0, "no tracking-error adaptation while |s| <= this, scaled in above it "
                              "(0 = off) [ours; paper: none]", ge=0.0)
    leakage: float = _field(0.0, "sigma-modification: a_hat_dot gets -sigma Gain (a_hat - a_hat(0)) (1/s; "
                            "0 = off) [ours; paper: none]", ge=0.0)
    thruster_weights: tuple[float, ...] | None = _field(None, "thrusters: weights w_i of the allocation's "
                                                        "least sum w_i f_i^2, one per thruster; default all 1 "
                                                        "[ours]", gt=0.0)
    kernel: str = _field("reference", "how the step is computed: reference (the readable numpy modules) | fast "
                         "(one numba-compiled kernel, equal to the reference to round-off; needs numba) [ours]",
                         choices=("reference", "fast"))

    @property
    def n_parameters(self) -> int:
        """18 (paper eq. 20), + 2 with `restoring`, + the disturbance's axes."""
        return 18 + 2 * self.restoring + self.disturbance_axes

    @property
    def disturbance_axes(self) -> int:
        """3 (d_N, d_E, d_D) with `disturbance`, 2 (d_N, d_E) with `restoring` too: d_D's column
        [-R^T e_3; 0] = [-k_b; 0] is W - B's, at every attitude, so only their sum could be estimated
        (measured before: the two moved together, both 20.3 N)."""
        return (2 if self.restoring else 3) if self.disturbance else 0

    def estimate0(self, truth) -> tuple[float, ...]:
        """a_hat(0), one per parameter: the paper's 18 (given, or a fraction of the truth), then the
        restoring pair (the same fraction of its truth; 0 after 18 given values), then the disturbance (0)."""
        restoring = truth[18:20] if self.restoring else ()
        if isinstance(self.initial_estimate, tuple):
            base = self.initial_estimate + (0.0,) * len(restoring)
        else:
            base = tuple(self.initial_estimate * a for a in (*truth[:18], *restoring))
        return base + (0.0,) * self.disturbance_axes

    def bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(a_min, a_max): the given ones, else physical: inertia, added mass and drag in [0, 1e4], the rest (the
        restoring pair, the disturbance) free, as issue 12 asks; a scenario that knows its vehicle bounds them
        (current_spiral_extended: the restoring pair within 0.1 W)."""
        free = (math.inf,) * (self.n_parameters - 18)
        lower = self.a_min or (0.0,) * 18 + tuple(-b for b in free)
        upper = self.a_max or (DEFAULT_UPPER_BOUND,) * 18 + free
        return lower, upper


@dataclass(frozen=True)
class SpiralConfig:
    kind = "spiral"
    x_m: float = _field(10.0, "N amplitude (m) [paper]", gt=0.0, magnitude=MAX_POSITION_M)
    y_m: float = _field(10.0, "E amplitude (m) [paper]", gt=0.0, magnitude=MAX_POSITION_M)
    a_omega: float = _field(0.4, "plateau turn rate (rad/s) [ours: our reading of the paper's 4/3 x 0.4]", ge=0.0)
    a_vz: float = _field(0.2, "plateau climb rate (m/s, up) [ours: our reading of 4/3 x 0.2]")
    b: float = _field(2.0, "ramp time from rest to the plateaus (s) [paper]; ramp shape: quintic [ours]", gt=0.0)


@dataclass(frozen=True)
class StationKeepingConfig:
    kind = "station_keeping"
    position: tuple[float, ...] = _field((0.0, 0.0, 0.0), "pose to hold, NED (m)", length=3, magnitude=MAX_POSITION_M)
    yaw_deg: float = _field(0.0, "heading to hold (deg)")


TRAJECTORIES = {c.kind: c for c in (SpiralConfig, StationKeepingConfig)}


@dataclass(frozen=True)
class ScalingConfig:
    enabled: bool = _field(False, "online trajectory scaling on (paper §IV)")
    rate: float = _field(4.0, "pole of the critically damped filter on sigma_dot that the speed-up and "
                       "slow-down filters share (rad/s) [ours]", gt=0.0)
    slow_down_above: float = _field(0.9, "the margin mu = max_i |tau_i| / tau_max_i from which the reference "
                                  "slows down fully (target sigma_dot 0) [ours]", gt=0.0)
    speed_up_below: float = _field(0.75, "the margin below which it flies at full speed (target 1); linear in "
                                 "between [ours]", gt=0.0)


@dataclass(frozen=True)
class RunConfig:
    dt: float = _field(0.01, "control period and FMU communication step (s), a whole number of microseconds "
                       "(the wire's clock) [ours]", gt=0.0)
    duration: float = _field(100.0, "reference time to fly: the run ends when sigma reaches it (s) [ours]", gt=0.0)
    time_limit: float = _field(1000.0, "the run stops here even if sigma has not reached duration (s) [ours]", gt=0.0)


@dataclass(frozen=True)
class ArduSubConfig:
    """[ardusub]: the ardusub profile (a real ArduSub, or the bridge emulating one, in MANUAL mode)."""
    capacity: tuple[float, ...] | None = _field(None, "thrust at full demand per axis, X Y Z (N) K M N (N.m): "
                                              "the vehicle's, which the controller inverts; default: with [plant] "
                                              "input_mode = 'thrusters' the frame's through its thrust curve "
                                              "(Frame.capacity), else 2500 2500 2500 250 500 500 [ours]",
                                              gt=0.0, length=6)
    inverse: str = _field("chain", "how the controller turns its wrench into sticks with [plant] input_mode = "
                          "'thrusters': chain (each axis's deadband and its two senses' capacities, "
                          "Frame.capacities, inverted) | linear (one capacity per axis, the weaker sense) [ours]",
                          choices=("chain", "linear"))
    gain: float = _field(0.5, "joystick gain JS_GAIN_DEFAULT: the emulated vehicle's, and what the controller "
                       "assumes until the vehicle reports its own [ArduSub's default: half authority]", gt=0.0, le=1.0)
    throttle_gain: float = _field(1.0, "JS_THR_GAIN [ArduSub's default]", gt=0.0)
    pilot_timeout: float = _field(3.0, "FS_PILOT_TIMEOUT: no pilot input this long while armed disarms (s) "
                                "[ArduSub's default]", gt=0.0)
    command: str = _field("manual_control", "how the controller commands: manual_control (MANUAL_CONTROL x y z r "
                        "s t) | rc_override (RC_CHANNELS_OVERRIDE) [ours]", choices=("manual_control", "rc_override"))
    command_rate: float = _field(50.0, "pilot input sent at this rate at least (Hz; ArduSub wants >= 10) [ours]",
                               ge=10.0)
    state_rate: float = _field(50.0, "ATTITUDE_QUATERNION, LOCAL_POSITION_NED and ODOMETRY asked for at this "
                             "rate (Hz) [ours]", gt=0.0)


@dataclass(frozen=True)
class EnvelopeConfig:
    """[envelope]: the ardusub profile's safety envelope (controller/envelope.py); every limit off by default."""
    depth_min: float | None = _field(None, "abort above this depth, NED D (m) [ours: off]", magnitude=MAX_POSITION_M)
    depth_max: float | None = _field(None, "abort below this depth, NED D (m) [ours: off]", magnitude=MAX_POSITION_M)
    north: tuple[float, ...] | None = _field(None, "[min, max] of N (m): abort outside [ours: off]", length=2,
                                             magnitude=MAX_POSITION_M)
    east: tuple[float, ...] | None = _field(None, "[min, max] of E (m): abort outside [ours: off]", length=2,
                                            magnitude=MAX_POSITION_M)
    tilt_max_deg: float | None = _field(None, "abort when body z leans further than this from down (deg) "
                                        "[ours: off]", gt=0.0, le=180.0)
    slew_max: float | None = _field(None, "abort when a stick demand changes faster than this (full scale per s) "
                                    "[ours: off]", gt=0.0)


@dataclass(frozen=True)
class CurrentConfig:
    """[current]: the ocean current fed to the FMU's current_* inputs, per NED axis a first-order
    Gauss-Markov process about `mean` (constant when sigma = 0)."""
    mean: tuple[float, ...] | None = _field(None, "mean current, NED (m/s); default the [plant] current_* values",
                                            length=3)
    sigma: tuple[float, ...] = _field((0.0, 0.0, 0.0), "stationary standard deviation per axis (m/s); 0 = "
                                      "constant [ours]", ge=0.0, length=3)
    time_constant: float = _field(60.0, "correlation time of the Gauss-Markov process (s) [ours]", gt=0.0)
    seed: int = _field(0, "seed of its random sequence (an integer >= 0)")


@dataclass(frozen=True)
class SensorConfig:
    """[sensors.<quantity>]: one measured quantity, per axis: x_m = x(t_j) + b_j + sigma n_j, sampled at
    t_j = j / rate, seen latency seconds later, held in between; b a random walk."""
    sigma: float = _field(0.0, "white-noise standard deviation per axis (m, rad, m/s, rad/s)", ge=0.0)
    bias_walk: float = _field(0.0, "bias random-walk intensity per axis (unit/sqrt(s)); 0 = no bias", ge=0.0)
    rate: float = _field(0.0, "sample rate (Hz); 0 = every control step", ge=0.0)
    latency: float = _field(0.0, "from sampling to the controller (s), a multiple of [run] dt", ge=0.0)

    @property
    def perfect(self) -> bool:
        return self.sigma == 0.0 and self.bias_walk == 0.0 and self.rate == 0.0 and self.latency == 0.0


SENSOR_QUANTITIES = ("position", "attitude", "velocity", "angular_rate")


@dataclass(frozen=True)
class SensorsConfig:
    """[sensors]: what the controller measures. Every default is a perfect sensor (the paper's runs)."""
    seed: int = _field(0, "seed of the noise and bias sequences (an integer >= 0)")
    position: SensorConfig = field(default_factory=SensorConfig)  # NED (m): an acoustic fix
    attitude: SensorConfig = field(default_factory=SensorConfig)  # rad, a small rotation about body axes
    velocity: SensorConfig = field(default_factory=SensorConfig)  # body u v w (m/s): a DVL
    angular_rate: SensorConfig = field(default_factory=SensorConfig)  # body p q r (rad/s): a gyro

    @property
    def perfect(self) -> bool:
        return all(getattr(self, q).perfect for q in SENSOR_QUANTITIES)


@dataclass(frozen=True)
class NavigationConfig:
    """[navigation]: the controller's linear Kalman filter of position (NED) and body velocity, and its
    attitude filter."""
    filter: bool = _field(False, "filter position and velocity before the law (off: the raw measurement) [paper: off]")
    acceleration_noise: float = _field(0.2, "process noise on the body acceleration (m/s2/sqrt(Hz)): what the "
                                       "nominal model misses, current and buoyancy included [ours]", gt=0.0)
    position_noise: float = _field(0.01, "process noise on the position rate (m/s/sqrt(Hz)) [ours]", gt=0.0)
    current_noise: float | tuple[float, ...] = _field(0.01, "random walk of the ocean current c the filter "
                                                      "estimates (m/s/sqrt(s)): one value, or N E D [ours]", gt=0.0,
                                                      length=3)
    initial_current: float = _field(0.5, "standard deviation of c at the start (m/s) [ours]", gt=0.0)
    vertical_current: bool = _field(True, "the law's relative drag against the filter's whole c (false: its "
                                    "horizontal part only, c_D = 0; the filter's c_D takes up a vertical force its "
                                    "model leaves out, such as W - B, not water) [ours]")
    position_step: str = _field("euler", "how the prediction integrates p_dot = R(q) v over a control step: euler "
                                "(the attitude at its start) | midpoint (the attitude turned by omega h / 2: second "
                                "order in the turn, no outward drift on a turning path) [ours]",
                                choices=("euler", "midpoint"))
    acceleration_bias: bool = _field(False, "estimate a body-frame acceleration bias b (a random walk) added to the "
                                     "predicted v_dot: the nominal model's steady error, read from the DVL instead "
                                     "of biasing v (needs filter = true) [ours]")
    acceleration_bias_noise: float = _field(0.01, "random walk of b (m/s2/sqrt(s)) [ours: a model error that moves "
                                            "with the speed through the water at the path's rates; against a DVL of "
                                            "0.02 m/s at 5 Hz it gives b a bandwidth (q_b^2 / r_v)^(1/4) ~ 1 rad/s]",
                                            gt=0.0)
    initial_acceleration_bias: float = _field(1.0, "standard deviation of b at the start (m/s2) [ours: a model 20 % "
                                              "off at 4 m/s errs by ~2 m/s2 in surge, 2 sigma]", gt=0.0)
    attitude_prediction: bool = _field(False, "carry the held, late attitude sample to the present with the "
                                       "measured rates, for the filter and the law (off: as measured) [ours]")
    attitude_filter: bool = _field(False, "fuse the AHRS and the gyro in an error-state Kalman filter of the "
                                   "attitude and the gyro bias, for the law (off: as measured) [ours]")
    initial_gyro_bias: float = _field(0.01, "the attitude filter's standard deviation of the gyro bias at the "
                                      "start (rad/s) [ours: a MEMS gyro's turn-on bias, ~0.5 deg/s]", gt=0.0)
    inertia: tuple[float, ...] = _field((215.0, 265.0, 265.0), "the filter's nominal M_X M_Y M_Z (kg) [ours: "
                                        "the paper's, as a designer knows the vehicle]", gt=0.0, length=3)
    linear_drag: tuple[float, ...] = _field((70.0, 100.0, 100.0), "nominal Dl_X Dl_Y Dl_Z (N.s/m) [ours]", ge=0.0,
                                            length=3)
    quadratic_drag: tuple[float, ...] = _field((100.0, 200.0, 200.0), "nominal Dq_X Dq_Y Dq_Z (N.s2/m2) [ours]",
                                               ge=0.0, length=3)


TABLES = {"actuators": ActuatorsConfig, "controller": ControllerConfig, "scaling": ScalingConfig, "run": RunConfig,
          "ardusub": ArduSubConfig, "current": CurrentConfig, "navigation": NavigationConfig,
          "envelope": EnvelopeConfig}
SECTIONS = ("plant", "actuators", "controller", "trajectory", "scaling", "run", "ardusub", "current", "sensors",
            "navigation", "envelope")


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str  # the file it came from
    plant: PlantConfig
    actuators: ActuatorsConfig
    controller: ControllerConfig
    trajectory: SpiralConfig | StationKeepingConfig
    scaling: ScalingConfig
    run: RunConfig
    ardusub: ArduSubConfig
    current: CurrentConfig
    sensors: SensorsConfig
    navigation: NavigationConfig
    envelope: EnvelopeConfig
    raw: Mapping[str, Any] = field(repr=False, compare=False)  # the TOML tables, for `updated`

    @property
    def current_mean(self) -> tuple[float, ...]:
        """The mean ocean current, NED (m/s): [current] mean, else the [plant] current_* values."""
        return self.current.mean or tuple(self.plant.value(f"current_{c}") for c in "NED")

    @property
    def ardusub_capacity(self) -> tuple[float, ...]:
        """[ardusub] capacity as given, else the thrusters' own (frame and curve), else our wrench-mode default."""
        if self.ardusub.capacity is not None:
            return self.ardusub.capacity
        if self.plant.thrusters:
            return FRAMES[self.plant.frame].capacity(CURVES[self.plant.thrust_curve])
        return DEFAULT_CAPACITY

    @property
    def full_scale(self) -> tuple[float, ...]:
        return self.actuators.full_scale or self.actuators.tau_max

    def fmu_start_values(self) -> dict[str, float]:
        """Every FMU variable this scenario sets before initialisation: [plant] values, the
        [actuators] limits and the initial state (at rest)."""
        values = dict(self.plant.values)
        values.update(self.plant.thruster_values())
        values.update({f"tauMax_{a}": limit for a, limit in zip(AXES, self.actuators.tau_max)})
        values.update(zip(("pos_N", "pos_E", "pos_D"), self.plant.initial_position))
        values.update(zip(("quat_w", "quat_x", "quat_y", "quat_z"), self.plant.initial_quaternion))
        values.update(dict.fromkeys(TWIST, 0.0))
        if self.current.mean is not None:  # the current at t = 0 (a varying one starts at its mean)
            values.update(zip(("current_N", "current_E", "current_D"), self.current.mean))
        return values

    def toml(self) -> str:
        """The scenario as resolved (its file with every override applied) as TOML text: what a process
        loads to fly exactly this scenario. The file's comments are not kept."""
        return tomli_w.dumps(self.raw)

    def updated(self, overrides: Mapping[str, Any]) -> "Scenario":
        """The same scenario with some keys replaced, checked like the file: {"run.dt": 0.005}."""
        return _scenario(self.name, self.source, _merge(self.raw, overrides, self.source))


def load_scenario(source: "str | Path | Scenario", overrides: Mapping[str, Any] | None = None) -> Scenario:
    """A shipped scenario by name, or a TOML file by path; `overrides` as in `Scenario.updated`."""
    if isinstance(source, Scenario):
        return source.updated(overrides) if overrides else source
    path = shipped_or_path(source, SCENARIO_DIR, "scenario", ScenarioError)
    raw = _read_toml(path)
    return _scenario(path.stem, str(path), _merge(raw, overrides or {}, str(path)))


def _read_toml(path: Path) -> dict:
    """The file's tables, or ScenarioError: too large, not UTF-8, not TOML, nested too deep."""
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: {size / 1e6:.1f} MB is too large for a scenario (at most "
                                f"{MAX_FILE_BYTES // 1024} KB: its text goes into every log)")
        data = path.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read it: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {e.start}); save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: tables or arrays nested too deep to be a scenario") from None


def shipped_names(folder) -> list[str]:
    """The names of the TOML files shipped in `folder` (a package resource folder)."""
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml"))


def shipped_or_path(source, folder, what: str, error: type[Exception]) -> Path:
    """A path to a TOML file (it must exist), or the name of one shipped in `folder`, as a path;
    `error` naming the culprit otherwise (the nearest shipped name suggested). For scenarios and sweeps."""
    text = str(source)
    if isinstance(source, Path) or text.endswith(".toml") or "/" in text:
        path = Path(source)
        if not path.is_file():
            raise error(f"no {what} file {path}")
        return path
    names = shipped_names(folder)
    if text not in names:
        hint = difflib.get_close_matches(text, names, n=1)
        raise error(f"no shipped {what} {text!r}" + (f" (did you mean {hint[0]!r}?)" if hint else "")
                    + f"; shipped: {', '.join(names)}; or give a path to a .toml file")
    return Path(str(folder / f"{text}.toml"))


def shipped_scenarios() -> list[str]:
    return shipped_names(SCENARIO_DIR)


def _unknown(where: str, key: str, known) -> ScenarioError:
    hint = difflib.get_close_matches(key, list(known), n=1)
    return ScenarioError(f"{where}: unknown key {key!r}" + (f" (did you mean {hint[0]!r}?)" if hint else ""))


_ATTITUDE_KEYS = {"initial_quaternion": "initial_yaw_deg", "initial_yaw_deg": "initial_quaternion"}


def _merge(raw: Mapping, overrides: Mapping[str, Any], where: str) -> dict:
    merged = {section: dict(table) if isinstance(table, Mapping) else table for section, table in raw.items()}
    for dotted, value in overrides.items():
        section, _, key = dotted.partition(".")
        if not key:
            raise ScenarioError(f"override {dotted!r}: write it as 'section.key', e.g. 'run.dt'")
        if section not in SECTIONS:
            raise _unknown(f"{where} override", section, SECTIONS)
        table = merged.setdefault(section, {})
        if "." in key:  # a sub-table's key: "sensors.position.sigma"
            sub, _, key = key.partition(".")
            table[sub] = dict(table.get(sub, {}))
            table = table[sub]
        table[key] = value
        if section == "plant" and key in _ATTITUDE_KEYS:  # one initial attitude replaces the other
            table.pop(_ATTITUDE_KEYS[key], None)
    if overrides.get("controller.projection") is False:  # a file's bounds mean nothing without it: they go with it
        for key in ("a_min", "a_max"):
            if f"controller.{key}" not in overrides:
                merged["controller"].pop(key, None)
    return merged


def _scenario(name: str, source: str, raw: dict) -> Scenario:
    for section, table in raw.items():
        if section not in SECTIONS:
            raise _unknown(source, section, SECTIONS)
        if not isinstance(table, Mapping):
            raise ScenarioError(f"{source}: [{section}] must be a table, got {_quote(table)}")
    trajectory = dict(raw.get("trajectory", {}))
    kind = trajectory.pop("kind", "spiral")
    if not isinstance(kind, str) or kind not in TRAJECTORIES:
        raise ScenarioError(f"{source} [trajectory] kind: {_quote(kind)} is not one of {', '.join(TRAJECTORIES)}")
    tables = {section: _table(cls, raw.get(section, {}), f"{source} [{section}]") for section, cls in TABLES.items()}
    scenario = Scenario(name, source, plant=_plant(raw.get("plant", {}), f"{source} [plant]"),
                        trajectory=_table(TRAJECTORIES[kind], trajectory, f"{source} [trajectory] (kind = {kind!r})"),
                        sensors=_sensors(raw.get("sensors", {}), f"{source} [sensors]"), raw=raw, **tables)
    _check_together(scenario)
    return scenario


def _table(cls, table: Mapping, where: str):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise _unknown(where, key, fields)
    return cls(**{key: _value(value, fields[key].type, fields[key].metadata, f"{where} {key}")
                  for key, value in table.items()})


def _value(value, annotation, meta: Mapping, where: str):
    """`value` converted to the annotated type and checked against the key's metadata, or ScenarioError."""
    types = get_args(annotation) if isinstance(annotation, UnionType) else (annotation,)
    errors = []
    for kind in (t for t in types if t is not type(None)):
        try:
            converted = _convert(value, kind, meta)
            break
        except (TypeError, ValueError) as e:
            errors.append(str(e))
    else:
        raise ScenarioError(f"{where}: {' or '.join(errors)} (got {_quote(value)})")
    for number in converted if isinstance(converted, tuple) else (converted,):
        if isinstance(number, (int, float)) and not isinstance(number, bool):  # (integers: gain_check_every)
            _check_range(number, meta, where)
    if meta.get("choices") and converted not in meta["choices"]:
        raise ScenarioError(f"{where}: {_quote(converted)} is not one of {', '.join(meta['choices'])}")
    return converted


def _convert(value, kind, meta):
    if kind is bool:
        if not isinstance(value, bool):
            raise TypeError("expected true or false")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise TypeError("expected a string")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError("expected an integer")
        if value < 0:
            raise ValueError("expected an integer >= 0")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError("expected a number")
        if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:  # (10**400 does not even convert)
            raise ValueError(f"expected a number of magnitude at most {MAX_MAGNITUDE:g}")
        if not math.isfinite(value) and not (meta.get("infinite") and not math.isnan(value)):
            raise ValueError("expected a finite number")
        if math.isfinite(value) and abs(value) > meta.get("magnitude", MAX_MAGNITUDE):
            raise ValueError(f"expected a number of magnitude at most {meta.get('magnitude', MAX_MAGNITUDE):g}")
        return float(value)
    if get_origin(kind) is tuple:
        length = meta.get("length")
        if not isinstance(value, (list, tuple)) or (length and len(value) != length):
            got = f", not {len(value)}" if isinstance(value, (list, tuple)) else ""
            raise TypeError(f"expected a list of {length} numbers{got}")
        return tuple(_convert(v, float, meta) for v in value)
    raise TypeError(f"unsupported type {kind}")


def _check_range(number: float, meta, where: str):
    gt, ge, le = meta.get("gt"), meta.get("ge"), meta.get("le")
    if (gt is not None and number <= gt) or (ge is not None and number < ge) or (le is not None and number > le):
        bounds = " and ".join(f"{op} {b}" for op, b in ((">", gt), (">=", ge), ("<=", le)) if b is not None)
        raise ScenarioError(f"{where}: {number!r} is out of range, must be {bounds}")


def _sensors(table: Mapping, where: str) -> SensorsConfig:
    """[sensors]: `seed`, and one sub-table per measured quantity ([sensors.position], ...)."""
    flat, quantities = {}, {}
    for key, value in table.items():
        if key in SENSOR_QUANTITIES:
            if not isinstance(value, Mapping):
                raise ScenarioError(f"{where} {key}: must be a table ([sensors.{key}]), got {value!r}")
            quantities[key] = _table(SensorConfig, value, f"{where[:-1]}.{key}]")
        elif key == "seed":
            flat[key] = value
        else:
            raise _unknown(where, key, ("seed", *SENSOR_QUANTITIES))
    return dataclasses.replace(_table(SensorsConfig, flat, where), **quantities)


_PLANT_KEYS = {f.name: f for f in dataclasses.fields(PlantConfig) if f.name != "values"}
_THRUSTER_KEYS = ("frame", "thrust_curve", "thruster_time_constant")


def _plant(table: Mapping, where: str) -> PlantConfig:
    values, config = {}, {}
    for key, value in table.items():
        if key in PLANT_VARIABLES:
            bounds = {"gt": 0.0} if key.startswith("M_") else {"ge": PLANT_VARIABLES[key].min}
            values[key] = _value(value, float, bounds, f"{where} {key}")
        elif key.startswith("tauMax_"):
            raise ScenarioError(f"{where} {key}: actuator limits go in [actuators] tau_max (the controller reads them too)")
        elif key in ("initial_position", "initial_quaternion", "input_mode", *_THRUSTER_KEYS):
            config[key] = _value(value, _PLANT_KEYS[key].type, _PLANT_KEYS[key].metadata, f"{where} {key}")
        elif key == "initial_yaw_deg":
            config[key] = _value(value, float, {}, f"{where} {key}")
        else:
            raise _unknown(where, key, [*PLANT_VARIABLES, *_PLANT_KEYS, "initial_yaw_deg"])
    given = [key for key in _THRUSTER_KEYS if key in config]
    if given and config.get("input_mode", "wrench") == "wrench":
        raise ScenarioError(f"{where} {given[0]}: only meaningful with input_mode = 'thrusters' (the plant "
                            "takes a wrench); set input_mode = 'thrusters' or remove it")
    if "initial_yaw_deg" in config:
        if "initial_quaternion" in config:
            raise ScenarioError(f"{where}: give initial_yaw_deg or initial_quaternion, not both")
        half = math.radians(config.pop("initial_yaw_deg")) / 2.0  # the unwrapped heading: 360 deg more gives -q
        config["initial_quaternion"] = (math.cos(half), 0.0, 0.0, math.sin(half))
    elif "initial_quaternion" in config:  # written with a few digits it is unit to ~1e-4: normalise it
        norm = math.hypot(*config["initial_quaternion"])
        if abs(norm - 1.0) > 1e-3:
            raise ScenarioError(f"{where} initial_quaternion: norm {norm!r} is not 1")
        config["initial_quaternion"] = tuple(c / norm for c in config["initial_quaternion"])
    return PlantConfig(values, **config)


def _check_together(s: Scenario):
    """Rules that tie keys of different sections."""
    c, scaling = s.controller, s.scaling
    microseconds = s.run.dt / MIN_DT_S
    if microseconds < 1 - 1e-9 or abs(microseconds - round(microseconds)) > 1e-9 * microseconds:
        raise ScenarioError(f"{s.source} [run] dt: {s.run.dt!r} s is not a whole number of microseconds (at least "
                            "1e-06): MAVLink's time_usec could not stamp every step, so a run over MAVLink would "
                            "differ from `uuv simulate`")
    if c.lambda0 * s.run.dt > 1.0:
        raise ScenarioError(f"{s.source}: [controller] lambda0 * [run] dt = {c.lambda0 * s.run.dt:g} must be <= 1 "
                            "(it keeps ||P||_F <= k0 at every step)")
    if c.k0 <= c.P0 * math.sqrt(N_PARAMETERS):
        raise ScenarioError(f"{s.source} [controller] k0: {c.k0!r} must exceed ||P(0)||_F = {c.P0 * math.sqrt(N_PARAMETERS):g}")
    if scaling.speed_up_below >= scaling.slow_down_above:
        raise ScenarioError(f"{s.source} [scaling] speed_up_below: {scaling.speed_up_below!r} must be < "
                            f"slow_down_above ({scaling.slow_down_above!r})")
    if s.actuators.full_scale and any(f < m for f, m in zip(s.actuators.full_scale, s.actuators.tau_max)):
        raise ScenarioError(f"{s.source} [actuators] full_scale: every axis must be >= tau_max "
                            "(the saturated wrench must fit in [-1, 1])")
    _check_sensors(s)
    _check_acceleration_bias(s)
    _check_attitude_filter(s)
    _check_law(s)
    _check_thrusters(s)
    _check_envelope(s)


def _check_envelope(s: Scenario):
    """Each interval of the envelope has room inside it."""
    e, where = s.envelope, f"{s.source} [envelope]"
    if e.depth_min is not None and e.depth_max is not None and not e.depth_min < e.depth_max:
        raise ScenarioError(f"{where} depth_min: {e.depth_min!r} must be < depth_max ({e.depth_max!r})")
    for key in ("north", "east"):
        bounds = getattr(e, key)
        if bounds is not None and not bounds[0] < bounds[1]:
            raise ScenarioError(f"{where} {key}: [{bounds[0]!r}, {bounds[1]!r}] must be [min, max] with min < max")


def _check_thrusters(s: Scenario):
    """Thruster mode: the thrusters are the limits, one weight per thruster."""
    c, where = s.controller, f"{s.source} [controller]"
    if s.plant.input_mode != "thrusters":
        if c.thruster_weights is not None:
            raise ScenarioError(f"{where} thruster_weights: only with [plant] input_mode = 'thrusters' (the plant "
                                "takes a wrench here)")
        return
    if any(limit != NO_LIMIT for limit in s.actuators.tau_max):
        raise ScenarioError(f"{s.source} [actuators] tau_max: in thruster mode the limits are the thrusters' "
                            "([plant] thrust_curve); leave tau_max unset")
    motors = FRAMES[s.plant.frame].motors
    if c.thruster_weights is not None and len(c.thruster_weights) != motors:
        raise ScenarioError(f"{where} thruster_weights: expected {motors} values, one per thruster of frame "
                            f"{s.plant.frame!r}, got {len(c.thruster_weights)}")


def steps_of(seconds: float, dt: float) -> int | None:
    """seconds as a whole number of control periods dt, or None if it is not one."""
    n = round(seconds / dt)
    return n if abs(n * dt - seconds) <= 1e-9 * max(1.0, seconds) else None


def _check_sensors(s: Scenario):
    """Latency and sample period are whole control periods: the truth is known at the steps only."""
    dt = s.run.dt
    for quantity in SENSOR_QUANTITIES:
        sensor, where = getattr(s.sensors, quantity), f"{s.source} [sensors.{quantity}]"
        if steps_of(sensor.latency, dt) is None:
            raise ScenarioError(f"{where} latency: {sensor.latency!r} s is not a multiple of [run] dt = {dt!r} s")
        if sensor.rate > 0.0 and (not (period := steps_of(1.0 / sensor.rate, dt)) or period < 1):
            raise ScenarioError(f"{where} rate: {sensor.rate!r} Hz is not a whole number of [run] dt = {dt!r} s "
                                "per sample (and at most 1 / dt)")


def _check_acceleration_bias(s: Scenario):
    """The bias is a state of the navigation filter: without the filter there is nothing to carry it."""
    if s.navigation.acceleration_bias and not s.navigation.filter:
        raise ScenarioError(f"{s.source} [navigation] acceleration_bias: a state of the navigation filter, which is "
                            "off; set filter = true (or acceleration_bias = false)")


def _check_attitude_filter(s: Scenario):
    """The attitude filter only where it has something to fuse, and not beside the prediction it replaces."""
    n, where = s.navigation, f"{s.source} [navigation] attitude_filter"
    if not n.attitude_filter:
        return
    if n.attitude_prediction:
        raise ScenarioError(f"{where}: carries the attitude to the present itself; set attitude_prediction = false "
                            "(or attitude_filter = false)")
    if s.sensors.attitude.sigma == 0.0:
        raise ScenarioError(f"{where}: [sensors.attitude] sigma is 0, a perfect AHRS leaves nothing to filter; "
                            "give the AHRS its noise (or set attitude_filter = false)")


def _check_law(s: Scenario):
    """Extensions only where the law has them, bounds that fit them and contain a_hat(0)."""
    c, where = s.controller, f"{s.source} [controller]"
    if c.law == "known":
        for key in ("disturbance", "projection", "dead_zone", "leakage"):
            if getattr(c, key):
                raise ScenarioError(f"{where} {key}: the known law adapts nothing (law = 'known'); use teb or bgf")
    if c.relative_drag and not s.navigation.filter:
        raise ScenarioError(f"{where} relative_drag: needs the navigation filter's current estimate; set "
                            "[navigation] filter = true (or relative_drag = false)")
    given = [key for key in ("a_min", "a_max") if getattr(c, key) is not None]
    if given and not c.projection:
        raise ScenarioError(f"{where} {given[0]}: bounds without projection = true would be ignored")
    n = c.n_parameters
    for key in given:
        if len(getattr(c, key)) != n:
            raise ScenarioError(f"{where} {key}: expected {n} values, one per parameter (18 + 2 restoring + 3 "
                                f"disturbance, 2 with restoring, as switched on), got {len(getattr(c, key))}")
    if c.projection:
        lower, upper = c.bounds()
        a0 = c.estimate0(s.plant.parameters + s.plant.restoring_parameters)
        for i, (lo, hi, a) in enumerate(zip(lower, upper, a0)):
            if not lo <= hi:
                raise ScenarioError(f"{where} a_min: element {i} ({lo!r}) exceeds a_max ({hi!r})")
            if not lo <= a <= hi:
                key = "a_min" if a < lo else "a_max"
                raise ScenarioError(f"{where} {key}: element {i} ({(lo if a < lo else hi)!r}) excludes a_hat(0) = "
                                    f"{a!r} (initial_estimate): the projection needs a_hat(0) inside the bounds")
