"""The fast kernel ([controller] kernel = "fast", controller/fast.py) against the reference modules: the
same measurements in, the same step out, to 1e-12 of each quantity's scale, over the shipped scenarios
and random inputs, branch decisions included; the closed loop it flies against the reference's.

Where the two differ by more, it is the reference's own round-off, shown against exact arithmetic:
||P||_F from the eigenvalues of an ill-conditioned P^-1 (cond ~1e8) errs by ~3e-12, the kernel's
Cholesky route by ~3e-13 (`test_gain_norm_difference_is_the_reference_eigenvalues_error`); lambda =
lambda0 (1 - ||P||_F / k0) inherits it, multiplied by ||P||_F / (k0 - ||P||_F) when ||P||_F rides k0."""

import math
from fractions import Fraction

import numpy as np
import pytest

from controller import fast as fast_layout
from controller.node import Controller, ControllerInputError
from fmu_src.variables import OUT_NU, OUT_POS, OUT_QUAT
from uuv.cli.plugins import load, simulate
from uuv.core.disturbance import current_from
from uuv.core.sensors import sensors_from
from uuv.core.thruster import CURVES
from uuv.scenario import load_scenario

pytest.importorskip("numba")

TOLERANCE = 1e-12
N_EPS = 23  # the gain's round-off allowance: n eps cond(P^-1), n <= 23 parameters
SHIPPED = ("paper_teb", "paper_bgf", "paper_scaling", "station_keeping", "current_spiral", "current_spiral_extended",
           "bluerov2_heavy", "bluerov2_heavy_scaling")
FIELDS = ("sigma", "sigma_dot", "sigma_ddot", "margin", "pos", "quat", "nu", "pos_desired", "quat_desired",
          "nu_desired", "pos_error", "quat_error", "attitude_error", "nu_r", "s", "tau_requested", "tau_applied",
          "a_hat", "P_norm", "forgetting", "e1", "pos_raw", "nu_raw", "navigation_sigma")


def fast(scenario):
    return load_scenario(scenario).updated({"controller.kernel": "fast"})


ALLOCATED = ("thrust_requested", "thrust", "command")  # allocation.Allocated, thruster mode


def stack(states, conditions, allocations=()):
    series = {name: np.array([getattr(s, name) for s in states], dtype=float) for name in FIELDS + ("slowing",)}
    series["condition"] = np.array(conditions)
    for name in ALLOCATED if allocations else ():
        series[name] = np.array([getattr(a, name) for a in allocations])
    return series


def condition(controller) -> float:
    """cond(P^-1) of a reference BGF controller (from its eigenvalues), else 1."""
    eigenvalues = getattr(controller.estimate, "P_eigenvalues", None)
    return 1.0 if eigenvalues is None else float(np.abs(eigenvalues).max() / np.abs(eigenvalues).min())


def scales(ref, scenario) -> dict[str, float]:
    """Each quantity's scale: its largest magnitude over the run (at least 1); e1, a difference of two
    filtered wrenches, on the wrench's; the gain on k0, lambda on lambda0."""
    out = {name: max(1.0, float(np.abs(ref[name]).max())) for name in FIELDS}
    out["e1"] = max(out["e1"], out["tau_applied"])
    c = scenario.controller
    out["P_norm"], out["forgetting"] = max(out["P_norm"], c.k0), max(1.0, c.lambda0)
    return out


def differences(ref, fast_, scenario) -> dict[str, float]:
    """max |fast - reference| / scale per quantity (thruster mode: the allocation's too, the thrusts on
    their largest magnitude, the commands on 1)."""
    scale = scales(ref, scenario)
    if "thrust" in ref:
        scale["thrust_requested"] = scale["thrust"] = max(1.0, float(np.abs(ref["thrust_requested"]).max()))
        scale["command"] = 1.0
    return {name: float(np.abs(fast_[name] - ref[name]).max()) / scale[name] for name in scale}


