"""The statechart service on a real Zenoh bus (loopback peers), on a virtual clock."""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zenoh
from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.charts.node import ServiceNode, send_command
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import Settings
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    CommandReply,
    Event,
    GearResult,
    MarkerResult,
    NavPose,
    NavReset,
    OperatorCommand,
    PressureSample,
    StateMsg,
    TactileEvent,
    TactileResult,
    ThrusterCmd,
)

from tests.conftest import connect_config, free_port, listen_config, wait_for


class Tap:
    """Everything the service publishes, as seen by another peer."""

    def __init__(self, bus: Bus) -> None:
        self.lock = threading.Lock()
        self.clamps: list[ClampCmd] = []
        self.thrusters: list[ThrusterCmd] = []
        self.events: list[Event] = []
        self.states: list[StateMsg] = []
        self.resets: list[NavReset] = []
        self.ops: list[OperatorCommand] = []
        bus.subscribe(K.CLAMP_CMD, ClampCmd, self._add(self.clamps))
        bus.subscribe(K.THRUSTERS_CMD, ThrusterCmd, self._add(self.thrusters))
        bus.subscribe(K.EVENT, Event, self._add(self.events))
        bus.subscribe(K.STATE, StateMsg, self._add(self.states))
        bus.subscribe(K.NAV_RESET, NavReset, self._add(self.resets))
        bus.subscribe(K.OPERATOR_CMD, OperatorCommand, self._add(self.ops))

    def _add(self, into: list) -> Callable[[object], None]:  # type: ignore[type-arg]
        def cb(m: object) -> None:
            with self.lock:
                into.append(m)

        return cb

    def leaf(self) -> str | None:
        with self.lock:
            return self.states[-1].leaf if self.states else None


@pytest.fixture
def peers() -> Iterator[tuple[Bus, Bus]]:
    port = free_port()
    a = Bus(listen_config(port), dock="test")
    b = Bus(connect_config(port), dock="test")
    yield a, b
    b.close()
    a.close()


