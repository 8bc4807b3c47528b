"""The bus benchmark's harness: discovery, the demo traffic mix, and a short end-to-end run."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from cormorant.config import RecordConfig
from cormorant.msgs.stereo import StereoPair, encode_stereo

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import bus as bench_bus  # noqa: E402
from bench.__main__ import discover  # noqa: E402


def test_discovery_and_unknown_name() -> None:
    assert "bus" in discover()
    res = subprocess.run(
        [sys.executable, "-m", "bench", "nosuchbench"], cwd=ROOT, capture_output=True, text=True
    )
    assert res.returncode == 2 and "unknown benchmark" in res.stderr


def test_demo_second_is_the_documented_mix() -> None:
    items = bench_bus.demo_second(0, 1000.0, [b"pair"] * 16)
    counts = Counter(s for s, _, _ in items)
    assert counts == {
        "sensor/stereo": 30,
        "sensor/pressure": 200,
        "sensor/nav": 20,
        "actuator/clamp/status": 50,
        "sim/truth": 30,
        "perception/gear": 30,
        "perception/tactile": 50,
        "actuator/thrusters/cmd": 30,
        "state": 1,
    }
    times = [t for _, _, t in items]
    assert times == sorted(times) and 1000.0 <= times[0] and times[-1] < 1001.0


def test_short_end_to_end_run_records_everything_sent() -> None:
    # small images: this checks the harness and the recorder, not the machine's loopback (full
    # size pairs at 2x can be dropped by Zenoh's publisher on a loaded machine)
    img = np.zeros((48, 64, 3), np.uint8)
    pairs = [encode_stereo(StereoPair(0.0, img + i, img, seq=i)) for i in range(4)]
    e = bench_bus.bench_end_to_end(1, pairs, RecordConfig(), speed=2.0)
    assert e["sent"] == 441 and e["received"] == e["sent"] and e["dropped"] == 0
    assert e["file_MB"] > 0
