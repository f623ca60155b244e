"""Which controller process flies a `--profile`: the controller side of the profile choice.

The choice lives here so that `process` need not know `ardusub_client`, which extends it: the
imports run one way.
"""

from uuv.mavlink.signing import Signing
from uuv.scenario import Scenario

from .process import ControllerProcess, ControllerTimeouts

PROFILES = ("sim", "ardusub")


def process_class(profile: str) -> type[ControllerProcess]:
    """The class of `profile`'s process, `ardusub_client` imported only when that profile flies
    (every `uuv run` would otherwise load it)."""
    if profile == "ardusub":
        from .ardusub_client import ArduSubControllerProcess
        return ArduSubControllerProcess
    if profile != "sim":
        raise LookupError(f"no controller process for profile {profile!r}; valid: {', '.join(PROFILES)}")
    return ControllerProcess


def serve(scenario: Scenario, url: str, log_path, *, summary_path=None, state_timeout: float = 10.0,
          connect_timeout: float = 30.0, signing: Signing | None = None, profile: str = "sim",
          wire: str = "lean") -> int:
    """The `uuv controller` process (entry point `uuv.controller:process`); returns its exit code."""
    timeouts = ControllerTimeouts(connect_timeout=connect_timeout, state_timeout=state_timeout)
    return process_class(profile)(scenario, url, log_path, timing=timeouts, summary_path=summary_path,
                                  signing=signing, wire=wire).run()