def test_uaav_service_over_the_bus(peers: tuple[Bus, Bus]) -> None:
    svc_bus, dev = peers
    clk = VirtualClock(500.0)
    tap = Tap(dev)
    tokens = {d: dev.declare_alive(d) for d in ("stereo", "pressure", "clamp")}
    settings = Settings(dock="test")
    # its clock stands still, and a loss is confirmed in the service's running time: taken at
    # once here (the confirmation: tests/charts/test_charts_freshness.py)
    settings.charts.driver_lost_confirm_s = 0.0
    node = ServiceNode(svc_bus, settings, clk, profile="uaav").start()
    try:
        assert wait_for(lambda: node.watcher and node.watcher.is_alive("clamp"))
        assert wait_for(lambda: dev.session.liveliness().get(dev.keys.alive("service")))

        def inputs() -> None:
            """The streams the chart decides on (fresh once heard: the clock stands still)."""
            dev.publish(K.CLAMP_STATUS, ClampStatus(stamp=clk.now(), gap_m=0.36, limit_open=True))
            dev.publish(K.PRESSURE, PressureSample(stamp=clk.now(), forces_n=(0.0,) * 4))
            dev.publish(K.TACTILE, TactileResult(stamp=clk.now(), state="empty", total_n=0.0))

        gear = GearResult(
            stamp=clk.now(),
            detected=True,
            in_touchdown_zone=True,
            feasible=True,
            spacing_m=0.12,
            target_gap_m=0.13,
            sweep_checked=True,  # and nothing but the gear in the jaws' sweep
        )
        assert wait_for(
            lambda: tap.leaf() == "touchdown",
            poke=lambda: (inputs(), dev.publish(K.GEAR, gear)),
            poll=0.05,
        )
        reply = send_command(
            dev, OperatorCommand(stamp=clk.now(), command="close", request_id="r1")
        )
        assert reply is not None and not reply.accepted and "tactile" in reply.reason
        assert reply.request_id == "r1"
        dev.publish(
            K.TACTILE,
            TactileResult(
                stamp=clk.now(),
                state="contact",
                total_n=9.0,
                events=[TactileEvent(t=clk.now(), type="contact")],
            ),
        )
        assert wait_for(lambda: any(c.action == "close" for c in tap.clamps))
        assert node.service.logic.contact_t is not None
        close = next(c for c in tap.clamps if c.action == "close")
        assert close.target_gap_m == pytest.approx(0.13 + Settings().charts.preclose_margin_m)
        held = ClampStatus(stamp=clk.now(), gap_m=0.14, load_n=25.0)
        assert wait_for(
            lambda: tap.leaf() == "locked",
            poke=lambda: dev.publish(K.CLAMP_STATUS, held),
            poll=0.05,
        )
        ev = next(e for e in tap.events if e.target == "locked")
        assert ev.values["load_n"] == pytest.approx(25.0) and ev.trial_id
        assert any(e.kind == "trial" and e.name == "start" for e in tap.events)
        # a driver gone while locked holds the vehicle and raises the alarm, until it is back.
        # (Each subscriber's callback runs in a thread of its own, so the lock's stop command
        # may be seen after the state published behind it: wait for it before counting.)
        assert wait_for(lambda: any(c.action == "stop" for c in tap.clamps))
        n_clamps = len(tap.clamps)
        tokens.pop("stereo").undeclare()
        assert wait_for(lambda: any(e.name == "holding" for e in tap.events))
        holding = next(e for e in tap.events if e.name == "holding")
        assert holding.kind == "alarm" and holding.values["input"] == "stereo"
        assert tap.leaf() == "locked" and len(tap.clamps) == n_clamps
        tokens["stereo"] = dev.declare_alive("stereo")
        assert wait_for(lambda: any(e.name == "hold_cleared" for e in tap.events))
        # elsewhere a driver gone is an emergency: the clamp opens and the service says why
        r = send_command(dev, OperatorCommand(stamp=clk.now(), command="estop"))
        assert r is not None and r.accepted
        assert wait_for(lambda: bool(tap.clamps) and tap.clamps[-1].source == "emergency")
        assert tap.clamps[-1].action == "open"
        tokens.pop("pressure").undeclare()
        assert wait_for(lambda: not node.watcher.is_alive("pressure"))
        r = send_command(dev, OperatorCommand(stamp=clk.now(), command="reset"))
        assert r is not None and not r.accepted and "pressure" in r.reason
        tokens["pressure"] = dev.declare_alive("pressure")
        assert wait_for(lambda: node.watcher.is_alive("pressure"))
        r = send_command(dev, OperatorCommand(stamp=clk.now(), command="reset", operator="ana"))
        assert r is not None and r.accepted and r.state == "approach"
        assert wait_for(lambda: any(o.operator == "ana" for o in tap.ops))
        # a malformed command is answered, not raised
        replies = list(dev.session.get(dev.keys.service_command, payload=b"{nope", timeout=3.0))
        bad = CommandReply.model_validate_json(replies[0].ok.payload.to_bytes())
        assert not bad.accepted and "bad command" in bad.reason
        # the state is republished at 1 Hz on the given clock
        n = len(tap.states)
        clk.advance(1.1)
        assert wait_for(lambda: len(tap.states) > n)
    finally:
        node.close()
        node.close()  # idempotent


def test_auv_service_servos_over_the_bus(peers: tuple[Bus, Bus]) -> None:
    svc_bus, dev = peers
    clk = VirtualClock(0.0)
    tap = Tap(dev)
    node = ServiceNode(svc_bus, Settings(dock="test"), clk, profile="auv").start()
    try:
        nav = NavPose(stamp=clk.now(), position_m=(-0.9, 0.0, 0.0), yaw_rad=0.0)
        assert wait_for(
            lambda: node.service.logic.stream_fresh("nav"),
            poke=lambda: dev.publish(K.NAV, nav),
            poll=0.05,
        )
        yaw = math.radians(3)
        q = (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2))

        def marker(x: float) -> MarkerResult:
            return MarkerResult(
                stamp=clk.now(),
                detected=True,
                fitness=0.55,
                position_m=(0.03, 0.0, x),
                quaternion_xyzw=q,
            )

        assert wait_for(
            lambda: tap.leaf() == "visual_servo",
            poke=lambda: dev.publish(K.MARKER, marker(0.9)),
            poll=0.05,
        )
        clk.advance(0.05)
        assert wait_for(lambda: tap.thrusters and tap.thrusters[-1].mode == 32)
        cmd = tap.thrusters[-1]
        assert cmd.surge_mps == pytest.approx(min(0.15, 0.5 * (0.9 - 0.6)))  # eq 3
        assert cmd.yaw_radps == pytest.approx(-0.4 * yaw)  # eq 2
        for _ in range(8):  # conditions held 165 ms start the advance
            clk.advance(0.033)
            dev.publish(K.MARKER, marker(0.6))
            time.sleep(0.02)
        assert wait_for(lambda: tap.leaf() == "advance")
        r = send_command(dev, OperatorCommand(stamp=clk.now(), command="estop"))
        assert r is not None and r.accepted and r.state == "emergency"
        clk.advance(0.05)
        assert wait_for(lambda: tap.thrusters[-1].surge_mps < 0)
    finally:
        node.close()


