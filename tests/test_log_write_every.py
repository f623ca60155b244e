"""RunLog's `write_every` (the lockstep pair's log written every N steps, issue 14): what is held, when it
is written, by whom, its bound, and that nothing is lost or reordered."""

import time

import pytest

from uuv.runlog.reader import read_run
from uuv.runlog.writer import IDLE_MAX_QUEUE, LOCKSTEP_WRITE_EVERY, STEP_MESSAGES, RunLog

EVERY = 5


def counters(path) -> list[int]:
    return [r.message["n"] for r in read_run(path).topics["/counters"]]


def step(log: RunLog, k: int, wait: bool, per_step: int = 3) -> None:
    """Lockstep step k's messages put (`per_step` of them, numbered), then the step said done."""
    for i in range(per_step):
        log.publish("/counters", {"n": k * per_step + i}, k * 10_000_000)
    log.stepped(k, wait)


def test_the_idle_turns_hold_the_queue_and_every_nth_step_writes_it_all_at_once(tmp_path):
    with RunLog(tmp_path / "bridge.mcap", "bridge", background="idle", write_every=EVERY) as log:
        backlogs, started = [], {}
        for k in range(1, 3 * EVERY + 3):
            started[k] = time.time_ns()
            step(log, k, wait=True)
            assert log.work() is False  # nothing written in an idle turn between two due steps
            backlogs.append(log.backlog)
        assert log.stats["lockstep_writes"] == 3
    # due at 5, 10, 15: written there; held (growing by 3 a step) in between
    assert backlogs == [3, 6, 9, 12, 0, 3, 6, 9, 12, 0, 3, 6, 9, 12, 0, 3, 6]
    assert counters(tmp_path / "bridge.mcap") == list(range(3, 3 * (3 * EVERY + 3)))  # close() wrote the rest
    # held or not, a step's messages are one entry: their publish_time is the wall clock of that step's calls
    for record in read_run(tmp_path / "bridge.mcap").topics["/counters"]:
        k = record.message["n"] // 3
        assert started[k] <= record.publish_time < started.get(k + 1, time.time_ns()), k
    assert log.stats["max_backlog"] == 4 * 3 + 3  # four held steps and the due step's own


def test_each_step_is_one_queue_entry_even_without_an_idle_turn_between_steps(tmp_path):
    """The bridge often finds the next command already waiting, so no idle turn closes a step's batch:
    `stepped` closes it. Otherwise a batch ran over several steps (up to `BATCH` messages), and only the
    first step of each got `_write_step`'s one compiled call; and all its messages the first step's
    wall clock as publish_time, which the contract says is the wall clock at the call."""
    path = tmp_path / "bridge.mcap"
    with RunLog(path, "bridge", background="idle", write_every=EVERY) as log:
        started = {}
        for k in range(1, EVERY):
            started[k] = time.time_ns()
            step(log, k, wait=True, per_step=4)  # no log.work() in between
        assert [len(entry[3]) for entry in log._queue] == [4] * (EVERY - 1)
        started[EVERY] = time.time_ns()
        step(log, EVERY, wait=True, per_step=4)
        assert log.backlog == 0
    for record in read_run(path).topics["/counters"]:
        k = record.message["n"] // 4
        assert started[k] <= record.publish_time < started.get(k + 1, time.time_ns()), k


def test_a_due_step_without_wait_opens_idle_turns_that_write_until_the_queue_is_empty(tmp_path):
    with RunLog(tmp_path / "controller.mcap", "controller", background="idle", write_every=EVERY) as log:
        for k in range(1, EVERY):
            step(log, k, wait=False)
            assert log.work() is False and log.backlog == 3 * k
        step(log, EVERY, wait=False)
        assert log.backlog == 3 * EVERY  # the caller writes nothing: its idle turns do
        while log.work():
            pass
        assert log.backlog == 0
        step(log, EVERY + 1, wait=False)  # the window closed with the queue: held again
        assert log.work() is False and log.backlog == 3
    assert counters(tmp_path / "controller.mcap") == list(range(3, 3 * (EVERY + 2)))


def test_the_window_stays_open_across_steps_until_what_it_holds_is_written(tmp_path):
    """A peer that answers before the window has written everything (the controller's writing outlasts
    the bridge's burst) leaves the rest to the next steps' idle turns, not to the next due step."""
    with RunLog(tmp_path / "controller.mcap", "controller", background="idle", write_every=EVERY) as log:
        for k in range(1, EVERY + 1):
            step(log, k, wait=False, per_step=12)  # 60 messages: five queue entries, one a step
        assert log.work() is True and log.backlog == 60 - 12  # one written: the peer's datagram ends the turns
        step(log, EVERY + 1, wait=False, per_step=12)  # not due: the window stays open
        while log.work():
            pass
        assert log.backlog == 0 and log.stats["queue_waits"] == 0  # the idle turns wrote it all, the caller nothing


def test_a_stalled_lockstep_still_writes_its_log_every_flush_interval(tmp_path):
    """A silent peer means no due step for a while: the idle turns write the queue once `flush_interval`
    has passed, so a killed process loses what it always could (README: the log survives a crash)."""
    path = tmp_path / "bridge.mcap"
    with RunLog(path, "bridge", background="idle", write_every=1000, flush_interval=0.05) as log:
        step(log, 1, wait=True)
        assert log.work() is False and log.backlog == 3
        time.sleep(0.06)
        while log.work():
            pass
        assert log.backlog == 0
        assert counters(path) == [3, 4, 5]  # on disk while the log is still open


def test_the_bound_grows_to_n_steps_of_messages_and_holds_past_it_losing_nothing(tmp_path):
    assert RunLog.__init__.__kwdefaults__["write_every"] == 0  # the default: the idle turns write, as before
    every = 40
    with RunLog(tmp_path / "bridge.mcap", "bridge", background="idle", write_every=every) as log:
        depths = []
        for n in range(3000):  # never stepped: the caller writes the oldest batch past the bound
            log.publish("/counters", {"n": n}, n)
            depths.append(log.backlog)
    assert max(depths) == every * STEP_MESSAGES > IDLE_MAX_QUEUE and log.stats["queue_waits"] > 0
    assert counters(tmp_path / "bridge.mcap") == list(range(3000))
    assert LOCKSTEP_WRITE_EVERY * STEP_MESSAGES >= IDLE_MAX_QUEUE


def test_a_live_view_turns_it_off(tmp_path):
    class Sink:
        def wants(self, topic):
            return topic == "/counters"

        def send(self, *args):
            pass

        def poll(self, now):
            pass

    with RunLog(tmp_path / "bridge.mcap", "bridge", background="idle", write_every=EVERY, live=Sink()) as log:
        step(log, 1, wait=True)
        while log.work():
            pass
        assert log.backlog == 0 and log.stats["lockstep_writes"] == 0  # the idle turns wrote, as without it


@pytest.mark.parametrize("background, every", [(True, 5), (False, 5), ("idle", -1), ("idle", 2.5)])
def test_a_bad_write_every_is_refused_and_names_itself(tmp_path, background, every):
    with pytest.raises(ValueError, match="write_every"):
        RunLog(tmp_path / "x.mcap", "bridge", background=background, write_every=every)
    assert not (tmp_path / "x.mcap").exists()
