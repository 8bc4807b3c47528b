"""What the station is doing: probes, health, state, configuration, chart, page metadata, image.

``/healthz`` (the process answers) and ``/readyz`` (the bus is open and the statechart service's
liveliness token is seen) are open, for container and systemd probes, and say nothing beyond
that; everything else needs a viewer.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends, Query, Response

from cormorant.bus import keys as K
from cormorant.config import redact
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.models import (
    Chart,
    ConfigAnswer,
    DriverInfo,
    EventsAnswer,
    Health,
    Meta,
    NodeAlive,
    Probe,
    Processes,
    StateAnswer,
    StreamInfo,
)
from cormorant.dashboard.problems import ProblemError, problem_responses

DRIVERS = ("stereo", "pressure", "clamp", "nav", "thrusters")
NODES = K.NODE_TOKENS  # the tokens of processes that are not drivers
#: which stream tells whether a driver is talking
DRIVER_STREAM = {"stereo": "image", "pressure": "pressure", "clamp": "clamp", "nav": "nav"}
VIEWER_PROBLEMS = ("unauthenticated",)


def streams(dash: Dashboard) -> dict[str, StreamInfo]:
    ages = dash.hub.ages()
    counts = dash.hub.counts()
    return {
        n: StreamInfo(
            age_s=None if a is None else round(a, 3),
            status=dash.stream_status(n, a),
            stale_after_s=dash.stale_after.get(n, dash.cfg.stale_s),
            count=counts[n],
        )
        for n, a in ages.items()
    }


def live_status(dash: Dashboard) -> dict[str, Any]:
    """The streams, the lease and the latencies, as the live WebSocket sends them each second."""
    return {
        "streams": {n: s.model_dump() for n, s in streams(dash).items()},
        "lease": dash.lease_info().model_dump(),
        "latency": dash.latency.as_dict(),
    }


def processes(dash: Dashboard) -> Processes | None:
    """The supervisor's last word on the station's processes (None: no supervisor heard)."""
    item = dash.hub.latest("nodes")
    if item is None:
        return None
    age = dash.hub.ages()["nodes"]
    return Processes(
        supervisor_pid=item.msg.supervisor_pid,
        age_s=None if age is None else round(age, 3),
        nodes=list(item.msg.nodes),
    )


def _driver(tok: dict[str, Any] | None, st: StreamInfo | None) -> DriverInfo:
    if tok is None:
        status: Any = "unknown" if st is None or st.status == "never" else st.status
    elif not tok["alive"]:
        status = "lost"
    elif st is not None and st.status in ("stale", "offline"):
        status = "stale"
    else:
        status = "alive"
    return DriverInfo(
        status=status,
        token=None if tok is None else bool(tok["alive"]),
        since=None if tok is None else tok["since"],
        stream=st,
    )


def rejections(dash: Dashboard) -> dict[str, Any]:
    """Rejected payloads per key over every process of the dock: their reports, with this
    process's own counts as they are now."""
    own = dash.bus.rejections.snapshot()
    if dash.reports is None:
        return {k: {**v, "nodes": {}} for k, v in own.items()}
    return dash.reports.by_key(own=dash.bus.node_name or "dashboard", own_counts=own)


def health(dash: Dashboard, live_clients: int) -> Health:
    tokens_alive = dash.alive.snapshot()
    by_stream = streams(dash)
    drivers = {
        d: _driver(tokens_alive.get(d), by_stream.get(DRIVER_STREAM.get(d, "")))
        for d in sorted(set(DRIVERS) | {k for k in tokens_alive if k not in NODES})
    }
    nodes = {
        n: NodeAlive(alive=bool(tokens_alive.get(n, {}).get("alive", False)))
        for n in sorted(set(NODES) | {k for k in tokens_alive if k in NODES})
    }
    bus = dash.bus
    try:
        links = bus.links()
        peers, routers, zid = links.peers, links.routers, links.zid
    except Exception:  # a closing session: report it empty rather than fail the page
        peers, routers, zid = [], [], "?"
    try:
        n_trials: int | None = len(dash.trials.list())
    except Exception:
        n_trials = None
    drivers_ok = all(v.status == "alive" for v in drivers.values() if v.token is not None)
    recorder = dash.hub.latest("recorder")
    return Health.model_validate(
        {
            "dock": dash.settings.dock,
            "ok": drivers_ok and nodes["service"].alive,
            "drivers": drivers,
            "nodes": nodes,
            "bus": {
                "zid": zid,
                "peers": peers,
                "routers": routers,
                "rejections": rejections(dash),
                "reports": {}
                if dash.reports is None
                else {n: round(a, 3) for n, a in sorted(dash.reports.ages().items())},
            },
            "recorder": {
                "alive": nodes["recorder"].alive,
                "enabled": dash.settings.record.enabled,
                "trials": n_trials,
                "status": None if recorder is None else recorder.msg,
            },
            "streams": by_stream,
            "lease": dash.lease_info(),
            "control": dash.tokens.control_enabled,
            "live_clients": live_clients,
            "processes": processes(dash),
            "latency": dash.latency.snapshot(),
            "alarms": sum(a.state != "acknowledged" for a in dash.alarms.alarms()),
        }
    )


