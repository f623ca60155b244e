"""The layout's rules, written as tests (README "Layout"): three floors and no arrow back up.

- the base -- `fmu_src` (contract 1's table and build), `uuv.core`, `uuv.scenario`, `uuv.mavlink`,
  `uuv.runlog` -- imports nothing above it;
- the two processes -- `bridge` and `controller` -- stand on the base and are siblings: neither
  imports the other, nor the tool;
- the tool -- `uuv.cli`, `uuv.analysis`, `uuv.api` -- reaches the processes only through the entry
  points `uuv.bridge` / `uuv.controller`, never by import.
"""

import ast
import subprocess
import sys
import zipfile
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from uuv.cli.plugins import load

ROOT = Path(__file__).resolve().parents[1]
BASE = ("fmu_src", "uuv.core", "uuv.scenario", "uuv.mavlink", "uuv.runlog")
PROCESSES = ("bridge", "controller")
TOOL = ("uuv.cli", "uuv.analysis", "uuv.api", "uuv.sweep", "uuv.__main__")


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module `path` imports, relative imports resolved, at any depth (lazy ones included)."""
    module = _module(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module
            found.add(stem)
            found.update(f"{stem}.{a.name}" for a in node.names)  # `from pkg import module`
    return found


def _sources():
    for top in ("fmu_src", "bridge", "controller", "uuv"):
        yield from (ROOT / top).rglob("*.py")


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _floor(module: str) -> str:
    if _within(module, BASE):
        return "base"
    if _within(module, PROCESSES):
        return module.split(".")[0]
    if _within(module, TOOL) or module == "uuv":
        return "tool"
    raise AssertionError(f"{module} belongs to no floor: add it to a floor in this test and in the README")


@pytest.mark.slow
def test_every_module_has_a_floor_and_imports_only_down_or_sideways():
    allowed = {"base": {"base"}, "bridge": {"base", "bridge"}, "controller": {"base", "controller"},
               "tool": {"base", "tool"}}
    wrong = []
    for path in _sources():
        module = _module(path)
        floor = _floor(module)
        for name in _imports(path):
            if not _within(name, ("fmu_src", "bridge", "controller", "uuv")):
                continue
            if _floor(name) not in allowed[floor]:
                wrong.append(f"{module} ({floor}) imports {name} ({_floor(name)})")
    assert not wrong, "\n".join(wrong)


@pytest.mark.slow
def test_no_module_level_import_cycles():
    graph = {}
    for path in _sources():
        module, tree = _module(path), ast.parse(path.read_text())
        top_level = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        names = set()
        for node in top_level:
            wrapper = ast.Module(body=[node], type_ignores=[])
            names |= {n for n in _imports_of(wrapper, path)}
        graph[module] = {n for n in names if n in _all_modules()} - {module}
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m):] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for n in graph.get(m, ()):
            visit(n)
        stack.pop()
    for m in graph:
        visit(m)
    assert not cycles, cycles


def _imports_of(tree, path):
    module = _module(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - node.level + 1] if node.level else []
            stem = ".".join(base + ([node.module] if node.module else [])) if node.level else node.module
            yield stem
            yield from (f"{stem}.{a.name}" for a in node.names)


_MODULES = None


def _all_modules() -> set[str]:
    global _MODULES
    if _MODULES is None:
        _MODULES = {_module(p) for p in _sources()}
    return _MODULES


def test_importing_the_base_or_the_package_does_not_import_the_tool_or_a_process():
    code = ("import sys, uuv, uuv.core.quaternion, uuv.core.metrics, uuv.scenario, uuv.mavlink.wire, uuv.runlog.topics\n"
            "bad = [m for m in sys.modules if m.startswith(('uuv.cli', 'uuv.analysis', 'uuv.api', 'bridge', 'controller'))"
            " or m in ('matplotlib', 'fmpy')]\n"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_controller_never_imports_fmpy_or_the_plant():
    code = ("import sys, controller.closed_loop, controller.node, controller.bench, controller.profiles\n"
            "bad = [m for m in sys.modules if m == 'fmpy' or m.startswith(('fmpy.', 'bridge')) or m == 'fmu_src.build']\n"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_the_entry_points_are_the_two_processes():
    expected = {
        "uuv.bridge": {"plant": "bridge.plant:plant_from_scenario", "process": "bridge.profiles:serve",
                       "step_costs": "bridge.bench:step_costs", "step_log": "bridge.bench_step_log:log_costs"},
        "uuv.controller": {"closed_loop": "controller.closed_loop:simulate", "node": "controller.node:Controller",
                           "batch": "controller.batch:simulate_batch", "process": "controller.profiles:serve",
                           "step_costs": "controller.bench:step_costs",
                           "step_log": "controller.bench_step_log:log_costs"},
    }
    for group, names in expected.items():
        assert {ep.name: ep.value for ep in entry_points(group=group)} == names, group
    from controller.closed_loop import simulate
    from controller.node import Controller
    assert load("controller", "closed_loop") is simulate and load("controller", "node") is Controller
    with pytest.raises(LookupError, match="no entry point 'nothing' in group 'uuv.bridge'"):
        load("bridge", "nothing")


@pytest.mark.slow
def test_the_wheel_adds_no_generic_top_level_package(tmp_path):
    """What `pip install` would put into site-packages: the wheel built from this checkout."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                    str(tmp_path), str(ROOT)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("uuv_cosim-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    top_level = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top_level == {"fmu_src", "bridge", "controller", "uuv"}
    assert "uuv/scenario/shipped/paper_bgf.toml" in names and "uuv/runlog/foxglove_layout.json" in names
    assert "fmu_src/model.c" in names and "fmu_src/fmi2/fmi2Functions.h" in names


