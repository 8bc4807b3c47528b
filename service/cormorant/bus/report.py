"""Each process's rejections, told on the bus, and the station's view of them.

A malformed payload is rejected and counted by the :class:`~cormorant.bus.session.Bus` of the
process that received it (:class:`~cormorant.bus.codec.Rejections`). Those counts live in that
process; the dashboard must not reach into another one to read them. So every node's process
publishes a :class:`~cormorant.msgs.types.BusReport` on ``cormorant/{dock}/bus/report``
(:class:`BusReporter`): what it subscribes to and what it rejected, per key, when the counts
change (at most once a period) and once a period besides. :class:`BusReports` keeps the newest
report of each process and adds them up per key; a node that was restarted counts from zero
again, so the counts of its earlier lives are kept beside the new ones.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any

from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.clock import Clock, WallClock
from cormorant.msgs.types import BusReport, KeyRejections

log = logging.getLogger("cormorant.bus")


class BusReporter:
    """Publishes this process's :class:`BusReport` as ``node`` (see the module doc)."""

    def __init__(self, bus: Bus, node: str, period_s: float = 5.0, min_gap_s: float = 1.0) -> None:
        self.bus = bus
        self.node = node
        bus.node_name = node
        self.period_s = period_s
        self.min_gap_s = min_gap_s
        self.sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def report(self) -> BusReport:
        return BusReport(
            stamp=time.time(),
            node=self.node,
            pid=os.getpid(),
            subscriptions=self.bus.subscriptions(),
            rejections={
                # the ignore below: the snapshot's values are typed object; count is the int
                # Rejections keeps
                k: KeyRejections(count=int(v["count"]), last_reason=str(v["last_reason"]))  # type: ignore[call-overload]
                for k, v in self.bus.rejections.snapshot().items()
            },
        )

    def publish(self) -> None:
        try:
            self.bus.publish(K.BUS_REPORT, self.report())
            self.sent += 1
        except Exception:  # a closing bus: the next report, or none
            log.debug("bus report not published")

    def start(self) -> BusReporter:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="bus-report", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        last_total = -1
        next_due = 0.0
        while not self._stop.wait(self.min_gap_s):  # intervals on the monotonic clock
            total = self.bus.rejections.total
            now = time.monotonic()
            if total != last_total or now >= next_due:
                last_total = total
                next_due = now + self.period_s
                self.publish()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


class BusReports:
    """The newest report of every process of the dock, summed per key (see the module doc)."""

    def __init__(self, bus: Bus, clock: Clock | None = None) -> None:
        self.bus = bus
        self.clock = clock or WallClock()
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[float, BusReport]] = {}  # node -> (arrival, report)
        self._earlier: dict[str, dict[str, KeyRejections]] = {}  # node -> counts of past lives
        self._handle = bus.subscribe(K.BUS_REPORT, BusReport, self._on_report)

    def _on_report(self, rep: BusReport) -> None:
        with self._lock:
            prev = self._latest.get(rep.node)
            if prev is not None and prev[1].pid != rep.pid:  # restarted: keep what it counted
                past = self._earlier.setdefault(rep.node, {})
                for k, r in prev[1].rejections.items():
                    old = past.get(k)
                    past[k] = KeyRejections(
                        count=r.count + (old.count if old else 0), last_reason=r.last_reason
                    )
            self._latest[rep.node] = (self.clock.monotonic(), rep)

    def per_node(self) -> dict[str, dict[str, KeyRejections]]:
        """node -> key -> rejections over every life of the node's process."""
        with self._lock:
            out: dict[str, dict[str, KeyRejections]] = {}
            for node in set(self._latest) | set(self._earlier):
                merged = dict(self._earlier.get(node, {}))
                latest = self._latest.get(node)
                for k, r in (latest[1].rejections if latest else {}).items():
                    old = merged.get(k)
                    merged[k] = KeyRejections(
                        count=r.count + (old.count if old else 0), last_reason=r.last_reason
                    )
                out[node] = merged
            return out

    def subscriptions(self) -> dict[str, list[str]]:
        """node -> the key expressions its process subscribes to (its newest report)."""
        with self._lock:
            return {n: list(r.subscriptions) for n, (_, r) in self._latest.items()}

    def ages(self) -> dict[str, float]:
        now = self.clock.monotonic()
        with self._lock:
            return {n: max(0.0, now - t) for n, (t, _) in self._latest.items()}

    def by_key(
        self, own: str | None = None, own_counts: dict[str, Any] | None = None
    ) -> dict[str, dict[str, Any]]:
        """key -> {count, last_reason, nodes: {node: count}}, every process summed. ``own`` and
        ``own_counts``: the reading process's name and its live counts (fresher than its report)."""
        nodes = self.per_node()
        if own is not None and own_counts is not None:
            with self._lock:
                mine = dict(self._earlier.get(own, {}))
            for k, v in own_counts.items():
                old = mine.get(k)
                mine[k] = KeyRejections(
                    count=int(v["count"]) + (old.count if old else 0),
                    last_reason=str(v["last_reason"]),
                )
            nodes[own] = mine
        out: dict[str, dict[str, Any]] = {}
        for node in sorted(nodes):
            for key, r in nodes[node].items():
                row = out.setdefault(key, {"count": 0, "last_reason": "", "nodes": {}})
                row["count"] += r.count
                row["last_reason"] = r.last_reason or row["last_reason"]
                row["nodes"][node] = r.count
        return out

    def close(self) -> None:
        self.bus.undeclare([self._handle])