def assert_equivalent(ref, fast_, scenario, tolerance=TOLERANCE):
    """Everything to TOLERANCE of its scale, but the gain's norm and lambda. ||P||_F: to TOLERANCE plus
    the round-off any method has on P = (P^-1)^-1, eps cond(P^-1) relative (the reference's eigenvalues
    err by that much, see test_gain_norm_difference_is_the_reference_eigenvalues_error); lambda: to what
    that difference implies through lambda0 / k0. Returns the differences, and the largest ratio of the
    gain's difference to eps cond."""
    diff = differences(ref, fast_, scenario)
    bad = {name: d for name, d in diff.items() if d > tolerance and name not in ("P_norm", "forgetting")}
    assert not bad, f"fast differs from reference: {bad}"
    c = scenario.controller
    if c.law == "bgf":
        relative = np.abs(fast_["P_norm"] - ref["P_norm"]) / ref["P_norm"]
        allowed = gain_allowance(ref, tolerance)
        assert np.all(relative <= allowed), f"||P||_F: {relative.max():.1e} relative, cond {ref['condition'].max():.1e}"
        diff["P_norm_over_eps_cond"] = float((relative / (np.finfo(float).eps * ref["condition"])).max())
        implied = c.lambda0 / c.k0 * np.abs(fast_["P_norm"] - ref["P_norm"])  # lambda's difference is the norm's
        positive = (ref["forgetting"] > 0) & (fast_["forgetting"] > 0)
        assert np.all(np.abs(fast_["forgetting"] - ref["forgetting"])[positive]
                      <= 1.01 * implied[positive] + tolerance * c.lambda0)
    else:
        assert diff["P_norm"] <= tolerance and diff["forgetting"] <= tolerance
    assert_same_branches(ref, fast_, scenario, tolerance)
    if scenario.controller.law == "bgf":
        diff["clamp_decided_by_round_off"] = int(np.count_nonzero(
            branches(ref, scenario)["no_forgetting"] != branches(fast_, scenario)["no_forgetting"]))
    return diff


def branches(series, scenario) -> dict[str, np.ndarray]:
    """The non-smooth decisions of each step: saturation per axis, the scaler's filter, the forgetting
    clamp, the dead zone, the projection's active bounds."""
    c = scenario.controller
    out = {"saturated": series["tau_requested"] != series["tau_applied"], "slowing": series["slowing"],
           "no_forgetting": series["forgetting"] == 0.0}
    if "thrust" in series:  # the allocation: the common scale taken or not, each thrust's sense (its limit),
        # zero thrust (the deadband's jump), the thruster that sets mu. (The command's clamp at 1 is not one:
        # the limiting thruster's |f_sat| / f_max is 1 to round-off and the clamp continuous there.)
        f = series["thrust_requested"]
        out["saturated"] = series["margin"] > 1.0
        out["reverse"], out["no_thrust"] = f < 0.0, series["thrust"] == 0.0
        out["limiting"] = np.argmax(np.abs(f) / CURVES[scenario.plant.thrust_curve].limit(f), axis=1)
    if c.dead_zone:
        out["dead_zone"] = np.linalg.norm(series["s"], axis=1) <= c.dead_zone
    if c.projection:
        lower, upper = (np.array(b) for b in c.bounds())
        out["at_lower"], out["at_upper"] = series["a_hat"] == lower, series["a_hat"] == upper
    return out


def gain_allowance(ref, tolerance=TOLERANCE):
    """The relative round-off of ||P||_F per step: tolerance + n eps cond(P^-1)."""
    return tolerance + N_EPS * np.finfo(float).eps * ref["condition"]


def assert_same_branches(ref, fast_, scenario, tolerance=TOLERANCE):
    """Every decision the same, but the forgetting clamp where ||P||_F is within its round-off of k0:
    BGF drives ||P||_F to k0 and rides it with lambda ~ 0, so there the clamp is decided by the last bits
    of ||P||_F (the reference's eigenvalues or the kernel's Cholesky factor) and lambda is 0 on one side,
    ~1e-12 lambda0 on the other: the same to the tolerance."""
    a, b = branches(ref, scenario), branches(fast_, scenario)
    for name in a:
        differ = a[name] != b[name]
        if name == "no_forgetting":
            at_k0 = np.abs(ref["P_norm"] - scenario.controller.k0) <= gain_allowance(ref, tolerance) * scenario.controller.k0
            differ &= ~at_k0
        mismatched = np.argwhere(differ)
        assert not len(mismatched), f"{name} decided differently at step(s) {mismatched[:5].tolist()}"


