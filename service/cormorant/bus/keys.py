"""Every key expression of the bus contract (docs/bus.md), built in one place.

``{dock}`` is the dock id (``Settings.dock``, default ``dock1``). Names may grow; they never
silently change.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "cormorant"
_DOCK_RE = re.compile(r"^[A-Za-z0-9_-]+$")

STEREO = "sensor/stereo"
#: the stereo driver's calibration (StereoCameraInfo): published on open, answered on query
STEREO_CALIBRATION = "sensor/stereo/calibration"
PRESSURE = "sensor/pressure"
NAV = "sensor/nav"
NAV_RESET = "sensor/nav/reset"
CLAMP_CMD = "actuator/clamp/cmd"
CLAMP_STATUS = "actuator/clamp/status"
THRUSTERS_CMD = "actuator/thrusters/cmd"
GEAR = "perception/gear"
GEAR_CLOUD = "perception/gear/cloud"
MARKER = "perception/marker"
TACTILE = "perception/tactile"
STATE = "state"
EVENT = "event"
OPERATOR_CMD = "operator/cmd"
SERVICE_COMMAND = "service/command"
SERVICE_STATUS = "service/status"
RECORDER_STATUS = "recorder/status"
SIM_TRUTH = "sim/truth"
#: between the simulated world's process and the driver twins' (simulator only)
WORLD_SAMPLE = "sim/world/sample"
WORLD_SCENE = "sim/world/scene"
WORLD_COMMAND = "sim/world/command"
WORLD_FAULT = "sim/world/fault"
WORLD_ASSET = "sim/world/asset"
NODES = "nodes"
#: each process's subscriptions and rejected payloads (bus.report)
BUS_REPORT = "bus/report"
ALIVE = "alive"
#: liveliness tokens of the station's processes that are not drivers (``alive/{name}``)
NODE_TOKENS = (
    "service",
    "dashboard",
    "recorder",
    "perception-gear",
    "perception-marker",
    "perception-tactile",
    "sim",
)

#: keys that move the station: only the statechart service publishes them (bus.command_publishers)
COMMAND_KEYS = (CLAMP_CMD, THRUSTERS_CMD, NAV_RESET)


def every_dock(suffix: str) -> str:
    """The key expression of ``suffix`` under any dock (``cormorant/*/suffix``)."""
    return f"{ROOT}/*/{suffix}"


@dataclass(frozen=True)
class Keys:
    """Key expressions of one dock."""

    dock: str = "dock1"

    def __post_init__(self) -> None:
        if not _DOCK_RE.match(self.dock):
            raise ValueError(f"dock id {self.dock!r} must match {_DOCK_RE.pattern}")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.dock}"

    def key(self, suffix: str) -> str:
        """The full key of a suffix such as ``sensor/pressure``."""
        return f"{self.prefix}/{suffix}"

    def suffix(self, key: str) -> str:
        """The suffix of a full key of this dock (inverse of :meth:`key`)."""
        p = self.prefix + "/"
        if not key.startswith(p):
            raise ValueError(f"{key!r} is not a key of dock {self.dock!r}")
        return key[len(p) :]

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"

    stereo = property(lambda self: self.key(STEREO))
    stereo_calibration = property(lambda self: self.key(STEREO_CALIBRATION))
    pressure = property(lambda self: self.key(PRESSURE))
    nav = property(lambda self: self.key(NAV))
    nav_reset = property(lambda self: self.key(NAV_RESET))
    clamp_cmd = property(lambda self: self.key(CLAMP_CMD))
    clamp_status = property(lambda self: self.key(CLAMP_STATUS))
    thrusters_cmd = property(lambda self: self.key(THRUSTERS_CMD))
    gear = property(lambda self: self.key(GEAR))
    gear_cloud = property(lambda self: self.key(GEAR_CLOUD))
    marker = property(lambda self: self.key(MARKER))
    tactile = property(lambda self: self.key(TACTILE))
    state = property(lambda self: self.key(STATE))
    event = property(lambda self: self.key(EVENT))
    operator_cmd = property(lambda self: self.key(OPERATOR_CMD))
    service_command = property(lambda self: self.key(SERVICE_COMMAND))
    service_status = property(lambda self: self.key(SERVICE_STATUS))
    recorder_status = property(lambda self: self.key(RECORDER_STATUS))
    sim_truth = property(lambda self: self.key(SIM_TRUTH))
    nodes = property(lambda self: self.key(NODES))

    def world_asset(self, asset_id: str = "*") -> str:
        """Key of a simulated world's texture, by content hash (``*`` for the queryable)."""
        return self.key(f"{WORLD_ASSET}/{asset_id}")

    def alive(self, driver: str = "*") -> str:
        """Liveliness token key of a driver (``*`` for all)."""
        return self.key(f"{ALIVE}/{driver}")


def dock_of(key: str) -> str | None:
    """The dock id of a full key, or None when it is not a Cormorant key."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == ROOT:
        return parts[1]
    return None
