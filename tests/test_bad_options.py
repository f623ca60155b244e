"""Command-line numbers and ports are checked when parsed (issue 11, item 4): one line, exit 2.

A NaN timeout compares false with everything and so disabled the failsafes; these run the real
command (`python -m uuv ...`) and need it to stop at once, before any process or file is made.
"""

import subprocess

import pytest

from robust import uuv
from uuv.cli.main import main
from uuv.mavlink.handover import LISTEN_FD_ENV, LISTENING

REFUSED = [
    ("controller", "--scenario", "paper_bgf", "--state-timeout", "nan"),
    ("bridge", "--scenario", "paper_bgf", "--command-timeout", "nan"),
    ("bridge", "--scenario", "paper_bgf", "--command-timeout", "0"),
    ("bridge", "--scenario", "paper_bgf", "--failsafe-exit", "-1"),
    ("bridge", "--scenario", "paper_bgf", "--connect-timeout", "inf"),
    ("run", "--realtime", "--rate", "0"),
    ("run", "--realtime", "--rate", "-1"),
    ("run", "--realtime", "--rate", "nan"),
    ("run", "--realtime", "--rate", "1e-300"),
    ("bridge", "--scenario", "paper_bgf", "--realtime", "--rate", "0"),
    ("run", "--duration", "nan"),
    ("run", "--duration", "0"),
    ("simulate", "paper_bgf", "--duration", "1e400"),
    ("paper", "--duration", "-5"),
    ("animate", "RUN", "--fps", "0"),
    ("animate", "RUN", "--speed", "-1"),
    ("bench", "fmu", "--seconds", "nan"),
    ("bench", "cosim", "--repeats", "0"),
    ("bridge", "--scenario", "paper_bgf", "--mavlink", "udpin:127.0.0.1:99999"),
    ("controller", "--scenario", "paper_bgf", "--mavlink", "udpout:127.0.0.1:-4"),
    ("controller", "--scenario", "paper_bgf", "--mavlink", "udpout:127.0.0.1"),
    ("run", "--rate", "2"),  # without --realtime it would be ignored
    ("run", "--live-full-rate"),  # without --live there is no live view to feed
    ("controller", "--scenario", "paper_bgf", "--live-full-rate"),
    ("bench", "cosim", "--live-full-rate"),
    ("run", "--live-port", "9000"),  # without --live there is no view to serve there
    ("bridge", "--scenario", "paper_bgf", "--live-host", "0.0.0.0"),
]


@pytest.mark.parametrize("argv", REFUSED, ids=[" ".join(a) for a in REFUSED])
def test_a_bad_number_or_port_is_refused_in_one_line(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(list(argv))
    err = capsys.readouterr().err
    assert stop.value.code == 2, err
    assert err.count("\n") == 1 and "error:" in err and argv[0] in err, err
    assert not list(tmp_path.iterdir())  # nothing started, nothing written


@pytest.mark.slow
@pytest.mark.parametrize("argv", [REFUSED[0], REFUSED[1], REFUSED[5]], ids=["state-timeout", "command-timeout", "rate"])
def test_the_real_command_stops_at_once(tmp_path, argv):
    result = subprocess.run(uuv(*argv), capture_output=True, text=True, timeout=30, cwd=tmp_path)
    assert result.returncode == 2, result
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr, result.stderr
    assert not list(tmp_path.iterdir())


def test_the_live_options_name_what_they_need(capsys):
    for argv, line in ((("run", "--live-port", "9000"), "uuv run: error: --live-port needs --live (there is no live view)"),
                       (("controller", "--scenario", "paper_bgf", "--live-full-rate"),
                        "uuv controller: error: --live-full-rate needs --live-forward (there is no live view)")):
        with pytest.raises(SystemExit):
            main(list(argv))
        assert capsys.readouterr().err.strip() == line


@pytest.mark.slow
def test_port_0_still_means_pick_one_and_announce_it(tmp_path):
    process = subprocess.Popen(uuv("bridge", "--scenario", "paper_bgf", "--mavlink", "udpin:127.0.0.1:0", "--log",
                                   tmp_path / "b.mcap", "--connect-timeout", "0.5"), stdout=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    assert line.startswith(f"{LISTENING} udpin:127.0.0.1:") and int(line.rsplit(":", 1)[1]) > 0, line
    assert process.wait(30) == 4  # nobody came


def test_a_bad_handed_over_socket_is_one_line_naming_the_variable(tmp_path, capsys, monkeypatch):
    """`uuv run` hands the bridge its socket on an inherited descriptor; a value that is none is the
    user's (or a wrapper's) error: one line, exit 2, nothing written."""
    monkeypatch.setenv(LISTEN_FD_ENV, "3x")
    code = main(["bridge", "--scenario", "paper_bgf", "--log", str(tmp_path / "bridge.mcap")])
    assert (code, capsys.readouterr().err) == (2, f"uuv bridge: error: {LISTEN_FD_ENV}='3x': not a file descriptor\n")
    assert not list(tmp_path.iterdir())
