"""What a new user met (issue 11, "Small things"): progress on a terminal only, a report whose
reader stopped early, --rate without --realtime (in test_bad_options), `uuv log repair:` errors."""

import os
import pty
import select
import signal
import subprocess

import pytest

from robust import uuv
from uuv.cli.main import main


@pytest.fixture(scope="module")
def spiral_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("small") / "run"
    subprocess.run(uuv("run", "paper_bgf", "--duration", "3", "--out", out), check=True, capture_output=True,
                   timeout=120)
    return out


@pytest.mark.slow
def test_uuv_run_shows_progress_on_a_terminal_only(tmp_path):
    primary, secondary = pty.openpty()
    run = subprocess.Popen(uuv("run", "station_keeping", "--duration", "3", "--out", tmp_path / "tty"),
                           stdout=subprocess.PIPE, stderr=secondary, text=True)
    os.close(secondary)
    seen = b""
    while True:
        ready, _, _ = select.select([primary], [], [], 60)
        if not ready:
            break
        try:
            chunk = os.read(primary, 4096)
        except OSError:  # the terminal's other end closed: every process has exited
            break
        if not chunk:
            break
        seen += chunk
    os.close(primary)
    out, _ = run.communicate(timeout=60)
    assert run.returncode == 0
    assert b"flying: t = " in seen and b"of 3 s" in seen, seen[-400:]
    assert "flying" not in out  # the summary on stdout stays clean
    piped = subprocess.run(uuv("run", "station_keeping", "--duration", "1", "--out", tmp_path / "pipe", "--json",
                               tmp_path / "s.json"), capture_output=True, text=True, timeout=120)
    assert piped.returncode == 0 and "flying" not in piped.stderr + piped.stdout
    assert "flying" not in (tmp_path / "s.json").read_text()


@pytest.mark.slow
def test_a_report_piped_into_head_is_still_written(spiral_run):
    run_dir = spiral_run
    report = subprocess.Popen(uuv("report", run_dir), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    head = [report.stdout.readline() for _ in range(2)]
    report.stdout.close()  # as `| head -2` does
    _, stderr = report.communicate(timeout=120)
    assert head[0].startswith(b"reading")
    assert report.returncode == 0 and b"Traceback" not in stderr and b"Broken pipe" not in stderr, stderr
    assert (run_dir / "report" / "report.md").is_file()


def test_log_repair_errors_name_the_whole_command(tmp_path, capsys):
    assert main(["log", "repair", str(tmp_path / "missing.mcap")]) == 2
    assert capsys.readouterr().err.startswith("uuv log repair: error:")


def test_legends_list_only_what_is_drawn_and_the_reference_is_on_top(spiral_run):
    from uuv.analysis.figures import FIGURES, draw
    from uuv.analysis.runs import load_run
    run = load_run(spiral_run)  # paper_bgf: no actuator limit, no scaling
    legends = {}
    for spec in FIGURES:
        fig = draw(spec, [run])
        legends[spec.name] = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
        if spec.name == "position":
            lines = fig.axes[0].get_lines()
            vehicle, reference = lines[0], lines[1]
            assert reference.get_linestyle() == "--" and reference.get_zorder() > vehicle.get_zorder()
            assert reference.get_color() != vehicle.get_color()
    assert not any("limit" in text for text in legends["surge_force"]), legends["surge_force"]
    assert not any("slow down" in text for text in legends["scaling"]), legends["scaling"]
    assert "bound k0" in legends["gain"]  # a BGF run draws its bound


@pytest.mark.slow
def test_the_animation_keeps_its_axis_labels_inside_the_frame(spiral_run, tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from uuv.analysis import animation
    from uuv.analysis.runs import load_run
    captured = {}
    real_writer = animation._writer

    class Recorder:
        def __init__(self, writer):
            self.writer = writer

        def saving(self, fig, *args):
            captured["fig"] = fig
            return self.writer.saving(fig, *args)

        def grab_frame(self):
            self.writer.grab_frame()

    animation._writer = lambda path, fps: Recorder(real_writer(path, fps))
    try:
        for name in ("paper_bgf", "station_keeping"):
            out = spiral_run if name == "paper_bgf" else tmp_path / "sk"
            if name == "station_keeping":
                subprocess.run(uuv("run", name, "--duration", "1", "--out", out), check=True, capture_output=True,
                               timeout=120)
            animation.animate(load_run(out), tmp_path / f"{name}.gif", fps=2, progress=lambda _: None)
            fig = captured["fig"]
            renderer = FigureCanvasAgg(fig).get_renderer()
            frame = fig.bbox
            ax = fig.axes[0]
            for label in (ax.xaxis.label, ax.yaxis.label, ax.zaxis.label):
                box = label.get_window_extent(renderer)
                assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1, (
                    name, label.get_text(), box, frame)
    finally:
        animation._writer = real_writer


def _interrupted(script: str) -> subprocess.CompletedProcess:
    """`script` run with SIGINT's default action restored: a shell starts a background job (`pytest &`)
    with SIGINT ignored, the child inherits that, and Python then never turns the signal into
    KeyboardInterrupt (a Ctrl-C cannot reach such a job anyway)."""
    return subprocess.run([os.sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def test_a_ctrl_c_while_the_cli_imports_ends_quietly_with_130():
    """A real SIGINT, raised by the process itself the moment `uuv.cli.main` starts importing (where a
    Ctrl-C lands when `uuv run` is interrupted within its first second): no traceback, exit 130."""
    script = (
        "import os, signal, sys, importlib.abc\n"
        "class Interrupt(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'uuv.cli.main':\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Interrupt())\n"
        "from uuv.__main__ import command\n"
        "sys.exit(command())\n")
    done = _interrupted(script)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and done.stderr.strip() == "uuv: interrupted while starting"


def _simulate_interrupted(patch: str) -> subprocess.CompletedProcess:
    """`uuv simulate paper_bgf` through `command`, with `patch` (source that replaces a step of
    `uuv.cli.main`, bound as `cli`) raising a real SIGINT in that step."""
    return _interrupted("import os, signal, sys\nimport uuv.cli.main as cli\n" + patch
                        + "from uuv.__main__ import command\nsys.argv = ['uuv', 'simulate', 'paper_bgf']\n"
                        "sys.exit(command())\n")


# Where a real SIGINT lands, as source that replaces that step of `uuv.cli.main` (bound as `cli`), and
# the one line it must give. The parser: past the import, before any command's own handling (the
# argparse tree takes ~50 ms, longer on a loaded machine; a random-moment Ctrl-C of `uuv run` landed
# there, a KeyboardInterrupt traceback from gettext, seen in tests/test_signals.py under load). The
# command: `uuv simulate` flies in this process, and a Ctrl-C mid-flight names it.
INTERRUPTED = {
    "parser": ("built = cli.parser\ndef parser(*args):\n    os.kill(os.getpid(), signal.SIGINT)\n"
               "    return built(*args)\ncli.parser = parser\n", "uuv: interrupted while starting"),
    "command": ("def flying(args):\n    os.kill(os.getpid(), signal.SIGINT)\n    return 0\n"
                "cli._simulate = flying\n", "uuv simulate: interrupted"),
}


@pytest.mark.slow
@pytest.mark.parametrize("where", INTERRUPTED)
def test_a_ctrl_c_past_the_import_is_one_line_and_exit_130(where):
    patch, line = INTERRUPTED[where]
    done = _simulate_interrupted(patch)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and done.stderr.strip() == line
