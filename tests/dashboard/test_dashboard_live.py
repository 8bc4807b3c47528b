"""The live WebSocket and the proxied 3D scene, through a real uvicorn server and a real bus."""

from __future__ import annotations

import base64
import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import websocket  # websocket-client
from cormorant.bus.session import Bus
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.dashboard.auth import Lease
from cormorant.dashboard.context import stream_status
from cormorant.dashboard.hub import Item
from cormorant.dashboard.live import thin
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import (
    Event,
    MarkerResult,
    PressureSample,
    StateMsg,
    TactileEvent,
    TactileResult,
)

from tests.conftest import connect_config, free_port, listen_config

VIEW = "view-live-77"


def make_door(tmp: Path, zport: int, **dash: Any) -> tuple[Bus, Bus, DashboardNode]:
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(
            port=free_port(), viewer_token=VIEW, viser_port=free_port(), **dash
        ),
        record=RecordConfig(directory=tmp),
    )
    bus = Bus(listen_config(zport), dock="test")
    peer = Bus(connect_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    return bus, peer, node


@pytest.fixture
def door(tmp_path: Path, zport: int) -> Iterator[tuple[Bus, DashboardNode]]:
    bus, peer, node = make_door(tmp_path, zport, viser_enabled=False)
    yield peer, node
    node.close()
    peer.close()
    bus.close()


def ws_url(node: DashboardNode, path: str = "/api/live") -> str:
    return node.url.replace("http://", "ws://") + path


def connect(node: DashboardNode, **kw: Any) -> websocket.WebSocket:
    return websocket.create_connection(
        ws_url(node), header=[f"Authorization: Bearer {VIEW}"], timeout=5, **kw
    )


def frames(ws: websocket.WebSocket, seconds: float) -> list[dict[str, Any]]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            out.append(json.loads(ws.recv()))
        except websocket.WebSocketTimeoutException:
            break
    return out


def until(ws: websocket.WebSocket, pred: Any, seconds: float = 5.0) -> dict[str, Any] | None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        f = json.loads(ws.recv())
        if pred(f):
            return f
    return None


def test_viewing_the_live_stream_needs_a_token(door: tuple[Bus, DashboardNode]) -> None:
    _, node = door
    with pytest.raises(websocket.WebSocketBadStatusException) as exc:
        websocket.create_connection(ws_url(node), timeout=5)
    assert exc.value.status_code == 403  # the handshake is refused before any frame
    with pytest.raises(websocket.WebSocketBadStatusException):
        websocket.create_connection(ws_url(node), header=["Authorization: Bearer nope"], timeout=5)
    connect(node).close()


def test_late_joiner_gets_state_and_events_at_once(door: tuple[Bus, DashboardNode]) -> None:
    peer, node = door
    st = StateMsg(stamp=2.0, profile="uaav", active=["root", "locked"], leaf="locked", since=2.0)
    ev = Event(stamp=2.0, kind="transition", name="clamped", source="clamping", target="locked")

    def heard() -> bool:
        return node.hub is not None and node.hub.latest("event") is not None

    end = time.monotonic() + 5
    while time.monotonic() < end and not heard():
        peer.publish("state", st)
        peer.publish("event", ev)
        time.sleep(0.1)
    assert heard()
    ws = connect(node)
    first = json.loads(ws.recv())  # the very first frame
    assert first["state"]["leaf"] == "locked"
    assert first["event"][-1]["name"] == "clamped"
    # a change is pushed; an unchanged state is not repeated
    rel = StateMsg(stamp=3.0, profile="uaav", active=["root", "release"], leaf="release", since=3.0)
    peer.publish("state", rel)
    f = until(ws, lambda f: "state" in f)
    assert f is not None and f["state"]["leaf"] == "release"
    # the service republishes its state every second: an unchanged state is not sent again
    for _ in range(3):
        rel.stamp += 1.0
        peer.publish("state", rel)
        time.sleep(0.1)
    later = frames(ws, 0.6)
    assert node.hub is not None and node.hub.latest("state").msg.stamp == rel.stamp
    assert all("state" not in f for f in later)
    ws.close()


def pump_pressure(peer: Bus, stop: threading.Event, sent: list[int]) -> None:
    i = 0
    while not stop.is_set():
        peer.publish(
            "sensor/pressure", PressureSample(stamp=i * 0.005, forces_n=(1, 2, 3, 4), seq=i)
        )
        i += 1
        sent[0] = i
        time.sleep(0.005)


def test_pressure_is_thinned_per_client(door: tuple[Bus, DashboardNode]) -> None:
    peer, node = door
    fast = connect(node)
    slow = connect(node)
    slow.send(json.dumps({"rates": {"pressure_hz": 5}}))
    stop, sent = threading.Event(), [0]
    t = threading.Thread(target=pump_pressure, args=(peer, stop, sent), daemon=True)
    t.start()
    got: dict[str, list[int]] = {"fast": [], "slow": []}

    def read(name: str, ws: websocket.WebSocket) -> None:
        for f in frames(ws, 2.0):
            got[name] += [p["seq"] for p in f.get("pressure", [])]

    readers = [threading.Thread(target=read, args=a) for a in (("fast", fast), ("slow", slow))]
    for r in readers:
        r.start()
    for r in readers:
        r.join()
    stop.set()
    t.join()
    fast.close()
    slow.close()
    assert sent[0] > 100
    assert 0 < len(got["slow"]) < len(got["fast"]) < sent[0]
    assert got["fast"] == sorted(got["fast"]), "samples arrive in order"


def test_tactile_events_are_never_thinned_away(door: tuple[Bus, DashboardNode]) -> None:
    peer, node = door
    ws = connect(node)
    ws.send(json.dumps({"rates": {"pressure_hz": 1}}))
    time.sleep(0.3)
    for i in range(200):
        events = [TactileEvent(t=i * 0.005, type="contact")] if i == 137 else []
        peer.publish(
            "perception/tactile",
            TactileResult(stamp=i * 0.005, state="contact", total_n=5.0, events=events),
        )
        time.sleep(0.002)
    seen = []
    for f in frames(ws, 1.5):
        seen += f.get("tactile", [])
    ws.close()
    assert any(t["events"] and t["events"][0]["type"] == "contact" for t in seen)
    assert len(seen) < 50


def stereo(seed: int, w: int = 640, h: int = 480) -> StereoPair:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)  # noise: a large JPEG
    return StereoPair(stamp=float(seed), left=img, right=img, seq=seed)


