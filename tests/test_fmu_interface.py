"""The FMU as other FMI tools see it: conformance checkers, exports, start values, FMU state, errors."""

import ctypes
import math
import os
import re
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from cosim import tool
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from bridge.plant import Plant, PlantError
from fmu_src import generate
from fmu_src.variables import VARIABLES
from uuv.cli.main import main as uuv

FMI2_FUNCTIONS = """
fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance
fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate fmi2Reset
fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal fmi2SetInteger fmi2SetBoolean
fmi2SetString fmi2GetFMUstate fmi2SetFMUstate fmi2FreeFMUstate fmi2SerializedFMUstateSize
fmi2SerializeFMUstate fmi2DeSerializeFMUstate fmi2GetDirectionalDerivative
fmi2EnterEventMode fmi2NewDiscreteStates fmi2EnterContinuousTimeMode fmi2CompletedIntegratorStep
fmi2SetTime fmi2SetContinuousStates fmi2GetDerivatives fmi2GetEventIndicators
fmi2GetContinuousStates fmi2GetNominalsOfContinuousStates
fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives fmi2DoStep fmi2CancelStep fmi2GetStatus
fmi2GetRealStatus fmi2GetIntegerStatus fmi2GetBooleanStatus fmi2GetStringStatus
""".split()


@pytest.fixture(scope="module")
def fmu_file(built_fmu, tmp_path_factory):
    """UUVPlant.fmu written by the user-facing command."""
    path = tmp_path_factory.mktemp("fmu") / "UUVPlant.fmu"
    assert uuv(["fmu", "build", "-o", str(path)]) == 0
    return path


def test_fmu_archive_has_binary_sources_and_description(fmu_file):
    names = set(zipfile.ZipFile(fmu_file).namelist())
    assert {"modelDescription.xml", "binaries/linux64/UUVPlant.so", "sources/fmi2.c", "sources/instance.c",
            "sources/instance.h", "sources/model.c", "sources/variables.c", "sources/variables.h", "sources/model.h",
            "sources/fmi2Functions.h"} <= names
    description = read_model_description(str(fmu_file))
    listed = [s.sourceFiles for c in description.buildConfigurations for s in c.sourceFileSets]
    assert listed and all(files == ["fmi2.c", "instance.c", "model.c", "variables.c"] for files in listed)


def test_fmpy_validate_finds_no_problems(fmu_file):
    assert validate_fmu(str(fmu_file)) == []
    assert subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu_file)]).returncode == 0


@pytest.mark.slow
def test_fmutool_check_reports_no_errors(fmu_file):
    fmutool = tool("fmutool")  # the test environment's (beside sys.executable), activated or not
    assert fmutool, "fmutool (fmu-manipulation-toolbox) is not installed: pip install -e '.[test]'"
    result = subprocess.run([fmutool, "-input", str(fmu_file), "-check"], capture_output=True, text=True)
    output = result.stdout + result.stderr
    assert "This FMU seems to be compliant with FMI-2.0" in output, output
    assert "No semantic error against the FMI-2 standard" in output, output
    problems = [line for line in output.splitlines() if line.split("|")[0].strip() in ("ERROR", "WARNING")]
    assert problems == [], output


def test_exactly_the_44_fmi2_functions_are_exported(built_fmu):
    library = built_fmu.unzipped / "binaries" / "linux64" / "UUVPlant.so"
    dll = ctypes.CDLL(str(library))
    missing = [name for name in FMI2_FUNCTIONS if not hasattr(dll, name)]
    assert len(FMI2_FUNCTIONS) == 44 and missing == []
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(library)], capture_output=True, text=True,
                             check=True).stdout
    exported = {line.split()[-1] for line in symbols.splitlines() if line.split()[1] == "T"}
    assert exported == set(FMI2_FUNCTIONS)  # -fvisibility=hidden: nothing else leaks


