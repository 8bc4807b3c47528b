"""A ``cormorant demo`` station watched from outside over the bus, for the fault drills
(``test_station_processes``, ``test_station_faults``): what the supervisor, the charts and the
drivers said, each with its arrival time (monotonic)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from cormorant.bus.session import Bus
from cormorant.msgs.types import (
    ClampCmd,
    Event,
    GearResult,
    NodeInfo,
    NodesStatus,
    PressureSample,
    StateMsg,
)

from tests.conftest import Demo, connect_config, wait_for

#: nine processes, the gear's kernels loaded from their cache, on two cores that other work shares
STARTUP_S = 240.0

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

    def node(self, name: str) -> NodeInfo | None:
        with self.lock:
            last = self.nodes[-1] if self.nodes else None
        return None if last is None else next((n for n in last.nodes if n.name == name), None)

    def all_running(self) -> bool:
        with self.lock:
            last = self.nodes[-1] if self.nodes else None
        return last is not None and all(n.state == "running" for n in last.nodes)

    def leaf(self) -> str | None:
        with self.lock:
            return self.states[-1][1].leaf if self.states else None

    def events_since(self, t0: float) -> list[Event]:
        with self.lock:
            return [e for t, e in self.events if t >= t0]

    def leaves_since(self, t0: float) -> list[str]:
        with self.lock:
            return [s.leaf for t, s in self.states if t >= t0]

    def named(self, t0: float, name: str, **values: object) -> list[Event]:
        return [
            e
            for e in self.events_since(t0)
            if e.name == name and all(e.values.get(k) == v for k, v in values.items())
        ]


@dataclass
class Station:
    demo: Demo
    bus: Bus
    watch: Watch

    @property
    def out(self) -> Path:
        return self.demo.out

    @property
    def url(self) -> str:
        return self.demo.url


@contextmanager
def watched_station(
    tmp: Path, scenario: str = LONG_HOLD, env: dict[str, str] | None = None
) -> Iterator[Station]:
    """A demo station running ``scenario`` (YAML, looped by the world), watched (see module);
    ``env`` adds to the demo's environment (settings, the operator token)."""
    name = next(line.split(":", 1)[1].strip() for line in scenario.splitlines() if "name:" in line)
    (tmp / "scenarios").mkdir()
    (tmp / "scenarios" / f"{name}.yaml").write_text(scenario)
    demo = Demo(
        tmp,
        ["--scenario", name],
        {"CORMORANT_SIM__SCENARIOS_DIR": str(tmp / "scenarios"), **(env or {})},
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
        demo.wait_up(STARTUP_S)
        assert wait_for(lambda: bool(w.gear) and bool(w.pressure) and w.leaf() is not None, 60)
        yield Station(demo, bus, w)
    finally:
        bus.close()
        demo.stop()
