"""The frame of the two processes' step-log benchmarks (`bridge/bench_step_log.py`,
`controller/bench_step_log.py`; docs/SPEED.md, issue 14): what a fast-path lockstep step costs a process in
CPU (thread time) for its log -- the calls the step makes after its `sendto`, and the idle-time
writing of what they queued (`RunLog.work` until the queue is empty, as the loop does while it waits
for its peer) -- over STEPS frames the process received in a recorded fast-kernel paper_bgf run (its
own log). Each round builds a fresh process and log; the best is printed. Figures, never asserted.
A benchmark uses no API younger than the methods it calls and this module, so another checkout that
has this module can be measured with it side by side (`PYTHONPATH=TREE python path/to/the/file LOG
[STEPS [ROUNDS]]`).
"""

import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader


def received_frames(path: str, msgid: int, steps: int) -> list[bytes]:
    """Frames 1..steps of message `msgid` that the log at `path` holds as received (`/mavlink/raw`, in)."""
    with open(path, "rb") as f:
        frames = [bytes(m.data) for _, channel, m in make_reader(f).iter_messages(topics=["/mavlink/raw"])
                  if channel.metadata["direction"] == "in" and (m.data[7] | m.data[8] << 8) == msgid]
    return frames[1:steps + 1]


def attach(owner, path: Path, process: str, peer: tuple):
    """`owner` (a SimVehicle or ControllerProcess, not started) with an idle-mode log at `path`, its link
    open and `peer` latched, its heartbeats off: what its loop has once attached."""
    from uuv.runlog.writer import RunLog
    compiled = getattr(owner, "_compiled_log", lambda: False)()  # as its `run` opens it (a checkout without it: off)
    owner.log = RunLog(path, process, background="idle", link={}, **({"compiled": True} if compiled else {}))
    owner.link = owner._open_link()
    owner.peer, owner._next_heartbeat = peer, float("inf")
    return owner


def timed(owner, frames: list[bytes], answer, log_step) -> tuple[float, float]:
    """(calls, writing) in us a frame: `answer(frame)` untimed (the step up to its `sendto`), then
    `log_step(frame, answer's result)` timed, then `owner.log`'s idle-time writing until it is empty."""
    calls = writing = 0
    for frame in frames:
        answered = answer(frame)
        start = time.thread_time_ns()
        log_step(frame, answered)
        called = time.thread_time_ns()
        while owner.log.work():
            pass
        calls, writing = calls + called - start, writing + time.thread_time_ns() - called
    owner.log.close()
    owner.link.close()
    return calls / len(frames) / 1e3, writing / len(frames) / 1e3


def log_costs(log: str, msgid: int, measure, steps: int = 1500, rounds: int = 3) -> list[tuple[float, float]]:
    """(calls, writing) in us a step of each round, `measure(scenario, path, frames)` over the first
    `steps` frames of `msgid` received in `log`; fast-kernel paper_bgf, as `uuv bench` flies it."""
    from uuv.scenario import load_scenario
    scenario = load_scenario("paper_bgf").updated({"controller.kernel": "fast", "run.duration": 600.0})
    frames = received_frames(log, msgid, steps)
    out = Path(tempfile.mkdtemp(prefix="uuv-bench-step-log-"))
    return [measure(scenario, out / f"{r}.mcap", frames) for r in range(rounds)]


def main(argv: list[str], process: str, msgid: int, measure) -> None:
    """`python -m PROCESS.bench_step_log LOG [STEPS [ROUNDS]]`: the best round printed."""
    steps, rounds = int(argv[1]) if len(argv) > 1 else 1500, int(argv[2]) if len(argv) > 2 else 3
    figures = log_costs(argv[0], msgid, measure, steps, rounds)
    best = min(figures, key=sum)
    print(f"{process}: calls {best[0]:.1f} us + writing {best[1]:.1f} us = {sum(best):.1f} us a step "
          f"(best of {rounds}; all: {', '.join(f'{sum(f):.1f}' for f in figures)})")
