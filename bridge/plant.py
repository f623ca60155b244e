"""`Plant`: the plant FMU stepped through fmpy, with numpy in and out.

A thin layer over fmpy's `FMU2Slave` for the rest of the project: value references and ctypes
buffers are made once, a step is one setReal (wrench, or in thruster mode the eight commands), one
doStep and one getReal (every output a controller or a log needs), called as the C functions fmpy
loaded (its argument types) without its Python wrappers (`_fmi`), and any FMU error is raised as
`PlantError` carrying the message the FMU logged, which names the culprit. Thruster commands beyond
full scale (|c| > 1) are clamped here and counted in `clamped_commands`: bad input at run time is
counted, never raised.
"""

import ctypes
import difflib
import itertools
import logging
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from fmpy import calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2ValueReference,
)
from fmpy.logging import addLoggerProxy

from fmu_src.build import BuiltFmu, cached_fmu
from fmu_src.variables import AXES, INPUT_MODES, MODEL_IDENTIFIER, N_THRUSTERS, STEP_BLOCKS, STEP_OUTPUTS, VR
from uuv.core.errors import UserError

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
WARNING = 1  # fmi2Warning: a status above it is a failure (as fmpy's check)
STEP_FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")  # the calls of a step, by their C names


class PlantError(UserError, RuntimeError):
    """An FMU call failed; the message is what the FMU logged."""


# fmpy's logger proxy (it formats the "%s", message varargs ctypes cannot read) keeps ONE logger
# for the whole process, so every Plant registers the same function and the FMU's
# componentEnvironment (a per-Plant number) says whose message it is.
_SINKS: dict[int, deque] = {}
_ids = itertools.count(1)


def _route_log_message(env, instance_name, status, category, message):
    entry = (STATUS[status] if 0 <= status < len(STATUS) else str(status),
             category.decode(errors="replace"), message.decode(errors="replace"))
    sink = _SINKS.get(env or 0)
    if sink is None:
        logging.getLogger("uuv.fmu").info("%s [%s] %s", instance_name.decode(errors="replace"), entry[0], entry[2])
    else:
        sink.append(entry)


_LOGGER = fmi2CallbackLoggerTYPE(_route_log_message)


def _buffer(ctype, values):
    values = list(values)
    return (ctype * len(values))(*values)


@dataclass(frozen=True)
class CStep:
    """What a compiled loop needs to step a `Plant` without Python in between (`Plant.c_step`):
    the instance, the addresses of fmi2SetReal / fmi2DoStep / fmi2GetReal, and the plant's own
    buffers and value references as numpy views (so `outputs` stays the plant's)."""
    component: int
    set_real: int
    do_step: int
    get_real: int
    vr_tau: np.ndarray      # uint32 (6; thruster mode: 8, the commands')
    tau: np.ndarray         # float64 (6; thruster mode: 8)
    vr_current: np.ndarray  # uint32 (3)
    current: np.ndarray     # float64 (3)
    vr_out: np.ndarray      # uint32 (STEP_OUTPUTS)
    outputs: np.ndarray     # float64 (STEP_OUTPUTS)