def test_images_reach_clients_as_jpeg(door: tuple[Bus, DashboardNode]) -> None:
    import cv2

    peer, node = door
    ws = connect(node)
    f = None
    for i in range(40):
        peer.publish_stereo(stereo(i, 320, 240))
        time.sleep(0.05)
        ws.settimeout(0.05)
        try:
            fr = json.loads(ws.recv())
        except websocket.WebSocketTimeoutException:
            continue
        if "image" in fr:
            f = fr
            break
    ws.close()
    assert f is not None, "no image frame"
    img = cv2.imdecode(np.frombuffer(base64.b64decode(f["image"]["jpeg_b64"]), np.uint8), 1)
    assert img.shape == (240, 320, 3) and f["image"]["width"] == 320
    r = httpx.get(node.url + "/api/stream/left.jpg", headers={"Authorization": f"Bearer {VIEW}"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"


def test_envelope_follows_the_marker(door: tuple[Bus, DashboardNode]) -> None:
    peer, node = door
    ws = connect(node)
    m = MarkerResult(
        stamp=1.0,
        detected=True,
        fitness=0.8,
        position_m=(0.01, 0.0, 0.5),
        quaternion_xyzw=(0.0, 0.0, 0.0, 1.0),
    )
    f = None
    for _ in range(30):
        peer.publish("perception/marker", m)
        ws.settimeout(0.2)
        try:
            fr = json.loads(ws.recv())
        except websocket.WebSocketTimeoutException:
            continue
        if "envelope" in fr:
            f = fr
            break
    ws.close()
    assert f is not None
    env = f["envelope"]
    assert env["profile"] == "auv" and env["go"] is True, env
    assert [r["ok"] for r in env["rows"]] == [True, True, True, True]


def test_a_stalled_client_is_dropped_and_others_keep_flowing(tmp_path: Path, zport: int) -> None:
    bus, peer, node = make_door(
        tmp_path,
        zport,
        viser_enabled=False,
        send_timeout_s=0.5,
        image_hz=30.0,
        image_width_px=640,
        live_tick_hz=30.0,
    )
    try:
        # a client that completes the handshake and then never reads, with a tiny receive buffer
        raw = socket.socket()
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        raw.connect(("127.0.0.1", node.port))
        key = base64.b64encode(b"0123456789abcdef").decode()
        raw.sendall(
            (
                f"GET /api/live HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                f"Authorization: Bearer {VIEW}\r\n\r\n"
            ).encode()
        )
        assert b"101" in raw.recv(200)
        good = connect(node)
        good_frames = 0
        end = time.monotonic() + 15
        i = 0
        while time.monotonic() < end and node.app.state.dropped_clients == 0:
            peer.publish_stereo(stereo(i))
            i += 1
            good.settimeout(0.05)
            try:
                while True:
                    good.recv()
                    good_frames += 1
            except websocket.WebSocketTimeoutException:
                pass
        assert node.app.state.dropped_clients == 1, "the stalled client was never dropped"
        before = good_frames
        for j in range(10):
            peer.publish_stereo(stereo(i + j))
            time.sleep(0.03)
        after = until(good, lambda f: True)  # the next frame, however slow the machine
        assert before > 0 and after, "the good client stopped receiving"
        good.close()
        raw.close()
    finally:
        node.close()
        peer.close()
        bus.close()


def test_viser_is_behind_the_door(tmp_path: Path, zport: int) -> None:
    import viser

    bus, peer, node = make_door(tmp_path, zport, viser_enabled=True)
    try:
        assert node.scene is not None
        with httpx.Client(base_url=node.url) as c:
            assert c.get("/viser/").status_code == 401
            assert c.post("/api/login", json={"token": VIEW}).status_code == 200
            r = c.get("/viser/")
            assert r.status_code == 200 and "Viser" in r.text
            cookie = c.cookies.get("cormorant_token")
        proto = f"viser-v{viser.__version__}"
        with pytest.raises(websocket.WebSocketBadStatusException):
            websocket.create_connection(ws_url(node, "/viser"), subprotocols=[proto], timeout=5)
        ws = websocket.create_connection(
            ws_url(node, "/viser"),
            subprotocols=[proto],
            cookie=f"cormorant_token={cookie}",
            timeout=5,
        )
        op, data = ws.recv_data()
        assert op == websocket.ABNF.OPCODE_BINARY and len(data) > 0
        ws.close()
        # viser itself listens on loopback only
        host = node.scene.server._websock_server._host  # noqa: SLF001 - the bind address
        assert host == "127.0.0.1"
    finally:
        node.close()
        peer.close()
        bus.close()


def test_thinning_keeps_marked_items_and_spacing() -> None:
    items = [Item(i, i * 0.01, "{}", None, keep=(i == 33)) for i in range(100)]
    kept, last = thin(items, 10.0, None)
    seqs = [i.seq for i in kept]
    assert 33 in seqs
    unmarked = [i.t for i in kept if not i.keep]
    assert all(b - a >= 0.0999 for a, b in zip(unmarked, unmarked[1:], strict=False))
    assert last == kept[-1].t
    assert thin(items, 0.0, None)[0] == [items[33]]


def test_lease_lapses_on_the_clock() -> None:
    clock = VirtualClock(100.0)
    lease = Lease(clock, 30.0)
    assert lease.acquire("alice") == (True, "")
    ok, why = lease.acquire("bob")
    assert not ok and "alice" in why
    clock.advance(29.0)
    assert not lease.acquire("bob")[0]
    assert lease.acquire("alice")[0]  # renewed
    clock.advance(30.5)
    assert lease.holder() == (None, None)
    assert lease.acquire("bob")[0]
    assert not lease.release("alice") and lease.release("bob")


def test_stream_status_marks() -> None:
    assert stream_status(None, 2, 5) == "never"
    assert stream_status(0.5, 2, 5) == "live"
    assert stream_status(2.0, 2, 5) == "stale"
    assert stream_status(7.0, 2, 5) == "offline"
