"""The dashboard's ASGI app: the REST routers, the live WebSocket, the page and the 3D scene.

:func:`create_app` builds it from a bus, the settings and a clock, so tests can serve it with a
real uvicorn on a free port. The REST API lives in :mod:`.routers` (status, access, control,
trials), each route answering errors as problem documents (:mod:`.problems`); commands go
through the statechart (:mod:`.commands`); reads come from the hub (:mod:`.hub`).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import AsyncIterator
from importlib import metadata, resources
from typing import Any

from fastapi import FastAPI, Request, WebSocket
from fastapi import Path as FastPath
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.report import BusReports
from cormorant.bus.session import Bus
from cormorant.clock import Clock, WallClock
from cormorant.config import Settings
from cormorant.dashboard.alarms import AlarmBoard
from cormorant.dashboard.auth import COOKIE, AuthError, Lease, Sessions, Tokens, authorize
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.hub import Hub
from cormorant.dashboard.latency import LatencyProbe
from cormorant.dashboard.live import LiveClient
from cormorant.dashboard.openapi import honest_openapi
from cormorant.dashboard.problems import PROBLEMS, ProblemError, problem_response
from cormorant.dashboard.routers import access, alarms, checklist, control, replay, status, trials
from cormorant.dashboard.trials import TRIAL_ID_PATTERN, TrialSource, open_trials

log = logging.getLogger("cormorant.dashboard")
#: the page: package data (``cormorant/data/web/``), found through importlib as a wheel installs it
WEB_PACKAGE = ("cormorant", "data/web")


def _version() -> str:
    try:
        return metadata.version("cormorant")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "0+unknown"


def create_app(
    bus: Bus,
    settings: Settings,
    clock: Clock,
    trial_index: TrialSource | None = None,
    hub: Hub | None = None,
    door_clock: Clock | None = None,
    viser_port: int | None = None,
) -> FastAPI:
    """The dashboard's ASGI app. ``clock`` stamps commands (the service's time); ``door_clock``
    (wall time by default) measures staleness and the lease, which are about people and links."""
    cfg = settings.dashboard
    door_clock = door_clock or WallClock()
    own_hub = hub is None
    if hub is None:
        hub = Hub(bus, door_clock, cfg.image_width_px, getattr(settings, "control", None))
    board = AlarmBoard(bus, door_clock)
    for item in hub.since("event", 0):  # what the hub heard before the board was made
        board.on_message("event", item.msg)
    for name in ("state", "nodes", "recorder"):
        item = hub.latest(name)
        if item is not None:
            board.on_message(name, item.msg)
    hub.listen(board.on_message)
    camera = hub.rig.camera  # updated in place when the camera's driver tells another
    replay_scenes = None
    if viser_port is not None:
        from cormorant.dashboard.replay_scene import ReplayScenes

        replay_scenes = ReplayScenes(settings, camera, cfg.replay_sessions)
    dash = Dashboard(
        bus=bus,
        settings=settings,
        clock=clock,
        door_clock=door_clock,
        hub=hub,
        trials=trial_index if trial_index is not None else open_trials(settings.record.directory),
        tokens=Tokens(cfg),
        lease=Lease(door_clock, cfg.lease_s),
        sessions=Sessions(door_clock),
        alive=AliveWatcher(bus, on_change=board.on_alive, clock=door_clock),
        camera=camera,
        alarms=board,
        latency=LatencyProbe(bus, cfg.latency_probe_s),
        viser_port=viser_port,
        replay_scenes=replay_scenes,
        reports=BusReports(bus, door_clock),
    )

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        dash.start()
        yield
        dash.close()
        if own_hub:
            dash.hub.close()

    app = FastAPI(
        lifespan=lifespan,
        title="Cormorant dashboard",
        version=_version(),
        description="Watch and command a docking station. Control endpoints need an operator "
        "bearer token; commands go through the statechart, which may refuse them. Every error "
        "is an RFC 9457 problem document (application/problem+json) whose `type` names it.",
    )
    app.state.dash = dash
    app.state.hub = hub
    app.state.lease = dash.lease
    app.state.live_clients = 0
    app.state.dropped_clients = 0
    if cfg.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=cfg.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type", "X-Operator"],
        )
    if own_hub:
        hub.start()
    _add_problem_handlers(app)

    app.include_router(status.router(dash, live_clients=lambda: app.state.live_clients))
    app.include_router(access.router(dash))
    app.include_router(control.router(dash))
    app.include_router(trials.router(dash))
    app.include_router(replay.router(dash))
    app.include_router(alarms.router(dash))
    app.include_router(checklist.router(dash))
    honest_openapi(app)

    # -- live ---------------------------------------------------------------------------------
    @app.websocket("/api/live")
    async def live(ws: WebSocket) -> None:
        header = ws.headers.get("authorization")
        token = header.partition(" ")[2].strip() if header else None
        cookie_role = dash.sessions.role_of(ws.cookies.get(COOKIE))
        try:
            authorize(dash.tokens, token or None, cookie_role, "viewer")
        except AuthError as exc:
            await ws.close(code=1008, reason=exc.reason)
            return

        def dropped(_why: str) -> None:
            app.state.dropped_clients += 1

        client = LiveClient(
            ws, hub, cfg, lambda: status.live_status(dash), on_drop=dropped, alarms=dash.alarms
        )
        app.state.live_clients += 1
        try:
            await client.run()
        finally:
            app.state.live_clients -= 1

    # -- 3D scene (viser) and live Foxglove channels: loopback servers, proxied -----------------
    def ws_allowed(ws: WebSocket) -> bool:
        try:
            cookie_role = dash.sessions.role_of(ws.cookies.get(COOKIE))
            authorize(dash.tokens, None, cookie_role, "viewer")
            return True
        except AuthError:
            return False

    if viser_port is not None:
        from cormorant.dashboard.proxy import add_replay_proxy, add_viser_proxy

        add_viser_proxy(app, viser_port, dash.viewer, ws_allowed)
        if replay_scenes is not None:
            add_replay_proxy(app, replay_scenes, dash.viewer, ws_allowed)
    if settings.foxglove.enabled:
        from cormorant.dashboard.proxy import add_foxglove_proxy

        add_foxglove_proxy(app, settings.foxglove.port, ws_allowed)

    # -- the page -----------------------------------------------------------------------------
    page = resources.files(WEB_PACKAGE[0]) / WEB_PACKAGE[1] / "index.html"

    @app.get("/", include_in_schema=False)
    def index() -> HTMLResponse:
        return HTMLResponse(page.read_text(), headers={"Cache-Control": "no-cache"})

    @app.get("/trials/{trial_id}", include_in_schema=False)
    def replay_page(trial_id: str = FastPath(pattern=TRIAL_ID_PATTERN)) -> HTMLResponse:
        """The page, replaying a recorded trial (the page reads the id from its address)."""
        return HTMLResponse(page.read_text(), headers={"Cache-Control": "no-cache"})

    app.mount("/web", StaticFiles(packages=[WEB_PACKAGE]), name="web")
    return app


def _methods_of(app: FastAPI, scope: Any) -> list[str]:
    """Every method some route serves at this request's path (the ``Allow`` of a 405)."""
    methods: set[str] = set()
    for route in app.router.routes:
        match, _ = route.matches(scope)
        if match != Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    return sorted(methods)


