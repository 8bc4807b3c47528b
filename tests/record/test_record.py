"""Recorder, trial index and replay over a real Zenoh bus, read back with the mcap library."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from cormorant.bus.codec import encode
from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.session import Bus
from cormorant.cli import app
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import RecordConfig, Settings
from cormorant.foxglove.convert import split_time
from cormorant.msgs.stereo import StereoPair, decode_stereo, encode_stereo
from cormorant.msgs.types import (
    MESSAGE_TYPES,
    ClampStatus,
    Event,
    OperatorCommand,
    PressureSample,
    StateMsg,
)
from cormorant.record.images import Decimator
from cormorant.record.index import TrialIndex
from cormorant.record.mcap_writer import McapLog
from cormorant.record.reader import LogReadError, count_messages, iter_messages
from cormorant.record.recorder import RecorderNode
from cormorant.record.replay import Replayer
from mcap.reader import make_reader
from typer.testing import CliRunner

from tests.conftest import free_port, listen_config, until_routed, validate_foxglove, wait_for

ROOT = Path(__file__).resolve().parents[2]
PFX = "cormorant/test"


def _settings(tmp: Path, **record: object) -> Settings:
    cfg = {"directory": tmp, "preroll_s": 0.0, "image_rate_hz": 1000.0, **record}
    return Settings(dock="test", record=RecordConfig(**cfg))


def _pair(i: int, w: int = 64, h: int = 48) -> StereoPair:
    rng = np.random.default_rng(i)
    base = np.zeros((h, w, 3), np.uint8)
    base[:, : w // 2] = (20 * i) % 255
    left = base.copy()
    right = np.roll(base, 3, axis=1)
    left[0, 0] = rng.integers(0, 255, 3)
    return StereoPair(stamp=100.0 + i / 30, left=left, right=right, seq=i)


def _trial_event(name: str, stamp: float, **values: object) -> Event:
    return Event(stamp=stamp, kind="trial", name=name, trial_id="t-001", values=values)


def _check_schema(schema: dict, obj: dict) -> None:
    """The parts of JSON Schema our schemas use at top level: required keys and basic types."""
    for req in schema.get("required", []):
        assert req in obj, f"{req} missing"
    types = {"number": (int, float), "integer": int, "string": str, "boolean": bool}
    for name, prop in schema.get("properties", {}).items():
        if name in obj and prop.get("type") in types and obj[name] is not None:
            assert isinstance(obj[name], types[prop["type"]]), name


# -- units ------------------------------------------------------------------------------------


def test_decimator_keeps_the_configured_rate() -> None:
    d = Decimator(5.0)
    kept = [i for i in range(300) if d.keep(i / 30.0)]
    assert len(kept) == 50 and kept[:3] == [0, 6, 12]
    d = Decimator(5.0)
    assert [d.keep(t) for t in (0.0, 0.1, 0.21, 5.0, 5.05, 5.2)] == [1, 0, 1, 1, 0, 1]


def test_split_time() -> None:
    assert split_time(12.5) == (12, 500_000_000)
    assert split_time(0.9999999999) == (1, 0)
    sec, nsec = split_time(1765600000.123456)
    assert abs(sec + nsec * 1e-9 - 1765600000.123456) < 1e-6


def test_index_api(tmp_path: Path) -> None:
    idx = TrialIndex(tmp_path)
    assert idx.list() == [] and idx.get("x") is None and idx.path_of("x") is None
    (tmp_path / "a.mcap").write_bytes(b"x")
    idx.begin("a", 10.0, "a.mcap", profile="uaav", scenario="uaav-nominal")
    idx.begin("b", 20.0, "b.mcap", profile="auv", scenario="auv-iterative")
    idx.finish("a", 16.5, "locked", {"clamp_time_s": 6.0}, 1234, {"k": 3}, dropped=1)
    rows = idx.list()
    assert [r.id for r in rows] == ["b", "a"]
    a = idx.get("a")
    assert a is not None and a.outcome == "locked" and a.timings == {"clamp_time_s": 6.0}
    assert a.counts == {"k": 3} and a.bytes == 1234 and a.duration_s == pytest.approx(6.5)
    assert idx.get("b").outcome == "recording"  # type: ignore[union-attr]
    assert idx.path_of("a") == (tmp_path / "a.mcap").resolve()
    assert idx.path_of("b") is None  # no file
    # a row left open by a dead recorder is marked interrupted on the next start
    assert TrialIndex(tmp_path / "index.sqlite").mark_interrupted() == ["b"]
    assert idx.get("b").outcome == "interrupted"  # type: ignore[union-attr]
    # a path outside the folder is never served
    idx.begin("evil", 30.0, "../../etc/passwd")
    assert idx.path_of("evil") is None


def test_reader_rejects_non_mcap(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello, not an mcap file")
    with pytest.raises(LogReadError, match="not an MCAP"):
        list(iter_messages(bad))
    with pytest.raises(LogReadError, match="cannot open"):
        list(iter_messages(tmp_path / "missing.mcap"))


# -- the recorder on a real bus ----------------------------------------------------------------


def _publish_trial(a: Bus) -> Counter[str]:
    """A known trial on dock ``test``; returns the number of messages sent per logged topic."""
    sent: Counter[str] = Counter()

    def pub(suffix: str, msg: object) -> None:
        a.publish(suffix, msg)  # type: ignore[arg-type]
        sent[f"{PFX}/{suffix}"] += 1

    pub("event", _trial_event("start", 100.0, profile="uaav", scenario="uaav-nominal"))
    time.sleep(0.05)
    for i in range(60):
        pub("sensor/pressure", PressureSample(stamp=100 + i * 0.005, forces_n=(i, 1, 2, 3), seq=i))
        if i % 3 == 0:
            pub("actuator/clamp/status", ClampStatus(stamp=100 + i * 0.005, gap_m=0.3 - i * 1e-3))
        if i % 6 == 0:
            a.publish_stereo(_pair(i // 6))
            sent[f"{PFX}/sensor/stereo/left"] += 1
            sent[f"{PFX}/sensor/stereo/right"] += 1
        if i % 20 == 0:
            st = StateMsg(
                stamp=100 + i * 0.005,
                profile="uaav",
                active=["root", "approach"],
                leaf="approach",
                since=100.0,
            )
            pub("state", st)
        time.sleep(0.002)
    pub("operator/cmd", OperatorCommand(stamp=100.4, command="close", operator="ops"))
    a.publish_bytes("custom/thing", b'{"stamp": 100.5, "x": 1}')
    sent[f"{PFX}/custom/thing"] += 1
    a.publish_bytes("custom/blob", b"\x00\x01binary")
    sent[f"{PFX}/custom/blob"] += 1
    time.sleep(0.05)
    pub(
        "event",
        _trial_event("end", 106.5, outcome="released", clamp_time_s=5.9, release_time_s=5.4),
    )
    return sent


def test_recorded_trial_has_exact_counts_and_valid_json(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    a, b = bus_pair
    rec = RecorderNode(b, _settings(tmp_path), WallClock())
    rec.start()
    try:
        # messages before the trial are not in the trial file (preroll 0 here)
        until_routed(a, "sensor/pressure")
        a.publish("sensor/pressure", PressureSample(stamp=1.0, forces_n=(0, 0, 0, 0)))
        time.sleep(0.5)
        a.declare_alive("pressure")
        time.sleep(0.3)
        sent = _publish_trial(a)
        idx = TrialIndex(tmp_path)
        assert wait_for(lambda: getattr(idx.get("t-001"), "outcome", None) == "released")
    finally:
        rec.close()
    path = idx.path_of("t-001")
    assert path is not None and path.name == "t-001.mcap"

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        by_topic: Counter[str] = Counter()
        alive: list[dict] = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic] += 1
            if channel.message_encoding == "protobuf":
                fox = validate_foxglove(schema, message.data)
            obj = json.loads(message.data) if channel.message_encoding == "json" else None
            if channel.topic.endswith("/alive"):
                alive.append(obj)  # type: ignore[arg-type]
                continue
            suffix = channel.topic.split("/", 2)[2]
            if suffix in MESSAGE_TYPES:
                assert schema is not None and schema.encoding == "jsonschema"
                _check_schema(json.loads(schema.data), obj)  # type: ignore[arg-type]
                MESSAGE_TYPES[suffix].model_validate(obj)
                assert message.publish_time == round(obj["stamp"] * 1e9)  # type: ignore[index]
            elif suffix.startswith("sensor/stereo/"):
                assert schema is not None and schema.name == "foxglove.CompressedImage"
                assert fox.format == "jpeg" and fox.frame_id.endswith(suffix[-5:].strip("/"))
                img = cv2.imdecode(np.frombuffer(fox.data, np.uint8), 1)
                assert img.shape == (48, 64, 3)
            elif suffix == "custom/thing":
                assert schema is None and obj == {"stamp": 100.5, "x": 1}
            elif suffix == "custom/blob":
                assert channel.message_encoding == "application/octet-stream"
                assert message.data == b"\x00\x01binary"
    # the recorder's own status (free space, once a second) is recorded too; it is not ours
    counts_wo_alive = {
        k: v
        for k, v in by_topic.items()
        if not k.endswith(("/alive", "/recorder/status")) and "/foxglove/" not in k
    }
    assert counts_wo_alive == dict(sent)
    assert {"driver": "pressure", "alive": True} in [
        {k: d[k] for k in ("driver", "alive")} for d in alive
    ]
    # the summary the mcap library reads agrees
    stats = summary.statistics
    assert stats is not None and stats.message_count == sum(by_topic.values())

    info = idx.get("t-001")
    assert info is not None
    assert (info.profile, info.scenario, info.outcome) == ("uaav", "uaav-nominal", "released")
    assert info.timings == {"clamp_time_s": 5.9, "release_time_s": 5.4}
    assert info.start == 100.0 and info.end == 106.5 and info.bytes == path.stat().st_size
    assert info.counts == dict(by_topic) and info.dropped == 0


def test_preroll_and_trial_replay_on_another_dock(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    """Preroll lands in the trial file; replaying it reproduces keys, payloads and order."""
    a, b = bus_pair
    rec = RecorderNode(b, _settings(tmp_path, preroll_s=30.0), WallClock())
    rec.start()
    until_routed(a, "sensor/pressure")
    a.publish("sensor/pressure", PressureSample(stamp=99.0, forces_n=(9, 9, 9, 9), seq=99))
    time.sleep(0.1)
    sent = _publish_trial(a)
    idx = TrialIndex(tmp_path)
    assert wait_for(lambda: getattr(idx.get("t-001"), "outcome", None) == "released")
    rec.close()
    path = idx.path_of("t-001")
    assert path is not None
    recorded = [  # the recorder's own status is the recorder's, not the trial's traffic
        m
        for m in iter_messages(path)
        if not m.topic.endswith(("/alive", "/recorder/status")) and "/foxglove/" not in m.topic
    ]
    assert sum(sent.values()) + 1 == len(recorded)
    assert json.loads(recorded[0].data)["seq"] == 99  # the preroll sample came first

    # replay onto dock test2 and listen there
    got: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on(key: str, payload: bytes) -> None:
        with lock:
            got.append((key, payload))

    b.subscribe_raw("cormorant/test2/**", on)
    until_routed(a, "cormorant/test2/event")
    rep = Replayer(a, path, speed=0.0, dock="test2")
    stats = rep.run()
    n_pairs = sent[f"{PFX}/sensor/stereo/left"]
    expected = len(recorded) - n_pairs  # left + right become one pair
    assert stats.published == expected and stats.errors == 0
    assert wait_for(lambda: len(got) == expected)

    # the same sequence: JSON byte for byte, stereo pairs recombined in place
    want: list[tuple[str, bytes | None]] = []
    for m in recorded:
        key = m.topic.replace(PFX + "/", "cormorant/test2/")
        if m.topic.endswith("/right"):
            continue
        if m.topic.endswith("/left"):
            want.append((key.rsplit("/", 1)[0], None))
        else:
            want.append((key, m.data))
    assert [k for k, _ in got] == [k for k, _ in want]
    seqs = []
    for (k, payload), (_, data) in zip(got, want, strict=True):
        if data is None:
            pair = decode_stereo(payload)
            seqs.append(pair.seq)
            ref = _pair(pair.seq)
            assert pair.stamp == pytest.approx(ref.stamp, abs=1e-6)
            assert np.abs(pair.left.astype(int) - ref.left).mean() < 3.0
        else:
            assert payload == data, k
    assert seqs == list(range(n_pairs))


def test_replay_paces_by_log_time_scaled_by_speed(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    path = tmp_path / "paced.mcap"
    mlog = McapLog(path)
    times = [0.0, 0.1, 0.1, 0.25, 1.0, 3.0]
    for i, t in enumerate(times):
        msg = PressureSample(stamp=50 + t, forces_n=(i, 0, 0, 0), seq=i)
        mlog.write(f"{PFX}/sensor/pressure", encode(msg), 1000.0 + t)
    mlog.write(f"{PFX}/sensor/stereo", encode_stereo(_pair(1)), 1003.5)
    mlog.close()
    a, _ = bus_pair
    for speed in (1.0, 4.0):
        clock = VirtualClock(500.0)
        at: list[float] = []

        def mark(
            key: str, payload: bytes, at: list[float] = at, clock: VirtualClock = clock
        ) -> None:
            at.append(clock.now())

        rep = Replayer(a, path, speed=speed, clock=clock, on_publish=mark)
        rep.run()
        rel = [round(x - 500.0, 9) for x in at]
        assert rel == pytest.approx([t / speed for t in times + [3.5]], abs=1e-6)


def test_replay_filters(bus_pair: tuple[Bus, Bus], tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    mlog = McapLog(path)
    mlog.write(f"{PFX}/sensor/pressure", encode(PressureSample(stamp=1, forces_n=(0, 0, 0, 0))), 1)
    mlog.write(f"{PFX}/actuator/clamp/cmd", b'{"stamp": 1, "action": "close"}', 2)
    mlog.write_alive("test", "clamp", True, 3)
    mlog.close()
    a, _ = bus_pair
    seen: list[str] = []
    Replayer(a, path, speed=0, include=["sensor/**"], on_publish=lambda k, p: seen.append(k)).run()
    assert seen == [f"{PFX}/sensor/pressure"]
    seen.clear()
    Replayer(a, path, speed=0, exclude=["actuator/*"], on_publish=lambda k, p: seen.append(k)).run()
    assert seen == [f"{PFX}/sensor/pressure"]  # alive is never replayed


# -- crash safety ------------------------------------------------------------------------------

RECORDER_CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from cormorant.bus.session import Bus
    from cormorant.clock import WallClock
    from cormorant.config import BusConfig, RecordConfig, Settings
    from cormorant.record.recorder import RecorderNode
    s = Settings(dock="test", record=RecordConfig(directory=Path(sys.argv[2]), chunk_max_s=0.2,
                                                  preroll_s=0.0))
    bus = Bus(BusConfig(connect=[sys.argv[1]]), dock="test")
    RecorderNode(bus, s, WallClock()).start()
    while True:
        time.sleep(1)
    """
)


