"""A full disk under `--out` (issue 11, item 9): one clear line (from `uuv run`, for all the processes
that hit it), no traceback, no empty or half summary, logs readable up to what fit, exit 2."""

import errno
import subprocess

import pytest

from robust import uuv
from uuv.runlog.reader import read_run


def _disk(folder, size_kb: int):
    folder.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(folder)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a {size_kb} KB tmpfs here: {mounted.stderr.decode().strip()}")
    return folder


@pytest.fixture
def small_disk(tmp_path):
    """200 KB: a lone process fills it while it waits for its peer."""
    yield _disk(tmp_path / "disk", 200)
    subprocess.run(["umount", str(tmp_path / "disk")], check=False)


@pytest.fixture
def run_disk(tmp_path):
    """400 KB: both logs of `uuv run` get past their first chunk (the controller's first is ~150 KB),
    then the disk fills in flight."""
    yield _disk(tmp_path / "disk", 400)
    subprocess.run(["umount", str(tmp_path / "disk")], check=False)


@pytest.mark.slow
def test_a_full_disk_gives_one_line_valid_logs_and_exit_2(run_disk):
    out = run_disk / "run"
    result = subprocess.run(uuv("run", "paper_bgf", "--duration", "10", "--out", out), capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result
    assert "Traceback" not in result.stderr and len(result.stderr.splitlines()) == 1, result.stderr
    line = result.stderr.strip()
    assert line.startswith(f"uuv run: error: cannot write to {out}: No space left on device"), line
    for who in ("bridge", "controller"):  # how much of each log was kept, in the same line
        assert f"{who}.mcap {(out / f'{who}.mcap').stat().st_size} bytes" in line, line
    assert "uuv write failure" not in result.stdout, result.stdout  # the children report to `uuv run` only
    for path in out.iterdir():
        assert path.stat().st_size > 0, path  # nothing empty, nothing half-written left behind
        assert not path.name.endswith(".partial"), path
    for who in ("bridge", "controller"):
        log = read_run(out / f"{who}.mcap")  # up to what fit
        assert log.tail.messages > 10 and log.tail.valid_bytes > 0, log.tail


def test_a_full_disk_for_a_lone_process_is_one_line_and_exit_2(small_disk):
    (small_disk / "filler").write_bytes(b"\0" * (200 * 1024 - 8192))
    result = subprocess.run(uuv("bridge", "--scenario", "paper_bgf", "--log", small_disk / "bridge.mcap", "--summary",
                                small_disk / "bridge_summary.json", "--connect-timeout", "1"),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result
    assert "Traceback" not in result.stderr and len(result.stderr.splitlines()) == 1, result.stderr
    assert "No space left on device" in result.stderr
    assert not (small_disk / "bridge_summary.json").exists()


def _fill(disk):
    """Every byte of the disk taken (a filler written until ENOSPC)."""
    with open(disk / "filler", "wb", buffering=0) as filler:
        try:
            while True:
                filler.write(b"\0" * 4096)
        except OSError as e:
            assert e.errno == errno.ENOSPC, e


@pytest.mark.slow
def test_a_disk_full_before_the_logs_start_leaves_no_empty_file(small_disk):
    _fill(small_disk)
    out = small_disk / "run"
    result = subprocess.run(uuv("run", "paper_bgf", "--duration", "2", "--out", out), capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result
    assert "Traceback" not in result.stderr and len(result.stderr.splitlines()) == 1, result.stderr
    assert result.stderr.startswith(f"uuv run: error: cannot write to {out}: No space left on device"), result.stderr
    assert "bridge.mcap 0 bytes" in result.stderr, result.stderr  # the line as when the disk fills in flight
    assert [path.name for path in out.iterdir() if path.stat().st_size == 0] == []  # before: a 0-byte bridge.mcap


def test_a_lone_process_whose_log_cannot_start_says_so_and_leaves_no_file(small_disk):
    _fill(small_disk)
    log = small_disk / "bridge.mcap"
    result = subprocess.run(uuv("bridge", "--scenario", "paper_bgf", "--log", log, "--summary",
                                small_disk / "bridge_summary.json", "--connect-timeout", "1"),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result
    assert result.stderr.strip() == (f"uuv bridge: error: cannot write the log {log}: No space left on device; "
                                     "the log could not start, no file is left"), result.stderr
    assert sorted(path.name for path in small_disk.iterdir()) == ["filler"]