def router(dash: Dashboard, live_clients: Any = lambda: 0) -> APIRouter:
    api = APIRouter(tags=["status"])
    cfg = dash.cfg
    viewer = Depends(dash.viewer)

    @api.get("/healthz", summary="liveness: the dashboard's process answers (open)")
    def healthz() -> Probe:
        return Probe(status="up")

    @api.get(
        "/readyz",
        summary="readiness: the bus is open and the statechart service is seen (open)",
        responses=problem_responses("not-ready"),
    )
    def readyz() -> Probe:
        if dash.bus.closed:
            raise ProblemError("not-ready", "the bus session is closed")
        if not dash.alive.is_alive("service"):
            raise ProblemError("not-ready", "the statechart service is not reachable on the bus")
        return Probe(status="ready")

    @api.get(
        "/api/health",
        summary="drivers alive or stale, bus, recorder",
        responses=problem_responses(*VIEWER_PROBLEMS),
    )
    def get_health(_: Any = viewer) -> Health:
        return health(dash, live_clients())

    @api.get(
        "/api/events",
        summary="the recent events (decisions with reasons, faults, alarms), oldest first",
        responses=problem_responses(*VIEWER_PROBLEMS, "invalid-request"),
    )
    def get_events(
        limit: int = Query(50, ge=1, le=500, description="how many, the newest"),
        _: Any = viewer,
    ) -> EventsAnswer:
        items = dash.hub.since("event", 0)[-limit:]
        return EventsAnswer(events=[i.msg for i in items])

    @api.get(
        "/api/state",
        summary="the active statechart configuration",
        responses=problem_responses(*VIEWER_PROBLEMS),
    )
    def get_state(_: Any = viewer) -> StateAnswer:
        item = dash.hub.latest("state")
        age = dash.hub.ages()["state"]
        return StateAnswer(
            state=None if item is None else item.msg,
            age_s=age,
            status=dash.stream_status("state", age),
            lease=dash.lease_info(),
        )

    @api.get(
        "/api/config",
        summary="the running configuration (secrets redacted)",
        responses=problem_responses(*VIEWER_PROBLEMS),
    )
    def get_config(_: Any = viewer) -> ConfigAnswer:
        # the ignore below: redact walks JSON of any shape (Any); the settings dump is a dict
        return redact(dash.settings.model_dump(mode="json"))  # type: ignore[no-any-return]

    @api.get(
        "/api/chart",
        summary="the statechart of a profile, as JSON",
        responses=problem_responses(*VIEWER_PROBLEMS, "invalid-request", "chart-unavailable"),
    )
    def get_chart(profile: Literal["uaav", "auv"] | None = None, _: Any = viewer) -> Chart:
        from cormorant.charts.diagram import describe

        try:
            return Chart.model_validate(describe(profile or dash.settings.sim.profile))
        except Exception as exc:  # a chart file that does not load: say so, no 500
            why = f"cannot describe the statechart: {exc}"
            raise ProblemError("chart-unavailable", why) from exc

    @api.get(
        "/api/meta",
        summary="what the page needs to draw",
        responses=problem_responses(*VIEWER_PROBLEMS),
    )
    def get_meta(_: Any = viewer) -> Meta:
        return Meta.model_validate(
            {
                "dock": dash.settings.dock,
                "profile": dash.settings.sim.profile,
                "stale_s": cfg.stale_s,
                "stale_after_s": dash.stale_after,
                "offline_s": cfg.offline_s,
                "control": dash.tokens.control_enabled,
                "viewing_open": dash.tokens.viewing_open,
                "viser": dash.viser_port is not None,
                "clamp_gap_open_m": dash.settings.clamp.gap_open_m,
                "clamp_gap_min_m": dash.settings.clamp.gap_min_m,
                "camera": dash.camera,
            }
        )

    @api.get(
        "/api/stream/left.jpg",
        summary="the newest left camera image as JPEG",
        response_class=Response,
        responses={
            200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}}},
            **problem_responses(*VIEWER_PROBLEMS, "not-found"),
        },
    )
    def left_jpg(_: Any = viewer) -> Response:
        got = dash.hub.jpeg(1.0 / cfg.image_hz)
        if got is None:
            raise ProblemError("not-found", "no stereo image received yet")
        return Response(got[1], media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    return api
