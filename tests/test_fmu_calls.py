"""The FMI 2 layer driven call by call through fmpy's FMU2Slave/FMU2Model: phase rules of fmi2Reset and
fmi2SetTime, refused Model Exchange states, out-of-memory reporting, and the generated state indices."""

import ctypes
import itertools
import math
import re
import shutil
from collections import deque

import pytest
from fmpy import calloc, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2Real,
)
from fmpy.logging import addLoggerProxy

import bridge.plant as plant_module
from fmu_src import build
from fmu_src.variables import ERROR_CODES, STATES, VARIABLES, VR

ERR = {name: code for name, (code, _) in ERROR_CODES.items()}
_ids = itertools.count(10_000)


class Logged:
    """An fmpy FMU2 object whose FMU logs into `messages`, through the project's one logger proxy
    (fmpy keeps a single Python logger per process; bridge.plant dispatches by componentEnvironment)."""

    def __init__(self, cls, unzipped, guid=None, instantiate=True):
        self.messages = deque(maxlen=50)
        self.id = next(_ids)
        plant_module._SINKS[self.id] = self.messages
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = plant_module._LOGGER
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.callbacks.componentEnvironment = self.id
        addLoggerProxy(ctypes.byref(self.callbacks))
        guid = guid or read_model_description(str(unzipped)).guid
        self.fmu = cls(guid=guid, unzipDirectory=str(unzipped), modelIdentifier="UUVPlant", instanceName="calls")
        if instantiate:
            self.fmu.instantiate(callbacks=self.callbacks)

    def refused(self, call, *args, match):
        """`call(*args)` must fail with fmi2Error and log a message matching `match`."""
        mark = len(self.messages)
        with pytest.raises(FMICallException, match="status 3"):
            call(*args)
        logged = [m for _, _, m in list(self.messages)[mark:]]
        assert logged and re.search(match, logged[-1]), logged

    @property
    def error_code(self):
        return self.fmu.getInteger([VR["error_code"]])[0]

    def close(self):
        self.fmu.freeInstance()
        plant_module._SINKS.pop(self.id, None)


def _states(fmu):
    x = (fmi2Real * len(STATES))()
    fmu.getContinuousStates(x, len(x))
    return list(x)


def _derivatives(fmu):
    dx = (fmi2Real * len(STATES))()
    fmu.getDerivatives(dx, len(dx))
    return list(dx)


@pytest.fixture
def model(built_fmu):
    """A Model Exchange instance in Instantiated."""
    logged = Logged(FMU2Model, built_fmu.unzipped)
    yield logged
    logged.close()


@pytest.fixture
def slave(built_fmu):
    logged = Logged(FMU2Slave, built_fmu.unzipped)
    yield logged
    logged.close()


def _to_continuous_time(fmu, start=None):
    fmu.setupExperiment(startTime=0.0)
    for name, value in (start or {}).items():
        fmu.setReal([VR[name]], [value])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()


# ---- fmi2SetTime: Event Mode and Continuous-Time Mode only (FMI 2.0, 3.2.3) ---------------------------

def test_set_time_is_refused_before_initialisation_ends_and_after_terminate(model):
    fmu = model.fmu
    model.refused(fmu.setTime, 1.0, match=r"^fmi2SetTime: not allowed in this state of the FMU$")
    assert model.error_code == ERR["ERR_CALL"]
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    model.refused(fmu.setTime, 1.0, match="fmi2SetTime: not allowed")
    fmu.exitInitializationMode()
    fmu.setTime(0.5)  # Event Mode
    fmu.enterContinuousTimeMode()
    fmu.setTime(0.75)  # Continuous-Time Mode
    fmu.terminate()
    model.refused(fmu.setTime, 1.0, match="fmi2SetTime: not allowed")


def test_set_continuous_states_only_in_continuous_time_mode(model):
    """FMI 2.0, 3.2.3: fmi2SetContinuousStates belongs to Continuous-Time Mode alone; in Instantiated,
    Initialization and Event Mode it is refused and the states stay the start values."""
    fmu = model.fmu
    x = [v.start for v in VARIABLES[:len(STATES)]]
    moved = list(x)
    moved[VR["pos_N"]] = 3.0
    states = (fmi2Real * len(moved))(*moved)
    model.refused(fmu.setContinuousStates, states, len(moved), match=r"^fmi2SetContinuousStates: not allowed")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    model.refused(fmu.setContinuousStates, states, len(moved), match=r"^fmi2SetContinuousStates: not allowed")
    fmu.exitInitializationMode()  # Event Mode
    model.refused(fmu.setContinuousStates, states, len(moved), match=r"^fmi2SetContinuousStates: not allowed")
    assert _states(fmu) == x
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    fmu.setContinuousStates(states, len(moved))
    assert _states(fmu) == moved


