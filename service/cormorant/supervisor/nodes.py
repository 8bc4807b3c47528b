"""The station's nodes by name: what ``cormorant node NAME`` builds in its process.

Every node keeps the bus-node contract (``start()`` returns at once, ``close()`` is idempotent),
so this table only says which class each name is and which streams it serves. Drivers take
their devices from ``--streams`` (``esp32`` carries ``pressure,clamp``): each one the real
device or its simulated twin, as ``drivers.<device>`` in the configuration says. A twin reads
the world stepping in the ``sim`` node (``cormorant.sim.link``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import Settings


class Node(Protocol):
    def start(self) -> Any: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class NodeKind:
    """A node name: what it serves, and whether its streams pick devices."""

    name: str
    streams: tuple[str, ...]  # the default (and, for drivers, the allowed) streams
    summary: str
    devices: bool = False  # True: --streams names the devices this driver process carries


KINDS: dict[str, NodeKind] = {
    k.name: k
    for k in (
        NodeKind("sim", ("truth", "world"), "the simulated world: physics, ground truth"),
        NodeKind("stereo", ("stereo",), "the stereo camera (or its twin)", devices=True),
        NodeKind(
            "esp32", ("pressure", "clamp"), "the ESP32: pressure array and clamp", devices=True
        ),
        NodeKind("pressure", ("pressure",), "the pressure array alone", devices=True),
        NodeKind("clamp", ("clamp",), "the clamp alone", devices=True),
        NodeKind("nav", ("nav",), "the INS/DVL (or its twin)", devices=True),
        NodeKind("thrusters", ("thrusters",), "the thrusters (or their twin)", devices=True),
        NodeKind("gear", ("gear", "gear-cloud"), "landing-gear perception (stereo)"),
        NodeKind("tactile", ("tactile",), "tactile perception (pressure)"),
        NodeKind("marker", ("marker",), "3D-marker perception (stereo)"),
        NodeKind("service", ("state", "event", "actuators"), "the statechart service"),
        NodeKind("recorder", ("trials",), "the trial recorder (MCAP)"),
        NodeKind("dashboard", ("http",), "the dashboard (REST, page, 3D scene)"),
        NodeKind("foxglove", ("foxglove",), "live Foxglove channels on loopback (optional)"),
    )
}


def check_streams(kind: NodeKind, streams: Sequence[str] | None) -> tuple[str, ...]:
    """The streams of a node: the default, or a subset of what it may serve (ValueError)."""
    if not streams:
        return kind.streams
    bad = [s for s in streams if s not in kind.streams]
    if bad:
        serves = ", ".join(kind.streams)
        raise ValueError(f"node {kind.name} does not serve {', '.join(bad)} (it serves {serves})")
    return tuple(dict.fromkeys(streams))


def build_node(
    name: str, streams: Sequence[str], bus: Bus, settings: Settings, clock: Clock
) -> list[Node]:
    """The node(s) of one process. A driver process with some devices real and some simulated
    gives one node for each kind."""
    kind = KINDS[name]
    if kind.devices:
        return _drivers(list(streams), bus, settings, clock)
    if name == "sim":
        from cormorant.drivers.station import SimStation

        return [SimStation(bus, settings, clock, devices=(), serve_link=True, loop_trials=True)]
    if name == "gear":
        from cormorant.perception.gear.node import GearNode

        return [GearNode(bus, settings, clock)]
    if name == "tactile":
        from cormorant.perception.tactile.node import TactileNode

        return [TactileNode(bus, settings, clock)]
    if name == "marker":
        from cormorant.perception.marker.node import MarkerNode

        return [MarkerNode(bus, settings, clock)]
    if name == "service":
        from cormorant.charts.node import ServiceNode

        scenario = settings.sim.scenario if _any_simulated(settings) else None
        return [ServiceNode(bus, settings, clock, scenario=scenario)]
    if name == "recorder":
        from cormorant.record.recorder import RecorderNode

        settings.record.directory.mkdir(parents=True, exist_ok=True)
        return [RecorderNode(bus, settings, clock)]
    if name == "dashboard":
        from cormorant.dashboard.node import DashboardNode

        return [DashboardNode(bus, settings, clock)]
    if name == "foxglove":
        from cormorant.foxglove.node import FoxgloveNode

        return [FoxgloveNode(bus, settings, clock)]
    raise ValueError(f"unknown node {name!r}")  # pragma: no cover - KINDS and this agree


def _any_simulated(settings: Settings) -> bool:
    d = settings.drivers
    return "sim" in (d.stereo, d.pressure, d.clamp, d.nav, d.thrusters)


def _drivers(devices: list[str], bus: Bus, settings: Settings, clock: Clock) -> list[Node]:
    from cormorant.drivers.node import NODE_TYPES
    from cormorant.drivers.twins import TwinDrivers

    simulated = [d for d in devices if getattr(settings.drivers, d) == "sim"]
    real = [d for d in devices if d not in simulated]
    nodes: list[Node] = []
    if simulated:
        nodes.append(TwinDrivers(bus, settings, clock, simulated))
    for d in real:  # each opened by its hardware adapter (drivers.hardware), retried on failure
        nodes.append(NODE_TYPES[d](bus, settings, clock))
    return nodes
