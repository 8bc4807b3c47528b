"""The live WebSocket: one loop per client, each at its own rates, reading the hub's rings.

Every tick (``live_tick_hz``) a client gets one JSON frame with whatever is new for it::

    {"t": 12.3, "state": {...}, "event": [...], "pressure": [...], "tactile": [...],
     "gear": {...}, "marker": {...}, "clamp": {...}, "nav": {...}, "thrusters": {...},
     "nodes": {...}, "recorder": {...}, "image": {...}, "alarms": [...],
     "health": {"streams": {...}, "lease": {...}, "latency": {...}}}

State and events are sent on change and, to a late joiner, at once (the current state and the
recent events); pressure and tactile are thinned to the client's rate; results and images are
sent newest-only at the client's rate; the alarm board whole, at once and on every change. A
client may ask for lower rates with a text frame ``{"rates": {"pressure_hz": 20, "image_hz":
1}}`` (never above the configured ones).

A client that does not take a frame within ``send_timeout_s`` is dropped: it can fall behind, it
cannot hold anything back, because the hub never waits for a client.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from starlette.websockets import WebSocket, WebSocketDisconnect

from cormorant.config import DashboardConfig
from cormorant.dashboard.alarms import AlarmBoard
from cormorant.dashboard.hub import Hub, Item

log = logging.getLogger("cormorant.dashboard")

#: streams sent newest-only at ``result_hz``
RESULT_STREAMS = ("gear", "marker", "clamp", "nav", "thrusters", "nodes", "recorder", "envelope")
#: streams sent in full
ALL_STREAMS = ("state", "event", "operator")
#: streams thinned to ``pressure_hz``
BATCH_STREAMS = ("pressure", "tactile")
LATE_JOINER_EVENTS = 100


@dataclass
class Rates:
    tick_hz: float
    pressure_hz: float
    result_hz: float
    image_hz: float

    @classmethod
    def from_config(cls, cfg: DashboardConfig) -> Rates:
        return cls(cfg.live_tick_hz, cfg.pressure_hz, cfg.result_hz, cfg.image_hz)

    def lowered(self, asked: dict[str, Any], cap: Rates) -> Rates:
        """These rates with the client's wishes applied, never above ``cap`` (0 = off)."""
        out = Rates(self.tick_hz, self.pressure_hz, self.result_hz, self.image_hz)
        for name in ("pressure_hz", "result_hz", "image_hz", "tick_hz"):
            v = asked.get(name)
            if isinstance(v, int | float) and v >= 0:
                setattr(out, name, min(float(v), getattr(cap, name)))
        out.tick_hz = max(out.tick_hz, 0.5)
        return out


def thin(
    items: list[Item], rate_hz: float, last_t: float | None
) -> tuple[list[Item], float | None]:
    """Keep items at most ``rate_hz`` apart (by receive time), plus every item marked ``keep``."""
    if rate_hz <= 0:
        return [i for i in items if i.keep], last_t
    period = 1.0 / rate_hz
    out = []
    for i in items:
        if i.keep or last_t is None or i.t - last_t >= period * 0.999:
            out.append(i)
            last_t = i.t
    return out, last_t


