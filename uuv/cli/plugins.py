"""The tool's only way to the two processes: the entry-point groups `uuv.bridge` and `uuv.controller`.

`uuv/` imports neither `bridge` nor `controller` (the architecture tests hold it to that): each side
registers its objects in pyproject.toml and the tool loads them by name, so another package may
register a controller (or a vehicle) of its own. What each side offers:

- `uuv.bridge`: `plant` (`plant_from_scenario(scenario)`, a context manager), `process` (the `uuv
  bridge` process, `serve(scenario, url, log, ..., wire="lean" | "pymavlink")`), `step_costs` (the
  FMU's benchmark figures), `step_log` (`log_costs(bridge_log)`: its log work a lockstep step).
- `uuv.controller`: `closed_loop` (`simulate(scenario, plant, duration)`), `batch`
  (`simulate_batch(scenarios, plants, duration)`: many runs at once, a `Run` or an exception each,
  the plants `bridge.plant.Plant`s), `node` (the controller class a MAVLink process drives),
  `process` (the `uuv controller` process, with the same `wire`), `step_costs` (its benchmark), `step_log` (as the bridge's).
"""

from importlib.metadata import entry_points

SIDES = ("bridge", "controller")


def load(side: str, name: str):
    """The object registered as `name` in the group `uuv.<side>`, or LookupError saying what is missing."""
    group = f"uuv.{side}"
    found = list(entry_points(group=group, name=name))
    if not found:
        raise LookupError(f"no entry point {name!r} in group {group!r}: is uuv-cosim installed (pip install -e .)?")
    if len(found) > 1:
        raise LookupError(f"entry point {name!r} in group {group!r} is registered more than once: "
                          + ", ".join(f"{ep.value} ({ep.dist.name if ep.dist else '?'})" for ep in found))
    return found[0].load()


def simulate(scenario, duration: float | None = None, on_step=None):
    """The closed loop of `scenario` in this process: the registered controller flying the
    registered plant (what `uuv simulate` runs); returns the controller side's `Run`."""
    with load("bridge", "plant")(scenario) as plant:
        return load("controller", "closed_loop")(scenario, plant, duration=duration, on_step=on_step)


def simulate_batch(scenarios, duration: float | None = None) -> list:
    """`simulate` of each scenario, flown all at once by the registered batched runner: a `Run` or
    the exception of that run (its plant's, else its controller's, as `simulate` would raise), in order."""
    results, plants = [None] * len(scenarios), {}
    try:
        for i, scenario in enumerate(scenarios):
            try:
                plants[i] = load("bridge", "plant")(scenario)
            except Exception as e:  # this run's failure, the others fly
                results[i] = e
        flown = load("controller", "batch")([scenarios[i] for i in plants], list(plants.values()), duration=duration)
        for i, result in zip(plants, flown):
            results[i] = result
    finally:
        for plant in plants.values():
            plant.close()
    return results
