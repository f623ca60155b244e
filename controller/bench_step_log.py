"""Benchmark of the controller's log work in a lockstep step (`uuv.runlog.step_log_bench`): the calls
a fast-path step makes after its `sendto` -- both frames counted and logged, `FastAnswer.logged` (the
state, the compiled reference report) -- and the idle-time writing of what they queued.

    python -m controller.bench_step_log CONTROLLER.mcap [STEPS [ROUNDS]]
"""

import sys
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.runlog import step_log_bench

RECEIVED = mavlink.MAVLink_odometry_message.id  # the frames the controller answers


def _controller(scenario, path: Path, states: list[bytes]) -> tuple[float, float]:
    from controller.fast_answer import FastAnswer
    from controller.process import ControllerProcess
    from uuv.mavlink import lean, wire
    process = step_log_bench.attach(ControllerProcess(scenario, "udpin:127.0.0.1:0", path), path, "controller",
                                    (wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT))
    fast = FastAnswer(process)

    def answer(state):
        t_usec, pos, quat, nu = wire.state_from_odometry(lean.decode(state))
        process.controller.update(t_usec * 1e-6, pos, quat, nu)
        process._last_usec = t_usec
        return t_usec, process._command(t_usec, process.controller._fast.output()).pack(process.link.mav)

    def log_step(state, answered):
        t_usec, command = answered
        process.link.count_in("ODOMETRY", process.peer, state[4], frame=state)
        process.t_usec = t_usec
        process.link.count_out("HIL_ACTUATOR_CONTROLS", command)
        fast.logged(t_usec)

    return step_log_bench.timed(process, states, answer, log_step)


def log_costs(log: str, steps: int = 1500, rounds: int = 3) -> tuple[float, float]:
    """The best round's (calls, writing) in us a step over `steps` frames controller's `log` received (`uuv bench`)."""
    return min(step_log_bench.log_costs(log, RECEIVED, _controller, steps, rounds), key=sum)


if __name__ == "__main__":
    step_log_bench.main(sys.argv[1:], "controller", RECEIVED, _controller)
