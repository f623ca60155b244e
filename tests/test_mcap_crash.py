"""A real writer process killed (SIGKILL), terminated (SIGTERM) or interrupted (SIGINT)."""

import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from uuv.runlog.reader import LogFileError, read_run, repair_log
from uuv.runlog.topics import TOPICS

# Logs one HEARTBEAT frame and one counter per millisecond until stopped, then prints how many; says
# "ready" when its log is open and "logged N" once N = argv[2] messages are in.
WRITER = r"""
import sys, time
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from uuv.runlog.writer import RunLog, install_signal_handlers, raise_if_interrupted

install_signal_handlers()
mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
sent, announce = 0, int(sys.argv[2])
with RunLog(sys.argv[1], "bridge") as log:
    try:
        print("ready", flush=True)
        while True:
            if sent == announce:
                print(f"logged {sent}", flush=True)
            heartbeat = mav.heartbeat_encode(12, 3, 0, 0, 0)
            heartbeat.pack(mav)
            log.mavlink("out", heartbeat, sent * 1_000_000)
            log.publish("/counters", {"sent": sent}, sent * 1_000_000)
            sent += 1
            time.sleep(0.001)
            raise_if_interrupted()  # the handlers only record the signal; the loop acts on it
    finally:
        print(sent, flush=True)
"""


def writer(path, messages: int, signum: int):
    """Run the writer until it says it has logged `messages` (0: as soon as its log is open), send
    `signum`; (exit code, stdout words after that, wall ns of the signal). It says so itself: no
    fixed sleep, so a slow machine only makes the wait longer."""
    child = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(messages)], stdout=subprocess.PIPE,
                             text=True)
    assert child.stdout.readline() == "ready\n"
    if messages:
        assert child.stdout.readline() == f"logged {messages}\n"
    signalled = time.time_ns()
    child.send_signal(signum)
    out, _ = child.communicate(timeout=20)
    return child.returncode, out.split(), signalled


def counters(run) -> list[int]:
    return [record.message["sent"] for record in run.topics["/counters"]]


@pytest.mark.slow
def test_sigkill_loses_under_a_second_and_the_torn_file_repairs(tmp_path):
    path = tmp_path / "bridge.mcap"
    code, _, killed = writer(path, 1500, signal.SIGKILL)  # >= 1.5 s of writing: the 1 ms sleep caps the rate
    assert code == -signal.SIGKILL
    run = read_run(path)
    assert run.tail.torn and run.tail.reason and run.tail.valid_bytes <= run.tail.file_bytes
    sent = counters(run)
    assert sent == list(range(len(sent))) and len(sent) > 300  # every surviving message, in order: < 1 s lost
    lost_s = (killed - run.topics["/counters"][-1].publish_time) / 1e9
    assert 0 <= lost_s < 1.0, f"lost the last {lost_s:.3f} s"
    assert len(run.topics["/mavlink/raw"]) == len(sent)

    repaired = repair_log(path)
    assert repaired == tmp_path / "bridge.repaired.mcap"
    with open(repaired, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == run.tail.messages
        messages = list(reader.iter_messages())
        assert {m.name for m in reader.iter_metadata()} >= {"run", "versions"}
    assert len(messages) == run.tail.messages
    assert counters(read_run(repaired)) == sent and not read_run(repaired).tail.torn


def test_a_crash_before_the_first_chunk_keeps_the_channel_list(tmp_path):
    path = tmp_path / "bridge.mcap"
    writer(path, 0, signal.SIGKILL)
    run = read_run(path)
    assert run.tail.torn
    assert {"/mavlink/raw", "/plant/state", "/plant/wrench", "/tf", "/log"} <= run.topics.keys()
    assert {c.schema_name for c in run.channels.values()} >= {TOPICS["/plant/state"].schema_name, "foxglove.Log"}


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, -signal.SIGINT)])
def test_sigterm_and_sigint_finish_the_file_with_every_message(tmp_path, signum, code):
    path = tmp_path / "bridge.mcap"
    returncode, out, _ = writer(path, 200, signum)
    assert returncode == code
    sent = int(out[-1])
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = [c.topic for _, c, _ in reader.iter_messages()]
    assert topics.count("/counters") == topics.count("/mavlink/raw") == sent > 100
    assert not read_run(path).tail.torn


def test_a_log_left_open_is_finished_at_normal_exit(tmp_path):
    path = tmp_path / "controller.mcap"
    script = ("import sys\nfrom uuv.runlog.writer import RunLog\nlog = RunLog(sys.argv[1], 'controller')\n"
              "for n in range(500):\n    log.publish('/counters', {'n': n}, n)\n")  # never closed
    subprocess.run([sys.executable, "-c", script, str(path)], check=True, timeout=20)
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.channel_message_counts
    run = read_run(path)
    assert not run.tail.torn and [r.message["n"] for r in run.topics["/counters"]] == list(range(500))


@pytest.mark.parametrize("content, error", [(b"", "empty file"), (b"PAR1 not an mcap file", "not an MCAP file")])
def test_bad_input_names_the_file(tmp_path, content, error):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    for function in (read_run, repair_log):
        with pytest.raises(LogFileError, match=error) as raised:
            function(path)
        assert str(path) in str(raised.value)
    assert not (tmp_path / "bad.repaired.mcap").exists()
