"""Downloading a trial while it is recorded: a complete MCAP of everything recorded so far."""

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

from .conftest import free_port
from .test_record import PFX, _pair, _trial_event, wait_for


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
        time.sleep(0.3)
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