def assert_same_commands(commands, rtol):
    """Each step's (reference, fast) command or wrench the same to rtol and 1e-9 absolute, checked once
    after the flight (np.testing's check at every step was a fifth of a twin's cost)."""
    reference, fast_ = (np.array(c) for c in zip(*commands))
    np.testing.assert_allclose(fast_, reference, rtol=rtol, atol=1e-9)


_REFERENCE_POS = {}  # scenario name: the plant's true position each step of a whole run the reference flew


def twin(scenario, duration=None, synced=True, on_its_own=False):
    """The reference controller flies the plant; a fast one is fed the very same measurements. Both
    controllers' states per step. `synced`: the fast one takes over the reference's whole state before
    each step, so each step is compared from the very same state; else both run on their own.
    `on_its_own`: a third, fast and on its own, fed the same measurements too, its states returned last.
    The reference flies the plant as `simulate` does (the same loop): a whole run's truth is kept."""
    scenario = load_scenario(scenario, {"run.duration": duration} if duration is not None else None)
    reference, lean = Controller(scenario), Controller(scenario.updated({"controller.kernel": "fast"}))
    alone = Controller(scenario.updated({"controller.kernel": "fast"})) if on_its_own else None
    ocean, sensors = current_from(scenario), sensors_from(scenario)
    ref_states, fast_states, alone_states, conditions, k = [], [], [], [], 0
    ref_allocations, fast_allocations, alone_allocations, true_pos = [], [], [], []
    commands = []  # (reference, fast) per step
    with load("bridge", "plant")(scenario) as plant:
        outputs = plant.outputs
        while True:
            pos, quat, nu = outputs[OUT_POS], outputs[OUT_QUAT], outputs[OUT_NU]
            true_pos.append(pos.copy())
            if not sensors.perfect:
                pos, quat, nu = sensors.measure(pos, quat, nu)
            t = k * scenario.run.dt
            if synced:
                lean._fast.copy_state_of(reference)
            wrench = reference.update(t, pos, quat, nu)
            lean_wrench = lean.update(t, pos, quat, nu)
            if synced:  # in full, each quantity on its scale, by the caller
                commands.append((np.array(wrench), np.array(lean_wrench)))
            ref_states.append(reference.state)
            fast_states.append(lean.state)
            conditions.append(condition(reference))
            if reference.allocator is not None:
                ref_allocations.append(reference.thrusters)
                fast_allocations.append(lean.thrusters)
            assert lean.finished == reference.finished
            if alone is not None:
                alone.update(t, pos, quat, nu)
                alone_states.append(alone.state)
                if reference.allocator is not None:
                    alone_allocations.append(alone.thrusters)
                assert alone.finished == reference.finished
            if reference.finished:
                break
            if reference.allocator is not None:
                plant.set_thrust_commands(wrench)
            else:
                plant.set_wrench(wrench)
            if ocean.varying:
                plant.set_current(ocean.value)
            outputs = plant.step(scenario.run.dt)
            if ocean.varying:
                ocean.advance()
            k += 1
    if synced:
        assert_same_commands(commands, rtol=1e-9)
    if duration is None:
        _REFERENCE_POS[scenario.name] = np.array(true_pos)
    flown = (scenario, stack(ref_states, conditions, ref_allocations),
             stack(fast_states, conditions, fast_allocations))
    return flown + (stack(alone_states, conditions, alone_allocations),) if alone is not None else flown


ACCUMULATED = 1e-10  # both kernels on their own for a whole run: the steps' round-off adds up
# current_spiral is the paper's BGF lost in real water (README "Real water"): within 4 s a_hat reaches 3e7
# and the wrench 6e7 N, cond(P^-1) 7e9 (the paper runs': 3e7); the solves with G then differ by
# ~eps cond(G) of the step: up to 3.3e-12 of a_hat's scale in 20 s, 2.1e-11 of the wrench's over its
# 600 s. Its allowance, and only its. On their own the two kernels cannot stay together on a run that
# diverges (their round-off grows with it), so it is not in the test of whole runs on their own.
TOLERANCE_OF = {"current_spiral": 1e-10}
# current_spiral_extended on its own for 600 s: before the relative drag, the estimates that drifted there
# (z_GB W, dq3) did not contract and the kernels' round-off added up along them to 2.4e-9 of a_hat's
# scale; with it (and the attitude prediction) measured 2.4e-12 of a_hat's, 2.5e-13 of the wrench's,
# 2.7e-13 of the position error's scale. The allowance stays loose.
ACCUMULATED_OF = {"current_spiral_extended": 1e-8}


