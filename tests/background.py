"""Work the suite starts in the background once it knows it needs it (`conftest.pytest_collection_finish`),
one job after the other in one child, on the core the suite leaves mostly idle (load average ~1.1 on
2 cores while it runs):

- `warm-numba`: the fast kernel, the batched kernel, both processes' compiled answers and the log's
  compiled calls, compiled into the suite's numba cache (UUV_COSIM_CACHE) by short flights and calls. From
  a cold cache the batched kernel alone took 28 s of test_batch's set-up (31 s, against 3 s warm), one
  of the first tests.
- `cold-fast-run OUT`: the first fast-kernel `uuv run`, from an empty numba cache of its own, that
  test_cosim's `fast_run` reads. Its compile took 63 s of that fixture's setup in a full suite (cold
  caches), the longest setup of the suite. It goes first: test_cosim comes before test_fmu_platforms.
- `cross-build`: the multi-platform FMUs, FMI 2 and 3. On a fresh machine Zig first builds MinGW's C
  runtime for win64 (121 s of a cold build, the other targets 5-7 s each, measured).

A job that fails changes nothing: its fixture does the work itself and raises as it would have.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

FAST_STEPS = 301  # 3 s of paper_bgf, the fast kernel's
DONE = "summary.json"


def cold_fast_run(out: Path) -> dict:
    """One `uuv run` of paper_bgf with kernel = "fast", compiling into `out/numba` (empty): the compile a
    first run pays. Its log is what the fast kernel logs (the same machine code once it is cached)."""
    from uuv.cli.launcher import launch
    from uuv.scenario import load_scenario

    scenario = load_scenario("paper_bgf").updated({"controller.kernel": "fast"})
    before = os.environ.get("NUMBA_CACHE_DIR")
    os.environ["NUMBA_CACHE_DIR"] = str(out / "numba")  # both processes inherit it
    try:
        return launch(scenario, out / "run", duration=(FAST_STEPS - 1) * 0.01)
    finally:
        if before is None:
            del os.environ["NUMBA_CACHE_DIR"]
        else:
            os.environ["NUMBA_CACHE_DIR"] = before


def warm_numba() -> None:
    from bridge import compiled_answer
    from bridge.plant import plant_from_scenario
    from controller import fast_answer
    from controller.batch import simulate_batch
    from controller.closed_loop import simulate
    from uuv.scenario import load_scenario

    scenarios = [load_scenario(name, {"controller.kernel": "fast", "run.duration": 0.1})
                 for name in ("paper_bgf", "current_spiral_extended", "bluerov2_heavy")]
    plants = [plant_from_scenario(s) for s in scenarios]
    try:
        simulate_batch(scenarios, plants)
    finally:
        for plant in plants:
            plant.close()
    with plant_from_scenario(scenarios[0]) as plant:
        simulate(scenarios[0], plant)
    fast_answer.compiled()
    compiled_answer.compiled(True), compiled_answer.compiled(False)
    from uuv.runlog import compiled_log  # noqa: F401 -- compiled at import: the logs' per-step calls, their numbers


def cross_build() -> None:
    from fmu_src.build import PLATFORMS, cached_fmu

    for fmi in (2, 3):
        cached_fmu(fmi, tuple(PLATFORMS))


def start(warm: bool, cold_run: Path | None, cross: bool) -> subprocess.Popen | None:
    """The child that does the jobs asked for, in order; None when there is none."""
    args = ((["warm-numba"] if warm else []) + (["cold-fast-run", str(cold_run)] if cold_run is not None else [])
            + (["cross-build"] if cross else []))
    if not args:
        return None
    return subprocess.Popen([sys.executable, __file__, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def cold_run_result(child: subprocess.Popen | None, out: Path | None) -> dict | None:
    """The cold run's summary once the child has written it; None if it was not asked for or failed."""
    if child is None or out is None:
        return None
    done = out / DONE
    while not done.exists() and child.poll() is None:
        time.sleep(0.2)
    return json.loads(done.read_text()) if done.exists() else None


def main(args: list[str]) -> None:
    """Each job in turn; one that fails (numba missing, a build error) leaves the next ones to run."""
    jobs = {"warm-numba": (0, warm_numba), "cold-fast-run": (1, _cold_fast_run_to), "cross-build": (0, cross_build)}
    while args:
        name = args.pop(0)
        if name not in jobs:
            raise SystemExit(f"background.py: unknown job {name!r}")
        arity, job = jobs[name]
        job_args = [args.pop(0) for _ in range(arity)]
        try:
            job(*job_args)
        except Exception as e:  # its fixture does the work itself, and reports the error there
            print(f"background.py: {name} failed: {e!r}", file=sys.stderr)


def _cold_fast_run_to(out: str) -> None:
    summary = cold_fast_run(Path(out))
    part = Path(out) / (DONE + ".part")
    part.write_text(json.dumps(summary))
    part.rename(Path(out) / DONE)  # whole or absent: the fixture reads it as soon as it exists


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the project, as pytest's rootdir puts it
    main(sys.argv[1:])