def _add_problem_handlers(app: FastAPI) -> None:
    """Every error the app answers, whoever raised it, as a problem document."""

    @app.exception_handler(ProblemError)
    async def _problem(_request: Request, exc: ProblemError) -> JSONResponse:
        return problem_response(exc.kind, exc.kind.status, exc.detail, exc.headers)

    @app.exception_handler(AuthError)
    async def _denied(_request: Request, exc: AuthError) -> JSONResponse:
        if exc.status == 401:
            kind = PROBLEMS["unauthenticated"]
            return problem_response(kind, 401, exc.reason, {"WWW-Authenticate": "Bearer"})
        name = "control-disabled" if exc.control_disabled else "forbidden"
        return problem_response(PROBLEMS[name], exc.status, exc.reason)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors, texts = [], []
        for e in exc.errors():
            loc = [p if isinstance(p, int) else str(p) for p in e.get("loc", ())]
            msg = str(e.get("msg", "invalid"))
            errors.append({"loc": loc, "msg": msg})
            names = [str(p) for p in loc if p not in ("body", "header", "query", "path")]
            texts.append(f"{'.'.join(names) or 'body'}: {msg}")
        kind = PROBLEMS["invalid-request"]
        return problem_response(kind, 422, "; ".join(texts) or "invalid request", errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400:  # FastAPI's "error parsing the body": bytes that are not JSON
            kind = PROBLEMS["invalid-request"]
            errors = [{"loc": ["body"], "msg": "the body is not valid JSON"}]
            return problem_response(kind, 422, "body: the body is not valid JSON", errors=errors)
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # Starlette names the first route's methods only
            headers["Allow"] = ", ".join(_methods_of(app, request.scope))
        return problem_response(None, exc.status_code, str(exc.detail), headers or None)

    @app.exception_handler(Exception)
    async def _crash(_request: Request, exc: Exception) -> JSONResponse:
        log.exception("unexpected error answering a request")
        kind = PROBLEMS["internal"]
        return problem_response(kind, 500, f"{type(exc).__name__}: the dashboard failed")
