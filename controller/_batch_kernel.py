"""The compiled loop of `controller.batch`: many runs stepped together, each as `closed_loop.simulate`
flies it, with no Python between the sensors, the control step and the FMU.

Per step of every run still flying: record the truth, measure it (`uuv.core.sensors`, transliterated
below), call the fast kernel's `step` (the same compiled function `kernel = "fast"` runs), check
`Controller.finished`, then fmi2SetReal (wrench, or the thrusters' commands; and current if it varies), fmi2DoStep, fmi2GetReal
through the FMU's C entry points, and advance the current (`uuv.core.disturbance`). Random numbers
are drawn by the caller (numpy's generators, the models' own streams) chunk by chunk.
"""

import math
from pathlib import Path

import numpy as np

from uuv.mavlink.jit import forget_stale

from . import _fast_kernel, fast
from ._fast_kernel import step
from .fast import A_COMMAND, I_ALLOCATE, O_SIGMA, O_TAU_APP, OK, _numba

numba = _numba()
from uuv.core import native  # noqa: E402 -- numba is loaded (its cache set up) by the line above
from uuv.core.native import c_call

# the kernel's step, its layout's constants and `c_call` are compiled in from other files (see `forget_stale`)
forget_stale(__file__, Path(fast.__file__), Path(_fast_kernel.__file__), Path(native.__file__))
jit = numba.njit(cache=True, error_model="numpy")

RUNNING, FINISHED, CONTROL_FAILED, PLANT_FAILED = 0, 1, 2, 3  # a run's status
SET_WRENCH, SET_CURRENT, DO_STEP, GET_OUTPUTS = 0, 1, 2, 3  # which FMU call failed
FMI_WARNING = 1  # fmpy raises above this status; so does the loop
TRUTH_WIDTH = 16  # pos (3), quat (4), nu (6), current (3)