def report(label, diff):
    print(label, {k: f"{v:.1e}" for k, v in diff.items() if v})


FIRST_S = 20.0


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_fast_step_equals_the_reference_over_the_first_20_s_of_each_scenario(built_fmu, name, request):
    """Where the whole-run test of `name` is to run too, on its flight's first 20 s (the same steps bit for
    bit: [run] duration only ends a run; the whole run was flown after 20 s of it), else on a 20-s twin."""
    if _whole_run_selected(request, name):
        if (name, True) not in _KEPT:
            _fly_whole(name)
        scenario, ref, fast_ = first_seconds(_KEPT[name, True], FIRST_S)
    else:
        scenario, ref, fast_ = twin(name, duration=FIRST_S)
    report(f"{name} synced", assert_equivalent(ref, fast_, scenario, TOLERANCE_OF.get(name, TOLERANCE)))


# The 600-s real-water runs are flown for their first 120 s here (the reference law with every extension
# costs ~2x the paper BGF's step, ~0.4 ms of CPU, and the suite has a budget); the figures above were measured over the 600 s.
WHOLE_S = {"current_spiral": 120.0, "current_spiral_extended": 120.0}
ON_ITS_OWN = [name for name in SHIPPED if name != "current_spiral"]
_KEPT = {}  # (name, synced): the other whole-run test's share of a flight, until that test takes it


def _fly_whole(name):
    """The whole-run twin of `name` for the two tests below, the reference flown once for both (it was
    flown twice, and it is most of their cost): the flight carries a synced fast controller and one on
    its own, both fed the same measurements; each test's share kept until it asks."""
    if name not in ON_ITS_OWN:
        _KEPT[name, True] = twin(name, duration=WHOLE_S.get(name))
        return
    scenario, ref, synced_fast, alone = twin(name, duration=WHOLE_S.get(name), on_its_own=True)
    _KEPT[name, True], _KEPT[name, False] = (scenario, ref, synced_fast), (scenario, ref, alone)


def whole(name, synced):
    if (name, synced) not in _KEPT:
        _fly_whole(name)
    return _KEPT.pop((name, synced))


def _whole_run_selected(request, name) -> bool:
    return any(getattr(item, "originalname", None) == "test_fast_step_equals_the_reference_over_each_whole_scenario"
               and item.callspec.params["name"] == name for item in request.session.items)


def first_seconds(flown, seconds):
    """A twin flight's steps up to the one where sigma reaches `seconds`: where a run of that [run]
    duration ends (node.Controller.finished), the last state recorded."""
    scenario, *series = flown
    n = int(np.argmax(series[0]["sigma"] >= seconds - 1e-9 * scenario.run.dt)) + 1
    return (scenario, *({key: values[:n] for key, values in s.items()} for s in series))


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_fast_step_equals_the_reference_over_each_whole_scenario(built_fmu, name):
    scenario, ref, fast_ = whole(name, synced=True)
    report(f"{name} synced", assert_equivalent(ref, fast_, scenario, TOLERANCE_OF.get(name, TOLERANCE)))


@pytest.mark.slow
@pytest.mark.parametrize("name", ON_ITS_OWN)
def test_the_fast_kernel_on_its_own_stays_with_the_reference_over_each_whole_scenario(built_fmu, name):
    scenario, ref, fast_ = whole(name, synced=False)
    report(f"{name} on its own", assert_equivalent(ref, fast_, scenario, ACCUMULATED_OF.get(name, ACCUMULATED)))


# --- random inputs ------------------------------------------------------------------------------------

