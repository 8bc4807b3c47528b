"""The bus under garbage: an outside process publishes malformed, oversized and wrong-schema
payloads on every key the running station subscribes to (each node says which, in its bus
report), a bounded count chosen by hypothesis. No node's process dies, every payload is counted
as a rejection by every process that subscribes to its key, the counts reach ``/api/health``,
and the streams still flow. (Their rates under garbage are measured by ``bench/bus_garbage.py``.)
"""

from __future__ import annotations

import json
import threading
import time
import urllib.request
from collections import Counter
from collections.abc import Iterator

import pytest
import zenoh
from cormorant.bus.report import BusReports
from cormorant.bus.session import Bus
from cormorant.msgs.types import Event, NodesStatus, PressureSample, StateMsg

from tests.conftest import Demo, connect_config, wait_for
from tests.garbage import QUERY_KEYS, draw

PREFIX = "cormorant/dock1/"
#: receivers that do not decode every sample as it comes, so cannot count each one: the
#: recorder (it records the raw bytes of every key, garbage included) and the dashboard's image
#: (decoded, and a bad pair counted, only when someone asks for the picture)
#: (the stereo driver answers queries on its calibration's key, it does not subscribe to it)
NOT_COUNTED = {
    ("dashboard", PREFIX + "sensor/stereo"),
    ("stereo", PREFIX + "sensor/stereo/calibration"),
}
EXAMPLES = 120


class Station:
    def __init__(self, demo: Demo, bus: Bus, reports: BusReports) -> None:
        self.demo, self.bus, self.reports = demo, bus, reports
        self.lock = threading.Lock()
        self.nodes: list[NodesStatus] = []
        self.events: list[tuple[float, Event]] = []
        self.pressure: list[float] = []
        self.states: list[float] = []


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    demo = Demo(tmp_path_factory.mktemp("garbage"))
    bus = Bus(connect_config(demo.zport), dock="dock1")
    reports = BusReports(bus)
    s = Station(demo, bus, reports)
    now = time.monotonic

    def keep(lst: list, wrap=lambda m: m):  # type: ignore[no-untyped-def]
        def add(m: object) -> None:
            with s.lock:
                lst.append(wrap(m))

        return add

    bus.subscribe("nodes", NodesStatus, keep(s.nodes))
    bus.subscribe("event", Event, keep(s.events, lambda m: (now(), m)))
    bus.subscribe("sensor/pressure", PressureSample, keep(s.pressure, lambda m: now()))
    bus.subscribe("state", StateMsg, keep(s.states, lambda m: now()))
    try:
        demo.wait_up()
        assert wait_for(lambda: bool(s.pressure) and bool(s.states), 60)
        yield s
    finally:
        reports.close()
        bus.close()
        demo.stop()


def _targets(reports: BusReports) -> dict[str, list[str]]:
    """Every concrete key some node subscribes to (or answers queries on) -> those nodes."""
    out: dict[str, list[str]] = {}
    for node, subs in reports.subscriptions().items():
        for key in subs:
            if "*" in key or not key.startswith(PREFIX):
                continue  # the recorder's whole-dock subscription, the texture queryable
            out.setdefault(key, []).append(node)
    return out


def _counts(reports: BusReports) -> dict[tuple[str, str], int]:
    return {
        (node, key): r.count for node, keys in reports.per_node().items() for key, r in keys.items()
    }


def test_garbage_on_every_key_is_counted_and_nothing_dies(station: Station) -> None:
    s = station
    nodes = ("router", "recorder", "stereo", "esp32", "tactile", "gear", "service", "sim")
    want = {*nodes[1:], "dashboard"}
    assert wait_for(lambda: want <= set(s.reports.subscriptions()), 30), s.reports.subscriptions()
    with s.lock:
        before = {n.name: (n.pid, n.restarts) for n in s.nodes[-1].nodes}
    targets = _targets(s.reports)
    # every node's inputs are among them, the simulator's and the binary stereo pair too
    for suffix in (
        "actuator/clamp/cmd",
        "sensor/stereo",
        "sensor/pressure",
        "perception/tactile",
        "perception/gear",
        "actuator/clamp/status",
        "state",
        "operator/cmd",
        "service/command",
        "sim/world/sample",
        "sim/world/scene",
        "sim/world/command",
        "sim/world/fault",
        "bus/report",
    ):
        assert PREFIX + suffix in targets, sorted(targets)
    start = _counts(s.reports)
    sent: Counter[str] = Counter()
    pubs: dict[str, object] = {}
    t0 = time.monotonic()

    def send(key: str, payload: bytes) -> None:
        suffix = key[len(PREFIX) :]
        if suffix in QUERY_KEYS:
            list(s.bus.session.get(key, payload=payload, timeout=5.0))
        else:
            pub = pubs.get(key)
            if pub is None:  # blocking, so none is dropped on the way: each must be counted
                pub = s.bus.session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK
                )
                pubs[key] = pub
            pub.put(payload)  # type: ignore[attr-defined]
        sent[key] += 1
        time.sleep(0.005)

    keys = sorted(targets)

    for kp in draw(keys, EXAMPLES, PREFIX):
        send(*kp)
    for key in keys:  # at least one on every key, whatever hypothesis drew
        if not sent[key]:
            send(key, b"\xffnot a message")
    for p in pubs.values():
        p.undeclare()  # type: ignore[attr-defined]

    def delta() -> dict[tuple[str, str], int]:
        now = _counts(s.reports)
        return {k: now.get(k, 0) - start.get(k, 0) for k in now}

    expected = {
        (node, key): n
        for key, n in sent.items()
        for node in targets[key]
        if (node, key) not in NOT_COUNTED
    }
    assert wait_for(lambda: all(delta().get(k, 0) >= n for k, n in expected.items()), 30), {
        k: (delta().get(k, 0), n) for k, n in expected.items() if delta().get(k, 0) != n
    }
    got = delta()
    assert {k: got.get(k, 0) for k in expected} == expected
    # nothing died: the same processes, none restarted
    time.sleep(1.5)
    with s.lock:
        after = {n.name: (n.pid, n.restarts) for n in s.nodes[-1].nodes}
        states = {n.name: n.state for n in s.nodes[-1].nodes}
    assert after == before and set(states.values()) == {"running"}, (before, after, states)
    # the streams still flow, and no garbage became a decision
    t1 = time.monotonic()
    assert wait_for(lambda: any(t > t1 for t in s.pressure) and any(t > t1 for t in s.states), 5)
    with s.lock:
        bad = [e for t, e in s.events if t >= t0 and e.kind == "emergency"]
        lost = [e for t, e in s.events if t >= t0 and e.name == "driver_lost"]
    assert not bad and not lost, (bad, lost)
    # and an operator sees them on the health view, per key and per node
    with urllib.request.urlopen(s.demo.url + "/api/health", timeout=10) as r:
        health = json.loads(r.read())
    rej = health["bus"]["rejections"]
    for (node, key), n in expected.items():
        assert rej[key]["nodes"][node] >= n, (node, key, rej.get(key))
    assert set(health["bus"]["reports"]) >= want
    print(
        f"garbage: {sum(sent.values())} payloads on {len(sent)} keys, {sum(got.values())} counted"
    )