class LiveClient:
    """One browser (or benchmark) connection."""

    def __init__(
        self,
        ws: WebSocket,
        hub: Hub,
        cfg: DashboardConfig,
        status: Callable[[], dict[str, Any]],
        on_drop: Callable[[str], None] | None = None,
        alarms: AlarmBoard | None = None,
    ) -> None:
        self.ws = ws
        self.hub = hub
        self.cfg = cfg
        self.cap = Rates.from_config(cfg)
        self.rates = Rates.from_config(cfg)
        self.status = status
        self.on_drop = on_drop
        self.cursor: dict[str, int] = {}
        self.last_kept: dict[str, float | None] = {}
        self.last_sent_at: dict[str, float] = {}
        self.frames = 0
        self.closed = False
        self.last_state_key: Any = None
        self.alarms = alarms
        self.alarms_version = -1

    def _first_cursors(self) -> None:
        for name in RESULT_STREAMS + ("image",):
            self.cursor[name] = 0
        for name in BATCH_STREAMS:
            self.cursor[name] = 0  # the ring's recent past, thinned: the trace starts full
        st = self.hub.since("state", 0)
        self.cursor["state"] = st[-1].seq - 1 if st else 0  # the current state at once
        ev = self.hub.since("event", 0)
        self.cursor["event"] = (
            ev[-LATE_JOINER_EVENTS].seq - 1 if len(ev) > LATE_JOINER_EVENTS else 0
        )
        self.cursor["operator"] = self.hub.seq("operator")

    def frame(self, now: float) -> str | None:
        """The next frame for this client, or None when nothing is new.

        ``now`` paces the client (monotonic seconds of the event loop); item times are the hub's.
        """
        parts: list[str] = []
        for name in ALL_STREAMS:
            items = self.hub.since(name, self.cursor[name])
            if not items:
                continue
            self.cursor[name] = items[-1].seq
            if name == "state":
                # on change only: the service republishes its state every second
                key = self._state_key(items[-1])
                if key != self.last_state_key:
                    self.last_state_key = key
                    parts.append(f'"state":{items[-1].json}')
            else:
                parts.append(f'"{name}":[{",".join(i.json for i in items)}]')
        for name in BATCH_STREAMS:
            items = self.hub.since(name, self.cursor[name])
            if not items:
                continue
            self.cursor[name] = items[-1].seq
            kept, self.last_kept[name] = thin(
                items, self.rates.pressure_hz, self.last_kept.get(name)
            )
            if kept:
                parts.append(f'"{name}":[{",".join(i.json for i in kept)}]')
        if self._due("results", now, self.rates.result_hz):
            for name in RESULT_STREAMS:
                item = self.hub.latest(name)
                if item is not None and item.seq > self.cursor[name]:
                    self.cursor[name] = item.seq
                    parts.append(f'"{name}":{item.json}')
        if (
            self._due("image", now, self.rates.image_hz)
            and self.hub.seq("image") > self.cursor["image"]
        ):
            got = self.hub.jpeg_json(1.0 / max(self.cap.image_hz, 0.1))
            if got is not None and got[0] > self.cursor["image"]:
                self.cursor["image"] = got[0]
                parts.append(f'"image":{got[1]}')
        if self.alarms is not None and self.alarms.version != self.alarms_version:
            self.alarms_version = self.alarms.version
            board = ",".join(a.model_dump_json() for a in self.alarms.alarms())
            parts.append(f'"alarms":[{board}]')
        if self._due("health", now, 1.0):
            parts.append(f'"health":{json.dumps(self.status())}')
        if not parts:
            return None
        return "{" + f'"t":{self.hub.clock.now()!r},' + ",".join(parts) + "}"

    @staticmethod
    def _state_key(item: Item) -> Any:
        m = item.msg
        return (tuple(m.active), m.leaf, m.trial_id, m.lease_holder, m.last_event, m.since)

    def _due(self, what: str, now: float, rate_hz: float) -> bool:
        if rate_hz <= 0:
            return False
        last = self.last_sent_at.get(what)
        if last is not None and now - last < 1.0 / rate_hz * 0.999:
            return False
        self.last_sent_at[what] = now
        return True

    async def _receive(self) -> None:
        """Read the client's rate requests until it goes away."""
        try:
            while True:
                text = await self.ws.receive_text()
                try:
                    asked = json.loads(text)
                except json.JSONDecodeError:
                    continue
                if isinstance(asked, dict) and isinstance(asked.get("rates"), dict):
                    self.rates = self.rates.lowered(asked["rates"], self.cap)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            self.closed = True

    async def run(self) -> None:
        await self.ws.accept()
        self._first_cursors()
        reader = asyncio.create_task(self._receive())
        loop = asyncio.get_running_loop()
        try:
            while not self.closed:
                started = loop.time()
                text = self.frame(started)
                if text is not None:
                    try:
                        await asyncio.wait_for(self.ws.send_text(text), self.cfg.send_timeout_s)
                    except TimeoutError:
                        self._drop("did not take a frame in time (stalled or too slow)")
                        break
                    except (WebSocketDisconnect, RuntimeError, OSError):
                        break
                    self.frames += 1
                period = 1.0 / self.rates.tick_hz
                await asyncio.sleep(max(0.0, period - (loop.time() - started)))
        finally:
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await reader
            with contextlib.suppress(Exception):
                await self.ws.close()

    def _drop(self, why: str) -> None:
        log.warning("live client dropped: %s", why)
        if self.on_drop is not None:
            self.on_drop(why)
