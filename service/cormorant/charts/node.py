"""The statechart service on the bus: ``ServiceNode(bus, settings, clock, profile=...)``.

Subscribes to the streams the profile declares (``Profile.streams``: perception outputs, pressure,
clamp status, navigation), watches the drivers' liveliness, answers operator commands on the
``service/command`` queryable, and publishes state, events and actuator commands. All decisions
are made by :class:`ChartService`; this class only moves messages. A tick thread paced by wall
time checks the freshness deadlines, fires the timeouts and runs the control loop on the *given*
clock, so a test's virtual clock stays under the test's control.

It also answers ``service/status`` queries with :class:`~cormorant.msgs.types.ServiceStatus`:
the latency of its recent decisions (an input that sent the chart an event, from the subscriber's
callback to the end of the chart step and its outputs, on ``time.perf_counter``) and the pending
timeouts. The dashboard asks once a second; the round trip of that query is its bus latency.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from cormorant.bus import keys as K
from cormorant.bus.codec import CodecError, decode, encode
from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.session import Bus
from cormorant.charts.outputs import FanOut, Outputs
from cormorant.charts.service import ChartService
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.msgs.types import (
    ClampCmd,
    CommandReply,
    DecisionLatency,
    Event,
    Message,
    NavReset,
    OperatorCommand,
    ServiceStatus,
    StateMsg,
    ThrusterCmd,
)

log = logging.getLogger("cormorant.service")
#: decisions kept for the latency figures of ``service/status``
DECISION_WINDOW = 512


class DecisionTimes:
    """The durations of the service's recent decisions (thread-safe, bounded)."""

    def __init__(self, window: int = DECISION_WINDOW) -> None:
        self._ms: deque[float] = deque(maxlen=window)
        self._lock = threading.Lock()

    def add(self, ms: float) -> None:
        with self._lock:
            self._ms.append(ms)

    def summary(self) -> DecisionLatency:
        with self._lock:
            ms = sorted(self._ms)
        if not ms:
            return DecisionLatency()

        def q(p: float) -> float:
            return round(ms[min(len(ms) - 1, int(p * (len(ms) - 1) + 0.5))], 3)

        return DecisionLatency(count=len(ms), p50_ms=q(0.5), p99_ms=q(0.99), max_ms=q(1.0))


class BusOutputs:
    """Chart outputs published on the dock's keys."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus

    def clamp(self, cmd: ClampCmd) -> None:
        self.bus.publish(K.CLAMP_CMD, cmd)

    def thrusters(self, cmd: ThrusterCmd) -> None:
        self.bus.publish(K.THRUSTERS_CMD, cmd)

    def nav_reset(self, msg: NavReset) -> None:
        self.bus.publish(K.NAV_RESET, msg)

    def event(self, ev: Event) -> None:
        self.bus.publish(K.EVENT, ev)

    def state(self, st: StateMsg) -> None:
        self.bus.publish(K.STATE, st)


class ServiceNode:
    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        profile: str | None = None,
        scenario: str | None = None,
        tap: Outputs | None = None,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        self.profile = profile or settings.sim.profile
        outs: Outputs = BusOutputs(bus) if tap is None else FanOut(BusOutputs(bus), tap)
        self.service = ChartService(settings, clock, outs, self.profile, scenario=scenario)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: list[Any] = []
        self.watcher: AliveWatcher | None = None
        self.decisions = DecisionTimes()
        self._started = False
        self._closed = False

    def start(self) -> ServiceNode:
        if self._started:
            return self
        self._started = True
        b, svc = self.bus, self.service
        for msg_type in svc.spec.streams.values():
            self._handles.append(b.subscribe(msg_type.key, msg_type, self._timed(svc.handle)))
        self._handles.append(b.queryable(b.keys.service_command, self._answer))
        self._handles.append(b.queryable(b.keys.service_status, self._on_status))
        self.watcher = AliveWatcher(b, on_change=svc.liveliness, clock=self.clock)
        self._handles.append(b.declare_alive("service"))
        self._thread = threading.Thread(target=self._loop, name="cormorant-service", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        period = self.settings.charts.tick_period_s
        while not self._stop.wait(period):
            try:
                self.service.tick()
            except Exception:  # keep deciding; the error is logged once per occurrence
                log.exception("service tick failed")

    def _timed(self, handle: Callable[[Message], list[Any]]) -> Callable[[Message], None]:
        """``handle`` timed: an input that sent the chart an event is a decision."""

        def timed(msg: Message) -> None:
            t0 = time.perf_counter()
            outs = handle(msg)
            if outs:
                self.decisions.add((time.perf_counter() - t0) * 1000.0)

        return timed

    def status(self) -> ServiceStatus:
        leaf, timers = self.service.leaf_and_timers()
        return ServiceStatus(
            stamp=self.clock.now(),
            profile=self.profile,
            leaf=leaf,
            decisions=self.decisions.summary(),
            timers_s=timers,
        )

    def _on_status(self, key: str, payload: bytes) -> bytes:
        """The status; a query that carries a payload is counted as a rejection (it asks
        nothing this query answers) and gets the status all the same."""
        if payload:
            self.bus.rejections.reject(key, "a status query carries no payload")
        return encode(self.status())

    def _answer(self, key: str, payload: bytes) -> bytes:
        """One operator command (a query): the chart's reply, or a refusal of a bad payload,
        which is counted with the bus's other rejections."""
        try:
            cmd = decode(payload, OperatorCommand)
        except CodecError as exc:
            self.bus.rejections.reject(key, str(exc))
            reply = CommandReply(
                stamp=self.clock.now(),
                accepted=False,
                reason=f"bad command: {exc}",
                state=self.service.leaf,
            )
        else:
            try:
                self.bus.publish(K.OPERATOR_CMD, cmd)
            except Exception:
                log.exception("cannot record the operator command")
            reply = self.service.command(cmd)
        return encode(reply)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        handles, self._handles = self._handles, []
        self.bus.undeclare(handles)


def send_command(bus: Bus, cmd: OperatorCommand, timeout_s: float = 3.0) -> CommandReply | None:
    """Send an operator command as a query and return the service's reply (None: no service)."""
    for payload in bus.query(bus.keys.service_command, encode(cmd), timeout_s):
        try:
            return decode(payload, CommandReply)
        except CodecError:
            return None
    return None
