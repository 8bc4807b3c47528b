"""The bus: codecs, docs in step with the types, pub/sub and liveliness over real Zenoh."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from cormorant.bus.codec import CodecError, decode, encode
from cormorant.bus.keys import Keys, dock_of
from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.report import BusReporter, BusReports
from cormorant.bus.session import Bus
from cormorant.config_reference import settings_markdown
from cormorant.msgs.schema import BEGIN, END, bus_markdown, json_schema
from cormorant.msgs.stereo import StereoDecodeError, StereoPair, decode_stereo, encode_stereo
from cormorant.msgs.types import MESSAGE_TYPES, ClampCmd, PressureSample
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import connect_config, until_routed, wait_for

ROOT = Path(__file__).resolve().parents[2]


def test_bus_doc_matches_types() -> None:
    text = (ROOT / "docs" / "bus.md").read_text()
    generated = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert generated == bus_markdown().strip(), "docs/bus.md is stale: cormorant config --bus-doc"


def test_configuration_doc_matches_settings() -> None:
    text = (ROOT / "docs" / "configuration.md").read_text().strip()
    assert text == settings_markdown().strip(), "stale: cormorant config --markdown"


def test_every_type_has_a_schema_with_stamp() -> None:
    for suffix, t in MESSAGE_TYPES.items():
        s = json_schema(t)
        assert "stamp" in s["properties"] and "stamp" in s["required"], suffix


def test_keys() -> None:
    k = Keys("dock7")
    assert k.pressure == "cormorant/dock7/sensor/pressure"
    assert k.alive("clamp") == "cormorant/dock7/alive/clamp"
    assert k.suffix(k.clamp_cmd) == "actuator/clamp/cmd"
    assert dock_of(k.state) == "dock7" and dock_of("other/x") is None
    with pytest.raises(ValueError):
        Keys("bad/dock")


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(stamp=finite, forces=st.tuples(finite, finite, finite, finite), seq=st.integers(0, 2**32))
def test_pressure_round_trip(stamp: float, forces: tuple, seq: int) -> None:
    msg = PressureSample(stamp=stamp, forces_n=forces, seq=seq)
    assert decode(encode(msg), PressureSample) == msg


@given(st.binary(max_size=200))
def test_garbage_is_rejected_not_raised_otherwise(payload: bytes) -> None:
    try:
        decode(payload, PressureSample)
    except CodecError:
        pass  # the only exception a codec may raise


@given(st.dictionaries(st.text(max_size=8), st.none() | st.integers() | st.text(), max_size=5))
def test_wrong_schema_is_rejected(data: dict) -> None:
    if "stamp" in data and "forces_n" in data:
        return
    with pytest.raises(CodecError):
        decode(json.dumps(data).encode(), PressureSample)


def test_reasons_are_readable() -> None:
    with pytest.raises(CodecError, match="forces_n"):
        decode(b'{"stamp": 1.0, "forces_n": [1, 2]}', PressureSample)
    with pytest.raises(CodecError, match="not JSON"):
        decode(b"{nope", PressureSample)
    with pytest.raises(CodecError, match="gt|greater"):
        decode(b'{"stamp": 1, "action": "close", "speed_mps": -1}', ClampCmd)


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(["bgr8", "png", "jpeg"]), st.integers(1, 40), st.integers(1, 40))
def test_stereo_round_trip(encoding: str, w: int, h: int) -> None:
    rng = np.random.default_rng(w * 100 + h)
    left = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    right = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    out = decode_stereo(encode_stereo(StereoPair(1.5, left, right, seq=3), encoding))
    assert out.stamp == 1.5 and out.seq == 3 and out.left.shape == (h, w, 3)
    if encoding != "jpeg":
        assert np.array_equal(out.left, left) and np.array_equal(out.right, right)


@given(st.binary(max_size=300))
def test_stereo_garbage_rejected(payload: bytes) -> None:
    try:
        decode_stereo(payload)
    except StereoDecodeError:
        pass


def test_non_finite_numbers_and_deep_nesting_are_rejected() -> None:
    """A NaN force would poison every window of the tactile detector it entered."""
    for bad in (
        b'{"stamp": NaN, "forces_n": [1, 2, 3, 4]}',
        b'{"stamp": 1.0, "forces_n": [Infinity, 2, 3, 4]}',
        b'{"stamp": 1e999, "forces_n": [1, 2, 3, 4]}',
        b"[" * 100_000,
    ):
        with pytest.raises(CodecError):
            decode(bad, PressureSample)
    head = json.dumps(
        {"stamp": 0.0, "width": 0, "height": 0, "encoding": "bgr8", "left_len": 0, "right_len": 0}
    ).encode()
    empty = b"CST1" + len(head).to_bytes(4, "little") + head  # a pair of no pixels
    with pytest.raises(StereoDecodeError, match="size"):
        decode_stereo(empty)


def test_truncated_stereo_rejected() -> None:
    img = np.zeros((4, 4, 3), np.uint8)
    good = encode_stereo(StereoPair(0.0, img, img))
    with pytest.raises(StereoDecodeError, match="length"):
        decode_stereo(good[:-1])


def test_pub_sub_and_rejections(bus_pair: tuple[Bus, Bus]) -> None:
    a, b = bus_pair
    got: list[PressureSample] = []
    b.subscribe("sensor/pressure", PressureSample, got.append)
    until_routed(a, "sensor/pressure")
    a.publish("sensor/pressure", PressureSample(stamp=1.0, forces_n=(1, 2, 3, 4)))
    a.publish_bytes("sensor/pressure", b'{"stamp": "soon"}')
    a.publish_bytes("sensor/pressure", b"\xff\x00")
    a.publish("sensor/pressure", PressureSample(stamp=2.0, forces_n=(1, 2, 3, 4)))
    assert wait_for(lambda: len(got) == 2 and b.rejections.total == 2)
    assert [m.stamp for m in got] == [1.0, 2.0]
    snap = b.rejections.snapshot()["cormorant/test/sensor/pressure"]
    assert snap["count"] == 2 and "JSON" in str(snap["last_reason"])


def test_each_process_reports_its_rejections_and_the_reader_sums_them(
    bus_pair: tuple[Bus, Bus],
) -> None:
    """A process's counts reach another process as its bus report, never by reaching in; a
    restarted process (another pid) counts from zero, and what it counted before is kept."""
    a, b = bus_pair
    b.subscribe("sensor/pressure", PressureSample, lambda m: None)
    reporter = BusReporter(b, "tactile", period_s=0.3, min_gap_s=0.05).start()
    reports = BusReports(a)
    try:
        until_routed(a, "sensor/pressure")
        until_routed(b, "bus/report")
        key = "cormorant/test/sensor/pressure"
        # blocking, not the stream's own congestion control: a stream drops what the link
        # cannot take at once, and on a loaded machine the 4 MiB payload once went that way
        block = zenoh.CongestionControl.BLOCK
        for _ in range(3):
            a.session.put(key, b"\x00garbage", congestion_control=block)
        a.session.put(key, b"x" * (b.cfg.max_message_bytes + 1), congestion_control=block)
        assert wait_for(lambda: reports.by_key().get(key, {}).get("count") == 4)
        row = reports.by_key()[key]
        assert row["nodes"] == {"tactile": 4} and "max_message_bytes" in row["last_reason"]
        assert key in reports.subscriptions()["tactile"]
        # the same node again in another process: its counts of before are kept
        again = reporter.report().model_copy(update={"pid": 1, "rejections": {}})
        a.publish("bus/report", again)
        later = again.model_copy(update={"pid": 2})
        a.publish("bus/report", later)
        assert wait_for(lambda: reports.by_key().get(key, {}).get("count") == 4)
    finally:
        reporter.close()
        reports.close()


def test_subscriber_exception_does_not_stop_delivery(bus_pair: tuple[Bus, Bus]) -> None:
    a, b = bus_pair
    got: list[float] = []

    def bad(m: PressureSample) -> None:
        got.append(m.stamp)
        raise RuntimeError("subscriber bug")

    b.subscribe("sensor/pressure", PressureSample, bad)
    until_routed(a, "sensor/pressure")
    for i in range(3):
        a.publish("sensor/pressure", PressureSample(stamp=float(i), forces_n=(0, 0, 0, 0)))
    assert wait_for(lambda: len(got) == 3)


def test_a_raw_subscriber_admits_samples_by_key_before_their_payload_is_taken(
    bus_pair: tuple[Bus, Bus],
) -> None:
    """``admit(key)`` is asked for every sample, in arrival order; a sample it turns down (or
    that it fails on) never reaches the callback, and the others arrive with their payloads."""
    a, b = bus_pair
    asked: list[str] = []
    got: list[tuple[str, bytes]] = []

    def admit(key: str) -> bool:
        asked.append(key)
        if key.endswith("/bug"):
            raise RuntimeError("admit bug")
        return not key.endswith("/skip")

    b.subscribe_raw("cormorant/test/**", lambda k, p: got.append((k, p)), admit=admit)
    until_routed(a, "cormorant/test/x/skip", "cormorant/test/x/keep")
    sent = ["skip", "keep", "bug", "skip", "keep", "end"]
    for i, name in enumerate(sent):
        a.publish_bytes(f"x/{name}", f"{name}{i}".encode())
    assert wait_for(lambda: got and got[-1][0].endswith("/end"))
    assert asked == [f"cormorant/test/x/{n}" for n in sent]
    assert got == [
        ("cormorant/test/x/keep", b"keep1"),
        ("cormorant/test/x/keep", b"keep4"),
        ("cormorant/test/x/end", b"end5"),
    ]


CHILD = textwrap.dedent(
    """
    import sys, time
    from cormorant.bus.session import Bus
    from cormorant.config import BusConfig
    from cormorant.msgs.types import PressureSample
    bus = Bus(BusConfig(connect=[sys.argv[1]]), dock="test")
    bus.declare_alive("pressure")
    i = 0
    while True:
        msg = PressureSample(stamp=time.time(), forces_n=(1, 1, 1, 1), seq=i)
        bus.publish("sensor/pressure", msg)
        i += 1
        time.sleep(0.01)
    """
)


def test_two_processes_and_liveliness_loss_within_1s(zport: int) -> None:
    """A driver in another process publishes; SIGKILL it and its token is gone within 1 s."""
    listener = Bus(
        connect_config(zport).model_copy(
            update={"connect": [], "listen": [f"tcp/127.0.0.1:{zport}"]}
        ),
        dock="test",
    )
    got: list[PressureSample] = []
    lost_at: list[float] = []
    listener.subscribe("sensor/pressure", PressureSample, got.append)
    watcher = AliveWatcher(
        listener, on_change=lambda d, a: (not a) and lost_at.append(time.monotonic())
    )
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-c", CHILD, f"tcp/127.0.0.1:{zport}"], env=env)
    try:
        assert wait_for(lambda: watcher.is_alive("pressure") and len(got) > 10, timeout=20)
        killed = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        assert wait_for(lambda: bool(lost_at), timeout=5)
        assert lost_at[0] - killed <= 1.0, f"loss seen after {lost_at[0] - killed:.2f} s"
        assert watcher.snapshot()["pressure"]["alive"] is False
        seqs = [m.seq for m in got]
        assert seqs == sorted(seqs)
    finally:
        proc.kill()
        proc.wait()
        listener.close()


def test_threads_publish_concurrently(bus_pair: tuple[Bus, Bus]) -> None:
    a, b = bus_pair
    got: list[PressureSample] = []
    lock = threading.Lock()

    def on(m: PressureSample) -> None:
        with lock:
            got.append(m)

    b.subscribe("sensor/pressure", PressureSample, on)
    until_routed(a, "sensor/pressure")

    def run(k: int) -> None:
        for i in range(50):
            a.publish("sensor/pressure", PressureSample(stamp=k, forces_n=(0, 0, 0, 0), seq=i))

    ts = [threading.Thread(target=run, args=(k,)) for k in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert wait_for(lambda: len(got) == 200)


def test_the_pages_typedefs_are_those_of_the_messages() -> None:
    """web/types.gen.js is what ``cormorant config --web-types`` makes of the messages now."""
    from cormorant.dashboard.web_types import web_types_js

    on_disk = (
        Path(__file__).resolve().parents[2]
        / "service"
        / "cormorant"
        / "data"
        / "web"
        / "types.gen.js"
    ).read_text()
    assert on_disk == web_types_js(), (
        "service/cormorant/data/web/types.gen.js is stale: cormorant config --web-types"
    )