VARIANTS = {
    "known": {"controller.law": "known"},
    "teb": {"controller.law": "teb"},
    "bgf": {},
    "teb_all": {"controller.law": "teb", "controller.restoring": True, "controller.disturbance": True,
                "controller.projection": True, "controller.dead_zone": 1.2, "controller.leakage": 0.05,
                "controller.a_max": [40.0] * 18 + [math.inf] * 4, "scaling.enabled": True,
                "controller.attitude": "sign_aware"},
    "bgf_all": {"controller.restoring": True, "controller.disturbance": True, "controller.projection": True,
                "controller.dead_zone": 1.2, "controller.leakage": 0.05,
                "controller.a_max": [40.0] * 18 + [math.inf] * 4, "scaling.enabled": True,
                "actuators.tau_max": [300.0, 300.0, 300.0, 100.0, 100.0, 100.0]},
    "station_bgf_nav": {"controller.restoring": True, "controller.projection": True},
    "nav_attitude_prediction": {"navigation.attitude_prediction": True, "navigation.attitude_filter": False},
    "attitude_filter_alone": {"navigation.filter": False, "controller.relative_drag": False},
    "vertical_water": {"navigation.vertical_current": True},
    "euler_position_step": {"navigation.position_step": "euler", "navigation.current_noise": [0.01, 0.02, 0.003]},
    "acceleration_bias": {"navigation.acceleration_bias": True},  # the filter's 12 states
    "bgf_checked_every_7": {"controller.gain_check_every": 7, "controller.projection": True,
                            "controller.a_max": [40.0] * 18},
    "extended_checked_every_10": {"controller.gain_check_every": 10},
    "thrusters": {"controller.initial_estimate": 1.0},  # the allocation, saturating often
    "thrusters_weighted_scaled": {"controller.thruster_weights": [1.0, 2.0, 0.5, 1.0, 3.0, 1.0, 1.0, 0.7],
                                  "scaling.enabled": True},
}
SCENARIO_OF = {"station_bgf_nav": "current_spiral_extended", "nav_attitude_prediction": "current_spiral_extended",
               "attitude_filter_alone": "current_spiral_extended", "vertical_water": "current_spiral_extended",
               "euler_position_step": "current_spiral_extended", "acceleration_bias": "current_spiral_extended",
               "thrusters": "bluerov2_heavy", "thrusters_weighted_scaled": "bluerov2_heavy",
               "extended_checked_every_10": "current_spiral_extended"}


def random_run(variant, steps=400, seed=1, synced=True):
    """Both kernels fed the same random measurements: the reference pose plus noise, random velocities,
    a non-unit quaternion; position, velocity and attitude held some steps (the navigation filter's stale fixes)."""
    overrides = dict(VARIANTS[variant])
    scenario = load_scenario(SCENARIO_OF.get(variant, "paper_bgf"), overrides)
    reference, lean = Controller(scenario), Controller(scenario.updated({"controller.kernel": "fast"}))
    rng = np.random.default_rng(seed)
    dt, ref_states, fast_states, conditions, ref_allocations, fast_allocations = scenario.run.dt, [], [], [], [], []
    pos = nu = quat = None
    commands = []  # (reference, fast) per step
    for k in range(steps):
        r = reference.trajectory.sample(k * dt)
        if pos is None or rng.random() < 0.3:
            pos = r.pos + rng.normal(0.0, 0.3, 3)
        if nu is None or rng.random() < 0.5:
            nu = r.nu + rng.normal(0.0, 0.4, 6)
        if quat is None or rng.random() < 0.6:  # held too: the attitude prediction's age
            quat = (r.quat + rng.normal(0.0, 0.2, 4)) * rng.uniform(0.5, 2.0)
        if k % 97 == 50:
            quat = -quat  # the sign logic's turn
        if synced:
            lean._fast.copy_state_of(reference)
        a, b = reference.update(k * dt, pos, quat, nu.copy()), lean.update(k * dt, pos, quat, nu.copy())
        ref_states.append(reference.state)
        fast_states.append(lean.state)
        conditions.append(condition(reference))
        if reference.allocator is not None:
            ref_allocations.append(reference.thrusters)
            fast_allocations.append(lean.thrusters)
        commands.append((np.array(a), np.array(b)))
    assert_same_commands(commands, rtol=1e-10)
    return (scenario, stack(ref_states, conditions, ref_allocations),
            stack(fast_states, conditions, fast_allocations))


