"""TactileNode over a real Zenoh bus: pressure in, decimated results with every event out."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
from cormorant.bus.keys import PRESSURE, STATE, TACTILE
from cormorant.bus.session import Bus
from cormorant.clock import VirtualClock
from cormorant.config import Settings, TactileConfig
from cormorant.msgs.types import PressureSample, StateMsg, TactileResult
from cormorant.perception.tactile import TactileDetector
from cormorant.perception.tactile.node import TactileNode
from cormorant.sim import traces

from tests.conftest import until_routed, wait_for


def publish(bus: Bus, tr: traces.Trace, start: int = 0, stop: int | None = None) -> None:
    stop = tr.t.size if stop is None else stop
    for i in range(start, stop):
        f = tr.forces[i]
        bus.publish(
            PRESSURE,
            PressureSample(stamp=float(tr.t[i]), forces_n=(f[0], f[1], f[2], f[3]), seq=i),
        )
        if i % 20 == 0:
            time.sleep(0.01)  # about 2 kHz: ten times the board's rate, never a flood


class Collector:
    def __init__(self, bus: Bus) -> None:
        self.results: list[TactileResult] = []
        self.lock = threading.Lock()
        bus.subscribe(TACTILE, TactileResult, self._on)

    def _on(self, msg: TactileResult) -> None:
        with self.lock:
            self.results.append(msg)

    def events(self) -> list:
        with self.lock:
            return [e for r in self.results for e in r.events]


@pytest.fixture
def started(bus_pair: tuple[Bus, Bus]) -> Iterator[tuple[TactileNode, Bus, Collector]]:
    """A started tactile node on one peer, and the other peer (which publishes the pressure and
    the chart's state, and collects the results), routed both ways; the node closed after."""
    a, b = bus_pair
    node = TactileNode(a, Settings(dock="test"), VirtualClock())
    col = Collector(b)
    node.start()
    try:
        until_routed(b, PRESSURE, STATE)
        until_routed(a, TACTILE)
        yield node, b, col
    finally:
        node.close()


def assert_a_whole_landing(col: Collector) -> None:
    """Once the detachment has crossed the bus: the landing's events, each once, in order."""
    assert wait_for(lambda: any(e.type == "detached" for e in col.events()), 20.0)
    assert [e.type for e in col.events()] == ["contact", "settled", "release_intent", "detached"]


def test_node_publishes_every_event_at_50_hz(bus_pair: tuple[Bus, Bus]) -> None:
    a, b = bus_pair
    settings = Settings(dock="test")
    node = TactileNode(a, settings, VirtualClock())
    alive: list[tuple[str, bool]] = []
    b.watch_alive(lambda d, ok: alive.append((d, ok)))
    col = Collector(b)
    node.start()
    node.start()  # idempotent
    try:
        assert wait_for(lambda: ("perception-tactile", True) in alive, 5.0)
        until_routed(b, PRESSURE, STATE)
        until_routed(a, TACTILE)
        tr = traces.fig6(2)
        publish(b, tr)
        assert wait_for(lambda: any(e.type == "detached" for e in col.events()), 20.0)
        assert wait_for(lambda: node.samples == tr.t.size, 5.0)  # nothing lost on the way
        offline = TactileDetector(settings.tactile).feed(tr.t, tr.forces)
        got = col.events()
        assert [(e.t, e.type) for e in got] == [(e.t, e.type) for e in offline]
        assert [e.type for e in got] == ["contact", "settled", "release_intent", "detached"]
        assert wait_for(lambda: node.samples == tr.t.size, 5.0)
        with col.lock:
            stamps = [r.stamp for r in col.results]
            settled = [r for r in col.results if r.baseline_n is not None]
        duration = tr.t[-1] - tr.t[0]
        assert len(stamps) >= 0.95 * 50 * duration  # >= 50 Hz of sample time
        assert len(stamps) <= 1.05 * 50 * duration + len(got)  # decimated, not per sample
        assert stamps == sorted(stamps)
        assert settled and all(r.state in ("stable", "interaction") for r in settled)
        assert {r.phase for r in col.results} >= {"empty", "contact", "settled", "releasing"}
        assert all(r.threshold == settings.tactile.theta for r in col.results)
    finally:
        node.close()
        node.close()
    assert wait_for(lambda: ("perception-tactile", False) in alive, 5.0)


def test_node_takes_the_lock_from_the_chart_and_resets_on_restart(
    started: tuple[TactileNode, Bus, Collector],
) -> None:
    node, b, col = started
    tr = traces.landing_takeoff(21)
    state = dict(profile="uaav", since=0.0)
    active = ["uaav", "docking", "clamping"]
    b.publish(STATE, StateMsg(stamp=0.0, active=active, leaf="clamping", **state))
    assert wait_for(lambda: node.states_seen == 1, 5.0)
    i_lock = int((tr.truth_time("contact") + 3.0) * 200)
    publish(b, tr, 0, i_lock)
    assert wait_for(lambda: node.samples == i_lock, 20.0)
    # no lock yet: not settled (waited for: the node has the samples, the contact may still be on
    # its way over the bus)
    assert wait_for(lambda: [e.type for e in col.events()] == ["contact"], 5.0), col.events()
    b.publish(STATE, StateMsg(stamp=1.0, active=["uaav", "locked"], leaf="locked", **state))
    assert wait_for(lambda: node.states_seen == 2, 5.0)
    publish(b, tr, i_lock)
    assert_a_whole_landing(col)
    settled = next(e for e in col.events() if e.type == "settled")
    assert settled.t >= tr.t[i_lock] + TactileConfig().settle_s  # stable since the lock
    # a source restarting from zero: the detector resets instead of failing
    publish(b, traces.empty_noise(1, 2.0))
    assert wait_for(lambda: node.resets == 1, 5.0)
    assert wait_for(lambda: node.last is not None and node.last.phase == "empty", 5.0)


@pytest.mark.parametrize("step_s", [-3600.0, 3600.0])
def test_a_wall_clock_step_during_a_hold_keeps_the_detector(
    started: tuple[TactileNode, Bus, Collector], step_s: float
) -> None:
    """The stamps step by an hour while the vehicle is held, the board's counter unbroken: the
    detector carries its time across the step, keeps its baseline, and still sees the release
    intent and the detachment (before, a step back reset it, with the vehicle on the deck)."""
    node, b, col = started
    tr = traces.landing_takeoff(21)
    state = dict(profile="uaav", since=float(tr.truth_time("contact") + 0.05))  # type: ignore[operator]
    # the chart locks after the contact, as it does at a landing (a node that hears "locked"
    # before its first sample takes the load on the deck for a held vehicle)
    i_lock = int((tr.truth_time("contact") + 0.05) * 200)  # type: ignore[operator]
    publish(b, tr, 0, i_lock)
    b.publish(STATE, StateMsg(stamp=0.0, active=["uaav", "locked"], leaf="locked", **state))
    assert wait_for(lambda: node.states_seen == 1, 5.0)
    i_step = int((tr.truth_time("contact") + 6.0) * 200)
    publish(b, tr, i_lock, i_step)
    assert wait_for(lambda: node.samples == i_step, 20.0)
    assert wait_for(lambda: [e.type for e in col.events()] == ["contact", "settled"], 5.0)
    shifted = traces.Trace(t=tr.t + step_s, forces=tr.forces, truth=tr.truth)
    publish(b, shifted, i_step)
    assert_a_whole_landing(col)
    assert node.resets == 0 and node.clock_steps == 1
    # results keep the samples' own (stepped) stamps
    assert node.last is not None and abs(node.last.stamp - (tr.t[-1] + step_s)) < 1.0


def test_a_node_started_under_a_held_vehicle_still_sees_the_release(
    started: tuple[TactileNode, Bus, Collector],
) -> None:
    """The tactile node restarted while the clamp is locked: the chart's state says so before
    the first sample, so the held load is the vehicle, not the empty platform's tare, and the
    vehicle's release intent and the detachment are still seen (before, they never were, and
    the vehicle stayed clamped until vision-lost called an emergency)."""
    node, b, col = started
    tr = traces.landing_takeoff(21)
    settled = tr.truth_time("settled") or tr.truth_time("contact") + 3.0  # type: ignore[operator]
    i0 = int((settled + 1.0) * 200)
    b.publish(
        STATE,
        StateMsg(stamp=0.0, profile="uaav", active=["uaav", "locked"], leaf="locked", since=0.0),
    )
    assert wait_for(lambda: node.states_seen == 1, 5.0)
    publish(b, tr, i0)
    assert wait_for(lambda: any(e.type == "detached" for e in col.events()), 30.0), col.events()
    kinds = [e.type for e in col.events()]
    assert "release_intent" in kinds and "static_load" not in kinds, kinds
    assert node.started_under_hold and node.resets == 0
