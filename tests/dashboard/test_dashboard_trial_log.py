"""Downloading a trial while it is recorded: a complete MCAP of everything recorded so far; a
finished trial with operators' bookmarks: a copy with them written in."""

from __future__ import annotations

import json
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.msgs.types import PressureSample
from cormorant.record.index import TrialIndex
from cormorant.record.recorder import RecorderNode
from mcap.reader import make_reader

from tests.conftest import free_port, until_routed
from tests.record.test_record import PFX, _pair, _trial_event, wait_for


def _read(path: Path) -> tuple[Counter[str], list[int], object]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics: Counter[str] = Counter()
        seqs = []
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            topics[ch.topic] += 1
            if ch.topic == f"{PFX}/sensor/pressure":
                seqs.append(json.loads(msg.data)["seq"])
    return topics, seqs, summary


def test_log_of_a_trial_being_recorded_is_a_complete_mcap_so_far(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    a, b = bus_pair
    settings = Settings(
        dock="test",
        record=RecordConfig(
            directory=tmp_path, preroll_s=0.0, chunk_max_s=0.2, image_rate_hz=1000.0
        ),
        dashboard=DashboardConfig(port=free_port(), viser_enabled=False),
    )
    rec = RecorderNode(b, settings, WallClock())
    rec.start()
    door = DashboardNode(b, settings, WallClock())
    door.start()
    client = httpx.Client(base_url=door.url, timeout=10.0)
    try:
        until_routed(a, "event")
        a.publish("event", _trial_event("start", 100.0, profile="uaav", scenario="s"))
        for i in range(100):
            a.publish(
                "sensor/pressure", PressureSample(stamp=100 + i / 200, forces_n=(i, 0, 0, 0), seq=i)
            )
            if i % 20 == 0:
                a.publish_stereo(_pair(i // 20))
            time.sleep(0.004)
        idx = TrialIndex(tmp_path)
        assert wait_for(
            lambda: (
                sum(rec.stats()["dropped"].values()) == 0 and rec.stats()["trial_messages"] >= 110
            )
        )
        time.sleep(0.6)  # > chunk_max_s: what the recorder took is on disk
        assert idx.get("t-001").outcome == "recording"  # type: ignore[union-attr]

        r = client.get("/api/trials/t-001/log")
        assert r.status_code == 200 and r.headers.get("x-cormorant-partial") == "recording"
        part = tmp_path / "part.mcap"
        part.write_bytes(r.content)
        topics, seqs, summary = _read(part)
        assert summary is not None and summary.statistics.message_count == sum(topics.values())
        assert seqs == list(range(100)), "every sample recorded so far, in order"
        assert topics[f"{PFX}/sensor/stereo/left"] == topics[f"{PFX}/sensor/stereo/right"] == 5
        copies = Path(tempfile.gettempdir()).glob
        assert wait_for(lambda: not list(copies("t-001-*.mcap"))), "the copy is removed once sent"

        # once the trial ends, the file itself is served, as complete as the copy and more
        a.publish("sensor/pressure", PressureSample(stamp=101.0, forces_n=(0, 0, 0, 0), seq=100))
        a.publish("event", _trial_event("end", 101.5, outcome="released"))
        assert wait_for(lambda: getattr(idx.get("t-001"), "outcome", None) == "released")
        r = client.get("/api/trials/t-001/log")
        assert r.status_code == 200 and "x-cormorant-partial" not in r.headers
        done = tmp_path / "done.mcap"
        done.write_bytes(r.content)
        topics2, seqs2, _ = _read(done)
        assert seqs2 == list(range(101)) and all(topics2[k] >= v for k, v in topics.items())
    finally:
        client.close()
        door.close()
        rec.close()


def test_bookmarks_live_in_the_index_and_in_the_downloaded_copy(tmp_path: Path, zport: int) -> None:
    """An operator's bookmarks through the REST API of a real dashboard: kept in the trial
    index, listed with the trial, never written into the finished file, and present (metadata
    ``cormorant.bookmarks``) in the copy a download serves; the copy reads back whole."""
    import hashlib

    from tests.conftest import TRIAL_SPAN_S, listen_config, write_trial
    from tests.integration.test_browser import OP

    trials = tmp_path / "trials"
    trials.mkdir()
    src = write_trial(trials / "t-1.mcap", t0=1000.0, trial_id="t-1")
    index = TrialIndex(trials / "index.sqlite")
    index.begin("t-1", 1000.0, "t-1.mcap", profile="uaav")
    index.finish("t-1", 1000.0 + TRIAL_SPAN_S, "released", {}, src.stat().st_size, {})
    original = hashlib.sha256(src.read_bytes()).hexdigest()
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(port=free_port(), operator_token=OP, viser_enabled=False),
        record=RecordConfig(directory=trials),
    )
    bus = Bus(listen_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    op = {"Authorization": f"Bearer {OP}", "X-Operator": "ana"}
    try:
        with httpx.Client(base_url=node.url, timeout=30.0) as c:
            assert c.post("/api/trials/t-1/bookmarks", json={"t": 1016.5}).status_code == 401
            bad = c.post("/api/trials/t-1/bookmarks", json={"t": -1}, headers=op)
            assert bad.status_code == 422
            for t, note in ((1016.5, "locked, jaws at 130 mm"), (1008.0, "touchdown")):
                r = c.post("/api/trials/t-1/bookmarks", json={"t": t, "note": note}, headers=op)
                assert r.status_code == 201, r.text
            marks = c.get("/api/trials/t-1/bookmarks").json()
            assert [(m["t"], m["note"], m["author"]) for m in marks] == [
                (1008.0, "touchdown", "ana"),
                (1016.5, "locked, jaws at 130 mm", "ana"),
            ]
            listed = next(t for t in c.get("/api/trials").json() if t["id"] == "t-1")
            assert [m["note"] for m in listed["bookmarks"]] == [
                "touchdown",
                "locked, jaws at 130 mm",
            ]
            r = c.get("/api/trials/t-1/log")
            assert r.status_code == 200 and r.headers["x-cormorant-bookmarks"] == "2"
            again = c.get("/api/trials/t-1/log", headers={"Range": "bytes=100-199"})
            assert again.status_code == 206 and again.content == r.content[100:200]
        copy = tmp_path / "copy.mcap"
        copy.write_bytes(r.content)
        assert hashlib.sha256(src.read_bytes()).hexdigest() == original  # never rewritten
        with open(copy, "rb") as f:
            reader = make_reader(f)
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            n_copy = sum(1 for _ in reader.iter_messages())
        with open(src, "rb") as f:
            n_src = sum(1 for _ in make_reader(f).iter_messages())
        assert n_copy == n_src
        kept = json.loads(meta["cormorant.bookmarks"]["json"])
        assert [(b["t"], b["note"]) for b in kept] == [
            (1008.0, "touchdown"),
            (1016.5, "locked, jaws at 130 mm"),
        ]
    finally:
        node.close()
        bus.close()