def test_set_time_is_not_a_co_simulation_call(slave):
    fmu = slave.fmu
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    set_time = fmu.dll.fmi2SetTime
    set_time.argtypes, set_time.restype = [ctypes.c_void_p, ctypes.c_double], ctypes.c_int
    assert set_time(fmu.component, 1.0) == 3  # fmi2Error: a slave's time moves only by fmi2DoStep
    assert slave.messages[-1][2] == "fmi2SetTime: not allowed in this state of the FMU"
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)  # its clock was not moved


# ---- fmi2Reset: allowed in every state after fmi2Instantiate, back to Instantiated ---------------------

def _run_cs(fmu, steps=20, start=None):
    fmu.setupExperiment(startTime=0.0)
    for name, value in (start or {}).items():
        fmu.setReal([VR[name]], [value])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([VR["tau_X"], VR["tau_N"]], [200.0, 15.0])
    t = 0.0
    for _ in range(steps):
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.01)
        t += 0.01
    return fmu.getReal(list(range(len(STATES))))


@pytest.mark.parametrize("phase", ["instantiated", "initialization", "step", "after an error", "terminated"])
def test_reset_in_every_co_simulation_state_gives_a_fresh_instance(built_fmu, slave, phase):
    fmu = slave.fmu
    if phase != "instantiated":
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([VR["M_X"], VR["u"]], [400.0, 1.0])
        fmu.enterInitializationMode()
    if phase in ("step", "after an error", "terminated"):
        fmu.exitInitializationMode()
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    if phase == "after an error":
        slave.refused(fmu.setReal, [VR["tau_X"]], [math.nan], match="tau_X = nan refused")
        assert slave.error_code == ERR["ERR_NONFINITE_INPUT"]
    if phase == "terminated":
        fmu.terminate()
    fmu.reset()
    assert slave.error_code == 0
    starts = {v.name: v.start for v in VARIABLES if v.start is not None}
    assert fmu.getReal([VR["M_X"], VR["u"], VR["pos_N"]]) == [starts["M_X"], starts["u"], starts["pos_N"]]
    fresh = Logged(FMU2Slave, built_fmu.unzipped)
    try:
        assert _run_cs(fmu) == _run_cs(fresh.fmu)  # from t = 0 again, bit for bit as a new instance
    finally:
        fresh.close()


@pytest.mark.parametrize("phase", ["event", "continuous"])
def test_reset_in_model_exchange_modes_gives_a_fresh_instance(model, phase):
    fmu = model.fmu
    _to_continuous_time(fmu, {"u": 1.0, "r": 0.3})
    fmu.setTime(2.0)
    if phase == "event":
        fmu.enterEventMode()
    fmu.reset()
    model.refused(fmu.setTime, 0.0, match="fmi2SetTime: not allowed")  # Instantiated again
    _to_continuous_time(fmu)
    assert _states(fmu) == [v.start for v in VARIABLES[:len(STATES)]]
    assert _derivatives(fmu) == [0.0] * len(STATES)


# ---- Model Exchange: a quaternion the kinematics cannot divide by is refused ----------------------------

@pytest.mark.parametrize("quat, why", [([0.0, 0.0, 0.0, 0.0], "is zero"), ([1e200, 1e200, 0.0, 0.0], "overflows")])
def test_model_exchange_refuses_a_zero_or_overflowing_quaternion(model, quat, why):
    fmu = model.fmu
    _to_continuous_time(fmu, {"u": 1.0, "r": 0.2})
    before, dx_before = _states(fmu), _derivatives(fmu)
    x = list(before)
    x[VR["quat_w"]:VR["quat_z"] + 1] = quat
    model.refused(fmu.setContinuousStates, (fmi2Real * len(x))(*x), len(x),
                  match=rf"^fmi2SetContinuousStates: quat_w, quat_x, quat_y, quat_z = .* refused \(norm {why}; "
                        r"a rotation needs a non-zero quaternion\); states kept$")
    assert model.error_code == ERR["ERR_NONFINITE_INPUT"]
    assert _states(fmu) == before and _derivatives(fmu) == dx_before
    assert all(math.isfinite(d) for d in dx_before)


