"""The bus latency and the service's decision latency, as the dashboard shows them.

Once every ``dashboard.latency_probe_s`` a thread asks the statechart service for its status
(a Zenoh query on ``service/status``). The query's round trip, from the dashboard to the service
and back, is the bus latency; the reply carries the service's own decision latency
(:class:`~cormorant.msgs.types.ServiceStatus`). Both are kept for the page (``/api/health``,
the live stream's ``health``): the last round trip and the median and 99th percentile of the
recent ones, and whether the service answered at all.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Any

from pydantic import BaseModel, Field

from cormorant.bus.codec import CodecError, decode
from cormorant.bus.session import Bus
from cormorant.msgs.types import ServiceStatus

log = logging.getLogger("cormorant.dashboard")
WINDOW = 120


class Latency(BaseModel):
    bus_rtt_ms: float | None = Field(
        None, description="the last status query's round trip to the service, milliseconds"
    )
    bus_rtt_p50_ms: float | None = Field(None, description="median of the recent ones, ms")
    bus_rtt_p99_ms: float | None = Field(None, description="99th percentile of the recent ones")
    probes: int = Field(0, description="status queries the figures are over")
    unanswered: int = Field(0, description="queries the service did not answer in time")
    service: ServiceStatus | None = Field(
        None, description="the service's last status: its decision latency, pending timeouts"
    )
    age_s: float | None = Field(None, description="seconds since the last answer")


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    return round(s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))], 3)


class LatencyProbe:
    """Asks ``service/status`` periodically (a daemon thread between ``start`` and ``close``)."""

    def __init__(self, bus: Bus, period_s: float, timeout_s: float = 1.0) -> None:
        self.bus = bus
        self.period_s = period_s
        self.timeout_s = timeout_s
        self._rtts: deque[float] = deque(maxlen=WINDOW)
        self._last: tuple[float, ServiceStatus] | None = None  # (monotonic time, status)
        self._last_rtt: float | None = None
        self._unanswered = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="dashboard-latency", daemon=True)
            self._thread.start()

    def probe(self) -> float | None:
        """One status query now; its round trip in milliseconds (None: no answer)."""
        t0 = time.perf_counter()
        try:
            replies = self.bus.query(self.bus.keys.service_status, timeout_s=self.timeout_s)
        except Exception as exc:  # a closing session
            log.debug("status query failed: %s", exc)
            replies = []
        rtt = (time.perf_counter() - t0) * 1000.0
        status: ServiceStatus | None = None
        for payload in replies:
            try:
                status = decode(payload, ServiceStatus)
                break
            except CodecError as exc:
                self.bus.rejections.reject(self.bus.keys.service_status, str(exc))
        with self._lock:
            if status is None:
                self._unanswered += 1
                return None
            self._rtts.append(rtt)
            self._last_rtt = rtt
            self._last = (time.monotonic(), status)
        return rtt

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.probe()

    def snapshot(self) -> Latency:
        with self._lock:
            rtts = list(self._rtts)
            last = self._last
            out = Latency(
                bus_rtt_ms=None if self._last_rtt is None else round(self._last_rtt, 3),
                bus_rtt_p50_ms=_pct(rtts, 0.5),
                bus_rtt_p99_ms=_pct(rtts, 0.99),
                probes=len(rtts),
                unanswered=self._unanswered,
            )
        if last is not None:
            out.service = last[1]
            out.age_s = round(time.monotonic() - last[0], 3)
        return out

    def as_dict(self) -> dict[str, Any]:
        return self.snapshot().model_dump()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.timeout_s + 1.0)
            self._thread = None