@pytest.mark.slow
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_fast_step_equals_the_reference_on_random_inputs(variant):
    scenario, ref, fast_ = random_run(variant)
    report(f"{variant} synced", assert_equivalent(ref, fast_, scenario))
    _, ref_own, fast_own = random_run(variant, synced=False)
    report(f"{variant} on its own", assert_equivalent(ref_own, fast_own, scenario, ACCUMULATED))
    taken = {name: int(np.count_nonzero(v)) for name, v in branches(ref, scenario).items()}
    if variant.endswith("_all"):  # the non-smooth terms were exercised both ways
        assert 0 < taken["dead_zone"] < len(ref["s"]), taken
        assert taken["at_upper"] > 0 or taken["at_lower"] > 0, taken
    if variant.startswith("thrusters"):  # the allocation's common scale taken and not, both senses, full commands
        steps, thrusts = len(ref["s"]), ref["thrust"].size
        assert 0 < taken["saturated"] < steps and 0 < taken["reverse"] < thrusts, taken
        assert len(np.unique(branches(ref, scenario)["limiting"])) > 1


def test_the_fast_kernel_refuses_what_the_reference_refuses():
    messages = []
    for kernel in ("reference", "fast"):
        controller = Controller(load_scenario("paper_bgf", {"controller.kernel": kernel}))
        controller.update(0.0, [0.0, 0.0, 0.0], [1, 0, 0, 0], np.zeros(6))  # lists and ints are converted
        found = []
        for args in ((0.01, [0.0, 0.0], [1, 0, 0, 0], np.zeros(6)), (0.01, np.zeros(3), np.zeros(4), np.zeros(6)),
                     (0.01, np.zeros(3), [1.0, 0, 0, 0], [0, 0, math.nan, 0, 0, 0]),
                     (0.01, np.zeros((3, 1)), [1.0, 0, 0, 0], np.zeros(6)),
                     (0.0, np.zeros(3), [1.0, 0, 0, 0], np.zeros(6)), (math.inf, np.zeros(3), [1.0, 0, 0, 0], np.zeros(6))):
            with pytest.raises(ControllerInputError) as refused:
                controller.update(*args)
            found.append(str(refused.value))
        controller.update(0.01, np.zeros(3)[::1], np.array([1.0, 0, 0, 0])[::-1][::-1], np.zeros(12)[::2])
        messages.append((found, controller.state.tau_applied))
    assert messages[0][0] == messages[1][0]
    np.testing.assert_allclose(messages[1][1], messages[0][1], rtol=1e-12, atol=1e-9)


# --- the blocked loops: the same bits as one sum at a time ----------------------------------------------

def sequential_cholesky(A) -> list:
    """The Cholesky factor in Python floats, each entry's sum alone over k ascending (the order the
    kernel documents)."""
    n, L = len(A), [[0.0] * len(A) for _ in A]
    for j in range(n):
        d = A[j][j]
        for k in range(j):
            d -= L[j][k] * L[j][k]
        L[j][j] = math.sqrt(d)
        for i in range(j + 1, n):
            v = A[i][j]
            for k in range(j):
                v -= L[i][k] * L[j][k]
            L[i][j] = v / L[j][j]
    return L


def sequential_frobenius_of_inverse(L) -> float:
    """||(L L^T)^-1||_F in Python floats: M = L^-1 and each entry of M^T M summed alone over k ascending,
    the squares added row by row, column by column."""
    n, M = len(L), [[0.0] * len(L) for _ in L]
    for i in range(n):
        for j in range(i):
            v = 0.0
            for k in range(j, i):
                v -= L[i][k] * M[k][j]
            M[i][j] = v / L[i][i]
        M[i][i] = 1.0 / L[i][i]
    total = 0.0
    for i in range(n):
        for j in range(i + 1):
            v = 0.0
            for k in range(i, n):
                v += M[k][i] * M[k][j]
            total += v * v if i == j else 2.0 * v * v
    return math.sqrt(total)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 8, 18, 22, 23])