def test_sigkilled_recorder_leaves_a_readable_file(tmp_path: Path) -> None:
    port = free_port()
    a = Bus(listen_config(port), dock="test")
    watcher = AliveWatcher(a)
    proc = subprocess.Popen(
        [sys.executable, "-c", RECORDER_CHILD, f"tcp/127.0.0.1:{port}", str(tmp_path)],
        env=dict(os.environ),
    )
    try:
        assert wait_for(lambda: watcher.is_alive("recorder"), timeout=30)
        until_routed(a, "event")
        a.publish("event", _trial_event("start", 1.0, profile="uaav", scenario="s"))
        n = 0
        t_end = time.monotonic() + 2.5
        while time.monotonic() < t_end:
            a.publish("sensor/pressure", PressureSample(stamp=n, forces_n=(n, 0, 0, 0), seq=n))
            if n % 40 == 0:
                a.publish_stereo(_pair(n // 40, 320, 240))
            n += 1
            time.sleep(0.005)
        time.sleep(1.0)  # > chunk_max_s: what was received is on disk
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
        proc.wait()
        a.close()
    path = tmp_path / "t-001.mcap"
    assert path.exists()
    counts, status = count_messages(path)
    assert not status.complete
    seqs = [
        json.loads(m.data)["seq"]
        for m in iter_messages(path)
        if m.topic == f"{PFX}/sensor/pressure"
    ]
    assert seqs == list(range(len(seqs))), "what was read is an unbroken prefix"
    assert len(seqs) >= 0.8 * n, f"only {len(seqs)} of {n} samples readable"
    assert counts[f"{PFX}/sensor/stereo/left"] == counts[f"{PFX}/sensor/stereo/right"] >= 1
    # the next recorder on the folder recovers the file (as `mcap recover` does) and lists the
    # trial as interrupted; the mcap library then reads the whole file, summary and all
    port2 = free_port()
    bus = Bus(listen_config(port2), dock="test")
    rec = RecorderNode(bus, _settings(tmp_path), WallClock())
    try:
        rec.start()
    finally:
        rec.close()
        bus.close()
    info = TrialIndex(tmp_path).get("t-001")
    assert info is not None and info.outcome == "interrupted"
    assert info.counts[f"{PFX}/sensor/pressure"] == len(seqs) and info.bytes == path.stat().st_size
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        full = Counter(ch.topic for _, ch, _ in reader.iter_messages(log_time_order=False))
        assert {a.name for a in reader.iter_attachments()} >= {"config/resolved.json"}
    assert full == counts and summary.statistics.message_count == sum(counts.values())


# -- the command line --------------------------------------------------------------------------


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(Path(sys.executable).parent / "cormorant"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ),
    )


def test_cli_record_then_replay(tmp_path: Path) -> None:
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    a = Bus(listen_config(port), dock="test")
    stop = threading.Event()
    sent = [0]

    def publish() -> None:
        while not stop.is_set():
            i = sent[0]
            a.publish("sensor/pressure", PressureSample(stamp=i, forces_n=(i, 0, 0, 0), seq=i))
            sent[0] += 1
            time.sleep(0.01)

    out = tmp_path / "cap.mcap"
    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        res = _cli("record", "--out", str(out), "--duration", "2", "-e", ep, "--dock", "test")
    finally:
        stop.set()
        th.join()
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    counts, status = count_messages(out)
    assert status.complete and summary["messages"] == sum(counts.values()) > 20
    seqs = [json.loads(m.data)["seq"] for m in iter_messages(out)]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))

    got: list[int] = []
    a.subscribe("sensor/pressure", PressureSample, lambda m: got.append(m.seq))
    res = _cli("replay", str(out), "--speed", "0", "-e", ep)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1])["published"] == len(seqs)
    assert wait_for(lambda: len(got) == len(seqs))
    assert got == seqs
    a.close()


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("nope")
    dead = f"tcp/127.0.0.1:{free_port()}"
    good = tmp_path / "good.mcap"
    McapLog(good).close()
    for args, needle in (
        (("replay", str(tmp_path / "missing.mcap")), "does not exist"),
        (("replay", str(bad)), "not an MCAP"),
        (("record", "--out", str(tmp_path / "x.mcap"), "-e", dead, "--wait", "1"), "no Zenoh"),
        (("record", "--out", str(tmp_path / "no" / "x.mcap")), "does not exist"),
        (("trials", "--dir", str(tmp_path / "nowhere")), "not a folder"),
        (("replay", str(good), "--dock", "a/b"), "dock id"),
        (("record", "--out", str(tmp_path / "y.mcap"), "--dock", "a/b"), "dock id"),
    ):
        res = CliRunner().invoke(app, list(args))  # in process: the same code, no start-up cost
        assert res.exit_code == 2, (args, res.stdout, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in res.stderr, lines


def test_cli_trials_lists_the_index(tmp_path: Path) -> None:
    idx = TrialIndex(tmp_path)
    idx.begin("t-7", 1000.0, "t-7.mcap", profile="auv", scenario="auv-iterative")
    idx.finish("t-7", 1100.0, "docked", {"docking_time_s": 98.0}, 5_000_000, {"a": 4})
    res = CliRunner().invoke(app, ["trials", "--dir", str(tmp_path)])
    assert res.exit_code == 0, res.stderr
    assert "t-7" in res.stdout and "docked" in res.stdout and "100.0" in res.stdout
    res = CliRunner().invoke(app, ["trials", "--dir", str(tmp_path), "--json"])
    row = json.loads(res.stdout.strip())
    assert row["timings"] == {"docking_time_s": 98.0} and row["counts"] == {"a": 4}


def test_repeated_trial_id_keeps_both_trials(bus_pair: tuple[Bus, Bus], tmp_path: Path) -> None:
    """A trial id seen again (a replayed trial) gets its own file and row: nothing is lost."""
    a, b = bus_pair
    rec = RecorderNode(b, _settings(tmp_path), WallClock())
    rec.start()
    until_routed(a, "event")
    for n, tid in enumerate(["t:1", "t:1", "other"]):
        start = Event(stamp=10.0 * n, kind="trial", name="start", trial_id=tid)
        a.publish("event", start)
        for i in range(n + 1):
            a.publish("sensor/pressure", PressureSample(stamp=i, forces_n=(0, 0, 0, 0), seq=i))
        end = Event(stamp=10.0 * n + 5, kind="trial", name="end", trial_id=tid)
        a.publish("event", end.model_copy(update={"values": {"outcome": f"o{n}"}}))
    idx = TrialIndex(tmp_path)
    assert wait_for(lambda: len([r for r in idx.list() if r.outcome != "recording"]) == 3)
    rec.close()
    rows = {r.id: r for r in idx.list()}
    assert set(rows) == {"t:1", "t:1-2", "other"}
    assert (rows["t:1"].path, rows["t:1-2"].path) == ("t_1.mcap", "t_1-2.mcap")
    assert [rows[k].outcome for k in ("t:1", "t:1-2", "other")] == ["o0", "o1", "o2"]
    for k, n in (("t:1", 1), ("t:1-2", 2), ("other", 3)):
        path = idx.path_of(k)
        assert path is not None
        assert count_messages(path)[0][f"{PFX}/sensor/pressure"] == n


def test_trial_opened_from_the_state_when_its_start_was_lost(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    a, b = bus_pair
    rec = RecorderNode(b, _settings(tmp_path), WallClock())
    rec.start()
    until_routed(a, "event")

    def state(tid: str | None, t: float) -> StateMsg:
        return StateMsg(
            stamp=t, profile="auv", active=["root", "servo"], leaf="servo", since=t, trial_id=tid
        )

    a.publish("state", state(None, 1.0))  # no trial: nothing opens
    a.publish("state", state("lost", 2.0))  # the start event of "lost" never came
    a.publish("sensor/pressure", PressureSample(stamp=2.1, forces_n=(0, 0, 0, 0)))
    late_start = Event(stamp=2.0, kind="trial", name="start", trial_id="lost")
    a.publish("event", late_start.model_copy(update={"values": {"scenario": "auv-x"}}))
    a.publish("state", state("lost", 3.0))
    end = Event(stamp=4.0, kind="trial", name="end", trial_id="lost", values={"outcome": "ok"})
    a.publish("event", end)
    a.publish("state", state("lost", 4.5))  # a late state naming the closed trial
    a.publish("state", state(None, 5.0))
    idx = TrialIndex(tmp_path)
    assert wait_for(lambda: getattr(idx.get("lost"), "outcome", None) == "ok")
    time.sleep(0.3)
    rec.close()
    rows = idx.list()
    assert [r.id for r in rows] == ["lost"]
    info = rows[0]
    assert (info.start, info.end, info.profile, info.scenario) == (2.0, 4.0, "auv", "auv-x")
    counts, _ = count_messages(idx.path_of("lost"))  # type: ignore[arg-type]
    assert counts[f"{PFX}/state"] == 2 and counts[f"{PFX}/event"] == 2
    assert counts[f"{PFX}/sensor/pressure"] == 1


def test_json_nested_past_the_recursion_limit_is_logged_raw_and_loses_nothing(
    tmp_path: Path,
) -> None:
    """``json.loads`` raises RecursionError, not a JSON error, for arrays nested a hundred
    thousand deep; the garbage test's payloads on ``event`` and ``state`` once made the recorder
    lose the whole batch they came in. Now such a payload is kept as raw bytes like any other
    payload that is not JSON, and the messages beside it are logged."""
    from cormorant.bus.codec import CodecError, parse_json
    from cormorant.msgs.types import PressureSample
    from cormorant.record.recorder import _event_kind, _operator_of

    deep = b"[" * 100_000
    with pytest.raises(CodecError, match="not JSON"):
        parse_json(deep)
    assert _event_kind(deep) is None and _operator_of(deep) is None
    assert RecorderNode._trial_event(deep) is None
    path = tmp_path / "deep.mcap"
    mlog = McapLog(path)
    sample = encode(PressureSample(stamp=1.0, forces_n=(1.0, 2.0, 3.0, 4.0)))
    for i, (key, payload) in enumerate(
        [
            ("cormorant/d/event", deep),
            ("cormorant/d/sensor/pressure", sample),
            ("cormorant/d/state", deep),
            ("cormorant/d/sensor/pressure", sample),
        ]
    ):
        mlog.write(key, payload, 1.0 + i * 0.01)
    mlog.close()
    got = [(m.topic, m.encoding, m.data) for m in iter_messages(path)]
    assert [t for t, _, _ in got] == [
        "cormorant/d/event",
        "cormorant/d/sensor/pressure",
        "cormorant/d/state",
        "cormorant/d/sensor/pressure",
    ]
    assert got[0][1] == "application/octet-stream" and got[0][2] == deep
    assert got[1][1] == "json" and got[1][2] == sample
