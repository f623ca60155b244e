"""Bad input gives one line naming the culprit and exit 2, never a traceback (issue 11, "Bad input"):
scenarios, logs, and the silent misbehaviours (a dt the wire cannot stamp, a run the time limit
ended, a huge scenario copied into every log)."""

import subprocess

import pytest
from mcap.writer import Writer

from robust import summary, uuv
from uuv.cli.main import main


def _one_line(capsys, argv, *words):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and len(err) < 600 and all(w in err for w in words), err
    return err


SCENARIOS = {
    "big_int_dt.toml": ("[run]\ndt = 1" + "0" * 400 + "\n", "[run] dt"),
    "big_int_duration.toml": ("[run]\nduration = 1" + "0" * 400 + "\n", "[run] duration"),
    "nested_arrays.toml": ("x = " + "[" * 5000 + "]" * 5000 + "\n", "nested too deep"),
    "nested_tables.toml": ("[run]\nx = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n", "nested too deep"),
    "kind_list.toml": ("[trajectory]\nkind = []\n", "kind"),
    "kind_table.toml": ("[trajectory]\nkind = {}\n", "kind"),
    "x_m.toml": ("[trajectory]\nx_m = 1e308\n", "x_m"),
    "initial_position.toml": ("[plant]\ninitial_position = [1e300, 0, 0]\n", "initial_position"),
    "tiny_dt.toml": ("[run]\ndt = 1e-7\n", "microseconds"),
    "fractional_us_dt.toml": ("[run]\ndt = 1.5e-6\n", "microseconds"),
    "long_list.toml": ("[actuators]\ntau_max = [" + ",".join(["1.0"] * 2_000_00) + "]\n", "tau_max"),
    "comment.toml": ("#" + "x" * (2 << 20) + "\n", "too large"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_a_bad_scenario_is_one_line(tmp_path, capsys, name):
    text, culprit = SCENARIOS[name]
    path = tmp_path / name
    path.write_text(text)
    _one_line(capsys, ["simulate", path], name, culprit)


def test_a_scenario_that_is_not_utf8_is_one_line(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes("# caf\xe9\n[run]\ndt = 0.01\n".encode("latin-1"))
    _one_line(capsys, ["simulate", path], "latin1.toml", "UTF-8")


def test_the_shipped_dt_and_whole_microseconds_are_accepted():
    from uuv.scenario import load_scenario
    for dt in (0.01, 0.005, 0.001, 1e-6, 0.0125, 0.02):
        assert load_scenario("station_keeping", {"run.dt": dt}).run.dt == dt


def _mcap(path, kind):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("uuv.Counters", "jsonschema", b"{}")
        channel = w.register_channel("/counters", "json", 7 if kind == "schema" else schema)
        w.add_message(99 if kind == "channel" else channel, 1, b"{not json" if kind == "json" else b"{}", 1)
        w.finish()


@pytest.mark.parametrize("kind, words", [("json", ("not valid JSON", "/counters")), ("channel", ("channel 99",)),
                                         ("schema", ("schema 7",))])
def test_a_corrupt_log_is_one_line_for_every_reader(tmp_path, capsys, kind, words):
    run = tmp_path / "run"
    _mcap(run / "bridge.mcap", kind)
    for argv in (["report", run, "--out", tmp_path / "report"], ["export", run, "--csv", tmp_path / "csv"],
                 ["export", run, "--tlog", tmp_path / "x.tlog"], ["animate", run, "--out", tmp_path / "a.gif"]):
        _one_line(capsys, argv, "bridge.mcap", *words)
    if kind != "json":  # repair copies the bytes of a message, it does not decode them
        _one_line(capsys, ["log", "repair", run / "bridge.mcap", "-o", tmp_path / "r.mcap"], *words)
        assert not list(tmp_path.glob("*r.mcap*"))


def test_a_corrupt_summary_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    _mcap(run / "bridge.mcap", "fine")
    (run / "summary.json").write_text('{"exit_code": 0, ')
    _one_line(capsys, ["report", run, "--out", tmp_path / "report"], "summary.json")


@pytest.mark.slow
def test_a_run_ended_by_its_time_limit_says_so_and_fails(tmp_path):
    path = tmp_path / "limited.toml"
    path.write_text("[trajectory]\nkind = 'station_keeping'\n[run]\nduration = 1e9\ntime_limit = 0.5\n")
    result = subprocess.run(uuv("run", path, "--out", tmp_path / "run"), capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result
    assert "run FAILED: the time limit (0.5 s) ended the run before the reference was flown" in result.stdout
    assert summary(tmp_path / "run" / "summary.json")["ended_by"].startswith("the time limit")
    simulated = subprocess.run(uuv("simulate", path), capture_output=True, text=True, timeout=120)
    assert "note: the time limit (0.5 s) ended the run" in simulated.stdout


@pytest.mark.slow
def test_a_bridge_that_cannot_build_its_fmu_says_so_in_one_line(tmp_path):
    """No C compiler and no FMU in the cache (a fresh machine): the bridge's FMU build fails. That is
    the user's to fix (the message says how), so one line and exit 2, as `uuv simulate` says it; it was
    an "internal error" with a traceback (FmuBuildError was not among the bridge's user errors)."""
    import os
    env = dict(os.environ, CC=str(tmp_path / "no-such-cc"), UUV_COSIM_CACHE=str(tmp_path / "cache"))
    done = subprocess.run(uuv("bridge", "--scenario", "paper_bgf", "--log", tmp_path / "bridge.mcap", "--summary",
                              tmp_path / "bridge.json"), capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and "no C compiler" in done.stderr, done.stderr
    assert summary(tmp_path / "bridge.json")["outcome"].startswith("error: no C compiler")
