"""The statechart service on a real Zenoh bus (loopback peers), on a virtual clock."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.charts.node import ServiceNode, send_command
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    CommandReply,
    Event,
    GearResult,
    MarkerResult,
    NavReset,
    OperatorCommand,
    StateMsg,
    TactileEvent,
    TactileResult,
    ThrusterCmd,
)

from .conftest import connect_config, free_port, listen_config


def wait_for(
    pred: Callable[[], object], timeout: float = 5.0, poke: Callable[[], object] | None = None
) -> bool:
    """Wait until ``pred``; ``poke`` is repeated meanwhile (a subscriber's declaration reaches
    the other peer asynchronously, so the very first sample may find nobody listening)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if poke is not None:
            poke()
        if pred():
            return True
        time.sleep(0.05 if poke else 0.01)
    return bool(pred())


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
    node = ServiceNode(svc_bus, Settings(dock="test"), clk, profile="uaav").start()
    try:
        assert wait_for(lambda: node.watcher and node.watcher.is_alive("clamp"))
        assert wait_for(lambda: dev.session.liveliness().get(dev.keys.alive("service")))
        dev.publish(K.CLAMP_STATUS, ClampStatus(stamp=clk.now(), gap_m=0.36, limit_open=True))
        gear = GearResult(
            stamp=clk.now(),
            detected=True,
            in_touchdown_zone=True,
            feasible=True,
            spacing_m=0.12,
            target_gap_m=0.13,
        )
        assert wait_for(lambda: tap.leaf() == "touchdown", poke=lambda: dev.publish(K.GEAR, gear))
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
            lambda: tap.leaf() == "locked", poke=lambda: dev.publish(K.CLAMP_STATUS, held)
        )
        ev = next(e for e in tap.events if e.target == "locked")
        assert ev.values["load_n"] == pytest.approx(25.0) and ev.trial_id
        assert any(e.kind == "trial" and e.name == "start" for e in tap.events)
        # a driver gone is an emergency: the clamp opens and the service says why
        tokens.pop("stereo").undeclare()
        assert wait_for(lambda: tap.leaf() == "emergency")
        assert wait_for(lambda: tap.clamps[-1].source == "emergency")
        assert tap.clamps[-1].action == "open"
        em = next(e for e in tap.events if e.kind == "emergency")
        assert "stereo" in em.reason
        r = send_command(dev, OperatorCommand(stamp=clk.now(), command="reset"))
        assert r is not None and not r.accepted and "stereo" in r.reason
        tokens["stereo"] = dev.declare_alive("stereo")
        assert wait_for(lambda: node.watcher.is_alive("stereo"))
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
            lambda: tap.leaf() == "visual_servo", poke=lambda: dev.publish(K.MARKER, marker(0.9))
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