class Plant:
    """One instance of UUVPlant.fmu in co-simulation.

    `values` sets parameters and initial states by FMU variable name (`M_X`, `tauMax_X`, `pos_N`,
    `quat_w`, `u`, ...) before initialisation; `pos`, `quat`, `nu` are shortcuts for the states.
    """

    def __init__(self, values: Mapping[str, float] | None = None, *, pos=None, quat=None, nu=None,
                 start_time: float = 0.0, instance_name: str = "plant", fmu: BuiltFmu | None = None):
        self.fmu_files = fmu or cached_fmu()
        self.guid = self.fmu_files.guid
        self.messages: deque[tuple[str, str, str]] = deque(maxlen=200)  # (status, category, message)
        self._error_code = 0
        self._id = next(_ids)
        _SINKS[self._id] = self.messages
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks.componentEnvironment = self._id
        addLoggerProxy(ctypes.byref(self._callbacks))

        self._fmu = FMU2Slave(guid=self.guid, unzipDirectory=str(self.fmu_files.unzipped),
                              modelIdentifier=MODEL_IDENTIFIER, instanceName=instance_name)
        start = dict(values or {})
        self.thrusters = start.get("input_mode", INPUT_MODES["wrench"]) == INPUT_MODES["thrusters"]
        self.clamped_commands = 0  # thruster commands beyond +-1, clamped before they reach the FMU
        self._vr_tau = (_buffer(fmi2ValueReference, (VR[f"thrust_cmd_{i + 1}"] for i in range(N_THRUSTERS)))
                        if self.thrusters else _buffer(fmi2ValueReference, (VR[f"tau_{a}"] for a in AXES)))
        self._tau = (fmi2Real * len(self._vr_tau))()
        self._vr_out = _buffer(fmi2ValueReference, range(STEP_OUTPUTS))
        self._out = (fmi2Real * STEP_OUTPUTS)()
        self.outputs = np.ctypeslib.as_array(self._out)  # refreshed by every step
        self._tau_view = np.ctypeslib.as_array(self._tau)
        self._vr_current = _buffer(fmi2ValueReference, (VR[f"current_{a}"] for a in "NED"))
        self._current = (fmi2Real * 3)()
        self._current_view = np.ctypeslib.as_array(self._current)

        for prefix, names, given in (("pos", ("pos_N", "pos_E", "pos_D"), pos),
                                     ("quat", ("quat_w", "quat_x", "quat_y", "quat_z"), quat),
                                     ("nu", ("u", "v", "w", "p", "q", "r"), nu)):
            if given is not None:
                given = np.asarray(given, dtype=float)
                if given.shape != (len(names),):
                    raise ValueError(f"{prefix} must have {len(names)} values, got shape {given.shape}")
                start.update(zip(names, given))
        self._call(self._fmu.instantiate, callbacks=self._callbacks)
        self._set_real, self._do_step, self._get_real = self._fmi()
        try:
            self._call(self._fmu.setupExperiment, startTime=start_time)
            self.set(start)
            self._call(self._fmu.enterInitializationMode)
            self._call(self._fmu.exitInitializationMode)
        except PlantError:
            self.close()
            raise
        self.time = float(start_time)
        self._read_outputs()

    # -- FMU plumbing ------------------------------------------------------------------
    def _call(self, function, *args, **kwargs):
        mark = len(self.messages)
        try:
            return function(*args, **kwargs)
        except FMICallException as e:
            raise self.failure(e.function, e.status, mark) from None

    def failure(self, function: str, status: int, mark: int) -> PlantError:
        """The PlantError of a failed call: the last error the FMU logged since `mark` (a length of
        `messages`), else fmpy's text for the call and its status."""
        logged = [m for s, _, m in list(self.messages)[mark:] if s in ("error", "fatal")]
        self._refresh_error_code()
        return PlantError(logged[-1] if logged else str(FMICallException(function=function, status=status)))

    def _refresh_error_code(self) -> None:
        """The FMU sets error_code only in a call that fails, so reading it then keeps `error_code` exact
        without a getInteger on every step."""
        if getattr(self._fmu, "component", None) is not None:  # not instantiated: nothing to read
            self._error_code = self._fmu.getInteger([VR["error_code"]])[0]

    def _fmi(self) -> tuple:
        """fmi2SetReal, fmi2DoStep and fmi2GetReal as fmpy loaded them from the FMU's library (its
        ctypes argument types): a step calls them straight, without fmpy's two Python layers per call
        (`FMU2Slave.fmi2DoStep` -> `_call`) and ours (`_call`): a set_wrench + step 1.09-1.18x cheaper
        (16.8 -> 14.3-14.6 us, side by side at a load average of 7). `_checked` raises what `_call` would."""
        return tuple(getattr(self._fmu.dll, name) for name in STEP_FUNCTIONS)  # ctypes keeps fmpy's objects

    def _checked(self, status: int, call: int, mark: int) -> None:
        """PlantError if a step's call (`STEP_FUNCTIONS[call]`) failed, as `_call` raises it."""
        if status > WARNING:
            raise self.failure(STEP_FUNCTIONS[call], status, mark)

    def _read_outputs(self):
        mark = len(self.messages)
        self._checked(self._get_real(self._fmu.component, self._vr_out, STEP_OUTPUTS, self._out), 2, mark)

    # -- the interface ---------------------------------------------------------------------
    def set(self, values: Mapping[str, float]) -> None:
        """Set variables by name (parameters and initial states only before initialisation)."""
        if not values:
            return
        unknown = [n for n in values if n not in VR or n == "error_code"]
        if unknown:
            hint = [n for n in VR if n.lower() == unknown[0].lower()] or difflib.get_close_matches(unknown[0], VR, n=1)
            raise ValueError(f"no FMU variable named {unknown[0]!r}" + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        self._call(self._fmu.setReal, [VR[n] for n in values], [float(v) for v in values.values()])

    def set_wrench(self, tau) -> None:
        """Requested body wrench [X Y Z K M N]; the FMU saturates it to +-tauMax."""
        if self.thrusters:
            raise PlantError("set_wrench: this plant is in thruster mode (input_mode = 1); give it thruster "
                             "commands with set_thrust_commands")
        self._tau_view[:] = tau
        mark = len(self.messages)
        self._checked(self._set_real(self._fmu.component, self._vr_tau, 6, self._tau), 0, mark)

    def set_thrust_commands(self, commands) -> None:
        """The eight thruster commands, normalised -1..1 (ArduSub's (pwm - 1500) / 400); beyond full
        scale clamped and counted, a non-finite one refused by the FMU (the old value kept)."""
        if not self.thrusters:
            raise PlantError("set_thrust_commands: this plant is in wrench mode; set [plant] input_mode = "
                             "'thrusters' (FMU input_mode = 1) to command thrusters, or use set_wrench")
        commands = np.asarray(commands, dtype=float)
        if commands.shape != (N_THRUSTERS,):
            raise ValueError(f"set_thrust_commands: expected {N_THRUSTERS} commands, got shape {commands.shape}")
        if np.any(np.abs(commands) > 1.0):
            self.clamped_commands += 1
        np.clip(commands, -1.0, 1.0, out=self._tau_view)  # NaN passes through: the FMU refuses it
        mark = len(self.messages)
        self._checked(self._set_real(self._fmu.component, self._vr_tau, N_THRUSTERS, self._tau), 0, mark)

    def set_current(self, current_ned) -> None:
        """The current (NED, m/s) over the next steps: one setReal on preallocated buffers, as the wrench."""
        self._current_view[:] = current_ned
        mark = len(self.messages)
        self._checked(self._set_real(self._fmu.component, self._vr_current, 3, self._current), 0, mark)

    def c_step(self) -> CStep:
        """This instance's C entry points and buffers, for a compiled loop that steps many plants at
        once (`controller.batch`); it must keep `time` itself and report failures with `failure`. The
        inputs it writes are the six wrench inputs, or in thruster mode the eight thrust commands (its
        caller clamps them to -1..1, as `set_thrust_commands` does)."""
        dll = self._fmu.dll
        address = [ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                   for name in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")]
        vr = [np.ctypeslib.as_array(b).view(np.uint32) for b in (self._vr_tau, self._vr_current, self._vr_out)]
        return CStep(self._fmu.component, *address, vr[0], self._tau_view, vr[1], self._current_view, vr[2],
                     self.outputs)

    def step(self, h: float) -> np.ndarray:
        """Advance by h seconds; returns the refreshed `outputs` (states, Euler, applied wrench, nu_dot)."""
        mark = len(self.messages)
        self._checked(self._do_step(self._fmu.component, self.time, h, 1), 1, mark)
        self.time += h
        self._read_outputs()
        return self.outputs

    def get(self, names) -> list[float]:
        return self._call(self._fmu.getReal, [VR[n] for n in names])

    @property
    def error_code(self) -> int:
        """The FMU's Integer output error_code (0 = fine; sticky)."""
        return self._error_code

    def __getattr__(self, name):  # pos, quat, nu, thrust, euler, tau_applied, nu_dot as copies
        if name in STEP_BLOCKS:
            return self.outputs[STEP_BLOCKS[name]].copy()
        raise AttributeError(name)

    # -- FMU state -------------------------------------------------------------------------
    def get_fmu_state(self):
        return self._call(self._fmu.getFMUstate), self.time

    def set_fmu_state(self, saved) -> None:
        state, self.time = saved
        self._call(self._fmu.setFMUstate, state)
        self._read_outputs()

    def free_fmu_state(self, saved) -> None:
        self._call(self._fmu.freeFMUstate, saved[0])

    def serialize(self) -> bytes:
        state = self._call(self._fmu.getFMUstate)
        try:
            return bytes(self._call(self._fmu.serializeFMUstate, state))
        finally:
            self._call(self._fmu.freeFMUstate, state)

    def deserialize(self, data: bytes, time: float) -> None:
        state = self._call(self._fmu.deSerializeFMUstate, bytes(data))
        try:
            self.set_fmu_state((state, time))
        finally:
            self._call(self._fmu.freeFMUstate, state)

    def close(self) -> None:
        if getattr(self, "_fmu", None) is not None and self._fmu.component is not None:
            self._fmu.freeInstance()
            self._fmu.component = None
        _SINKS.pop(getattr(self, "_id", None), None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()



def plant_from_scenario(scenario, **kwargs) -> Plant:
    """The plant a `uuv.scenario.Scenario` describes: its [plant] values, [actuators] limits and
    initial pose, at rest; in thruster mode its frame's geometry, thrust curve and lag."""
    return Plant(scenario.fmu_start_values(), **kwargs)
