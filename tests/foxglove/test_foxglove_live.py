"""The live Foxglove node, spoken to as Foxglove does: the Foxglove WebSocket protocol, directly on
loopback and through the dashboard's proxy under a viewer's session."""

from __future__ import annotations

import base64
import json
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, FoxgloveConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.foxglove.node import FoxgloveNode
from cormorant.msgs.types import ClampStatus, PressureSample
from websockets.exceptions import InvalidStatus
from websockets.sync.client import ClientConnection, connect

from tests.conftest import free_port, validate_foxglove
from tests.record.test_record import PFX, _pair

SUBPROTOCOL = "foxglove.sdk.v1"
VIEW = "viewer-tok-77"


@dataclass
class _Schema:
    name: str
    encoding: str
    data: bytes


class ProtocolClient:
    """The client side of the Foxglove WebSocket protocol: reads ``serverInfo`` and
    ``advertise``, subscribes to topics, collects ``messageData`` (binary opcode 0x01)."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        self.channels: dict[int, dict[str, Any]] = {}
        self.server_info: dict[str, Any] | None = None
        self.subs: dict[int, int] = {}  # subscription id -> channel id
        self.got: dict[str, list[bytes]] = {}
        self.status: list[dict[str, Any]] = []
        self.asked: dict[int, tuple[int, float]] = {}  # channel id -> (subscription id, when)
        self.heard: set[int] = set()  # subscription ids that delivered

    def _subscribe(self, cids: list[int]) -> None:
        new = []
        for cid in cids:
            sid = max(self.subs, default=0) + 1
            self.subs[sid] = cid
            self.asked[cid] = (sid, time.monotonic())
            new.append({"id": sid, "channelId": cid})
        if new:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def _retry(self) -> None:
        """A subscription that raced the channel's registration in the server is dropped (the
        server logs "unknown channel"): ask again for channels silent for a second."""
        now = time.monotonic()
        heard = {self.subs[s] for s in self.heard}
        again = [c for c, (_, t) in self.asked.items() if c not in heard and now - t > 1.0]
        if again:
            old = [self.asked[c][0] for c in again]
            self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": old}))
            self._subscribe(again)

    def pump(self, until: Any, timeout: float = 15.0, subscribe: tuple[str, ...] = ()) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if until():
                return True
            self._retry()
            try:
                frame = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    self.server_info = msg
                elif msg["op"] == "status":
                    self.status.append(msg)
                elif msg["op"] == "advertise":
                    mine = []
                    for ch in msg["channels"]:
                        self.channels[ch["id"]] = ch
                        if ch["topic"].split("/", 2)[2] in subscribe:
                            mine.append(ch["id"])
                    self._subscribe(mine)
                continue
            assert frame[0] == 0x01, f"unexpected binary opcode {frame[0]}"
            sid, _ts = struct.unpack_from("<IQ", frame, 1)
            self.heard.add(sid)
            topic = self.channels[self.subs[sid]]["topic"]
            self.got.setdefault(topic.split("/", 2)[2], []).append(frame[13:])
        return until()

    def schema(self, suffix: str) -> _Schema:
        ch = next(c for c in self.channels.values() if c["topic"].endswith("/" + suffix))
        data = ch["schema"]
        raw = base64.b64decode(data) if ch["schemaEncoding"] == "protobuf" else data.encode()
        return _Schema(ch["schemaName"], ch["schemaEncoding"], raw)


def _settings(port: int, dash_port: int = 0) -> Settings:
    return Settings(
        dock="test",
        foxglove=FoxgloveConfig(enabled=True, port=port, calibration_period_s=0.5),
        record=RecordConfig(preroll_s=0.0),
        dashboard=DashboardConfig(
            port=dash_port or free_port(), viser_enabled=False, viewer_token=VIEW
        ),
    )


@pytest.fixture
def live(bus_pair: tuple[Bus, Bus]) -> Iterator[dict[str, Any]]:
    a, b = bus_pair
    settings = _settings(free_port())
    node = FoxgloveNode(b, settings, WallClock())
    node.start()
    stop = threading.Event()

    def traffic() -> None:
        i = 0
        while not stop.is_set():
            a.publish(
                "sensor/pressure", PressureSample(stamp=time.time(), forces_n=(i, 0, 0, 0), seq=i)
            )
            if i % 10 == 0:
                a.publish(
                    "actuator/clamp/status",
                    ClampStatus(stamp=time.time(), gap_m=0.3 - (i % 100) * 1e-3),
                )
                a.publish_stereo(_pair(i // 10))
            i += 1
            time.sleep(0.01)

    t = threading.Thread(target=traffic, daemon=True)
    t.start()
    try:
        yield {"a": a, "b": b, "node": node, "settings": settings}
    finally:
        stop.set()
        t.join(5)
        node.close()


WANT = (
    "sensor/pressure",
    "sensor/stereo/left",
    "foxglove/camera_left/calibration",
    "foxglove/scene",
)


def _check(client: ProtocolClient) -> None:
    assert client.pump(lambda: all(client.got.get(s) for s in WANT), subscribe=WANT), (
        sorted(client.got),
        sorted(c["topic"] for c in client.channels.values()),
    )
    assert client.server_info is not None and client.server_info["name"] == "Cormorant test"
    sample = json.loads(client.got["sensor/pressure"][-1])
    PressureSample.model_validate(sample)
    for suffix in WANT[1:]:
        for data in client.got[suffix][:3]:
            validate_foxglove(client.schema(suffix), data)
    topics = {c["topic"] for c in client.channels.values()}
    assert f"{PFX}/sensor/pressure" in topics and f"{PFX}/foxglove/tf" in topics


def test_a_protocol_client_subscribes_and_receives_on_loopback(live: dict[str, Any]) -> None:
    port = live["node"].port
    with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None) as ws:  # type: ignore[list-item]
        assert ws.subprotocol == SUBPROTOCOL
        _check(ProtocolClient(ws))


def test_viewers_reach_it_through_the_dashboard_under_their_session(live: dict[str, Any]) -> None:
    settings = live["settings"]
    door = DashboardNode(live["b"], settings, WallClock())
    door.start()
    try:
        ws_url = f"ws://127.0.0.1:{door.port}/foxglove"
        # no session: refused before anything is proxied
        with pytest.raises(InvalidStatus) as refused:
            connect(ws_url, subprotocols=[SUBPROTOCOL], open_timeout=5)  # type: ignore[list-item]
        assert refused.value.response.status_code == 403
        login = httpx.post(f"{door.url}/api/login", json={"token": VIEW}, timeout=5)
        assert login.status_code == 200
        cookie = "; ".join(f"{k}={v}" for k, v in login.cookies.items())
        with connect(
            ws_url,
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            additional_headers={"Cookie": cookie},
            max_size=None,
        ) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            _check(ProtocolClient(ws))
    finally:
        door.close()