def test_every_xml_start_value_is_what_the_binary_returns(built_fmu):
    description = read_model_description(str(built_fmu.unzipped))
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=str(built_fmu.unzipped),
                    modelIdentifier="UUVPlant", instanceName="starts")
    fmu.instantiate()
    try:
        with_start = [v for v in description.modelVariables if v.start is not None]
        assert len(with_start) == sum(v.start is not None for v in VARIABLES) > 40
        for v in with_start:
            value = fmu.getReal([v.valueReference])[0] if v.type == "Real" else fmu.getInteger([v.valueReference])[0]
            assert value == float(v.start), v.name
    finally:
        fmu.freeInstance()


def test_model_description_names_match_the_contract(built_fmu):
    description = read_model_description(str(built_fmu.unzipped))
    by_name = {v.name: v for v in description.modelVariables}
    axes = "X Y Z K M N".split()
    for name in ["tau_" + a for a in axes] + ["current_N", "current_E", "current_D"]:
        assert by_name[name].causality == "input"
    for name in "pos_N pos_E pos_D quat_w quat_x quat_y quat_z u v w p q r".split():
        assert (by_name[name].causality, by_name[name].initial) == ("output", "exact")
    for name in ["roll", "pitch", "yaw", "error_code"] + [f"tauApplied_{a}" for a in axes] + \
            [f"{n}_dot" for n in "uvwpqr"]:
        assert by_name[name].causality == "output"
    parameters = [f"{p}_{a}" for p in ("M", "Dl", "Dq", "tauMax") for a in axes] + ["max_step", "W_minus_B", "z_GB"]
    for name in parameters:
        assert by_name[name].causality == "parameter"
    assert by_name["error_code"].type == "Integer"
    assert [by_name[n].start for n in ("M_X", "Dl_Y", "Dq_N", "tauMax_K", "max_step")] == \
        ["215.0", "100.0", "100.0", "1000000.0", "0.001"]
    assert len(description.derivatives) == 21  # pose 7, twist 6, the eight thrusters' lag


def test_the_xml_attributes_are_quoted_as_the_standard_library_quotes_them():
    """The generator's own `quoteattr` (the stdlib's module imports urllib, http and ssl: ~60 ms of
    every bridge's start) writes what `xml.sax.saxutils.quoteattr` writes, so the generated
    modelDescription.xml, the GUID and the cache key are the same as before."""
    from xml.sax.saxutils import quoteattr as reference

    texts = ["", "plain", "a < b > c & d", 'say "hi"', "it's", "both ' and \"", "&amp; stays escaped once",
             "tab\tnew\nline\rreturn", "M nu_dot + C(nu) nu = sat(tau)", "\u00b0C, \u00b5s"]
    texts += [v.name for v in VARIABLES] + [v.description for v in VARIABLES]
    assert [generate.quoteattr(t) for t in texts] == [reference(t) for t in texts]


def test_fmu_state_get_set_continues_bit_identically(built_fmu):
    with Plant(nu=[1.0, 0.2, -0.1, 0.3, -0.2, 0.4]) as plant:
        plant.set_wrench([300, -50, 20, 10, -5, 8])
        for _ in range(50):
            plant.step(0.01)
        saved = plant.get_fmu_state()
        blob = plant.serialize()
        first = [plant.step(0.01).copy() for _ in range(100)]
        plant.set_fmu_state(saved)
        again = [plant.step(0.01).copy() for _ in range(100)]
        plant.free_fmu_state(saved)
        assert np.array_equal(first, again)
        with Plant(nu=[0, 0, 0, 0, 0, 0]) as other:  # a fresh instance takes the serialized state whole
            other.deserialize(blob, time=0.5)
            assert np.array_equal(first, [other.step(0.01).copy() for _ in range(100)])


def test_a_serialized_state_of_another_shape_is_refused(built_fmu):
    with Plant() as plant:
        blob = bytearray(plant.serialize())
        blob[0:4] = b"XXXX"
        with pytest.raises(PlantError, match="not a state of this FMU"):
            plant.deserialize(bytes(blob), time=0.0)
        with pytest.raises(PlantError, match="bytes is not a state"):
            plant.deserialize(bytes(blob[:-8]), time=0.0)


