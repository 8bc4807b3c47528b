"""The door: one FastAPI app for the REST API, the live WebSocket, the page and the 3D scene.

:func:`create_app` builds it from a bus, the settings and a clock, so tests can serve it with a
real uvicorn on a free port. Commands go through the statechart (:mod:`.commands`); reads come from
the hub (:mod:`.hub`); trial logs from the recorder's index (:mod:`.trials`).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any, Literal

from fastapi import Depends, FastAPI, HTTPException, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.session import Bus
from cormorant.clock import Clock, WallClock
from cormorant.config import Settings, redact
from cormorant.dashboard.auth import (
    COOKIE,
    AuthError,
    Lease,
    Principal,
    Role,
    Sessions,
    Tokens,
    authorize,
    operator_name,
)
from cormorant.dashboard.commands import send_command
from cormorant.dashboard.hub import Hub, stale_after_s
from cormorant.dashboard.live import LiveClient
from cormorant.dashboard.scene import camera_model
from cormorant.dashboard.trial_log import trial_log_response
from cormorant.dashboard.trials import TRIAL_ID_RE, TrialSource, as_dict, open_trials

log = logging.getLogger("cormorant.dashboard")
WEB_DIR = Path(__file__).resolve().parents[3] / "web"
DRIVERS = ("stereo", "pressure", "clamp", "nav", "thrusters")
NODES = (
    "service",
    "dashboard",
    "recorder",
    "perception-gear",
    "perception-marker",
    "perception-tactile",
    "sim",
)
#: which stream tells whether a driver is talking
DRIVER_STREAM = {"stereo": "image", "pressure": "pressure", "clamp": "clamp", "nav": "nav"}

_bearer = HTTPBearer(auto_error=False, description="operator or viewer token")


class ClampRequest(BaseModel):
    """Drive the clamp (through the statechart, which may refuse)."""

    action: Literal["open", "close", "stop"] = Field(description="open | close | stop")
    target_gap_m: float | None = Field(
        None, ge=0.0, le=1.0, description="jaw gap to close to, metres (close only)"
    )


class LoginRequest(BaseModel):
    token: str = Field(min_length=1, max_length=512, description="operator or viewer token")


class LeaseRequest(BaseModel):
    force: bool = Field(False, description="take the lease from its holder (operators only)")


class CommandAnswer(BaseModel):
    accepted: bool
    reason: str = ""
    state: str = ""
    command: str
    operator: str


def stream_status(age: float | None, stale_s: float, offline_s: float) -> str:
    """live | stale | offline | never, from the seconds since a stream's last message."""
    if age is None:
        return "never"
    if age >= offline_s:
        return "offline"
    if age >= stale_s:
        return "stale"
    return "live"


