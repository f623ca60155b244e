"""Benchmark of the bridge's log work in a lockstep step: figures printed, never asserted.

What a fast-path step costs the bridge in CPU (thread time) for its log: the calls the step makes
after its `sendto` (the command counted and logged, `_accepted`, `_stepped`, the state's
`count_out`, `_log_state`), and the idle-time writing of what they queued (`RunLog.work` until the queue is empty, as the loop does while it waits
for its peer), over STEPS recorded steps of a fast-kernel paper_bgf run (the bridge's own log of it:
the frames it received). Each round builds a fresh process and log; the best is printed. It uses
no API younger than the methods it calls, so another checkout can be measured with it side by side
(README, issue 14: `PYTHONPATH=TREE python path/to/this/file LOG [STEPS [ROUNDS]]`).

    python -m bridge.bench_step_log BRIDGE.mcap [STEPS [ROUNDS]]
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


def _bridge(scenario, path: Path, commands: list[bytes]) -> tuple[float, float]:
    from bridge.fast_answer import StateFrame
    from bridge.plant import plant_from_scenario
    from bridge.vehicle import SimVehicle
    from fmu_src.variables import OUT_NU, OUT_POS
    from uuv.mavlink import lean, wire
    from uuv.runlog.writer import RunLog
    vehicle = SimVehicle(scenario, "udpin:127.0.0.1:0", path)
    vehicle.log = RunLog(path, "bridge", background="idle", link={})
    vehicle.link = vehicle._open_link()
    vehicle.peer, vehicle._next_heartbeat = (wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT), float("inf")
    state = StateFrame(vehicle.link.mav)
    calls = writing = 0
    with plant_from_scenario(scenario, instance_name="bench") as vehicle.plant:
        for command in commands:
            msg = lean.decode(command)
            requested = wire.wrench_from_actuator_controls(msg, vehicle.full_scale)
            vehicle._drive(requested)
            vehicle.plant.step(vehicle.dt)
            frame = state.pack(wire.usec((vehicle.k + 1) * vehicle.dt),
                               vehicle.plant.outputs[OUT_POS.start:OUT_NU.stop].tolist())
            start = time.thread_time_ns()
            vehicle.link.count_in("HIL_ACTUATOR_CONTROLS", vehicle.peer, command[4], frame=command)
            vehicle._accepted(msg.time_usec, 0.0, 0.0, 0)
            vehicle._stepped(requested)
            vehicle.link.count_out("ODOMETRY", frame)
            vehicle._log_state()
            called = time.thread_time_ns()
            while vehicle.log.work():
                pass
            calls, writing = calls + called - start, writing + time.thread_time_ns() - called
    vehicle.log.close()
    vehicle.link.close()
    return calls / len(commands) / 1e3, writing / len(commands) / 1e3



def main(argv: list[str]) -> None:
    from uuv.scenario import load_scenario
    steps, rounds = int(argv[1]) if len(argv) > 1 else 1500, int(argv[2]) if len(argv) > 2 else 3
    scenario = load_scenario("paper_bgf").updated({"controller.kernel": "fast", "run.duration": 600.0})
    frames = _frames(argv[0], "in", 93, steps)
    out = Path(tempfile.mkdtemp(prefix="uuv-bench-step-log-"))
    figures = [_bridge(scenario, out / f"{r}.mcap", frames) for r in range(rounds)]
    best = min(figures, key=sum)
    print(f"bridge: calls {best[0]:.1f} us + writing {best[1]:.1f} us = {sum(best):.1f} us a step "
          f"(best of {rounds}; all: {', '.join(f'{sum(f):.1f}' for f in figures)})")


if __name__ == "__main__":
    main(sys.argv[1:])