def test_the_blocked_factorisation_and_gain_norm_are_one_sum_at_a_time_to_the_bit(n):
    """cholesky (four rows at a time) and frobenius_of_inverse (four entries at a time, its sums started
    at a block's first column over a zeroed upper triangle) give exactly the bits of the plain
    sequential sums, at every n the remainder loops see; their buffers start as NaN, so nothing
    unwritten is read into a result."""
    from controller import _fast_kernel

    rng = np.random.default_rng(n)
    X = rng.standard_normal((n, 3 * n))
    A = X @ X.T / n + 1e-3 * np.eye(n)  # ill-conditioned enough that the last bits vary
    L = np.full((n, n), np.nan)
    assert _fast_kernel.cholesky(A, L, n)
    expected = sequential_cholesky(A.tolist())
    assert L.tolist() == expected
    M = np.full((n, n + 3), np.nan)
    assert _fast_kernel.frobenius_of_inverse(L, n, M) == sequential_frobenius_of_inverse(expected)


def test_a_workspace_too_short_is_refused_before_any_state_moves():
    """The step's temporaries live in the law's workspace (fast.work_length(n)); a shorter one would be
    written past its end, so the kernel refuses it (BAD_SHAPE) and leaves the state as it was."""
    law = Controller(fast("paper_bgf"))._fast
    short = law._arrays[:-1] + (np.zeros(fast_layout.work_length(law.n) - 1),)
    before = [a.copy() for a in law._arrays[:-1]]
    assert law._step(0.0, 0.0, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(6), *short) == fast_layout.BAD_SHAPE
    assert all(np.array_equal(a, b) for a, b in zip(law._arrays[:-1], before))
    assert law.step(0.0, 0.0, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(6)) == fast_layout.OK


# --- the gain's norm against exact arithmetic -------------------------------------------------------------

def exact_frobenius_of_inverse(A) -> float:
    """||A^-1||_F in exact rational arithmetic (Gauss-Jordan on Fractions), rounded once."""
    n = len(A)
    M = [[Fraction(x) for x in row] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(A.tolist())]
    for c in range(n):
        p = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[p] = M[p], M[c]
        pivot = M[c][c]
        M[c] = [x / pivot for x in M[c]]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c]
                M[r] = [a - f * b for a, b in zip(M[r], M[c])]
    return math.sqrt(float(sum(x * x for row in M for x in row[n:])))


@pytest.mark.slow
def test_gain_norm_difference_is_the_reference_eigenvalues_error(built_fmu):
    """On the reference's own P^-1 after 30 s of paper_bgf (||P||_F at k0, cond(P^-1) ~1e8): the kernel's
    Cholesky ||P||_F is within 1e-12 of the exact value, and closer to it than the eigenvalues'."""
    from controller import _fast_kernel

    captured = {}

    def keep(controller):
        captured["P_inverse"] = controller.estimate.P_inverse.copy()
        captured["gain"] = controller.estimate.gain_norm

    simulate(load_scenario("paper_bgf", {"run.duration": 30.0}), on_step=keep)
    P_inverse = captured["P_inverse"]
    exact = exact_frobenius_of_inverse(P_inverse)
    c = load_scenario("paper_bgf").controller
    cf, st = np.zeros(fast_layout.N_CF), np.zeros(fast_layout.N_ST)
    cf[fast_layout.F_LAMBDA0], cf[fast_layout.F_K0] = c.lambda0, c.k0
    assert _fast_kernel.measure_gain(cf, st, P_inverse.copy()) == fast_layout.OK
    fast_error, reference_error = abs(st[fast_layout.S_GAIN] - exact) / exact, abs(captured["gain"] - exact) / exact
    assert fast_error < TOLERANCE
    assert fast_error <= reference_error


# --- the closed loop --------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_bgf", "current_spiral_extended", "bluerov2_heavy_scaling"])
def test_the_fast_closed_loop_flies_the_reference_trajectory(built_fmu, name):
    """The fast kernel's own closed loop: its trajectory within 1e-9 m of the reference's, the same series."""
    overrides = {"run.duration": 20.0}
    ref, lean = simulate(load_scenario(name, overrides)), simulate(fast(load_scenario(name, overrides)))
    assert set(ref.series) == set(lean.series)
    for key, value in ref.series.items():
        assert (value.shape, value.dtype) == (lean.series[key].shape, lean.series[key].dtype), key
    assert np.abs(lean.true_pos - ref.true_pos).max() <= 1e-9
    assert np.abs(lean.pos - ref.pos).max() <= 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_teb", "paper_bgf", "paper_scaling", "station_keeping"])
