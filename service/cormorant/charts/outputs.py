"""Where the chart's decisions go: the bus in the service, a list in tests and scenario runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from cormorant.msgs.types import ClampCmd, Event, NavReset, StateMsg, ThrusterCmd


class Outputs(Protocol):
    def clamp(self, cmd: ClampCmd) -> None: ...

    def thrusters(self, cmd: ThrusterCmd) -> None: ...

    def nav_reset(self, msg: NavReset) -> None: ...

    def event(self, ev: Event) -> None: ...

    def state(self, st: StateMsg) -> None: ...


@dataclass
class ListOutputs:
    """Keeps everything, in order (tests, scenario runs, benchmarks)."""

    clamps: list[ClampCmd] = field(default_factory=list)
    thruster_cmds: list[ThrusterCmd] = field(default_factory=list)
    resets: list[NavReset] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    states: list[StateMsg] = field(default_factory=list)
    keep_thrusters: bool = True

    def clamp(self, cmd: ClampCmd) -> None:
        self.clamps.append(cmd)

    def thrusters(self, cmd: ThrusterCmd) -> None:
        if self.keep_thrusters:
            self.thruster_cmds.append(cmd)

    def nav_reset(self, msg: NavReset) -> None:
        self.resets.append(msg)

    def event(self, ev: Event) -> None:
        self.events.append(ev)

    def state(self, st: StateMsg) -> None:
        self.states.append(st)


class FanOut:
    """Sends to several outputs (e.g. the bus and a tap)."""

    def __init__(self, *outs: Outputs) -> None:
        self.outs = outs

    def clamp(self, cmd: ClampCmd) -> None:
        for o in self.outs:
            o.clamp(cmd)

    def thrusters(self, cmd: ThrusterCmd) -> None:
        for o in self.outs:
            o.thrusters(cmd)

    def nav_reset(self, msg: NavReset) -> None:
        for o in self.outs:
            o.nav_reset(msg)

    def event(self, ev: Event) -> None:
        for o in self.outs:
            o.event(ev)

    def state(self, st: StateMsg) -> None:
        for o in self.outs:
            o.state(st)