HEAVY = ("matplotlib", "dask", "distributed", "pyarrow", "scipy", "numba", "control", "pymavlink.mavutil",
         "uuv.analysis", "uuv.sweep.runner")


@pytest.mark.slow
@pytest.mark.parametrize("process, url", [("bridge", "udpin:127.0.0.1:0"), ("controller", "udpout:127.0.0.1:9")])
def test_a_process_that_flies_imports_nothing_it_does_not_fly_with(process, url, tmp_path):
    """Start-up (issue 14, part 3): `uuv bridge` / `uuv controller` as `uuv run` starts them (reference
    kernel, a UDP link) load none of the tools' heavy packages; the controller not the FMU's build
    sources either. Each costs tens of ms of every run's start."""
    code = ("import sys\nfrom uuv.cli.main import main\n"
            f"code = main([{process!r}, '--scenario', 'paper_bgf', '--mavlink', {url!r}, '--log', "
            f"{str(tmp_path / 'x.mcap')!r}, '--connect-timeout', '0.1'])\n"
            "assert code == 4, code\n"
            f"heavy = {HEAVY + (('fmu_src.generate', 'fmpy') if process == 'controller' else ())!r}\n"
            "bad = sorted(m for m in sys.modules if m in heavy or m.startswith(tuple(h + '.' for h in heavy)))\n"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, capture_output=True)


LAUNCHER_HEAVY = HEAVY + ("pymavlink", "mcap", "fmpy", "fmu_src.build", "fmu_src.generate", "uuv.mavlink.link",
                          "uuv.runlog.writer", "bridge", "controller")


def test_uuv_run_starts_its_processes_before_loading_what_only_they_need(tmp_path):
    """Start-up (issue 14, part 3): everything `uuv run` loads before it starts the bridge and the
    controller delays both, so it loads neither their link (pymavlink), nor the MCAP writer, nor the
    FMU's code: the processes load what they fly with, in parallel."""
    code = ("import sys\nfrom uuv.cli import launcher\n"
            "def started(*args, **kwargs):\n"
            f"    heavy = {LAUNCHER_HEAVY!r}\n"
            "    bad = sorted(m for m in sys.modules if m in heavy or m.startswith(tuple(h + '.' for h in heavy)))\n"
            "    assert not bad, bad\n"
            "    raise SystemExit(0)\n"
            "launcher.launch = started\n"
            "from uuv.cli.main import main\n"
            f"main(['run', 'paper_bgf', '--duration', '0.01', '--out', {str(tmp_path / 'run')!r}])")
    result = subprocess.run([sys.executable, "-c", code], check=False, cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