class Pressure:
    """A pressure driver stand-in: samples at ~200 Hz on the bus until paused."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.running = threading.Event()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while not self.done.is_set():
            if self.running.is_set():
                self.bus.publish(
                    K.PRESSURE, PressureSample(stamp=time.time(), forces_n=(1.0, 1.0, 1.0, 1.0))
                )
            time.sleep(0.005)

    def close(self) -> None:
        self.done.set()
        self.thread.join(timeout=2.0)


def test_a_stream_that_stops_is_reported_stale_then_fresh_on_the_event_key(
    peers: tuple[Bus, Bus],
) -> None:
    """The event contract: JSON on ``cormorant/{dock}/event`` with the word ``stale`` and the
    stream's name (``name`` sensor_stale / sensor_fresh, ``values.stream``), on wall time."""
    svc_bus, dev = peers
    raw: list[dict[str, Any]] = []
    lock = threading.Lock()

    def on_event(sample: zenoh.Sample) -> None:
        text = sample.payload.to_bytes().decode()
        with lock:
            raw.append({"text": text, **json.loads(text)})

    sub = dev.session.declare_subscriber(dev.keys.event, on_event)
    node = ServiceNode(svc_bus, Settings(dock="test"), WallClock(), profile="uaav").start()
    pressure = Pressure(dev)
    try:

        def seen(name: str) -> list[dict[str, Any]]:
            with lock:
                return [e for e in raw if e["name"] == name and e["values"]["stream"] == "pressure"]

        pressure.running.set()
        assert wait_for(lambda: node.service.logic.stream_fresh("pressure"), timeout=10.0)
        assert not seen("sensor_stale")
        pressure.running.clear()  # the driver stops (a SIGSTOP looks the same from here)
        assert wait_for(lambda: seen("sensor_stale"), timeout=10.0)
        stale = seen("sensor_stale")[0]
        assert "stale" in stale["text"] and "pressure" in stale["text"]
        assert stale["kind"] == "fault" and stale["values"]["key"] == "sensor/pressure"
        assert stale["values"]["age_s"] >= stale["values"]["deadline_s"]  # rounded to ms
        pressure.running.set()
        assert wait_for(lambda: seen("sensor_fresh"), timeout=10.0)
        fresh = seen("sensor_fresh")[0]
        assert fresh["kind"] == "fault" and "pressure" in fresh["text"]
        assert fresh["stamp"] >= stale["stamp"] and len(seen("sensor_stale")) == 1
    finally:
        pressure.close()
        node.close()
        sub.undeclare()


def test_the_dashboard_shows_bus_round_trip_and_decision_latency(peers: tuple[Bus, Bus]) -> None:
    """The dashboard (a real server, on its own bus session) asks the service for its status
    each ``latency_probe_s``: the round trip and the service's decision latency over the gear
    results that sent the chart an event reach ``/api/health``."""
    import httpx
    from cormorant.config import DashboardConfig
    from cormorant.dashboard import DashboardNode
    from cormorant.msgs.types import GearResult

    svc_bus, dev = peers
    node = ServiceNode(svc_bus, Settings(dock="test"), WallClock(), profile="uaav").start()
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(port=free_port(), viser_enabled=False, latency_probe_s=0.2),
    )
    door = DashboardNode(dev, settings, WallClock())
    door.start()
    try:
        for _ in range(20):  # far from the touchdown zone: the chart hears "gear" and stays
            g = GearResult(stamp=time.time(), detected=True, center_m=(0.3, 0.0, 1.5), points=50)
            dev.publish("perception/gear", g)
            time.sleep(0.05)
        with httpx.Client(base_url=door.url, timeout=10.0) as c:

            def latency() -> dict[str, Any]:
                return c.get("/api/health").json()["latency"]

            def measured() -> bool:
                lat = latency()
                svc = lat.get("service") or {}
                return lat["probes"] >= 3 and (svc.get("decisions") or {}).get("count", 0) > 0

            assert wait_for(measured, timeout=20.0), latency()
            lat = latency()
        assert lat["bus_rtt_ms"] > 0 and lat["bus_rtt_p50_ms"] <= lat["bus_rtt_p99_ms"]
        d = lat["service"]["decisions"]
        assert 0 < d["p50_ms"] <= d["p99_ms"] <= d["max_ms"]
        assert lat["service"]["leaf"] == node.service.leaf and lat["service"]["profile"] == "uaav"
    finally:
        door.close()
        node.close()
