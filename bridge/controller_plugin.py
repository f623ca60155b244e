"""The bridge's only way to a controller: the entry-point group `uuv.controller`.

`bridge/` never imports `controller`; a controller package registers its objects in its
pyproject.toml (`closed_loop`, the in-process runner `simulate(scenario, plant, duration)`;
`node`, the controller class; `step_costs`, its benchmark) and the bridge loads them by name.
"""

from importlib.metadata import entry_points

GROUP = "uuv.controller"


def load(name: str):
    """The object registered as `name` in the group, or LookupError saying what is missing."""
    found = list(entry_points(group=GROUP, name=name))
    if not found:
        raise LookupError(f"no entry point {name!r} in group {GROUP!r}: is a controller package installed "
                          "(pip install -e .)?")
    if len(found) > 1:
        raise LookupError(f"entry point {name!r} in group {GROUP!r} is registered more than once: "
                          + ", ".join(f"{ep.value} ({ep.dist.name if ep.dist else '?'})" for ep in found))
    return found[0].load()
