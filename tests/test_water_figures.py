"""The real-water figures (`uuv.analysis.water_figures`) plot what the logs hold: each line of each
figure is compared with the logged series it claims to show, or with an independent computation
from the logged truth, on one short run over MAVLink (25 s, longer than the figure's 20-s zoom) (current_spiral_extended with the drag against
the body velocity, so that the disturbance estimate carries the current and all three figures apply)."""

import numpy as np
import pytest

from uuv.analysis import figures, water_figures
from uuv.analysis.runs import load_run
from uuv.cli.launcher import launch
from uuv.scenario import load_scenario

pytestmark = pytest.mark.slow  # a real run: the two processes, flown once for the module
PLANT, MEASURED, NAVIGATION, STATE = "/plant/state", "/sensors/measured", "/controller/navigation", "/controller/state"
SPECS = {spec.name: spec for spec, _ in water_figures.FIGURES}


@pytest.fixture(scope="module")
def run(tmp_path_factory, built_fmu):
    folder = tmp_path_factory.mktemp("absolute_drag")
    scenario = load_scenario("current_spiral_extended", {"controller.relative_drag": False,
                                                         "controller.kernel": "fast"})
    summary = launch(scenario, folder, duration=25.0)
    assert summary["exit_code"] == 0, summary
    return load_run(folder)


def drawn(name: str, run):
    return figures.draw(SPECS[name], [run])


def roles(ax) -> dict[str, list]:
    """The lines of a panel by what they show: black = truth, steps = the held measurement, dashed =
    what the law used (or the estimate), solid in the run's colour = the rest."""
    found = {"truth": [], "measured": [], "law": [], "other": []}
    for line in ax.get_lines():
        role = ("truth" if line.get_color() == "k" else "measured" if line.get_drawstyle() == "steps-post"
                else "law" if line.get_linestyle() == "--" else "other")
        found[role].append(line)
    return found


def only(lines: list):
    assert len(lines) == 1, lines
    return lines[0]


def assert_line(line, x, y) -> None:
    assert np.array_equal(line.get_xdata(), x) and np.array_equal(line.get_ydata(), y)


def rotation(q) -> np.ndarray:
    """R(q) body -> NED per row, the textbook entries (not uuv.core.quaternion's S(eps) form)."""
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def angle_between(q1, q2) -> np.ndarray:
    """Rotation angle between two attitudes per row, from the trace of R1^T R2."""
    cosine = (np.einsum("nij,nij->n", rotation(q1), rotation(q2)) - 1.0) / 2.0
    return np.arccos(np.clip(cosine, -1.0, 1.0))


def same_time(a, b):
    """Index arrays of the rows of tables a and b at equal log times, by a dictionary (not intersect1d)."""
    where = {t: i for i, t in enumerate(b.log_time)}
    pairs = [(i, where[t]) for i, t in enumerate(a.log_time) if t in where]
    return tuple(np.array(p) for p in zip(*pairs))


def test_true_vs_measured_plots_the_truth_the_measurement_and_what_the_law_used(run):
    plant, measured, nav, state = run[PLANT], run[MEASURED], run[NAVIGATION], run[STATE]
    north, roll, surge, rate, position_error, attitude_error = drawn("true_vs_measured", run).axes[:6]
    zoom = lambda table: table.t >= plant.t[-1] - water_figures.ZOOM_S
    z, zm, zn, zs = zoom(plant), zoom(measured), zoom(nav), zoom(state)
    assert 0 < z.sum() < len(plant) and zm.sum() > 100
    law_pos, law_quat, law_nu = state["pos_d"] + state["pos_err"], state["quat_d"] + state["quat_err"], \
        state["s"] + state["nu_r"]
    for ax, true, seen, used, filtered in ((north, plant["pos"][:, 0], measured["pos"][:, 0], law_pos[:, 0],
                                            nav["pos"][:, 0]),
                                           (surge, plant["nu"][:, 0], measured["nu"][:, 0], law_nu[:, 0],
                                            nav["nu"][:, 0])):
        lines = roles(ax)
        assert_line(only(lines["truth"]), plant.t[z], true[z])
        assert_line(only(lines["measured"]), measured.t[zm], seen[zm])
        assert_line(only(lines["law"]), state.t[zs], used[zs])
        assert np.allclose(used[zs], filtered[zn], rtol=1e-12, atol=1e-12)  # what the law used: the filter's
    # the roll the figure computes equals the FMU's own (logged) on the truth, and on the measurement
    # it is the textbook atan2(R_32, R_33)
    assert np.allclose(water_figures.roll(plant["quat"]), plant["euler"][:, 0], atol=1e-12)
    lines = roles(roll)
    assert_line(only(lines["truth"]), plant.t[z], plant["euler"][z, 0])
    R = rotation(measured["quat"])
    assert np.allclose(only(lines["measured"]).get_ydata(), np.arctan2(R[zm, 2, 1], R[zm, 2, 2]), atol=1e-12)
    R = rotation(law_quat)
    assert np.allclose(only(lines["law"]).get_ydata(), np.arctan2(R[zs, 2, 1], R[zs, 2, 2]), atol=1e-12)
    lines = roles(rate)
    assert_line(only(lines["truth"]), plant.t[z], plant["nu"][z, 5])
    assert_line(only(lines["measured"]), measured.t[zm], measured["nu"][zm, 5])
    # what the law used is the navigation filter's output, its rates the attitude filter's (not the gyro's)
    assert_line(only(lines["law"]), state.t[zs], law_nu[zs, 5])
    assert np.allclose(law_nu[zs, 5], nav["nu"][zn, 5], atol=1e-12) and not np.allclose(law_nu[zs, 5], nav["nu_raw"][zn, 5])
    # the errors against the truth, recomputed on rows matched by time
    i, j = same_time(plant, measured)
    lines = roles(position_error)
    assert np.allclose(only(lines["other"]).get_ydata(), np.linalg.norm(measured["pos"][j] - plant["pos"][i], axis=1))
    i, k = same_time(plant, nav)  # the filter's own log
    assert np.allclose(only(lines["law"]).get_ydata(), np.linalg.norm(nav["pos"][k] - plant["pos"][i], axis=1))
    lines = roles(attitude_error)
    assert np.allclose(only(lines["other"]).get_ydata(), angle_between(measured["quat"][j], plant["quat"][i]), atol=1e-7)
    i, k = same_time(plant, state)
    assert np.allclose(only(lines["law"]).get_ydata(), angle_between(law_quat[k], plant["quat"][i]), atol=1e-7)
    # the filters do better than the raw measurement, on both sides
    for ax in (position_error, attitude_error):
        lines = roles(ax)
        assert np.median(only(lines["law"]).get_ydata()) < np.median(only(lines["other"]).get_ydata())


