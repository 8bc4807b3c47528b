"""What every router of the dashboard shares: the bus, the settings, the hub, who may do what.

:class:`Dashboard` is built once by :func:`cormorant.dashboard.app.create_app` and handed to each
router's ``router(dash)`` factory, so a route reads its collaborators from one explicit object
rather than from globals or ``request.app.state``. ``dash.viewer`` and ``dash.operator`` are the
FastAPI dependencies that decide a request; a route that takes one is documented as secured.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi import Depends, Header, Request
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer

from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.report import BusReports
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import DashboardConfig, Settings
from cormorant.dashboard.alarms import AlarmBoard
from cormorant.dashboard.auth import (
    COOKIE,
    Lease,
    Principal,
    Role,
    Sessions,
    Tokens,
    authorize,
    bearer,
)
from cormorant.dashboard.hub import Hub, stale_after_s
from cormorant.dashboard.latency import LatencyProbe
from cormorant.dashboard.models import LeaseInfo, StreamStatus
from cormorant.dashboard.trials import TrialSource
from cormorant.record.timeline import Timelines

_bearer = HTTPBearer(auto_error=False, description="operator or viewer token")
_cookie = APIKeyCookie(
    name=COOKIE, auto_error=False, description="session cookie from POST /api/login (viewing only)"
)
#: what ``X-Operator`` may hold, declared in the schema and checked by FastAPI
OPERATOR_NAME_PATTERN = r"^[A-Za-z0-9 ._@-]{1,40}$"


def stream_status(age: float | None, stale_s: float, offline_s: float) -> StreamStatus:
    """live | stale | offline | never, from the seconds since a stream's last message."""
    if age is None:
        return "never"
    if age >= offline_s:
        return "offline"
    if age >= stale_s:
        return "stale"
    return "live"


@dataclass
class Dashboard:
    """The parts of one dashboard; ``door_clock`` keeps the name ``create_app`` takes."""

    bus: Bus
    settings: Settings
    clock: Clock  # stamps commands (the service's time)
    door_clock: Clock  # staleness and the lease (people and links)
    hub: Hub
    trials: TrialSource
    tokens: Tokens
    lease: Lease
    sessions: Sessions
    alive: AliveWatcher
    camera: dict[str, Any]
    alarms: AlarmBoard
    latency: LatencyProbe
    reports: BusReports | None = None  # every process's rejections (bus/report)
    viser_port: int | None = None
    replay_scenes: Any = None  # ReplayScenes, when the 3D scene is served
    counters: dict[str, int] = field(default_factory=lambda: {"live": 0, "dropped": 0})
    viewer: Callable[..., Principal] = field(init=False)
    operator: Callable[..., Principal] = field(init=False)
    stale_after: dict[str, float] = field(init=False)
    timelines: Timelines = field(init=False)
    checklist: Any = field(init=False)  # Checklist (it needs this object)
    _ticker_stop: threading.Event = field(init=False, repr=False)
    _ticker: threading.Thread | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        from cormorant.dashboard.checklist import Checklist

        self.viewer = self._viewer_dependency()
        self.operator = self._operator_dependency()
        self.stale_after = stale_after_s(self.settings)
        self.timelines = Timelines(self.cfg.replay_sessions)
        self.checklist = Checklist(self)
        self._ticker_stop = threading.Event()
        self._ticker: threading.Thread | None = None

    def start(self) -> None:
        """The dashboard's own threads: the latency probe, the alarm board's clock."""
        self.latency.start()
        if self._ticker is None:
            self._ticker = threading.Thread(target=self._tick, name="dashboard-alarms", daemon=True)
            self._ticker.start()

    def _tick(self) -> None:
        while not self._ticker_stop.wait(1.0):
            try:
                self.alarms.tick()
            except Exception:  # the board must keep its clock
                pass

    def close(self) -> None:
        self._ticker_stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2.0)
            self._ticker = None
        self.latency.close()
        self.timelines.close()
        if self.replay_scenes is not None:
            self.replay_scenes.close()
        if self.reports is not None:
            self.reports.close()

    @property
    def notes_cache(self) -> Path:
        """Where the downloads with bookmarks are kept (a hidden folder beside the trials)."""
        return Path(self.settings.record.directory) / ".with-bookmarks"

    def stream_status(self, name: str, age: float | None) -> StreamStatus:
        """live | stale | offline | never of one stream, by its own freshness deadline."""
        stale = self.stale_after.get(name, self.cfg.stale_s)
        return stream_status(age, stale, max(self.cfg.offline_s, stale))

    @property
    def cfg(self) -> DashboardConfig:
        return self.settings.dashboard

    def lease_info(self) -> LeaseInfo:
        holder, until = self.lease.holder()
        left = None if until is None else max(0.0, until - self.door_clock.monotonic())
        return LeaseInfo(holder=holder, expires_in_s=left, lease_s=self.cfg.lease_s)

    def _decide(self, request: Request, token: str | None, need: Role, name: str) -> Principal:
        cookie_role = self.sessions.role_of(request.cookies.get(COOKIE))
        return authorize(self.tokens, token, cookie_role, need, name)

    def _viewer_dependency(self) -> Callable[..., Principal]:
        """Viewing needs a token or the cookie, unless no viewer token is configured: then the
        schema declares no security for it either (a client is never told to log in for
        nothing)."""
        if self.tokens.viewing_open:

            def open_viewer(request: Request) -> Principal:
                token = bearer(request.headers.get("authorization"))
                return self._decide(request, token, "viewer", "viewer")

            return open_viewer

        def viewer(
            request: Request,
            cred: HTTPAuthorizationCredentials | None = Depends(_bearer),
            _cookie_value: str | None = Depends(_cookie),
        ) -> Principal:
            token = cred.credentials if cred is not None else None
            return self._decide(request, token, "viewer", "viewer")

        return viewer

    def _operator_dependency(self) -> Callable[..., Principal]:
        def operator(
            request: Request,
            cred: HTTPAuthorizationCredentials | None = Depends(_bearer),
            x_operator: str | None = Header(
                None,
                pattern=OPERATOR_NAME_PATTERN,
                description="the operator's name for the record and the lease (never the token)",
            ),
        ) -> Principal:
            token = cred.credentials if cred is not None else None
            name = (x_operator or "").strip() or "operator"
            return self._decide(request, token, "operator", name)

        return operator

    def named_viewer(self) -> Callable[..., Principal]:
        """A viewer that may also say who they are (``X-Operator``), for ``whoami``."""
        base = self.viewer

        def viewer_with_name(
            principal: Principal = Depends(base),
            x_operator: str | None = Header(
                None, pattern=OPERATOR_NAME_PATTERN, description="your name, if an operator"
            ),
        ) -> Principal:
            if principal.role != "operator":
                return principal
            return Principal("operator", (x_operator or "").strip() or "operator")

        return viewer_with_name
