"""Which vehicle serves a `--profile`: the bridge side of the profile choice."""

from uuv.mavlink.lifetime import LinkedProcess
from uuv.mavlink.signing import Signing
from uuv.scenario import Scenario

from .vehicle import SimVehicle, VehicleTimeouts

PROFILES = ("sim", "ardusub", "sitl-json")


def vehicle_class(profile: str) -> type[LinkedProcess]:
    """The class of `profile`'s vehicle, its module imported only when it flies: every bridge would
    otherwise compile and load the other profiles' modules (~20 ms of each `uuv run`'s start)."""
    if profile == "ardusub":
        from .ardusub_vehicle import ArduSubVehicle
        return ArduSubVehicle
    if profile == "sitl-json":
        from .sitl_json import SitlJsonVehicle
        return SitlJsonVehicle
    if profile != "sim":
        raise LookupError(f"no vehicle for profile {profile!r}; valid: {', '.join(PROFILES)}")
    return SimVehicle


def serve(scenario: Scenario, url: str, log_path, *, summary_path=None, command_timeout: float = 5.0,
          connect_timeout: float = 30.0, failsafe_exit: float = 10.0, realtime: bool = False, rate: float = 1.0,
          signing: Signing | None = None, profile: str = "sim", wire: str = "lean") -> int:
    """The `uuv bridge` process (entry point `uuv.bridge:process`); returns its exit code."""
    timeouts = VehicleTimeouts(command_timeout=command_timeout, connect_timeout=connect_timeout,
                               failsafe_exit=failsafe_exit)
    return vehicle_class(profile)(scenario, url, log_path, realtime=realtime, rate=rate, timing=timeouts,
                                  summary_path=summary_path, signing=signing, wire=wire).run()