def test_two_instances_in_one_process_are_independent(built_fmu):
    def run(plant, wrench, steps):
        plant.set_wrench(wrench)
        return [plant.step(0.01).copy() for _ in range(steps)]

    alone_a = run(Plant(nu=[0.5, 0, 0, 0, 0, 0.1]), [100, 0, 0, 0, 0, 5], 40)
    alone_b = run(Plant({"M_X": 400.0}, nu=[0, 0.3, 0, 0.2, 0, 0]), [0, 50, 0, 3, 0, 0], 40)
    a, b = Plant(nu=[0.5, 0, 0, 0, 0, 0.1]), Plant({"M_X": 400.0}, nu=[0, 0.3, 0, 0.2, 0, 0])
    a.set_wrench([100, 0, 0, 0, 0, 5])
    b.set_wrench([0, 50, 0, 3, 0, 0])
    together_a, together_b = [], []
    for _ in range(40):
        together_a.append(a.step(0.01).copy())
        together_b.append(b.step(0.01).copy())
    assert np.array_equal(alone_a, together_a) and np.array_equal(alone_b, together_b)
    with pytest.raises(PlantError):
        a.set_wrench([math.nan] * 6)
    assert a.error_code == 2 and b.error_code == 0 and len(b.messages) == 0  # errors stay with their instance


@pytest.mark.parametrize("name, value, message", [
    ("M_Y", 0.0, "M_Y = 0: inertia must be > 0"),
    ("M_N", -3.0, "M_N = -3: inertia must be > 0"),
    ("Dl_K", -1.0, "Dl_K = -1: linear drag must be >= 0"),
    ("Dq_X", -0.5, "Dq_X = -0.5: quadratic drag must be >= 0"),
    ("tauMax_Z", 0.0, "tauMax_Z = 0: actuator limit must be > 0"),
    ("max_step", 0.0, "max_step = 0: must be > 0"),
    ("z_GB", 0.05, "z_GB = 0.05: a CG offset needs the weight W > 0"),
])
def test_invalid_parameters_fail_initialisation_naming_the_variable(built_fmu, name, value, message):
    with pytest.raises(PlantError) as error:
        Plant({name: value})
    assert str(error.value) == message


def test_a_zero_initial_quaternion_fails_initialisation(built_fmu):
    with pytest.raises(PlantError, match="quat_w, quat_x, quat_y, quat_z: the initial quaternion is zero"):
        Plant(quat=[0, 0, 0, 0])


def test_an_unnormalised_initial_quaternion_is_normalised(built_fmu):
    with Plant(quat=[2, 0, 0, 2]) as plant:
        assert np.allclose(plant.quat, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-15)
        assert plant.euler[2] == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_and_the_state_untouched(built_fmu, bad):
    clean, dirty = Plant(nu=[1, 0, 0, 0, 0, 0.2]), Plant(nu=[1, 0, 0, 0, 0, 0.2])
    for plant in (clean, dirty):
        plant.set_wrench([100, 0, 0, 0, 0, 3])
        plant.step(0.01)
    with pytest.raises(PlantError, match=r"tau_M = .* refused \(not finite\); value kept"):
        dirty.set_wrench([1, 2, 3, 4, bad, 6])  # all or nothing: tau_X..tau_K are not taken either
    with pytest.raises(PlantError, match=r"current_E = .* refused"):
        dirty.set_current([0.1, bad, 0.0])
    assert dirty.error_code == 2
    for _ in range(10):
        assert np.array_equal(clean.step(0.01), dirty.step(0.01))


def test_a_step_that_would_go_non_finite_keeps_the_last_good_state(built_fmu):
    with Plant({"tauMax_X": 1e308}, nu=[1, 0, 0, 0, 0, 0]) as plant:
        plant.step(0.01)
        good = plant.outputs.copy()
        plant.set_wrench([1e300, 0, 0, 0, 0, 0])
        with pytest.raises(PlantError, match="would give a non-finite state; the last good state is kept"):
            plant.step(0.01)
        assert plant.error_code == 3
        assert np.array_equal(plant.outputs[:13], good[:13])
        plant.set_wrench([0] * 6)  # the host carries on from the kept state and time
        plant.step(0.01)
        assert plant.time == pytest.approx(0.02)
        assert np.all(np.isfinite(plant.outputs))


