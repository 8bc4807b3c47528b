"""The station as one OS process per node, hit from outside: a perception process killed, a
driver process stopped and continued. What the supervisor and the charts did is read on the bus.

One demo station runs for the whole module (its start costs tens of seconds on two cores)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from cormorant.bus.session import Bus
from cormorant.msgs.types import (
    ClampCmd,
    Event,
    GearResult,
    NodesStatus,
    PressureSample,
    StateMsg,
)

from .conftest import Demo, connect_config, wait_for

# a landing whose vehicle stays on the platform long enough to be stopped under
LONG_HOLD = """\
name: test-long-hold
profile: uaav
description: nominal landing held long enough for fault drills
duration_s: 90
uaav:
  object: gear
  offset_x_m: 0.03
  offset_y_m: 0.02
  angle_deg: 6
  hold_s: 25
expect: {outcome: released}
"""


@dataclass
class Watch:
    """Everything the outside client saw, with arrival times (monotonic)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    events: list[tuple[float, Event]] = field(default_factory=list)
    states: list[tuple[float, StateMsg]] = field(default_factory=list)
    nodes: list[NodesStatus] = field(default_factory=list)
    gear: list[float] = field(default_factory=list)
    pressure: list[float] = field(default_factory=list)
    clamp_cmds: list[tuple[float, ClampCmd]] = field(default_factory=list)
    alive: list[tuple[float, str, bool]] = field(default_factory=list)

    def node(self, name: str):  # type: ignore[no-untyped-def]
        with self.lock:
            last = self.nodes[-1] if self.nodes else None
        return None if last is None else next((n for n in last.nodes if n.name == name), None)

    def leaf(self) -> str | None:
        with self.lock:
            return self.states[-1][1].leaf if self.states else None

    def events_since(self, t0: float) -> list[Event]:
        with self.lock:
            return [e for t, e in self.events if t >= t0]


@dataclass
class Station:
    proc: subprocess.Popen[bytes]
    bus: Bus
    watch: Watch
    out: Path


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    tmp = tmp_path_factory.mktemp("station")
    (tmp / "scenarios").mkdir()
    (tmp / "scenarios" / "test-long-hold.yaml").write_text(LONG_HOLD)
    demo = Demo(
        tmp,
        ["--scenario", "test-long-hold"],
        {"CORMORANT_SIM__SCENARIOS_DIR": str(tmp / "scenarios")},
    )
    w = Watch()
    bus = Bus(connect_config(demo.zport), dock="dock1")

    def keep(lst: list, wrap=lambda m: m):  # type: ignore[no-untyped-def]
        def add(m: object) -> None:
            with w.lock:
                lst.append(wrap(m))

        return add

    now = time.monotonic
    bus.subscribe("event", Event, keep(w.events, lambda m: (now(), m)))
    bus.subscribe("state", StateMsg, keep(w.states, lambda m: (now(), m)))
    bus.subscribe("nodes", NodesStatus, keep(w.nodes))
    bus.subscribe("perception/gear", GearResult, keep(w.gear, lambda m: now()))
    bus.subscribe("sensor/pressure", PressureSample, keep(w.pressure, lambda m: now()))
    bus.subscribe("actuator/clamp/cmd", ClampCmd, keep(w.clamp_cmds, lambda m: (now(), m)))
    bus.watch_alive(lambda d, a: w.alive.append((now(), d, a)))
    try:
        demo.wait_up()
        assert wait_for(lambda: bool(w.gear) and bool(w.pressure) and w.leaf() is not None, 60)
        yield Station(demo.proc, bus, w, demo.out)
    finally:
        bus.close()
        demo.stop()


def test_a_killed_gear_process_runs_again_with_its_token(station: Station) -> None:
    w = station.watch
    before = w.node("gear")
    assert before is not None and before.state == "running" and before.pid
    t0 = time.monotonic()
    os.kill(before.pid, signal.SIGKILL)
    # the supervisor restarts it; it says so on the bus; its token and its results come back
    assert wait_for(
        lambda: (
            (n := w.node("gear")) is not None
            and n.state == "running"
            and n.pid != before.pid
            and n.restarts == before.restarts + 1
        ),
        30,
    ), station.out.read_text()[-3000:]
    assert wait_for(lambda: any(t > t0 and d == "perception-gear" and a for t, d, a in w.alive), 30)
    back = next(t for t, d, a in w.alive if t > t0 and d == "perception-gear" and a)
    names = [(e.kind, e.name) for e in w.events_since(t0)]
    assert ("supervisor", "node_died") in names and ("supervisor", "node_restarted") in names
    died = next(e for e in w.events_since(t0) if e.name == "node_died")
    assert died.values["node"] == "gear" and "SIGKILL" in died.values["last_exit"]
    assert wait_for(lambda: any(t > back for t in w.gear), 30)
    # perception is not a watched driver: the chart did not call an emergency for it
    assert not [e for e in w.events_since(t0) if e.kind == "emergency"]
    text = station.out.read_text()
    assert "gear" in text and "restarting gear" in text
