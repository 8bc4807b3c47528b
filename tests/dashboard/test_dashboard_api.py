"""The door's REST API through a real uvicorn server and a real Zenoh bus.

The statechart side is a small Zenoh queryable written here (a real bus peer answering
``service/command`` with ``CommandReply``), so these tests pin the door's contract on its own;
tests/integration/test_browser.py runs the door against the real service.
"""

from __future__ import annotations

import json
import logging
import ssl
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh
from cormorant.bus.codec import decode, encode
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.dashboard.hub import stale_after_s
from cormorant.dashboard.trials import TRIAL_ID_PATTERN
from cormorant.freshness import deadlines
from cormorant.msgs.types import CommandReply, OperatorCommand, PressureSample, StateMsg
from cormorant.record.index import TrialIndex
from mcap.reader import make_reader
from mcap.writer import Writer

from tests.conftest import connect_config, free_port, listen_config, make_pki, wait_for

OP = "op-secret-3141"
VIEW = "view-secret-2718"


class Responder:
    """A statechart stand-in on the bus: refuses what ``refuse`` names, accepts the rest."""

    def __init__(self, bus: Bus, refuse: dict[str, str]) -> None:
        self.bus = bus
        self.refuse = refuse
        self.received: list[OperatorCommand] = []
        self.q = bus.session.declare_queryable(bus.keys.service_command, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        cmd = decode(query.payload.to_bytes(), OperatorCommand)
        self.received.append(cmd)
        why = self.refuse.get(cmd.command)
        rep = CommandReply(
            stamp=time.time(),
            accepted=why is None,
            reason=why or f"{cmd.command} accepted",
            state="approach",
            request_id=cmd.request_id,
        )
        query.reply(query.key_expr, encode(rep))

    def close(self) -> None:
        if self.q is not None:
            self.q.undeclare()
            self.q = None


def write_mcap(path: Path, n: int = 50) -> None:
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="cormorant", library="test")
        sid = w.register_schema("cormorant.PressureSample", "jsonschema", b"{}")
        cid = w.register_channel("cormorant/test/sensor/pressure", "json", sid)
        for i in range(n):
            msg = PressureSample(stamp=i * 0.01, forces_n=(1.0, 2.0, 3.0, float(i)), seq=i)
            w.add_message(cid, log_time=i * 10_000_000, data=encode(msg), publish_time=i)
        w.finish()