def test_model_exchange_still_takes_a_slightly_unnormalised_quaternion(model):
    fmu = model.fmu
    _to_continuous_time(fmu, {"r": 0.2})
    x = _states(fmu)
    x[VR["quat_w"]] = 1.001
    fmu.setContinuousStates((fmi2Real * len(x))(*x), len(x))
    dx = _derivatives(fmu)
    # the drift correction k (1 - q'q) q pulls it back: d quat_w/dt = (1 - 1.001^2) 1.001 at rest in pitch/roll
    assert dx[VR["quat_w"]] == pytest.approx((1 - 1.001 ** 2) * 1.001, rel=1e-12)
    assert model.error_code == 0


# ---- out of memory is its own error_code -----------------------------------------------------------------

FAILING_MALLOC = r"""
#include <stddef.h>
void *__real_malloc(size_t size);
static int failures;
__attribute__((visibility("default"))) void uuv_test_fail_mallocs(int n) { failures = n; }
void *__wrap_malloc(size_t size) {
    if (failures > 0) { failures--; return NULL; }
    return __real_malloc(size);
}
"""


@pytest.fixture(scope="module")
def fmu_with_failing_malloc(built_fmu, tmp_path_factory):
    """The FMU's own sources linked with malloc wrapped (-Wl,--wrap=malloc): a test can make the next
    allocations inside the FMU fail, which no real importer can arrange on demand."""
    tree = tmp_path_factory.mktemp("oom") / "UUVPlant"
    shutil.copytree(built_fmu.unzipped, tree)
    shim = tree.parent / "failing_malloc.c"
    shim.write_text(FAILING_MALLOC)
    build.compile_library(tree / "sources", tree / "binaries" / "linux64" / "UUVPlant.so",
                          extra_sources=[shim], extra_flags=["-Wl,--wrap=malloc"])
    return tree


@pytest.mark.slow
def test_out_of_memory_is_reported_as_such_not_as_a_call_out_of_place(fmu_with_failing_malloc):
    slave = Logged(FMU2Slave, fmu_with_failing_malloc)
    try:
        fmu = slave.fmu
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fail_mallocs = fmu.dll.uuv_test_fail_mallocs
        fail_mallocs.argtypes, fail_mallocs.restype = [ctypes.c_int], None
        fail_mallocs(1)
        slave.refused(fmu.getFMUstate, match=r"^fmi2GetFMUstate: out of memory \(\d+ bytes for a state copy\)$")
        assert slave.error_code == ERR["ERR_MEMORY"] != ERR["ERR_CALL"]
        state = fmu.getFMUstate()  # the allocator works again: so does the call
        blob = fmu.serializeFMUstate(state)
        fmu.freeFMUstate(state)
        fail_mallocs(1)
        slave.refused(fmu.deSerializeFMUstate, blob, match="^fmi2DeSerializeFMUstate: out of memory")
        assert slave.error_code == ERR["ERR_MEMORY"]
    finally:
        slave.close()


def test_out_of_memory_at_instantiation_is_logged(fmu_with_failing_malloc):
    dll = ctypes.CDLL(str(fmu_with_failing_malloc / "binaries" / "linux64" / "UUVPlant.so"))
    dll.uuv_test_fail_mallocs.argtypes = [ctypes.c_int]
    dll.uuv_test_fail_mallocs(1)  # the instance name's copy
    slave = Logged(FMU2Slave, fmu_with_failing_malloc, instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.fmu.instantiate(callbacks=slave.callbacks)
    assert [m for _, _, m in slave.messages] == ["fmi2Instantiate: out of memory"]
    plant_module._SINKS.pop(slave.id)


# ---- the C state indices are the table's ----------------------------------------------------------------

def test_generated_state_indices_match_the_model_description(built_fmu):
    """IX_POS/IX_QUAT/IX_NU in variables.h against fmpy's reading of modelDescription.xml: the state
    vector is the first value references, in the order of the <Derivatives>."""
    header = (built_fmu.unzipped / "sources" / "variables.h").read_text()
    blocks = dict((k, int(v)) for k, v in re.findall(r"#define IX_(\w+) (\d+)", header))
    description = read_model_description(str(built_fmu.unzipped))
    by_name = {v.name: v.valueReference for v in description.modelVariables}
    assert blocks == {"POS": by_name["pos_N"], "QUAT": by_name["quat_w"], "NU": by_name["u"],
                      "THRUST": by_name["thrust_1"]} == {"POS": 0, "QUAT": 3, "NU": 7, "THRUST": 13}
    states = [d.variable.derivative.valueReference for d in description.derivatives]
    assert states == list(range(len(states))) == list(range(int(re.search(r"#define N_STATES (\d+)", header)[1])))
    assert "enum { IX_" not in (built_fmu.unzipped / "sources" / "model.c").read_text()