def test_the_fast_closed_loop_of_each_paper_run_is_within_1e_9_m(built_fmu, name):
    """Against the reference's closed loop: the whole-run twin's flight above where it flew (the loop of
    `simulate`, the same truth bit for bit: it was flown twice), else `simulate`'s."""
    reference_pos = _REFERENCE_POS.pop(name, None)
    if reference_pos is None:
        reference_pos = simulate(load_scenario(name)).true_pos
    lean = simulate(fast(name))
    assert len(reference_pos) == len(lean.time)
    assert np.abs(lean.true_pos - reference_pos).max() <= 1e-9


def test_the_state_is_built_on_demand_with_its_own_arrays():
    controller = Controller(fast("paper_bgf"))
    assert controller.state is None
    controller.update(0.0, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(6))
    first = controller.state
    assert first is controller.state and first.time == 0.0 and isinstance(first.slowing, bool)
    controller.update(0.01, np.full(3, 0.1), np.array([1.0, 0, 0, 0]), np.zeros(6))
    assert controller.state is not first and first.pos.tolist() == [0.0, 0.0, 0.0]
    assert controller.sigma == pytest.approx(0.01)


def test_a_rows_fields_read_at_once_are_its_fields_by_name_and_log_the_same_messages():
    """`RowState.fields` (one getter over the row) gives what attribute access gives, and the
    controller's /controller/state and /controller/navigation built from the row by it are, byte for
    byte, those built from the ControllerState of the same step (`fast.state()`, read by attribute)."""
    from controller.process import NAVIGATION_FIELDS, STATE_FIELDS, navigation_message, state_message
    from uuv.runlog.writer import encode_json
    controller = Controller(fast("current_spiral_extended"))  # navigation filter on: both topics
    for k in range(30):
        controller.update(0.01 * k, np.array([0.01 * k, 0.0, 0.2]), np.array([0.6, 0.0, 0.0, 0.8]), np.full(6, 0.01))
    row, state = controller.last_step(), controller.state
    names = tuple(fast_layout.row_layout(controller.n_parameters))
    for got, by_name in zip(row.fields(names), (getattr(row, name) for name in names)):
        assert np.array_equal(got, by_name)
    assert [np.array_equal(a, b) for a, b in zip(row.fields(STATE_FIELDS), state.fields(STATE_FIELDS))] == [True] * 17
    for build in (state_message, navigation_message):
        assert encode_json(build(0, row)) == encode_json(build(0, state))
    assert len(NAVIGATION_FIELDS) == 6


# --- the gain measured every k steps ([controller] gain_check_every) --------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["reference", "fast"])
def test_the_gain_measured_every_k_steps_bounds_P_at_every_step(built_fmu, kernel):
    """With ||P||_F measured every 10th step only, the carried value is an upper bound of the true
    ||P||_F at every step and stays <= k0 (adaptation.BGF proves both), equals the measurement on the
    measured steps, and the run rides the bound: ||P||_F reaches k0 within 1 %, where the bound is
    what keeps it. The true ||P||_F from the eigenvalues of P^-1, each step."""
    every, records = 10, []
    scenario = load_scenario("paper_bgf", {"run.duration": 30.0, "controller.gain_check_every": every,
                                           "controller.kernel": kernel})

    def keep(controller):
        law = controller._fast
        P_inverse = controller.estimate.P_inverse if law is None else law.P_inverse
        unchecked = controller.estimate.unchecked if law is None else law.st[fast_layout.S_UNCHECKED]
        true = float(np.linalg.norm(1.0 / np.linalg.eigvalsh(P_inverse)))
        records.append((true, controller.state.P_norm, unchecked))

    simulate(scenario, on_step=keep)
    true, carried, unchecked = np.array(records).T
    k0 = scenario.controller.k0
    assert np.all(true <= carried * (1 + 1e-11)) and np.all(carried <= k0 * (1 + 1e-12))
    measured = unchecked[1:] == 0  # the first row is before any step (measured at the start)
    assert np.count_nonzero(measured) == len(measured) // every
    np.testing.assert_allclose(carried[1:][measured], true[1:][measured], rtol=1e-10)
    assert np.mean(carried[1:][~measured] > true[1:][~measured]) > 0.5  # a bound, not the value (tight while W ~ 0)
    assert true.max() > 0.99 * k0
