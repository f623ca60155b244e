"""Benchmark of the controller's log work in a lockstep step: figures printed, never asserted.

What a fast-path step costs the controller in CPU (thread time) for its log: the calls the step
makes after its `sendto` (both frames counted and logged, `_logged_step`), and the idle-time
writing of what they queued (`RunLog.work` until the queue is empty, as the loop does while it waits
for its peer), over STEPS recorded steps of a fast-kernel paper_bgf run (the controller's own log of it:
the frames it received). Each round builds a fresh process and log; the best is printed. It uses
no API younger than the methods it calls, so another checkout can be measured with it side by side
(README, issue 14: `PYTHONPATH=TREE python path/to/this/file LOG [STEPS [ROUNDS]]`).

    python -m controller.bench_step_log CONTROLLER.mcap [STEPS [ROUNDS]]
"""

import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader


def _frames(path: str, direction: str, msgid: int, steps: int) -> list[bytes]:
    with open(path, "rb") as f:
        frames = [bytes(m.data) for _, channel, m in make_reader(f).iter_messages(topics=["/mavlink/raw"])
                  if channel.metadata["direction"] == direction and (m.data[7] | m.data[8] << 8) == msgid]
    return frames[1:steps + 1]


def _controller(scenario, path: Path, states: list[bytes]) -> tuple[float, float]:
    from controller.process import ControllerProcess
    from uuv.mavlink import lean, wire
    from uuv.runlog.writer import RunLog
    process = ControllerProcess(scenario, "udpin:127.0.0.1:0", path)
    process.log = RunLog(path, "controller", background="idle", link={})
    process.link = process._open_link()
    process.peer, process._next_heartbeat = (wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT), float("inf")
    calls = writing = 0
    for state in states:
        t_usec, pos, quat, nu = wire.state_from_odometry(lean.decode(state))
        process.controller.update(t_usec * 1e-6, pos, quat, nu)
        process._last_usec = t_usec
        command = process._command(t_usec, process.controller._fast.output()).pack(process.link.mav)
        start = time.thread_time_ns()
        process.link.count_in("ODOMETRY", process.peer, state[4], frame=state)
        process.t_usec = t_usec
        process.link.count_out("HIL_ACTUATOR_CONTROLS", command)
        process._logged_step(t_usec)
        called = time.thread_time_ns()
        while process.log.work():
            pass
        calls, writing = calls + called - start, writing + time.thread_time_ns() - called
    process.log.close()
    process.link.close()
    return calls / len(states) / 1e3, writing / len(states) / 1e3



def main(argv: list[str]) -> None:
    from uuv.scenario import load_scenario
    steps, rounds = int(argv[1]) if len(argv) > 1 else 1500, int(argv[2]) if len(argv) > 2 else 3
    scenario = load_scenario("paper_bgf").updated({"controller.kernel": "fast", "run.duration": 600.0})
    frames = _frames(argv[0], "in", 331, steps)
    out = Path(tempfile.mkdtemp(prefix="uuv-bench-step-log-"))
    figures = [_controller(scenario, out / f"{r}.mcap", frames) for r in range(rounds)]
    best = min(figures, key=sum)
    print(f"controller: calls {best[0]:.1f} us + writing {best[1]:.1f} us = {sum(best):.1f} us a step "
          f"(best of {rounds}; all: {', '.join(f'{sum(f):.1f}' for f in figures)})")


if __name__ == "__main__":
    main(sys.argv[1:])
