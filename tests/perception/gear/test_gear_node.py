"""GearNode over a real Zenoh bus: results per frame, stale frames dropped, cloud rate and size."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from cormorant.bus.keys import GEAR, GEAR_CLOUD
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import GearResult, PointCloud
from cormorant.perception.gear.node import GearNode, decimate

from tests.conftest import wait_for
from tests.perception.gear.test_gear_synth import Scene


@pytest.fixture(scope="module")
def scene_pair() -> tuple[Scene, np.ndarray, np.ndarray]:
    sc = Scene(center_xy=(-0.02, 0.01), yaw_rad=np.radians(-8))
    left, right = sc.pair()
    return sc, left, right


def test_node_publishes_gear_drops_stale_frames_and_rate_limits_the_cloud(
    bus_pair, scene_pair
) -> None:
    a, b = bus_pair
    sc, left, right = scene_pair
    clock = VirtualClock(100.0)
    node = GearNode(a, Settings(dock="test"), clock, calibration=sc.calib)
    results: list[GearResult] = []
    clouds: list[PointCloud] = []
    alive: list[tuple[str, bool]] = []
    lock = threading.Lock()

    def on_gear(m: GearResult) -> None:
        with lock:
            results.append(m)

    b.subscribe(GEAR, GearResult, on_gear)
    b.subscribe(GEAR_CLOUD, PointCloud, lambda m: clouds.append(m))
    b.watch_alive(lambda d, ok: alive.append((d, ok)))
    # three pairs arrive before the worker runs: only the newest is kept
    for k in range(3):
        node._on_pair(StereoPair(stamp=float(k), left=left, right=right, seq=k))
    assert node.dropped == 2 and node.received == 3
    node.start()
    node.start()  # idempotent
    try:
        assert wait_for(lambda: ("perception-gear", True) in alive, 10)
        assert wait_for(lambda: any(r.frame_stamp == 2.0 for r in results), 60)
        assert not any(r.frame_stamp in (0.0, 1.0) for r in results)
        # and over the bus (re-sent if the transport drops a large sample under load)
        for _ in range(10):
            b.publish_stereo(StereoPair(stamp=3.0, left=left, right=right, seq=3))
            if wait_for(lambda: any(r.frame_stamp == 3.0 for r in results), 20):
                break
        assert wait_for(lambda: node.frames + node.dropped == node.received, 30)
        with lock:
            last = [r for r in results if r.frame_stamp == 3.0][0]
        assert last.detected and last.stamp == 100.0 and last.ms > 0
        c_true, _ = sc.truth_camera()
        assert np.linalg.norm(np.array(last.center_m) - c_true) < 0.003
        # the virtual clock stood still: one cloud only (<= 5 Hz), at most 2000 points
        assert wait_for(lambda: len(clouds) >= 1, 10)
        assert len(clouds) == 1 and 100 < len(clouds[0].points_m) <= 2000
        # a frame of the wrong size is a counted rejection, never raised, nothing published
        assert node.process(StereoPair(stamp=9.0, left=left[:240], right=right[:240])) is None
        assert node.size_rejected == 1 and node.errors == 0
        reason = a.rejections.snapshot()[a.keys.stereo]["last_reason"]
        assert "640x240 px" in str(reason) and "for 640x480 px" in str(reason)
    finally:
        node.close()
        node.close()
    assert wait_for(lambda: ("perception-gear", False) in alive, 10)


def test_decimate_is_even_and_bounded() -> None:
    pts = np.arange(30000, dtype=float).reshape(-1, 3)
    d = decimate(pts, 2000)
    assert d.shape == (2000, 3) and d[0, 0] == 0 and d[-1, 0] == pts[-1, 0]
    assert decimate(pts[:10], 2000).shape == (10, 3)
