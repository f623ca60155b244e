"""No command writes over its input, and every output path is checked before any work (issue 11,
item 7 and the output-path part of the bad-input list): one line naming the path, exit 2."""

import hashlib
import subprocess

import pytest

from robust import uuv
from uuv.cli.main import main


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paths") / "run"
    subprocess.run(uuv("run", "station_keeping", "--duration", "0.3", "--out", out), check=True, timeout=120,
                   capture_output=True)
    return out


def _digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _refused(capsys, argv, *words):
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(w in err for w in words), err
    return err


@pytest.mark.slow
def test_no_command_writes_over_an_input(run_dir, capsys):
    before = _digests(run_dir)
    for argv in (["export", run_dir, "--tlog", run_dir / "bridge.mcap"],
                 ["export", run_dir, "--tlog", run_dir / "sub" / ".." / "controller.mcap"],
                 ["export", run_dir / "bridge.mcap", "--tlog", run_dir / "bridge.mcap"],
                 ["export", run_dir, "--csv", run_dir / "summary.json"],
                 ["report", run_dir, "--out", run_dir / "controller.mcap"],
                 ["animate", run_dir, "--out", run_dir / "bridge.mcap"],
                 ["log", "repair", run_dir / "bridge.mcap", "-o", run_dir / "bridge.mcap"]):
        _refused(capsys, argv, "input")
    assert _digests(run_dir) == before


def test_log_repair_paths(run_dir, tmp_path, capsys):
    assert "uuv log repair: error:" in _refused(capsys, ["log", "repair", run_dir / "bridge.mcap", "-o", tmp_path],
                                                "is a directory")
    _refused(capsys, ["log", "repair", run_dir / "bridge.mcap", "-o", tmp_path / "missing" / "x.mcap"], "does not exist")
    _refused(capsys, ["log", "repair", run_dir, "-o", tmp_path / "x.mcap"], "is a directory")


def test_outputs_under_a_file_or_in_a_missing_folder_are_refused_before_any_work(run_dir, tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = [(["run", "station_keeping", "--out", a_file], "a file"),
             (["run", "station_keeping", "--out", a_file / "nested"], "is a file, not a folder"),
             (["run", "station_keeping", "--out", tmp_path / "r", "--json", tmp_path / "missing" / "s.json"],
              "does not exist"),
             (["simulate", "station_keeping", "--json", tmp_path / "missing" / "s.json"], "does not exist"),
             (["report", run_dir, "--out", a_file / "r"], "is a file"),
             (["export", run_dir, "--csv", a_file / "csv"], "is a file"),
             (["animate", run_dir, "--out", tmp_path / "missing" / "a.gif"], "does not exist"),
             (["fmu", "build", "-o", a_file / "UUVPlant.fmu"], "is a file"),
             (["bridge", "--scenario", "station_keeping", "--log", tmp_path], "is a directory"),
             (["controller", "--scenario", "station_keeping", "--log", tmp_path / "c.mcap", "--summary",
               tmp_path / "c.mcap"], "input")]
    for argv, words in cases:
        _refused(capsys, argv, words)
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())  # refused before flying


def test_two_runs_never_share_an_out_folder(run_dir, capsys):
    before = _digests(run_dir)
    _refused(capsys, ["run", "station_keeping", "--duration", "0.3", "--out", run_dir], "holds a run already")
    assert _digests(run_dir) == before


def test_a_run_folder_in_use_is_refused(tmp_path, capsys):
    from uuv.cli.paths import claim_run_dir
    with claim_run_dir(tmp_path):
        _refused(capsys, ["run", "station_keeping", "--duration", "0.3", "--out", tmp_path], "another run")


@pytest.fixture
def read_only_dir(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {mounted.stderr.decode().strip()}")
    yield folder
    subprocess.run(["umount", str(folder)], check=False)


def test_read_only_outputs_are_refused_before_any_work(run_dir, read_only_dir, capsys):
    for argv in (["run", "station_keeping", "--out", read_only_dir],
                 ["run", "station_keeping", "--out", read_only_dir / "new"],
                 ["report", run_dir, "--out", read_only_dir],
                 ["export", run_dir, "--tlog", read_only_dir / "x.tlog"],
                 ["animate", run_dir, "--out", read_only_dir / "a.gif"],
                 ["log", "repair", run_dir / "bridge.mcap", "-o", read_only_dir / "x.mcap"],
                 ["simulate", "station_keeping", "--json", read_only_dir / "s.json"],
                 ["fmu", "build", "-o", read_only_dir]):
        _refused(capsys, argv, str(read_only_dir))


def test_uuv_paper_never_flies_over_earlier_paper_runs(run_dir, tmp_path, capsys):
    (tmp_path / "paper_teb").mkdir()
    (tmp_path / "paper_teb" / "bridge.mcap").write_bytes(b"x")
    _refused(capsys, ["paper", "--out", tmp_path, "--duration", "1"], "holds paper runs already")
