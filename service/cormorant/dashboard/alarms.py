"""The station's alarms, in the spirit of ISA-18.2: raised, acknowledged by an operator, cleared.

An alarm is a condition an operator must see and answer, not a line in the event log. The board
derives each one from what the dashboard hears on the bus:

========================  ==========================================  ===========================
alarm (id)                raised by                                   cleared by
========================  ==========================================  ===========================
``emergency``             the chart's state entering ``emergency``    the state leaving it
``driver_lost:<name>``    a driver's liveliness token going           the token coming back
``sensor_stale:<stream>`` a ``sensor_stale`` fault event              ``sensor_fresh``
``holding:<input>``       the chart's ``holding`` alarm event         ``hold_cleared``
``recorder_stopped``      the recorder's token going, or a write       the token back and the
                          failure (``recorder_disk_full`` ...)         recorder writing again
``disk_low``              the recorder's status: free space under      free space above it
                          ``record.disk_low_bytes``
``node:<name>``           the supervisor's ``node_died`` (a process    the process running again
                          of the station ended)
========================  ==========================================  ===========================

Each alarm is *unacknowledged* when raised (again), *acknowledged* once an operator has answered
it, and *cleared* when its condition has gone but nobody has acknowledged it yet (ISA-18.2's
"return to normal, unacknowledged"). An acknowledged alarm whose condition goes leaves the board.
A node that died and was restarted before anyone looked stays on the board, cleared and
unacknowledged, until someone does.

An acknowledgement is published as an event (``kind: alarm``, ``name: alarm_acknowledged``, who
and when in ``values``), so the event log and the trial's file record it, and every dashboard on
the bus applies it.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, Literal

from pydantic import BaseModel, Field

from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.msgs.types import Event, NodesStatus, RecorderStatus, StateMsg

log = logging.getLogger("cormorant.dashboard")

AlarmKind = Literal[
    "emergency", "driver_lost", "sensor_stale", "holding", "recorder_stopped", "disk_low", "node"
]
AlarmState = Literal["unacknowledged", "acknowledged", "cleared"]
Priority = Literal["critical", "high", "medium"]
#: the pattern of an alarm id, as the REST API declares it
ALARM_ID_PATTERN = r"^[a-z_]{1,32}(:[A-Za-z0-9_.-]{1,64})?$"
ACK_EVENT = "alarm_acknowledged"
PRIORITY: dict[str, Priority] = {
    "emergency": "critical",
    "driver_lost": "critical",
    "holding": "high",
    "recorder_stopped": "high",
    "node": "high",
    "sensor_stale": "medium",
    "disk_low": "medium",
}


class Alarm(BaseModel):
    """One alarm on the board."""

    id: str = Field(description="kind, and after a colon what it is about (driver_lost:stereo)")
    kind: AlarmKind
    priority: Priority = Field(description="critical | high | medium (ISA-18.2 priority)")
    title: str = Field(description="what is wrong, in a few words")
    detail: str = Field("", description="the reason the station gave")
    state: AlarmState = Field(
        description="unacknowledged (active, not answered) | acknowledged (active, answered) | "
        "cleared (the condition went, not answered yet)"
    )
    active: bool = Field(description="the condition is present now")
    raised_at: float = Field(description="when it was (last) raised, seconds (wall time)")
    cleared_at: float | None = Field(None, description="when its condition went, seconds")
    acknowledged_by: str | None = Field(None, description="the operator who acknowledged it")
    acknowledged_at: float | None = Field(None, description="when, seconds (wall time)")
    count: int = Field(1, description="times raised since it was last acknowledged")


class AlarmBoard:
    """The alarms of one dock, fed from the hub and the liveliness tokens (thread-safe)."""

    def __init__(
        self,
        bus: Bus,
        clock: Clock,
        on_change: Callable[[], None] | None = None,
        recorder_silence_s: float = 5.0,
    ) -> None:
        self.bus = bus
        self.clock = clock
        self.on_change = on_change
        self.recorder_silence_s = recorder_silence_s
        self._lock = threading.Lock()
        self._alarms: dict[str, Alarm] = {}
        self.version = 0
        self._recorder_seen: float | None = None  # monotonic time of its last status
        self._recorder_writing = True
        self._recorder_token: bool | None = None
        self._emergency_why = ""

    # -- the board ----------------------------------------------------------------------------
    def alarms(self) -> list[Alarm]:
        """Unacknowledged first, then by priority, newest first."""
        order = {"critical": 0, "high": 1, "medium": 2}
        with self._lock:
            items = [a.model_copy() for a in self._alarms.values()]
        return sorted(
            items,
            key=lambda a: (a.state != "unacknowledged", order[a.priority], -a.raised_at),
        )

    def get(self, alarm_id: str) -> Alarm | None:
        with self._lock:
            a = self._alarms.get(alarm_id)
            return None if a is None else a.model_copy()

    def _changed(self) -> None:
        self.version += 1
        if self.on_change is not None:
            try:
                self.on_change()
            except Exception:
                log.exception("alarm listener failed")

    def raise_(self, alarm_id: str, kind: AlarmKind, title: str, detail: str = "") -> None:
        """The condition is present (again): unacknowledged unless already active."""
        now = self.clock.now()
        with self._lock:
            a = self._alarms.get(alarm_id)
            if a is not None and a.active:
                if detail and detail != a.detail:
                    a.detail = detail
                    self.version += 1
                return
            if a is None:
                a = Alarm(
                    id=alarm_id,
                    kind=kind,
                    priority=PRIORITY[kind],
                    title=title,
                    detail=detail,
                    state="unacknowledged",
                    active=True,
                    raised_at=now,
                    count=1,
                )
                self._alarms[alarm_id] = a
            else:  # cleared but not acknowledged yet, and back
                a.active, a.state, a.raised_at, a.cleared_at = True, "unacknowledged", now, None
                a.title, a.detail = title, detail or a.detail
                a.acknowledged_by = a.acknowledged_at = None
                a.count += 1
        log.warning("alarm %s: %s %s", alarm_id, title, detail)
        self._changed()

    def clear(self, alarm_id: str, detail: str = "") -> None:
        """The condition went: acknowledged alarms leave the board, the others wait for it."""
        now = self.clock.now()
        with self._lock:
            a = self._alarms.get(alarm_id)
            if a is None or not a.active:
                return
            if a.state == "acknowledged":
                del self._alarms[alarm_id]
            else:
                a.active, a.state, a.cleared_at = False, "cleared", now
                if detail:
                    a.detail = detail
        self._changed()

    def acknowledge(
        self, alarm_id: str, operator: str, publish: bool = True, note: str = ""
    ) -> Alarm | None:
        """An operator answered the alarm: said on the bus (event log, trial) unless it came
        from there. Returns the alarm as it now is, None when there is no such alarm."""
        now = self.clock.now()
        with self._lock:
            a = self._alarms.get(alarm_id)
            if a is None:
                return None
            if a.state == "acknowledged":
                return a.model_copy()
            a.acknowledged_by, a.acknowledged_at = operator, now
            if a.active:
                a.state = "acknowledged"
                a.count = 0
                out = a.model_copy()
            else:
                del self._alarms[alarm_id]
                out = a.model_copy(update={"state": "acknowledged"})
        if publish:
            ev = Event(
                stamp=now,
                kind="alarm",
                name=ACK_EVENT,
                source="dashboard",
                reason=f"{out.title}: acknowledged by {operator}" + (f" ({note})" if note else ""),
                values={
                    "alarm": alarm_id,
                    "operator": operator,
                    "title": out.title,
                    "raised_at": out.raised_at,
                    "active": out.active,
                    "note": note,
                },
            )
            try:
                self.bus.publish(K.EVENT, ev)
            except Exception:
                log.exception("acknowledgement of %s not published", alarm_id)
        self._changed()
        return out

    # -- what the bus says --------------------------------------------------------------------
    def on_message(self, stream: str, msg: Any) -> None:
        """A message the hub kept (its listener)."""
        if stream == "event" and isinstance(msg, Event):
            self.on_event(msg)
        elif stream == "state" and isinstance(msg, StateMsg):
            self.on_state(msg)
        elif stream == "nodes" and isinstance(msg, NodesStatus):
            self.on_nodes(msg)
        elif stream == "recorder" and isinstance(msg, RecorderStatus):
            self.on_recorder(msg)

    def on_event(self, ev: Event) -> None:
        v = ev.values or {}
        if ev.kind == "emergency":
            self._emergency_why = ev.reason
            if self.get("emergency") is not None:
                self.raise_("emergency", "emergency", "Emergency", ev.reason)
        elif ev.name in ("sensor_stale", "sensor_fresh"):
            stream = str(v.get("stream") or "?")
            if ev.name == "sensor_stale":
                self.raise_(f"sensor_stale:{stream}", "sensor_stale", f"{stream} stale", ev.reason)
            else:
                self.clear(f"sensor_stale:{stream}", ev.reason)
        elif ev.kind == "alarm" and ev.name in ("holding", "hold_cleared"):
            what = str(v.get("input") or "?")
            if ev.name == "holding":
                self.raise_(f"holding:{what}", "holding", "Holding the vehicle", ev.reason)
            else:
                self.clear(f"holding:{what}", ev.reason)
        elif ev.kind == "alarm" and ev.name == ACK_EVENT:
            who = str(v.get("operator") or "operator")
            alarm = v.get("alarm")
            if isinstance(alarm, str):
                self.acknowledge(alarm, who, publish=False)
        elif ev.name in ("recorder_disk_full", "recorder_write_failed"):
            self._recorder_writing = False
            self.raise_("recorder_stopped", "recorder_stopped", "Recorder stopped", ev.reason)
        elif ev.kind == "supervisor" and ev.name in ("node_died", "node_restarted"):
            node = str(v.get("node") or ev.source or "?").removeprefix("node/")
            if ev.name == "node_died":
                self.raise_(f"node:{node}", "node", f"Process {node} ended", ev.reason)
            else:
                # restarted: an operator who did not see it die still has to see that it did
                self.raise_(f"node:{node}", "node", f"Process {node} restarted", ev.reason)
                self.clear(f"node:{node}", ev.reason)

    def on_state(self, st: StateMsg) -> None:
        if "emergency" in st.active:
            self.raise_("emergency", "emergency", "Emergency", self._emergency_why)
        else:
            self.clear("emergency", f"left emergency: {st.leaf}")

    def on_nodes(self, msg: NodesStatus) -> None:
        for n in msg.nodes:
            aid = f"node:{n.name}"
            if n.state == "failed":
                why = f"{n.name} gave up restarting ({n.last_exit or 'no exit status'})"
                self.raise_(aid, "node", f"Process {n.name} failed", why)
            elif n.state == "running":
                self.clear(aid, f"{n.name} running (pid {n.pid}, {n.restarts} restarts)")

    def on_recorder(self, msg: RecorderStatus) -> None:
        self._recorder_seen = self.clock.monotonic()
        gib = msg.free_bytes / 1024**3
        if msg.disk_low:
            limit = msg.low_free_bytes / 1024**3
            why = f"{gib:.2f} GiB free, below {limit:.2f} GiB"
            self.raise_("disk_low", "disk_low", "Trial disk nearly full", why)
        else:
            self.clear("disk_low", f"{gib:.2f} GiB free")
        self._recorder_writing = msg.writing
        if msg.writing:
            self._recorder_check("the recorder reports and writes again")

    def on_alive(self, name: str, alive: bool) -> None:
        """A liveliness token appeared or went (the dashboard's :class:`AliveWatcher`)."""
        if name == "recorder":
            self._recorder_token = alive
            if not alive:
                self.raise_(
                    "recorder_stopped",
                    "recorder_stopped",
                    "Recorder stopped",
                    "the recorder's liveliness token is gone: trials are not recorded",
                )
            else:
                self._recorder_check("the recorder is back")
            return
        if name in K.NODE_TOKENS:
            return
        if alive:
            self.clear(f"driver_lost:{name}", f"{name} is back (liveliness)")
        else:
            why = f"the liveliness token of {name} is gone"
            self.raise_(f"driver_lost:{name}", "driver_lost", f"Driver {name} lost", why)

    def _recorder_check(self, why: str) -> None:
        if self._recorder_token is not False and self._recorder_writing:
            self.clear("recorder_stopped", why)

    def tick(self) -> None:
        """A recorder that stops reporting its status is stopped too (a hung process keeps its
        token while its link lives)."""
        seen = self._recorder_seen
        if seen is None or self._recorder_token is False:
            return
        silent = self.clock.monotonic() - seen
        if silent > self.recorder_silence_s:
            why = f"no recorder status for {silent:.0f} s"
            self.raise_("recorder_stopped", "recorder_stopped", "Recorder stopped", why)
