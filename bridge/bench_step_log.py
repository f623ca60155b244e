"""Benchmark of the bridge's log work in a lockstep step (`uuv.runlog.step_log_bench`): the calls a
fast-path step makes after its `sendto` -- the command counted and logged, `_accepted`, `_stepped`,
the state's `count_out`, `_log_state` -- and the idle-time writing of what they queued.

    python -m bridge.bench_step_log BRIDGE.mcap [STEPS [ROUNDS]]
"""

import sys
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.runlog import step_log_bench

RECEIVED = mavlink.MAVLink_hil_actuator_controls_message.id  # the frames the bridge answers


def _bridge(scenario, path: Path, commands: list[bytes]) -> tuple[float, float]:
    from bridge.fast_answer import StateFrame
    from bridge.plant import plant_from_scenario
    from bridge.vehicle import SimVehicle
    from fmu_src.variables import OUT_NU, OUT_POS
    from uuv.mavlink import lean, wire
    vehicle = step_log_bench.attach(SimVehicle(scenario, "udpin:127.0.0.1:0", path), path, "bridge",
                                    (wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT))
    state = StateFrame(vehicle.link.mav)

    def answer(command):
        msg = lean.decode(command)
        requested = wire.wrench_from_actuator_controls(msg, vehicle.full_scale)
        vehicle._drive(requested)
        vehicle.plant.step(vehicle.dt)
        return msg, requested, state.pack(wire.usec((vehicle.k + 1) * vehicle.dt),
                                          vehicle.plant.outputs[OUT_POS.start:OUT_NU.stop].tolist())

    def log_step(command, answered):
        msg, requested, frame = answered
        vehicle.link.count_in("HIL_ACTUATOR_CONTROLS", vehicle.peer, command[4], frame=command)
        vehicle._accepted(msg.time_usec, 0.0, 0.0, 0)
        vehicle._stepped(requested)
        vehicle.link.count_out("ODOMETRY", frame)
        vehicle._log_state()

    with plant_from_scenario(scenario, instance_name="bench") as vehicle.plant:
        return step_log_bench.timed(vehicle, commands, answer, log_step)


def log_costs(log: str, steps: int = 1500, rounds: int = 3) -> tuple[float, float]:
    """The best round's (calls, writing) in us a step over `steps` frames bridge's `log` received (`uuv bench`)."""
    return min(step_log_bench.log_costs(log, RECEIVED, _bridge, steps, rounds), key=sum)


if __name__ == "__main__":
    step_log_bench.main(sys.argv[1:], "bridge", RECEIVED, _bridge)