def test_calls_out_of_place_are_errors_not_crashes(built_fmu):
    with Plant() as plant:
        with pytest.raises(PlantError, match="roll is calculated by the FMU and cannot be set"):
            plant.set({"roll": 1.0})
        with pytest.raises(PlantError, match="M_X can only be set before initialisation ends"):
            plant.set({"M_X": 100.0})
        with pytest.raises(ValueError, match="no FMU variable named 'tau_x' \\(did you mean 'tau_X'\\?\\)"):
            plant.set({"tau_x": 1.0})
        plant.time = 5.0  # a master whose clock disagrees with the FMU's
        with pytest.raises(PlantError, match="currentCommunicationPoint = 5 but the FMU is at t = 0"):
            plant.step(0.01)
        plant.time = 0.0
        with pytest.raises(PlantError, match="communicationStepSize = -0.01 must be > 0"):
            plant.step(-0.01)
        assert plant.error_code == 4


def test_a_wrong_guid_is_refused(built_fmu):
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=str(built_fmu.unzipped),
                    modelIdentifier="UUVPlant", instanceName="wrong")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate()


def test_fmpy_simulates_it_as_a_drop_in_in_both_interfaces(fmu_file):
    start = {"u": 1.0, "r": 0.1}
    cs = simulate_fmu(str(fmu_file), fmi_type="CoSimulation", stop_time=2.0, output_interval=0.01,
                      start_values=start, output=["pos_N", "yaw"])
    me = simulate_fmu(str(fmu_file), fmi_type="ModelExchange", stop_time=2.0, output_interval=0.01,
                      start_values=start, relative_tolerance=1e-9, output=["pos_N", "yaw"])
    assert cs["pos_N"][-1] > 1.0 and cs["yaw"][-1] > 0.05
    assert cs["pos_N"][-1] == pytest.approx(me["pos_N"][-1], abs=1e-6)


@pytest.mark.slow
def test_the_sources_rebuild_the_fmu_with_fmpys_cmake_route(fmu_file, tmp_path):
    """A user on another platform rebuilds from sources/ (what `fmpy compile` does)."""
    from fmpy.build import build_platform_binary
    unzipped = tmp_path / "unzipped"
    zipfile.ZipFile(fmu_file).extractall(unzipped)
    (unzipped / "binaries" / "linux64" / "UUVPlant.so").unlink()
    build_platform_binary(str(unzipped))
    result = simulate_fmu(str(unzipped), fmi_type="CoSimulation", stop_time=1.0, start_values={"u": 1.0},
                          output=["pos_N"])
    assert 0.5 < result["pos_N"][-1] < 1.0


@pytest.mark.slow
def test_the_cache_build_is_safe_under_concurrent_first_use(tmp_path):
    """Two processes building into one empty cache both get the same, complete FMU."""
    env = dict(os.environ, UUV_COSIM_CACHE=str(tmp_path))
    code = "from fmu_src.build import cached_fmu; b = cached_fmu(); print(b.fmu, b.guid)"
    processes = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
                 for _ in range(3)]
    outputs = {p.communicate()[0].strip() for p in processes}
    assert all(p.returncode == 0 for p in processes)
    assert len(outputs) == 1
    assert [p.name for p in tmp_path.iterdir()] == [outputs.pop().split()[0].split("/")[-2]]


def test_the_readme_documents_every_variable_and_error_code():
    from pathlib import Path

    from fmu_src.variables import ERROR_CODES
    readme = Path(__file__).resolve().parents[1].joinpath("README.md").read_text()
    table = readme[readme.index("| variables | causality"):]
    table = table[:table.index("\n\n")]
    for v in VARIABLES:
        prefix = v.name.rsplit("_", 1)[0]
        ranged = f"{prefix}_X .. {prefix}_N" in table or (v.name.startswith("der(") and "der(pos_N) .. der(quat_z)" in table)
        ranged = ranged or f"`{re.sub(r'_[0-9]+', '_i', v.name)}" in table or f" {re.sub(r'_[0-9]+', '_i', v.name)}" in table
        assert f"`{v.name}" in table or f" {v.name} " in table or f" {v.name}`" in table or ranged, v.name
    for code, doc in ERROR_CODES.values():
        assert f"{code} " in table.split("`error_code`")[1].split("\n")[0], doc
