"""The recorder under a full disk: the trial's file ends cleanly, an alarm goes out, it goes on.

The disk is a real 3 MiB tmpfs mounted by the test (root is needed; where mounting is not
allowed the test says so and skips).
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import Event, PressureSample
from cormorant.record.index import TrialIndex
from cormorant.record.recorder import RESERVE_NAME, RecorderNode
from mcap.reader import make_reader

from tests.conftest import until_routed
from tests.record.test_record import PFX, _settings, _trial_event, wait_for

SIZE = "3m"


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={SIZE},mode=0700", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root and mount rights): {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _noise_pair(i: int) -> StereoPair:
    """A pair that JPEG cannot shrink much (noise): about 100 kB an image."""
    rng = np.random.default_rng(i)
    img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    return StereoPair(stamp=100.0 + i / 30, left=img, right=img[:, ::-1].copy(), seq=i)


def test_full_disk_ends_the_trial_cleanly_raises_an_alarm_and_recording_goes_on(
    bus_pair: tuple[Bus, Bus], small_disk: Path
) -> None:
    a, b = bus_pair
    alarms: list[dict] = []
    low: list[dict] = []
    lock = threading.Lock()

    def on_event(_key: str, payload: bytes) -> None:
        obj = json.loads(payload)
        if obj.get("kind") == "fault":
            with lock:
                # a 3 MiB disk is nearly full from the start (record.disk_low_bytes)
                (low if obj.get("name") == "disk_low" else alarms).append(obj)

    a.subscribe_raw(f"{PFX}/event", on_event)
    rec = RecorderNode(b, _settings(small_disk, image_rate_hz=1000.0), WallClock())
    rec.start()
    try:
        assert (small_disk / RESERVE_NAME).stat().st_size > 0
        until_routed(a, "event")
        until_routed(b, "event")
        a.publish("event", _trial_event("start", 100.0, profile="uaav", scenario="s"))
        sent = 0
        for i in range(120):  # ~24 MB of images for a 3 MiB disk: it fills up on the way
            a.publish_stereo(_noise_pair(i))
            a.publish("sensor/pressure", PressureSample(stamp=100 + i / 30, forces_n=(i, 0, 0, 0)))
            sent += 1
            time.sleep(0.02)
            with lock:
                if alarms:
                    break
        assert wait_for(lambda: bool(alarms), 10.0), "no alarm when the disk filled up"
        a.publish("event", _trial_event("end", 110.0, outcome="released"))
        idx = TrialIndex(small_disk)
        assert wait_for(lambda: getattr(idx.get("t-001"), "outcome", None) == "disk_full")
        assert alarms[0]["name"] == "recorder_disk_full" and alarms[0]["trial_id"] == "t-001"
        assert low and low[0]["values"]["free_bytes"] < 4 * 1024 * 1024
        assert "recording stopped" in alarms[0]["reason"]

        # the file is a valid MCAP of what was written before the disk filled, read in full
        path = small_disk / "t-001.mcap"
        with open(path, "rb") as f:
            topics = Counter(ch.topic for _, ch, _ in make_reader(f).iter_messages())
        assert topics[f"{PFX}/sensor/stereo/left"] >= 1
        info = idx.get("t-001")
        assert info is not None and info.bytes == path.stat().st_size
        assert sum(info.counts.values()) >= sum(topics.values())

        # the recorder is still there: space freed, the next trial is recorded as usual
        path.unlink()
        assert rec.tap._thread.is_alive()
        a.publish(
            "event",
            Event(stamp=120.0, kind="trial", name="start", trial_id="t-002", values={}),
        )
        for i in range(5):
            a.publish("sensor/pressure", PressureSample(stamp=120 + i, forces_n=(i, 0, 0, 0)))
        a.publish(
            "event",
            Event(
                stamp=121.0,
                kind="trial",
                name="end",
                trial_id="t-002",
                values={"outcome": "released"},
            ),
        )
        assert wait_for(lambda: getattr(idx.get("t-002"), "outcome", None) == "released")
        with open(small_disk / "t-002.mcap", "rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages())
        assert n >= 7
    finally:
        rec.close()
