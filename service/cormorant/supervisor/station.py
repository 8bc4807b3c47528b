"""A station under supervision: the processes of :func:`~cormorant.supervisor.plan.station_plan`
and what the supervisor tells the bus about them.

Once the router is up the supervisor joins the bus like any node: every change of a process
(started, died, restarting, stopped) goes out as :class:`~cormorant.msgs.types.NodesStatus` on
``cormorant/{dock}/nodes`` (and again each second), and a death or a restart as an ``Event``
(``kind: "supervisor"``) on ``cormorant/{dock}/event``, so the dashboard and the trial log show
that a node was restarted and why.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence

from cormorant.bus import keys as K
from cormorant.bus.session import Bus, BusError
from cormorant.config import BusConfig, Settings
from cormorant.msgs.types import Event, NodeInfo, NodesStatus
from cormorant.supervisor.process import ProcessSpec, ProcessView, Supervisor

log = logging.getLogger("cormorant.supervisor")


def prefixed_printer(names: Sequence[str]) -> Callable[[str, str], None]:
    """``gear      | line``: each node's lines with its name, aligned, one write per line."""
    width = max((len(n) for n in names), default=6)
    lock = threading.Lock()

    def out(name: str, line: str) -> None:
        text = f"{name:<{width}} | {line}\n"
        with lock:
            sys.stdout.write(text)
            sys.stdout.flush()

    return out


class StationSupervisor:
    """Starts the station's processes and reports them on the bus (see the module doc)."""

    def __init__(
        self,
        settings: Settings,
        specs: Sequence[ProcessSpec],
        router: str,
        env: dict[str, str] | None = None,
        on_line: Callable[[str, str], None] | None = None,
    ) -> None:
        self.settings = settings
        self.router = router
        self.bus: Bus | None = None
        self._last: dict[str, ProcessView] = {}
        self._changes: list[ProcessView] = []
        self._wake = threading.Event()
        self._router_seen = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        self.sup = Supervisor(
            specs,
            on_line=on_line or prefixed_printer([s.name for s in specs]),
            on_change=self._changed,
            env={**os.environ, **(env or {})},
        )

    def start(self) -> None:
        """Start every process in order; returns once the last one is ready (or gave up)."""
        self._ticker = threading.Thread(target=self._tick, name="supervisor-status", daemon=True)
        self._ticker.start()
        self.sup.start(wait_ready=True)

    def stop(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2.0)
        self.sup.stop()
        if self.bus is not None:
            self.bus.close()

    # -- the bus --------------------------------------------------------------------------------
    def _join_bus(self) -> Bus | None:
        if self.bus is None:
            cfg = BusConfig(
                mode="peer",
                connect=[self.router],
                listen=["tcp/127.0.0.1:0"],
                liveliness_timeout_s=self.settings.bus.liveliness_timeout_s,
            )
            try:
                self.bus = Bus(cfg, self.settings.dock)
            except BusError as exc:
                log.warning("supervisor not on the bus: %s", exc)
        return self.bus

    def _changed(self, view: ProcessView) -> None:
        """From the supervisor (under its lock): noted here, told by the status thread."""
        with self._lock:
            self._changes.append(view)
        self._wake.set()

    def _tell(self, bus: Bus, view: ProcessView, before: ProcessView | None) -> None:
        if view.state == "backoff" and view.last_exit:
            wait = view.next_start_in_s or 0.0
            reason = f"{view.name} ended ({view.last_exit}); restart in {wait:.1f} s"
            self._event(bus, "node_died", reason, view)
        elif view.state in ("starting", "running") and view.restarts and before is not None:
            if before.state == "backoff":
                reason = f"{view.name} restarted (restart {view.restarts})"
                self._event(bus, "node_restarted", reason, view)

    def _event(self, bus: Bus, name: str, reason: str, view: ProcessView) -> None:
        try:
            bus.publish(
                K.EVENT,
                Event(
                    stamp=time.time(),
                    kind="supervisor",
                    name=name,
                    source=f"node/{view.name}",
                    reason=reason,
                    values={
                        "node": view.name,
                        "last_exit": view.last_exit,
                        "restarts": view.restarts,
                        "pid": view.pid,
                    },
                ),
            )
        except Exception:
            log.debug("supervisor event not published")

    def _publish(self, bus: Bus) -> None:
        views = self.sup.views()
        msg = NodesStatus(
            stamp=time.time(),
            supervisor_pid=os.getpid(),
            nodes=[
                NodeInfo(
                    name=v.name,
                    pid=v.pid,
                    state=v.state,
                    restarts=v.restarts,
                    since=v.since,
                    last_exit=v.last_exit,
                    nice=v.nice,
                    command=v.command,
                )
                for v in views
            ],
        )
        try:
            bus.publish(K.NODES, msg)
        except Exception:
            log.debug("node status not published")

    def _tick(self) -> None:
        """Status on each change and each second; events for deaths and restarts."""
        next_status = 0.0
        while not self._stop.is_set():
            self._wake.wait(0.2)
            self._wake.clear()
            with self._lock:
                changes, self._changes = self._changes, []
            if any(v.name == "router" and v.state == "running" for v in changes):
                self._router_seen = True
            bus = self.bus or (self._join_bus() if self._router_seen else None)
            if bus is None:
                continue
            for v in changes:
                self._tell(bus, v, self._last.get(v.name))
                self._last[v.name] = v
            if changes or time.monotonic() >= next_status:
                self._publish(bus)
                next_status = time.monotonic() + 1.0