@jit
def _rotate(q, d0, d1, d2, out):
    """sensors._rotate: q (x) exp(delta / 2), normalised, into out."""
    angle = math.sqrt(0.0 + d0 * d0 + d1 * d1 + d2 * d2)
    if angle == 0.0:
        out[:] = q
        return
    half = 0.5 * angle
    s = math.sin(half) / angle
    b0, b1, b2, b3 = math.cos(half), s * d0, s * d1, s * d2
    a0, a1, a2, a3 = q[0], q[1], q[2], q[3]
    out[0] = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3  # quaternion.quat_product
    out[1] = a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2
    out[2] = a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3
    out[3] = a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1
    norm = math.sqrt(0.0 + out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    for i in range(4):
        out[i] = out[i] / norm


@jit
def _measure(k, r, ring, head, sigma, period, latency, walk, bias, draws, cursor, held):
    """SensorSuite.measure at step k of run r: each quantity's fresh sample (noise, then the bias's
    walk, from its pre-drawn normals) of the truth `latency` steps back, else the held value.
    held[r]: pos (3), quat (4), u v w (3), p q r (3)."""
    size = ring.shape[1]
    for j in range(4):  # position, attitude, velocity, angular_rate
        lat = latency[r, j]
        sampled = k - lat
        if not (k == 0 or (sampled > 0 and sampled % period[r, j] == 0)):
            continue
        truth = ring[r, (head - (lat if k else 0)) % size]
        c = cursor[r, j]
        e = np.empty(3)
        for i in range(3):
            e[i] = bias[r, j, i] + sigma[r, j] * draws[r, j, c, i]
            bias[r, j, i] = bias[r, j, i] + walk[r, j] * draws[r, j, c, 3 + i]
        cursor[r, j] = c + 1
        if j == 0:
            for i in range(3):
                held[r, i] = truth[i] + e[i]
        elif j == 1:
            _rotate(truth[3:7], e[0], e[1], e[2], held[r, 3:7])
        elif j == 2:
            for i in range(3):
                held[r, 7 + i] = truth[7 + i] + e[i]
        else:
            for i in range(3):
                held[r, 10 + i] = truth[10 + i] + e[i]


@jit
def fly_chunk(steps, k0, set_real, do_step, get_real, fmu, vr_taus, vr_current, vr_out, taus, currents, outputs,
              fmu_time, dt, duration, time_limit, ci, cf, st, a_hat, a0, lower, upper, P_inverse, W_velocity,
              Y_velocity, nav_P, history, att_P, att_history, allocation, row, work, status, code, refused, done, rows,
              truth, allocated, varying, mean, phi, drive, current, current_draws,
              perfect, ring, sigma, period, latency, walk, bias, sensor_draws, cursor, held):
    """Steps k = k0 .. k0 + steps - 1 of every run whose status is RUNNING; rows[r][k] and truth[r][k]
    are step k (allocated[r][k]: its allocation table, thruster mode), done[r] how many it flew in this chunk. A run stops FINISHED (its last row
    recorded, not applied), CONTROL_FAILED (code[r]: the kernel's) or PLANT_FAILED (code[r]: which
    call, times 8, plus its status; refused[r]: the measurement the kernel refused).

    Run by run, each its whole chunk (the runs share nothing, so the order changes no bit): a run's
    arrays are taken out of the typed lists once a chunk, not once a step (21 list look-ups and their
    reference counts a step were ~1 us of a run-step), and its state stays in the cache."""
    for r in range(status.shape[0]):
        done[r] = 0
        if status[r] == RUNNING:
            _fly_run(r, steps, k0, set_real, do_step, get_real, fmu[r], vr_taus[r], vr_current, vr_out, taus[r],
                     currents[r], outputs[r], fmu_time, dt[r], duration[r], time_limit[r], ci[r], cf[r], st[r], a_hat[r],
                     a0[r], lower[r], upper[r], P_inverse[r], W_velocity[r], Y_velocity[r], nav_P[r], history[r],
                     att_P[r], att_history[r], allocation[r], row[r], work[r], status, code, refused, done, rows[r],
                     truth[r], allocated[r], varying[r], mean, phi[r], drive, current, current_draws, perfect[r], ring, sigma, period,
                     latency, walk, bias, sensor_draws, cursor, held)


@jit
def _fly_run(r, steps, k0, set_real, do_step, get_real, fmu, vr_tau, vr_current, vr_out, tau, current_in, out, fmu_time,
             dt, duration, time_limit, ci, cf, st, a_hat, a0, lower, upper, P_inverse, W_velocity, Y_velocity, nav_P,
             history, att_P, att_history, allocation, row, work, status, code, refused, done, rows, truth, allocated,
             varying, mean, phi, drive, current, current_draws, perfect, ring, sigma, period, latency, walk, bias,
             sensor_draws, cursor, held):
    """fly_chunk for run r: until its chunk ends or it stops."""
    pos, quat, nu = np.empty(3), np.empty(4), np.empty(6)
    thrusters, slack = ci[I_ALLOCATE], 1e-9 * dt
    size = ring.shape[1]
    for i in range(steps):
        k = k0 + i
        slot = k % size
        for j in range(13):
            truth[k, j] = out[j]
            ring[r, slot, j] = out[j]
        for j in range(3):
            truth[k, 13 + j] = current[r, j]
        if perfect:
            measured = out
        else:
            _measure(k, r, ring, slot, sigma, period, latency, walk, bias, sensor_draws, cursor, held)
            measured = held[r]
        pos[:] = measured[0:3]
        quat[:] = measured[3:7]
        nu[:] = measured[7:13]
        t = k * dt
        h = 0.0 if k == 0 else t - (k - 1) * dt
        result = step(t, h, pos, quat, nu, ci, cf, st, a_hat, a0, lower, upper, P_inverse, W_velocity, Y_velocity,
                      nav_P, history, att_P, att_history, allocation, row, work)
        if result != OK:
            status[r], code[r] = CONTROL_FAILED, result
            refused[r, :] = measured[0:13]  # for the error message
            return
        rows[k] = row
        if thrusters:
            allocated[k] = allocation
        done[r] = i + 1
        if row[O_SIGMA] >= duration - slack or t >= time_limit - slack:
            status[r] = FINISHED
            return
        if thrusters:  # Plant.set_thrust_commands: clamped to -1..1
            for j in range(tau.shape[0]):
                tau[j] = min(max(allocation[j, A_COMMAND], -1.0), 1.0)
        else:
            tau[:] = row[O_TAU_APP:O_TAU_APP + 6]
        s = c_call(set_real, fmu, vr_tau.ctypes.data, tau.shape[0], tau.ctypes.data)
        if s > FMI_WARNING:
            status[r], code[r] = PLANT_FAILED, 8 * SET_WRENCH + s
            return
        if varying:
            current_in[:] = current[r]
            s = c_call(set_real, fmu, vr_current.ctypes.data, 3, current_in.ctypes.data)
            if s > FMI_WARNING:
                status[r], code[r] = PLANT_FAILED, 8 * SET_CURRENT + s
                return
        s = c_call(do_step, fmu, fmu_time[r], dt, np.int32(1))
        if s > FMI_WARNING:
            status[r], code[r] = PLANT_FAILED, 8 * DO_STEP + s
            return
        fmu_time[r] += dt
        s = c_call(get_real, fmu, vr_out.ctypes.data, vr_out.shape[0], out.ctypes.data)
        if s > FMI_WARNING:
            status[r], code[r] = PLANT_FAILED, 8 * GET_OUTPUTS + s
            return
        if varying:  # OceanCurrent.advance
            for j in range(3):
                current[r, j] = mean[r, j] + phi * (current[r, j] - mean[r, j]) + drive[r, j] * current_draws[r, i, j]