def body_drag(R, v, current, Dl, Dq) -> np.ndarray:
    """The force the current adds in the body, D(v) v - D(v_rel) v_rel, v_rel = v - R^T c, per axis."""
    v_rel = v - np.einsum("nji,nj->ni", R, current)
    return (Dl + Dq * np.abs(v)) * v - (Dl + Dq * np.abs(v_rel)) * v_rel


def assert_the_plant_applied(run) -> None:
    """`body_drag` is the force the FMU applied, by its own balance: its logged nu_dot at row k is that
    of the state after step k - 1, flown under row k - 1's wrench and current (the current logged with a
    state is the one of the step that follows it), so there D(nu_rel) nu_rel = tau - C(nu) nu - g(q) -
    M nu_dot (model.c), and D(nu) nu minus it is `body_drag` with row k - 1's current, no moment."""
    plant, wrench, scenario = run[PLANT], run["/plant/wrench"], run.scenario
    assert np.array_equal(plant.log_time[:len(wrench)], wrench.log_time)
    value = scenario.plant.value
    M, Dl, Dq = (np.array([value(f"{name}_{a}") for a in ("X", "Y", "Z", "K", "M", "N")]) for name in ("M", "Dl", "Dq"))
    k = np.arange(1, len(wrench))
    nu, R = plant["nu"][k], rotation(plant["quat"][k])
    v, omega = nu[:, :3], nu[:, 3:]
    coriolis = np.hstack((np.cross(omega, M[:3] * v), np.cross(v, M[:3] * v) + np.cross(omega, M[3:] * omega)))
    down = R[:, 2, :]  # k_b = R^T e_3
    r_g_x_down = value("z_GB") * np.stack((-down[:, 1], down[:, 0], np.zeros(len(k))), axis=1)
    restoring = -np.hstack((value("W_minus_B") * down, value("W") * r_g_x_down))
    through_water = wrench["applied"][k - 1] - coriolis - restoring - M * plant["nu_dot"][k]
    added = (Dl + Dq * np.abs(nu)) * nu - through_water
    assert np.allclose(added[:, 3:], 0.0, atol=1e-6)
    assert np.allclose(added[:, :3], body_drag(R, v, plant["current"][k - 1], Dl[:3], Dq[:3]), rtol=1e-9, atol=1e-6)


def test_the_disturbance_figure_plots_the_estimate_against_the_current_drag_the_plant_applies(run):
    plant, state, scenario = run[PLANT], run[STATE], run.scenario
    i, k = same_time(plant, state)
    # the drag the current adds, body frame: D(nu) nu - D(nu_rel) nu_rel, nu_rel = nu - R^T c, per axis
    # (the FMU's model.c), rotated to NED
    R, v = rotation(plant["quat"][i]), plant["nu"][i, :3]
    Dl, Dq = (np.array([scenario.plant.value(f"{name}_{a}") for a in "XYZ"]) for name in ("Dl", "Dq"))
    drag = np.einsum("nij,nj->ni", R, body_drag(R, v, plant["current"][i], Dl, Dq))
    assert np.abs(drag[:, 0]).max() > 50.0  # 0.5 m/s of current at ~4 m/s: a force worth drawing
    assert_the_plant_applied(run)
    axes = drawn("disturbance", run).axes[:3]
    names = water_figures.water.parameter_names(scenario)
    for axis, ax in enumerate(axes):
        lines = roles(ax)
        assert np.allclose(only(lines["truth"]).get_ydata(), drag[:, axis], rtol=1e-9, atol=1e-9)
        assert np.array_equal(only(lines["truth"]).get_xdata(), plant.t[i])
        if axis < 2:  # d_N, d_E: the last two estimates
            assert names[-2 + axis] == "d_" + "NE"[axis]
            assert_line(only(lines["other"]), plant.t[i], state["a_hat"][k, -2 + axis])
        else:  # no d_D beside W - B
            assert not lines["other"]


def test_the_bounds_figure_plots_each_estimate_its_truth_and_its_bounds(run):
    state, scenario = run[STATE], run.scenario
    lower, upper = scenario.controller.bounds()
    truths = water_figures.water.truths(scenario)
    names = water_figures.water.parameter_names(scenario)
    axes = drawn("estimate_bounds", run).axes
    assert [ax.get_title() for ax in axes[:len(names)]] == names
    for k, ax in enumerate(axes[:len(names)]):
        estimate, *levels = ax.get_lines()
        assert_line(estimate, state.t, state["a_hat"][:, k])
        drawn_levels = sorted(float(line.get_ydata()[0]) for line in levels if np.isfinite(line.get_ydata()[0]))
        expected = sorted(x for x in (truths[k], lower[k], upper[k]) if np.isfinite(x))
        assert drawn_levels == expected, names[k]