def create_app(
    bus: Bus,
    settings: Settings,
    clock: Clock,
    trial_index: TrialSource | None = None,
    hub: Hub | None = None,
    door_clock: Clock | None = None,
    viser_port: int | None = None,
) -> FastAPI:
    """The door's ASGI app. ``clock`` stamps commands (the service's time); ``door_clock`` (wall
    time by default) measures staleness and the lease, which are about people and links."""
    cfg = settings.dashboard
    door_clock = door_clock or WallClock()
    own_hub = hub is None
    if hub is None:
        hub = Hub(bus, door_clock, cfg.image_width_px, getattr(settings, "control", None))
    trials = trial_index if trial_index is not None else open_trials(settings.record.directory)
    tokens = Tokens(cfg)
    lease = Lease(door_clock, cfg.lease_s)
    sessions = Sessions(door_clock)
    alive = AliveWatcher(bus, clock=door_clock)
    camera = camera_model(settings)
    stale_after = stale_after_s(settings)

    def status_of(name: str, age: float | None) -> str:
        stale = stale_after.get(name, cfg.stale_s)
        return stream_status(age, stale, max(cfg.offline_s, stale))

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        yield
        if own_hub:
            hub.close()

    app = FastAPI(
        lifespan=lifespan,
        title="Cormorant dashboard",
        version="1",
        description="Watch and command a docking station. Control endpoints need an operator "
        "bearer token; commands go through the statechart, which may refuse them (409).",
    )
    app.state.hub = hub
    app.state.lease = lease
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

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errs = []
        for e in exc.errors():
            loc = ".".join(str(p) for p in e.get("loc", ()) if p != "body") or "body"
            errs.append(f"{loc}: {e.get('msg', 'invalid')}")
        return JSONResponse({"detail": "; ".join(errs) or "invalid request"}, status_code=422)

    @app.exception_handler(AuthError)
    async def _denied(_request: Request, exc: AuthError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
        return JSONResponse({"detail": exc.reason}, status_code=exc.status, headers=headers)

    def _principal(request: Request, cred: HTTPAuthorizationCredentials | None, need: Role) -> Any:
        header = cred.credentials if cred is not None else None
        name = operator_name(request.headers.get("x-operator"))
        return authorize(tokens, header, sessions.role_of(request.cookies.get(COOKIE)), need, name)

    def viewer(
        request: Request, cred: HTTPAuthorizationCredentials | None = Depends(_bearer)
    ) -> Principal:
        return _principal(request, cred, "viewer")  # type: ignore[no-any-return]

    def operator(
        request: Request, cred: HTTPAuthorizationCredentials | None = Depends(_bearer)
    ) -> Principal:
        return _principal(request, cred, "operator")  # type: ignore[no-any-return]

    # -- status -------------------------------------------------------------------------------
    def lease_json() -> dict[str, Any]:
        holder, until = lease.holder()
        left = None if until is None else max(0.0, until - door_clock.now())
        return {"holder": holder, "expires_in_s": left, "lease_s": cfg.lease_s}

    def streams_json() -> dict[str, Any]:
        ages = hub.ages()
        counts = hub.counts()
        return {
            n: {
                "age_s": None if a is None else round(a, 3),
                "status": status_of(n, a),
                "stale_after_s": stale_after.get(n, cfg.stale_s),
                "count": counts[n],
            }
            for n, a in ages.items()
        }

    def health() -> dict[str, Any]:
        tokens_alive = alive.snapshot()
        streams = streams_json()
        drivers: dict[str, Any] = {}
        for d in sorted(set(DRIVERS) | {k for k in tokens_alive if k not in NODES}):
            tok = tokens_alive.get(d)
            st = streams.get(DRIVER_STREAM.get(d, ""), {})
            if tok is None:
                status = "unknown" if not st or st.get("status") == "never" else st["status"]
            elif not tok["alive"]:
                status = "lost"
            elif st and st["status"] in ("stale", "offline"):
                status = "stale"
            else:
                status = "alive"
            drivers[d] = {
                "status": status,
                "token": None if tok is None else tok["alive"],
                "since": None if tok is None else tok["since"],
                "stream": st or None,
            }
        nodes = {
            n: {"alive": tokens_alive.get(n, {}).get("alive", False)}
            for n in sorted(set(NODES) | {k for k in tokens_alive if k in NODES})
        }
        try:
            peers = [str(z) for z in bus.session.info.peers_zid()]
            routers = [str(z) for z in bus.session.info.routers_zid()]
            zid = str(bus.session.zid())
        except Exception:
            peers, routers, zid = [], [], "?"
        rec_alive = nodes.get("recorder", {}).get("alive", False)
        try:
            n_trials: int | None = len(trials.list())
        except Exception:
            n_trials = None
        return {
            "dock": settings.dock,
            "ok": drivers_ok(drivers) and nodes.get("service", {}).get("alive", False),
            "drivers": drivers,
            "nodes": nodes,
            "bus": {
                "zid": zid,
                "peers": peers,
                "routers": routers,
                "rejections": bus.rejections.snapshot(),
            },
            "recorder": {
                "alive": rec_alive,
                "enabled": settings.record.enabled,
                "trials": n_trials,
            },
            "streams": streams,
            "lease": lease_json(),
            "control": tokens.control_enabled,
            "live_clients": app.state.live_clients,
        }

    def drivers_ok(drivers: dict[str, Any]) -> bool:
        return all(v["status"] == "alive" for k, v in drivers.items() if v["token"] is not None)

    def live_status() -> dict[str, Any]:
        return {"streams": streams_json(), "lease": lease_json()}

    @app.get("/api/health", tags=["status"], summary="drivers alive or stale, bus, recorder")
    def get_health(_: Principal = Depends(viewer)) -> dict[str, Any]:
        return health()

    @app.get("/api/state", tags=["status"], summary="the active statechart configuration")
    def get_state(_: Principal = Depends(viewer)) -> dict[str, Any]:
        item = hub.latest("state")
        age = hub.ages()["state"]
        return {
            "state": None if item is None else item.msg.model_dump(mode="json"),
            "age_s": age,
            "status": status_of("state", age),
            "lease": lease_json(),
        }

    @app.get("/api/whoami", tags=["access"], summary="your role, and who holds the lease")
    def whoami(p: Principal = Depends(viewer)) -> dict[str, Any]:
        return {
            "role": p.role,
            "name": p.name,
            "control": tokens.control_enabled,
            "viewing_open": tokens.viewing_open,
            "lease": lease_json(),
        }

    @app.post("/api/login", tags=["access"], summary="exchange a token for a viewing cookie")
    def login(body: LoginRequest, response: Response) -> dict[str, Any]:
        role = tokens.role_of(body.token)
        if role is None:
            raise AuthError(401, "unknown token")
        sid = sessions.open(role)
        response.set_cookie(
            COOKIE,
            sid,
            httponly=True,
            samesite="strict",
            path="/",
            max_age=int(sessions.max_age_s),
        )
        return {"role": role}

    @app.post("/api/logout", tags=["access"])
    def logout(request: Request, response: Response) -> dict[str, Any]:
        sessions.close(request.cookies.get(COOKIE))
        response.delete_cookie(COOKIE, path="/")
        return {"ok": True}

    # -- control ------------------------------------------------------------------------------
    @app.get("/api/lease", tags=["access"], summary="who holds the control lease")
    def get_lease(_: Principal = Depends(viewer)) -> dict[str, Any]:
        return lease_json()

    @app.post("/api/lease", tags=["access"], summary="take (or renew) the control lease")
    def take_lease(body: LeaseRequest | None = None, p: Principal = Depends(operator)) -> Any:
        ok, why = lease.acquire(p.name, force=bool(body and body.force))
        if not ok:
            raise HTTPException(409, why)
        return lease_json()

    @app.delete("/api/lease", tags=["access"], summary="give the control lease back")
    def drop_lease(p: Principal = Depends(operator)) -> dict[str, Any]:
        lease.release(p.name)
        return lease_json()

    def command(p: Principal, name: str, target_gap_m: float | None = None) -> CommandAnswer:
        if name != "estop":  # anyone with the operator role may stop the station
            ok, why = lease.acquire(p.name)
            if not ok:
                raise HTTPException(409, why)
        out = send_command(bus, clock, name, p.name, cfg.command_timeout_s, target_gap_m)
        if out.status != 200:
            raise HTTPException(out.status, out.reason)
        rep = out.reply
        return CommandAnswer(
            accepted=True,
            reason=out.reason,
            state=rep.state if rep else "",
            command=name,
            operator=p.name,
        )

    responses: dict[int | str, dict[str, Any]] = {
        401: {"description": "no or unknown token"},
        403: {"description": "not an operator"},
        409: {"description": "refused by the statechart, or the lease is held by another"},
        422: {"description": "invalid body"},
        503: {"description": "no statechart service answered"},
    }

    @app.post("/api/clamp", tags=["control"], responses=responses, summary="open, close, stop")
    def post_clamp(body: ClampRequest, p: Principal = Depends(operator)) -> CommandAnswer:
        if body.target_gap_m is not None and body.action != "close":
            raise HTTPException(422, "target_gap_m is only for close")
        return command(p, body.action, body.target_gap_m)

    @app.post("/api/estop", tags=["control"], responses=responses, summary="emergency stop")
    def post_estop(p: Principal = Depends(operator)) -> CommandAnswer:
        return command(p, "estop")

    @app.post("/api/reset", tags=["control"], responses=responses, summary="leave emergency")
    def post_reset(p: Principal = Depends(operator)) -> CommandAnswer:
        return command(p, "reset")

    @app.post("/api/release", tags=["control"], responses=responses, summary="release the vehicle")
    def post_release(p: Principal = Depends(operator)) -> CommandAnswer:
        return command(p, "release")

    @app.post("/api/start", tags=["control"], responses=responses, summary="start a trial")
    def post_start(p: Principal = Depends(operator)) -> CommandAnswer:
        return command(p, "start")

    @app.post("/api/abort", tags=["control"], responses=responses, summary="abort the trial")
    def post_abort(p: Principal = Depends(operator)) -> CommandAnswer:
        return command(p, "abort")

    # -- trials -------------------------------------------------------------------------------
    def _trial_id(trial_id: str) -> str:
        if not TRIAL_ID_RE.match(trial_id):
            raise HTTPException(422, "trial id must be letters, digits and ._- (max 128)")
        return trial_id

    def _index(fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception as exc:  # a locked or damaged index: say so, no 500
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise HTTPException(503, f"the trial index cannot be read: {first}") from exc

    @app.get("/api/trials", tags=["trials"], summary="recorded trials, newest first")
    def get_trials(_: Principal = Depends(viewer)) -> list[dict[str, Any]]:
        return [as_dict(t) for t in _index(trials.list)]

    @app.get("/api/trials/{trial_id}", tags=["trials"], summary="one trial")
    def get_trial(trial_id: str, _: Principal = Depends(viewer)) -> dict[str, Any]:
        rec = _index(trials.get, _trial_id(trial_id))
        if rec is None:
            raise HTTPException(404, f"no trial {trial_id}")
        return as_dict(rec)

    @app.get(
        "/api/trials/{trial_id}/log",
        tags=["trials"],
        summary="the trial's MCAP file (supports HTTP Range; a trial still recording gives a "
        "complete copy of what is recorded so far)",
        response_class=FileResponse,
    )
    def get_trial_log(trial_id: str, _: Principal = Depends(viewer)) -> FileResponse:
        path = _index(trials.path_of, _trial_id(trial_id))
        if path is None or not Path(path).is_file():
            raise HTTPException(404, f"no log for trial {trial_id}")
        try:
            return trial_log_response(Path(path), trial_id)
        except Exception as exc:  # a file that is not MCAP at all: say so, no 500
            raise HTTPException(503, f"the log of trial {trial_id} cannot be read: {exc}") from exc

    # -- configuration and description ----------------------------------------------------------
    @app.get("/api/config", tags=["status"], summary="the running configuration (secrets redacted)")
    def get_config(_: Principal = Depends(viewer)) -> dict[str, Any]:
        return redact(settings.model_dump(mode="json"))  # type: ignore[no-any-return]

    @app.get("/api/chart", tags=["status"], summary="the statechart of a profile, as JSON")
    def get_chart(profile: Literal["uaav", "auv"] | None = None, _: Any = Depends(viewer)) -> Any:
        try:
            from cormorant.charts import describe  # type: ignore[attr-defined]
        except ImportError as exc:
            raise HTTPException(503, "the statechart description is not available") from exc
        try:
            return describe(profile or settings.sim.profile)
        except Exception as exc:  # a chart file that does not load: say so, no 500
            raise HTTPException(503, f"cannot describe the statechart: {exc}") from exc

    @app.get("/api/meta", tags=["status"], summary="what the page needs to draw")
    def get_meta(_: Principal = Depends(viewer)) -> dict[str, Any]:
        return {
            "dock": settings.dock,
            "profile": settings.sim.profile,
            "stale_s": cfg.stale_s,
            "stale_after_s": stale_after,
            "offline_s": cfg.offline_s,
            "control": tokens.control_enabled,
            "viewing_open": tokens.viewing_open,
            "viser": viser_port is not None,
            "clamp_gap_open_m": settings.clamp.gap_open_m,
            "clamp_gap_min_m": settings.clamp.gap_min_m,
            "camera": camera,
        }

    @app.get(
        "/api/stream/left.jpg",
        tags=["status"],
        summary="the newest left camera image as JPEG",
        response_class=Response,
    )
    def left_jpg(_: Principal = Depends(viewer)) -> Response:
        got = hub.jpeg(1.0 / cfg.image_hz)
        if got is None:
            raise HTTPException(404, "no stereo image received yet")
        return Response(got[1], media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    # -- live ---------------------------------------------------------------------------------
    @app.websocket("/api/live")
    async def live(ws: WebSocket) -> None:
        header = ws.headers.get("authorization")
        token = header.partition(" ")[2].strip() if header else None
        try:
            authorize(tokens, token or None, sessions.role_of(ws.cookies.get(COOKIE)), "viewer")
        except AuthError as exc:
            await ws.close(code=1008, reason=exc.reason)
            return

        def dropped(_why: str) -> None:
            app.state.dropped_clients += 1

        client = LiveClient(ws, hub, cfg, live_status, on_drop=dropped)
        app.state.live_clients += 1
        try:
            await client.run()
        finally:
            app.state.live_clients -= 1

    # -- 3D scene (viser) and live Foxglove channels: loopback servers, proxied -----------------
    def ws_allowed(ws: WebSocket) -> bool:
        try:
            authorize(tokens, None, sessions.role_of(ws.cookies.get(COOKIE)), "viewer")
            return True
        except AuthError:
            return False

    if viser_port is not None:
        from cormorant.dashboard.proxy import add_viser_proxy

        add_viser_proxy(app, viser_port, viewer, ws_allowed)
    if settings.foxglove.enabled:
        from cormorant.dashboard.proxy import add_foxglove_proxy

        add_foxglove_proxy(app, settings.foxglove.port, ws_allowed)

    # -- the page -----------------------------------------------------------------------------
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(WEB_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    if WEB_DIR.is_dir():
        app.mount("/web", StaticFiles(directory=WEB_DIR), name="web")

    app.state.health = health
    app.state.run_in_threadpool = run_in_threadpool
    return app
