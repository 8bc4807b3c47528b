"""The marker node over a real Zenoh bus, and the offline tools on files."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.marker_model import load_marker_model
from cormorant.cli import app
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import MarkerResult
from cormorant.perception.marker.node import MarkerNode
from cormorant.perception.marker.pose import quat_angle_rad, quat_from_rotvec
from cormorant.perception.marker.synth import render_marker_pair
from typer.testing import CliRunner

from tests.bus.test_bus import wait_for
from tests.conftest import until_routed

CAL = StereoCalibration.ideal()
MODEL = load_marker_model("seed001")
P = np.array([-0.03, 0.02, 0.55])
Q = quat_from_rotvec(np.radians([-4.0, 6.0, 2.0]))


def test_node_publishes_pose_and_projection_and_liveliness(bus_pair: tuple[Bus, Bus]) -> None:
    a, b = bus_pair
    settings = Settings()
    settings.marker.generations_per_frame = 12  # deterministic budget, independent of load
    clock = VirtualClock(100.0)
    node = MarkerNode(a, settings, clock, calibration=CAL)
    got: list[MarkerResult] = []
    alive: dict[str, bool] = {}
    b.subscribe("perception/marker", MarkerResult, got.append)
    b.watch_alive(lambda d, ok: alive.__setitem__(d, ok))
    node.start()
    node.start()  # idempotent
    try:
        assert wait_for(lambda: alive.get("perception-marker") is True)
        until_routed(b, "sensor/stereo")
        until_routed(a, "perception/marker")
        left, right = render_marker_pair(CAL, MODEL, P, Q, noise_sigma=2)
        for k in range(8):
            b.publish_stereo(StereoPair(stamp=float(k), left=left, right=right, seq=k))
            wait_for(lambda k=k: any(m.frame_stamp == float(k) for m in got), timeout=5)
        assert wait_for(lambda: len(got) >= 6, timeout=10)
        last = got[-1]
        assert last.detected and last.fitness > 0.8 and last.generations == 12
        assert last.stamp == 100.0  # stamped on the node's clock
        assert np.linalg.norm(np.array(last.position_m) - P) < 0.003
        assert np.degrees(quat_angle_rad(np.array(last.quaternion_xyzw), Q)) < 1.0
        assert len(last.projected_left_px) == 3 and len(last.projected_right_px) == 3
        # the projected red ball lies where the red ball was drawn (disparity positive)
        (ul, vl, rl), (ur, vr, _) = last.projected_left_px[0], last.projected_right_px[0]
        assert rl > 5 and ul > ur and abs(vl - vr) < 0.5
        # a garbage stereo payload is rejected by the bus, the node keeps going
        b.publish_bytes("sensor/stereo", b"CST1garbage")
        b.publish_stereo(StereoPair(stamp=50.0, left=left, right=right, seq=50))
        assert wait_for(lambda: got[-1].frame_stamp == 50.0, timeout=5)
        assert a.rejections.total >= 1
    finally:
        node.close()
        node.close()
    assert wait_for(lambda: alive.get("perception-marker") is False, timeout=3)


def test_node_drops_stale_frames(bus_pair: tuple[Bus, Bus]) -> None:
    """A burst of frames while one is processed: only the newest waiting one is kept."""
    a, b = bus_pair
    settings = Settings()
    settings.marker.generations_per_frame = 40
    node = MarkerNode(a, settings, VirtualClock(0.0), calibration=CAL)
    got: list[MarkerResult] = []
    b.subscribe("perception/marker", MarkerResult, got.append)
    node.start()
    try:
        until_routed(b, "sensor/stereo")
        until_routed(a, "perception/marker")
        left, right = render_marker_pair(CAL, MODEL, P, Q)
        for k in range(30):
            b.publish_stereo(StereoPair(stamp=float(k), left=left, right=right, seq=k))
        time.sleep(0.5)
        assert wait_for(lambda: node.idle and len(got) == node.frames, timeout=30)
        # every frame that arrived was either tracked or dropped, the newest one was tracked
        assert node.received >= 10 and node.dropped > 0
        assert node.frames + node.dropped == node.received
        assert got[-1].frame_stamp == node.last_received_stamp
        stamps = [m.frame_stamp for m in got]
        assert stamps == sorted(stamps) and len(stamps) < node.received
    finally:
        node.close()


# -- offline tools ------------------------------------------------------------------------------
def _files(tmp_path: Path) -> tuple[Path, Path, Path]:
    left, right = render_marker_pair(CAL, MODEL, P, Q, noise_sigma=2)
    lp, rp, cp = tmp_path / "l.png", tmp_path / "r.png", tmp_path / "calib.yaml"
    cv2.imwrite(str(lp), left)
    cv2.imwrite(str(rp), right)
    CAL.save(cp)
    return lp, rp, cp


def test_perceive_marker_prints_the_pose(tmp_path: Path) -> None:
    lp, rp, cp = _files(tmp_path)
    runner = CliRunner()
    args = ["perceive", "marker", "--left", str(lp), "--right", str(rp), "--calib", str(cp)]
    res = runner.invoke(app, args + ["--frames", "6"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out) >= {"detected", "fitness", "position_m", "quaternion_xyzw", "generations", "ms"}
    assert out["detected"] and out["generations"] == 6 * 15
    assert np.linalg.norm(np.array(out["position_m"]) - P) < 0.003
    base = json.loads(runner.invoke(app, args + ["--baseline"]).stdout)
    assert base["detected"] and np.linalg.norm(np.array(base["position_m"]) - P) < 0.005


def test_perceive_marker_bad_files_give_one_line_errors(tmp_path: Path) -> None:
    lp, rp, cp = _files(tmp_path)
    bad_model = tmp_path / "bad.yaml"
    bad_model.write_text("spheres: 3\n")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 100, 3), np.uint8))
    runner = CliRunner()
    base = ["perceive", "marker"]
    cases = [
        (["--left", str(tmp_path / "no.png"), "--right", str(rp), "--calib", str(cp)], "exist"),
        (["--left", str(lp), "--right", str(rp), "--calib", str(lp)], "FileStorage"),
        (["--left", str(cp), "--right", str(rp), "--calib", str(cp)], "cannot be read"),
        (["--left", str(small), "--right", str(small), "--calib", str(cp)], "640x480"),
        (["--left", str(lp), "--right", str(small), "--calib", str(cp)], "right is 100x100"),
        (
            ["--left", str(lp), "--right", str(rp), "--calib", str(cp), "--marker", str(bad_model)],
            "spheres",
        ),
    ]
    for args, needle in cases:
        res = runner.invoke(app, base + args)
        assert res.exit_code == 2, (args, res.output)
        err = res.stderr.strip()
        assert err.startswith("cormorant: error:") and needle in err and "\n" not in err, err


def test_marker_hue_measures_ranges_that_recognise_the_marker(tmp_path: Path) -> None:
    lp, rp, cp = _files(tmp_path)
    out = tmp_path / "measured.yaml"
    runner = CliRunner()
    res = runner.invoke(
        app, ["marker", "hue", "--left", str(lp), "--right", str(rp), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    measured = load_marker_model(out)
    for s, ref in zip(measured.spheres, MODEL.spheres, strict=True):
        lo, hi = s.hue_deg("left")
        span = (hi - lo) % 360
        assert 4 <= span <= 60, (s.color, lo, hi)
        assert s.position_m == ref.position_m
    # the measured model recognises the marker as well as the shipped one
    res = runner.invoke(
        app,
        ["perceive", "marker", "--left", str(lp), "--right", str(rp), "--calib", str(cp),
         "--marker", str(out), "--frames", "6"],
    )  # fmt: skip
    assert json.loads(res.stdout)["detected"]
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), np.full((480, 640, 3), (30, 20, 5), np.uint8))
    res = runner.invoke(app, ["marker", "hue", "--left", str(empty), "--right", str(rp)])
    assert res.exit_code == 2 and "no red ball" in res.stderr
