"""End to end over the real bus, one test per profile: the simulated station (world + driver
twins), the perception nodes and the statechart service as separate Zenoh peers, on a virtual
clock advanced in lock-step with the perception (so a slow machine changes nothing but the wall
time)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.charts.node import ServiceNode
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.types import ClampCmd, Event, NavReset, StateMsg, ThrusterCmd

from tests.conftest import connect_config, free_port, listen_config, wait_for


class Tap:
    def __init__(self, bus: Bus) -> None:
        self.lock = threading.Lock()
        self.msgs: dict[str, list[Any]] = {
            "clamp": [],
            "event": [],
            "state": [],
            "reset": [],
            "thrusters": [],
        }
        for key, t, name in (
            (K.CLAMP_CMD, ClampCmd, "clamp"),
            (K.EVENT, Event, "event"),
            (K.STATE, StateMsg, "state"),
            (K.NAV_RESET, NavReset, "reset"),
            (K.THRUSTERS_CMD, ThrusterCmd, "thrusters"),
        ):
            bus.subscribe(key, t, self._add(name))

    def _add(self, name: str) -> Callable[[Any], None]:
        def cb(m: Any) -> None:
            with self.lock:
                self.msgs[name].append(m)

        return cb

    def get(self, name: str) -> list[Any]:
        with self.lock:
            return list(self.msgs[name])

    def trial_end(self) -> Event | None:
        ends = [e for e in self.get("event") if e.kind == "trial" and e.name == "end"]
        return ends[0] if ends else None


def run_lockstep(
    station: Any, node: Any, clk: VirtualClock, tap: Tap, seconds: float, chunk: float
) -> None:
    """Advance the world ``chunk`` at a time; after each, wait until the perception node has
    processed every stereo pair it received (and let the service react)."""
    end = clk.now() + seconds
    while clk.now() < end and tap.trial_end() is None:
        station.run_for(chunk)
        wait_for(
            lambda: node.frames + node.dropped + node.errors + node.unusable >= node.received,
            20.0,
        )
        time.sleep(0.004)


def _slack(cfg: Any) -> Any:
    """A longer link lease: on a loaded machine a starved peer must not look dead (the
    liveliness emergencies have their own tests)."""
    return cfg.model_copy(update={"liveliness_timeout_s": 5.0})


@pytest.fixture
def two_peers() -> Any:
    port = free_port()
    a = Bus(_slack(listen_config(port)), dock="e2e")
    b = Bus(_slack(connect_config(port)), dock="e2e")
    yield a, b
    b.close()
    a.close()


def test_uaav_end_to_end_over_the_bus(two_peers: tuple[Bus, Bus]) -> None:
    from cormorant.drivers.station import SimStation
    from cormorant.perception.gear.node import GearNode
    from cormorant.perception.tactile.node import TactileNode

    station_bus, service_bus = two_peers
    s = Settings(dock="e2e")
    s.sim.scenario = "uaav-nominal"
    s.drivers.stereo_rate_hz = 5.0
    clk = VirtualClock(0.0)
    tap = Tap(station_bus)
    svc = ServiceNode(service_bus, s, clk, profile="uaav", scenario="uaav-nominal")
    gear = GearNode(station_bus, s, clk)
    tactile = TactileNode(station_bus, s, clk)
    station = SimStation(station_bus, s, clk)
    nodes = [svc, gear, tactile, station]
    try:
        for n in nodes:
            n.start()
        assert wait_for(
            lambda: (
                svc.watcher
                and all(svc.watcher.is_alive(d) for d in ("stereo", "pressure", "clamp"))
            )
        )
        run_lockstep(station, gear, clk, tap, 40.0, 0.1)
        end = tap.trial_end()
        assert end is not None, [(e.kind, e.name, e.target) for e in tap.get("event")][-10:]
        why = [(e.name, e.reason) for e in tap.get("event") if e.kind in ("emergency", "refusal")]
        assert end.values["outcome"] == "released", why
        assert end.values["clamp_time_s"] <= 6.0 and end.values["release_time_s"] <= 5.5
        leaves = [st.leaf for st in tap.get("state")]
        for leaf in ("touchdown", "clamping", "locked", "opening"):
            assert leaf in leaves
        sources = {c.source for c in tap.get("clamp")}
        assert "emergency" not in sources
        assert any(c.action == "close" for c in tap.get("clamp"))
    finally:
        for n in reversed(nodes):
            n.close()


def test_auv_end_to_end_over_the_bus(two_peers: tuple[Bus, Bus]) -> None:
    from cormorant.drivers.station import SimStation
    from cormorant.perception.marker.node import MarkerNode
    from cormorant.sim import make_world

    station_bus, service_bus = two_peers
    s = Settings(dock="e2e")
    s.sim.scenario = "auv-iterative"
    s.sim.profile = "auv"
    s.drivers.stereo_rate_hz = 6.0
    s.marker.generations_per_frame = 16
    clk = VirtualClock(0.0)
    world = make_world("auv-iterative", 1, s, start_distance_m=0.68, auv__dockings=1)
    tap = Tap(station_bus)
    svc = ServiceNode(service_bus, s, clk, profile="auv", scenario="auv-iterative")
    marker = MarkerNode(station_bus, s, clk)  # the camera twin tells it the world's camera
    station = SimStation(station_bus, s, clk, world=world)
    nodes = [svc, marker, station]
    try:
        for n in nodes:
            n.start()
        assert wait_for(
            lambda: (
                svc.watcher and all(svc.watcher.is_alive(d) for d in ("stereo", "nav", "thrusters"))
            )
        )
        run_lockstep(station, marker, clk, tap, 40.0, 1 / 30)
        resets = tap.get("reset")
        assert resets, [(e.kind, e.name, e.target) for e in tap.get("event")][-10:]
        leaves = [st.leaf for st in tap.get("state")]
        for leaf in ("visual_servo", "advance", "touchdown", "locked"):
            assert leaf in leaves
        assert {c.mode for c in tap.get("thrusters")} >= {32}
        assert world.truth().held or world.dockings >= 1
    finally:
        for n in reversed(nodes):
            n.close()