@pytest.fixture(scope="module")
def door(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("trials")
    write_mcap(tmp / "t-0001.mcap", 500)
    idx = TrialIndex(tmp)
    idx.begin("t-0001", 100.0, "t-0001.mcap", profile="uaav", scenario="uaav-nominal")
    idx.finish(
        "t-0001", 130.0, "released", {"clamp_time_s": 5.2}, (tmp / "t-0001.mcap").stat().st_size, {}
    )
    zport = free_port()
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(
            port=free_port(),
            operator_token=OP,
            viewer_token=VIEW,
            viser_enabled=False,
            command_timeout_s=1.0,
        ),
        record=RecordConfig(directory=tmp),
    )
    bus = Bus(listen_config(zport), dock="test")
    peer = Bus(connect_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    responder = Responder(peer, {"release": "release is not allowed in approach"})
    client = httpx.Client(base_url=node.url, timeout=5.0)
    d = {"node": node, "peer": peer, "client": client, "responder": responder, "dir": tmp}
    yield d
    client.close()
    d["responder"].close()
    node.close()
    peer.close()
    bus.close()


def op(name: str = "alice") -> dict[str, str]:
    return {"Authorization": f"Bearer {OP}", "X-Operator": name}


VIEWER = {"Authorization": f"Bearer {VIEW}"}


def test_viewing_needs_a_token_and_control_needs_an_operator(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    assert c.get("/api/health").status_code == 401
    assert c.get("/api/health", headers={"Authorization": "Bearer nope"}).status_code == 401
    assert c.get("/api/health", headers=VIEWER).status_code == 200
    assert c.get("/api/state", headers=op()).status_code == 200
    r = c.post("/api/clamp", json={"action": "open"})
    assert r.status_code == 401 and "operator" in r.json()["detail"]
    r = c.post("/api/clamp", json={"action": "open"}, headers=VIEWER)
    assert r.status_code == 403
    r = c.post("/api/estop", headers=VIEWER)
    assert r.status_code == 403
    r = c.post("/api/clamp", json={"action": "open"}, headers=op())
    assert r.status_code == 200, r.text
    assert r.json()["accepted"] is True and r.json()["state"] == "approach"
    got = door["responder"].received[-1]
    assert got.command == "open" and got.operator == "alice"


def test_refusal_by_the_chart_is_409_with_its_reason(door: dict[str, Any]) -> None:
    r = door["client"].post("/api/release", headers=op())
    assert r.status_code == 409
    assert r.json()["detail"] == "release is not allowed in approach"


def test_bad_bodies_are_422_with_the_reason(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    r = c.post("/api/clamp", json={"action": "crush"}, headers=op())
    assert r.status_code == 422 and "action" in r.json()["detail"]
    r = c.post("/api/clamp", json={"action": "close", "target_gap_m": -0.1}, headers=op())
    assert r.status_code == 422 and "target_gap_m" in r.json()["detail"]
    r = c.post(
        "/api/clamp", content=b"{not json", headers={**op(), "Content-Type": "application/json"}
    )
    assert r.status_code == 422
    r = c.post("/api/clamp", json={"action": "open", "target_gap_m": 0.1}, headers=op())
    assert r.status_code == 422 and "target_gap_m" in r.json()["detail"]
    r = c.post("/api/clamp", json={"action": "close", "target_gap_m": 0.12}, headers=op())
    assert r.status_code == 200
    assert door["responder"].received[-1].target_gap_m == pytest.approx(0.12)
    r = c.post("/api/clamp", json={"action": "open"}, headers={**op(), "X-Operator": "<script>"})
    assert r.status_code == 422


def test_one_operator_holds_the_lease_and_others_see_who(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    c.delete("/api/lease", headers=op("alice"))
    assert c.post("/api/reset", headers=op("carol")).status_code == 200
    lease = c.get("/api/lease", headers=VIEWER).json()
    assert lease["holder"] == "carol"
    r = c.post("/api/clamp", json={"action": "stop"}, headers=op("dave"))
    assert r.status_code == 409 and "carol" in r.json()["detail"]
    # e-stop is never gated by the lease
    assert c.post("/api/estop", headers=op("dave")).status_code == 200
    assert c.get("/api/state", headers=VIEWER).json()["lease"]["holder"] == "carol"
    assert c.post("/api/lease", json={"force": True}, headers=op("dave")).json()["holder"] == "dave"
    c.delete("/api/lease", headers=op("dave"))
    assert c.get("/api/lease", headers=VIEWER).json()["holder"] is None


def test_no_service_answering_is_503(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    door["responder"].close()
    try:
        r = c.post("/api/abort", headers=op("erin"))
        assert r.status_code == 503 and "no statechart service answered" in r.json()["detail"]
    finally:
        door["responder"] = Responder(
            door["peer"], {"release": "release is not allowed in approach"}
        )
        c.delete("/api/lease", headers=op("erin"))


def test_trials_and_log_download_with_range(door: dict[str, Any], tmp_path: Path) -> None:
    c: httpx.Client = door["client"]
    trials = c.get("/api/trials", headers=VIEWER).json()
    assert [t["id"] for t in trials] == ["t-0001"]
    one = c.get("/api/trials/t-0001", headers=VIEWER).json()
    assert one["outcome"] == "released" and one["timings"]["clamp_time_s"] == 5.2
    assert c.get("/api/trials/t-9999", headers=VIEWER).status_code == 404
    assert c.get("/api/trials/bad$id", headers=VIEWER).status_code == 422
    assert c.get("/api/trials/t-0001/log").status_code == 401

    r = c.get("/api/trials/t-0001/log", headers=VIEWER)
    assert r.status_code == 200 and r.headers["accept-ranges"] == "bytes"
    out = tmp_path / "down.mcap"
    out.write_bytes(r.content)
    with out.open("rb") as f:
        msgs = list(make_reader(f).iter_messages())
    assert len(msgs) == 500
    assert json.loads(msgs[-1][2].data)["forces_n"][3] == 499.0

    size = len(r.content)
    part = c.get("/api/trials/t-0001/log", headers={**VIEWER, "Range": "bytes=0-99"})
    assert part.status_code == 206 and part.content == r.content[:100]
    assert part.headers["content-range"] == f"bytes 0-99/{size}"
    tail = c.get("/api/trials/t-0001/log", headers={**VIEWER, "Range": "bytes=-64"})
    assert tail.status_code == 206 and tail.content == r.content[-64:]
    # resume a download from the middle: the two parts make the whole file
    mid = c.get("/api/trials/t-0001/log", headers={**VIEWER, "Range": f"bytes={size // 2}-"})
    first = c.get("/api/trials/t-0001/log", headers={**VIEWER, "Range": f"bytes=0-{size // 2 - 1}"})
    assert first.content + mid.content == r.content
    bad = c.get("/api/trials/t-0001/log", headers={**VIEWER, "Range": f"bytes={size + 10}-"})
    assert bad.status_code == 416


def test_config_is_redacted_and_cors_is_closed(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    r = c.get("/api/config", headers=VIEWER)
    assert r.status_code == 200
    assert OP not in r.text and VIEW not in r.text
    assert r.json()["dashboard"]["operator_token"] == "**********"
    assert r.json()["dock"] == "test"
    pre = c.options(
        "/api/clamp",
        headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"},
    )
    assert "access-control-allow-origin" not in {k.lower() for k in pre.headers}
    r = c.get("/api/health", headers={**VIEWER, "Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in {k.lower() for k in r.headers}


def test_state_and_health_come_from_the_bus(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    peer: Bus = door["peer"]
    tok = peer.declare_alive("pressure")
    stop = threading.Event()

    def pump() -> None:
        i = 0
        while not stop.is_set():
            peer.publish("sensor/pressure", PressureSample(stamp=i * 0.01, forces_n=(1, 1, 1, 1)))
            i += 1
            time.sleep(0.01)

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    try:
        st = StateMsg(
            stamp=1.0, profile="uaav", active=["root", "locked"], leaf="locked", since=1.0
        )
        assert (
            wait_for(
                lambda: (
                    peer.publish("state", st),
                    c.get("/api/state", headers=VIEWER).json()["state"],
                )[1]
            )["leaf"]
            == "locked"
        )
        h = wait_for(
            lambda: (lambda j: j if j["drivers"]["pressure"]["status"] == "alive" else None)(
                c.get("/api/health", headers=VIEWER).json()
            )
        )
        assert h is not None, "pressure never reported alive"
        assert h["streams"]["pressure"]["status"] == "live"
        assert h["drivers"]["stereo"]["status"] == "unknown"
        assert h["recorder"]["trials"] == 1
        # a malformed message is counted, visible in health
        peer.session.put(peer.keys.pressure, b'{"stamp": "x"}')
        h = wait_for(
            lambda: (lambda j: j if j["bus"]["rejections"] else None)(
                c.get("/api/health", headers=VIEWER).json()
            )
        )
        assert h and h["bus"]["rejections"][peer.keys.pressure]["count"] >= 1
        # the pressure stops: its mark goes stale after the charts' freshness deadline, not
        # after the dashboard's own 2 s
        stop.set()
        t.join()
        stale_after = c.get("/api/meta", headers=VIEWER).json()["stale_after_s"]
        h = wait_for(
            lambda: (lambda j: j if j["streams"]["pressure"]["status"] == "stale" else None)(
                c.get("/api/health", headers=VIEWER).json()
            )
        )
        assert h is not None and h["streams"]["pressure"]["age_s"] >= stale_after["pressure"]
        assert h["streams"]["pressure"]["stale_after_s"] == stale_after["pressure"]
    finally:
        stop.set()
        t.join()
        tok.undeclare()
    # the token goes away: the driver is reported lost
    h = wait_for(
        lambda: (lambda j: j if j["drivers"]["pressure"]["status"] == "lost" else None)(
            c.get("/api/health", headers=VIEWER).json()
        )
    )
    assert h is not None


def test_the_marks_read_the_freshness_deadlines_of_the_charts() -> None:
    s = Settings(freshness={"deadline_s": {"gear": 1.5}})
    marks = stale_after_s(s)
    table = deadlines(s)
    for stream in ("pressure", "tactile", "gear", "marker", "clamp", "nav"):
        assert marks[stream] == table[stream].deadline_s
    assert marks["gear"] == 1.5 and marks["image"] == table["stereo"].deadline_s
    assert marks["state"] == s.dashboard.stale_s  # no rate-derived deadline: the door's own


def test_tokens_never_reach_the_logs(
    door: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    c: httpx.Client = door["client"]
    with caplog.at_level(logging.DEBUG):
        c.post("/api/login", json={"token": OP})
        c.post("/api/clamp", json={"action": "open"}, headers=op("frank"))
        c.post("/api/release", headers=op("frank"))
        c.get("/api/health", headers={"Authorization": "Bearer wrong-token-777"})
        c.delete("/api/lease", headers=op("frank"))
    # the service side's records (the test's own HTTP client logs what it sends; not ours)
    ours = [r for r in caplog.records if r.name.startswith(("cormorant", "uvicorn", "fastapi"))]
    assert ours, "the door logged nothing at all; the check would be empty"
    text = "\n".join(r.getMessage() for r in ours)
    for secret in (OP, VIEW, "wrong-token-777"):
        assert secret not in text


def test_login_cookie_opens_viewing_but_not_control(door: dict[str, Any]) -> None:
    with httpx.Client(base_url=door["node"].url, timeout=5.0) as c:
        assert c.post("/api/login", json={"token": "nope"}).status_code == 401
        r = c.post("/api/login", json={"token": OP})
        assert r.status_code == 200 and r.json()["role"] == "operator"
        assert "httponly" in r.headers["set-cookie"].lower()
        assert "samesite=strict" in r.headers["set-cookie"].lower()
        assert OP not in r.headers["set-cookie"]  # a session id, never the token itself
        assert c.get("/api/health").status_code == 200  # the cookie is enough to look
        assert c.post("/api/estop").status_code == 401  # but control needs the header


def test_openapi_lists_the_api(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    assert c.get("/docs").status_code == 200
    paths = c.get("/openapi.json").json()["paths"]
    for p in (
        "/api/health",
        "/api/state",
        "/api/clamp",
        "/api/estop",
        "/api/reset",
        "/api/trials",
        "/api/trials/{trial_id}",
        "/api/trials/{trial_id}/log",
        "/api/config",
    ):
        assert p in paths, p


def test_without_an_operator_token_control_is_off(zport: int, tmp_path: Path) -> None:
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(port=free_port(), viser_enabled=False),
        record=RecordConfig(directory=tmp_path),
    )
    bus = Bus(listen_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    try:
        with httpx.Client(base_url=node.url) as c:
            assert c.get("/api/health").status_code == 200  # viewing open without a viewer token
            r = c.post("/api/estop", headers={"Authorization": "Bearer anything"})
            assert r.status_code == 403 and "no operator token" in r.json()["detail"]
            assert r.json()["type"] == "urn:cormorant:problem:control-disabled"
            assert c.get("/api/trials").json() == []
    finally:
        node.close()
        bus.close()


def test_port_in_use_is_a_one_line_error(zport: int, tmp_path: Path) -> None:
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    port = s.getsockname()[1]
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(port=port, viser_enabled=False),
        record=RecordConfig(directory=tmp_path),
    )
    bus = Bus(listen_config(zport), dock="test")
    try:
        node = DashboardNode(bus, settings, WallClock())
        with pytest.raises(RuntimeError, match="cannot serve the dashboard"):
            node.start()
    finally:
        bus.close()
        s.close()


def test_a_damaged_trial_index_is_503_not_500(zport: int, tmp_path: Path) -> None:
    (tmp_path / "index.sqlite").write_bytes(b"this is not a database" * 100)
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(port=free_port(), viser_enabled=False),
        record=RecordConfig(directory=tmp_path),
    )
    bus = Bus(listen_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    try:
        with httpx.Client(base_url=node.url) as c:
            r = c.get("/api/trials")
            assert r.status_code == 503 and "trial index cannot be read" in r.json()["detail"]
            assert c.get("/api/trials/t-1/log").status_code == 503
            assert c.get("/api/health").json()["recorder"]["trials"] is None
    finally:
        node.close()
        bus.close()


def test_an_unknown_field_in_a_control_body_is_refused_by_name(door: dict[str, Any]) -> None:
    """A misspelt target must never be read as a plain close that shuts the jaws fully."""
    c: httpx.Client = door["client"]
    before = len(door["responder"].received)
    r = c.post("/api/clamp", json={"action": "close", "target": "far"}, headers=op())
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"] == "urn:cormorant:problem:invalid-request"
    assert "target" in body["detail"] and body["errors"][0]["loc"][-1] == "target"
    r = c.post("/api/lease", json={"force": True, "forse": True}, headers=op())
    assert r.status_code == 422 and "forse" in r.json()["detail"]
    assert len(door["responder"].received) == before  # nothing reached the statechart


def test_every_error_is_a_problem_document_and_409s_differ(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    with httpx.Client(base_url=door["node"].url, timeout=5.0) as fresh:  # no cookie
        unauthenticated = fresh.get("/api/health")
    answers = {
        "unauthenticated": unauthenticated,
        "forbidden": c.post("/api/estop", headers=VIEWER),
        "chart-refused": c.post("/api/release", headers=op("gina")),
        "not-found": c.get("/api/trials/t-9999", headers=VIEWER),
        "invalid-request": c.get("/api/trials/bad$id", headers=VIEWER),
    }
    c.post("/api/lease", json={"force": True}, headers=op("gina"))
    answers["lease-held"] = c.post("/api/clamp", json={"action": "stop"}, headers=op("hal"))
    c.delete("/api/lease", headers=op("gina"))
    route_missing = c.get("/api/nothing-here", headers=VIEWER)
    for name, r in answers.items():
        assert r.headers["content-type"] == "application/problem+json", (name, r.text)
        p = r.json()
        assert p["type"] == f"urn:cormorant:problem:{name}", (name, p)
        assert p["status"] == r.status_code and p["title"] and p["detail"], p
    assert answers["unauthenticated"].headers["www-authenticate"] == "Bearer"
    assert answers["lease-held"].status_code == answers["chart-refused"].status_code == 409
    assert "gina" in answers["lease-held"].json()["detail"]
    assert route_missing.status_code == 404 and route_missing.json()["type"] == "about:blank"
    assert route_missing.json()["title"] == "Not Found"


def test_probes_are_open_and_say_nothing_more(door: dict[str, Any]) -> None:
    c: httpx.Client = door["client"]
    assert c.get("/healthz").json() == {"status": "up"}
    r = c.get("/readyz")  # no service token on this bus: not ready, and why
    assert r.status_code == 503 and r.json()["type"] == "urn:cormorant:problem:not-ready"
    assert "service" in r.json()["detail"]
    tok = door["peer"].declare_alive("service")
    try:
        r = wait_for(lambda: (lambda x: x if x.status_code == 200 else None)(c.get("/readyz")))
        assert r is not None and r.json() == {"status": "ready"}
    finally:
        tok.undeclare()


def test_the_schema_names_the_package_version_and_every_status(door: dict[str, Any]) -> None:
    from importlib.metadata import version

    schema = door["client"].get("/openapi.json").json()
    assert schema["info"]["version"] == version("cormorant")
    clamp = schema["paths"]["/api/clamp"]["post"]["responses"]
    assert {"200", "401", "403", "409", "422", "503"} <= set(clamp)
    assert list(clamp["409"]["content"]) == ["application/problem+json"]
    trial = schema["paths"]["/api/trials/{trial_id}"]["get"]
    assert trial["parameters"][0]["schema"]["pattern"] == TRIAL_ID_PATTERN
    assert "HTTPValidationError" not in schema["components"]["schemas"]
    assert "security" not in schema["paths"]["/healthz"]["get"]


def test_https_with_a_certificate_and_the_cookie_is_then_secure(zport: int, tmp_path: Path) -> None:
    make_pki(tmp_path, "test-ca", ["dashboard"])
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(
            port=free_port(),
            operator_token=OP,
            viser_enabled=False,
            tls_certificate=tmp_path / "dashboard.pem",
            tls_private_key=tmp_path / "dashboard.key",
        ),
        record=RecordConfig(directory=tmp_path),
    )
    bus = Bus(listen_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    try:
        assert node.url.startswith("https://")
        trust = ssl.create_default_context(cafile=str(tmp_path / "test-ca.pem"))
        with httpx.Client(base_url=node.url, verify=trust) as c:
            assert c.get("/healthz").json() == {"status": "up"}
            r = c.post("/api/login", json={"token": OP})
            assert r.status_code == 200
            assert "secure" in r.headers["set-cookie"].lower()
        with pytest.raises(httpx.HTTPError):  # plain HTTP on the HTTPS port gets no answer
            httpx.get(node.url.replace("https://", "http://") + "/healthz", timeout=3)
    finally:
        node.close()
        bus.close()


def test_the_cookie_is_not_secure_over_plain_http(door: dict[str, Any]) -> None:
    with httpx.Client(base_url=door["node"].url, timeout=5.0) as c:
        r = c.post("/api/login", json={"token": VIEW})
        assert r.status_code == 200 and "secure" not in r.headers["set-cookie"].lower()
