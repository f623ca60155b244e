"""The FMI 3.0 build of the same table and model: what checkers and fmpy see, and that it computes what
the FMI 2.0 build computes (co-simulation to 1e-12, Model Exchange within the integrator's tolerance)."""

import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fmu_src.build import cached_fmu
from fmu_src.variables import AXES, VR
from uuv.cli.main import main as uuv

FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")


def _fmi3_function_names():
    """The standard's own list: every `FMI3_Export fmi3XxxTYPE fmi3Xxx;` of the vendored header."""
    import re

    from fmu_src.generate import SOURCE_DIR
    return set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", (SOURCE_DIR / "fmi3" / "fmi3Functions.h").read_text()))


@pytest.fixture(scope="module")
def fmu3():
    return cached_fmu(3)


@pytest.fixture(scope="module")
def fmu3_file(fmu3, tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu3") / "UUVPlant.fmu"
    assert uuv(["fmu", "build", "--fmi", "3", "-o", str(path)]) == 0
    return path


def test_fmu3_archive_layout(fmu3_file):
    names = set(zipfile.ZipFile(fmu3_file).namelist())
    assert {"modelDescription.xml", "binaries/x86_64-linux/UUVPlant.so", "sources/fmi3.c", "sources/instance.c",
            "sources/model.c", "sources/variables.c", "sources/buildDescription.xml",
            *(f"sources/{h}" for h in FMI3_HEADERS)} <= names
    assert not any(n.startswith("sources/fmi2") or n.startswith("binaries/linux64") for n in names)
    description = read_model_description(str(fmu3_file))
    assert description.fmiVersion == "3.0"
    assert description.modelExchange and description.coSimulation
    listed = [s.sourceFiles for c in description.buildConfigurations for s in c.sourceFileSets]
    assert listed == [["fmi3.c", "instance.c", "model.c", "variables.c"]]


def test_fmpy_validate_passes_on_the_fmi3_fmu(fmu3_file):
    assert validate_fmu(str(fmu3_file)) == []
    assert subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu3_file)]).returncode == 0


def test_fmi3_description_has_the_fmi2_variables_and_structure(fmu3, built_fmu):
    """Read both descriptions with fmpy: same names, value references, types, causalities and starts;
    time is the one extra (FMI 3's independent variable); the same outputs, derivatives, initial unknowns."""
    d2, d3 = read_model_description(str(built_fmu.unzipped)), read_model_description(str(fmu3.unzipped))
    types = {"Real": "Float64", "Integer": "Int32"}

    def row(v, fmi):
        return (v.name, v.valueReference, types.get(v.type, v.type) if fmi == 2 else v.type, v.causality,
                v.variability, v.initial, None if v.start is None else float(v.start))

    v2 = [row(v, 2) for v in d2.modelVariables]
    v3 = [row(v, 3) for v in d3.modelVariables]
    assert v3[0] == ("time", len(v2), "Float64", "independent", "continuous", None, None)
    assert v3[1:] == v2
    assert d3.guid == fmu3.guid and d3.guid != d2.guid  # instantiationToken: the hash of the FMI 3 sources

    def names(unknowns):
        return [u.variable.name for u in unknowns]

    assert names(d3.outputs) == names(d2.outputs)
    assert names(d3.derivatives) == names(d2.derivatives) and len(d3.derivatives) == 21
    assert names(d3.initialUnknowns) == names(d2.initialUnknowns)
    assert [v.derivative.name for v in d3.modelVariables if v.derivative] == \
        [v.derivative.name for v in d2.modelVariables if v.derivative]


def test_exactly_the_fmi3_functions_are_exported(fmu3):
    expected = _fmi3_function_names()
    assert len(expected) == 75
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(fmu3.binary())], capture_output=True, text=True,
                             check=True).stdout
    assert {line.split()[-1] for line in symbols.splitlines() if line.split()[1] == "T"} == expected


# ---- the same numbers as FMI 2 ----------------------------------------------------------------------

CURRENT = (0.3, -0.2, 0.05)


def _random_wrench_with_current(seconds=60.0, hold=0.5, seed=16):
    """A seeded piecewise-constant wrench (new value every `hold` s) and a constant current, as an fmpy
    input signal."""
    rng = np.random.default_rng(seed)
    scale = np.array([300, 150, 150, 20, 40, 40.0])
    times = np.arange(0.0, seconds, hold)
    rows = []
    for k, t in enumerate(times):
        tau = rng.uniform(-1, 1, 6) * scale
        if k > 0:
            rows.append((t, *rows[-1][1:]))  # the step: previous value up to t, the new one from t
        rows.append((t, *tau, *CURRENT))
    rows.append((seconds, *rows[-1][1:]))
    return np.array(rows, dtype=[("time", float)] + [(f"tau_{a}", float) for a in AXES] +
                    [(f"current_{c}", float) for c in "NED"])


START = {"u": 0.5, "W_minus_B": 2.0, "W": 400.0, "z_GB": 0.01}
OUTPUTS = ["pos_N", "pos_E", "pos_D", "quat_w", "quat_x", "quat_y", "quat_z", "u", "v", "w", "p", "q", "r", "yaw",
           "u_dot", "tauApplied_X"]


def _simulate(fmu, fmi_type, **kwargs):
    return simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=60.0, output_interval=0.01,
                        input=_random_wrench_with_current(), start_values=START, output=OUTPUTS, **kwargs)


@pytest.mark.slow
def test_fmi3_co_simulation_equals_fmi2_over_a_minute_of_random_wrench_with_current(fmu3, built_fmu):
    cs2, cs3 = _simulate(built_fmu.unzipped, "CoSimulation"), _simulate(fmu3.unzipped, "CoSimulation")
    assert len(cs3) == len(cs2) == 6001
    assert np.ptp(cs2["pos_N"]) > 1.0 and np.ptp(cs2["yaw"]) > 0.5  # it went somewhere
    assert np.ptp(cs2["u"]) > 0.3  # the current and the wrench both act (u relative to the water)
    for name in OUTPUTS:
        assert np.max(np.abs(cs3[name] - cs2[name])) <= 1e-12, name


@pytest.mark.slow
def test_fmi3_model_exchange_agrees_with_its_co_simulation_and_with_fmi2(fmu3, built_fmu):
    me3 = _simulate(fmu3.unzipped, "ModelExchange", relative_tolerance=1e-9, record_events=False)
    me2 = _simulate(built_fmu.unzipped, "ModelExchange", relative_tolerance=1e-9, record_events=False)
    cs3 = _simulate(fmu3.unzipped, "CoSimulation")
    for name in ("pos_N", "pos_E", "pos_D", "u", "r"):
        assert np.max(np.abs(me3[name] - cs3[name])) < 1e-5, name  # CVode at rtol 1e-9 vs RK4 at 1 ms
        assert np.max(np.abs(me3[name] - me2[name])) < 1e-9, name  # the same integrator on the same equations


# ---- errors, as in FMI 2 -----------------------------------------------------------------------------

class Slave3:
    """FMU3Slave with the FMU's log messages kept."""

    def __init__(self, built):
        self.messages = []
        self.fmu = FMU3Slave(guid=built.guid, unzipDirectory=str(built.unzipped), modelIdentifier="UUVPlant",
                             instanceName="fmi3")
        self.fmu.instantiate(logMessage=lambda env, status, category, message:
                             self.messages.append((status, message.decode())))

    def error_code(self):
        return self.fmu.getInt32([VR["error_code"]])[0]

    def close(self):
        self.fmu.freeInstance()


@pytest.fixture
def slave3(fmu3):
    s = Slave3(fmu3)
    yield s
    s.close()


def test_fmi3_refuses_a_bad_parameter_at_exit_initialization_mode(slave3):
    fmu = slave3.fmu
    fmu.enterInitializationMode(startTime=0.0)
    fmu.setFloat64([VR["Dq_K"]], [-2.0])
    with pytest.raises(FMICallException, match="fmi3ExitInitializationMode failed with status 3"):
        fmu.exitInitializationMode()
    assert slave3.messages[-1] == (3, "Dq_K = -2: quadratic drag must be >= 0")
    assert slave3.error_code() == 1


def test_fmi3_refuses_a_non_finite_input_and_keeps_the_old_value(slave3):
    fmu = slave3.fmu
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.setFloat64([VR["tau_X"], VR["current_E"]], [100.0, 0.1])
    with pytest.raises(FMICallException, match="status 3"):
        fmu.setFloat64([VR["tau_X"], VR["current_E"]], [5.0, float("inf")])
    assert slave3.messages[-1] == (3, "fmi3SetFloat64: current_E = inf refused (not finite); value kept")
    assert fmu.getFloat64([VR["tau_X"], VR["current_E"]]) == [100.0, 0.1]  # all or nothing
    assert slave3.error_code() == 2
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
    assert fmu.getFloat64([VR["tauApplied_X"]]) == [100.0]
    assert fmu.getFloat64([len(VR)]) == [pytest.approx(0.1)]  # time, the independent variable


def test_fmi3_refuses_event_mode_in_co_simulation_and_a_wrong_token(fmu3):
    messages = []
    log = lambda env, status, category, message: messages.append(message.decode())  # noqa: E731
    fmu = FMU3Slave(guid=fmu3.guid, unzipDirectory=str(fmu3.unzipped), modelIdentifier="UUVPlant")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(eventModeUsed=True, logMessage=log)
    assert "eventModeUsed = true, but this FMU has no Event Mode" in messages[-1]
    wrong = FMU3Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=str(fmu3.unzipped),
                      modelIdentifier="UUVPlant")
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate(logMessage=log)
    assert messages[-1].startswith("fmi3InstantiateCoSimulation: instantiationToken {00000000")
