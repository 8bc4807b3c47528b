"""A gear held by the jaws: the pipeline leaves the jaws' own points out, given the gap."""

from __future__ import annotations

import time

import numpy as np
import pytest
from cormorant.bus.keys import CLAMP_STATUS
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.types import ClampCmd, ClampStatus
from cormorant.perception.gear.node import GearNode
from cormorant.perception.gear.pipeline import GearPipeline


@pytest.fixture(scope="module")
def held() -> tuple[object, np.ndarray, np.ndarray, float]:
    from cormorant.sim import make_world

    w = make_world("uaav-nominal", seed=2, offset_x_m=0.0, offset_y_m=0.0, angle_deg=0.0)
    while w.truth().phase != "landed" and w.t < 8.0:
        w.step(0.005)
    w.clamp_command(ClampCmd(stamp=w.t, action="close", target_gap_m=0.05, max_load_n=20.0))
    for _ in range(1200):  # 6 s: the jaws close onto the skids and hold them
        w.step(0.005)
    st = w.clamp_status()
    assert st.load_n > 10.0 and st.gap_m < 0.3
    left, right = w.render_stereo()
    return w, left, right, st.gap_m


def test_held_gear_is_seen_once_the_jaws_are_left_out(held) -> None:
    w, left, right, gap = held
    blind = GearPipeline(w.calibration)
    r = blind.process(left, right).result
    assert not r.detected  # jaws and skids merge: the priors break
    pipe = GearPipeline(w.calibration)
    pipe.set_jaw_gap(gap)
    fr = pipe.process(left, right)
    assert fr.result.detected, fr.result.rejected
    t = w.truth()
    assert np.linalg.norm(np.subtract(fr.result.center_m, t.gear_center_m)) < 0.004
    assert abs(fr.result.spacing_m - t.gear_spacing_m) < 0.002
    # no fitted point lies in a jaw
    T = w.calibration.platform_T_camera
    P = fr.cloud_m @ T[:3, :3].T + T[:3, 3]
    assert not np.any(np.abs(P[:, 0]) > 0.5 * gap + 0.001)


def test_jaws_are_not_guessed_without_the_platform_pose(held) -> None:
    from cormorant.camera.calibration import StereoCalibration

    w, left, right, gap = held
    c = w.calibration
    bare = StereoCalibration(c.image_width, c.image_height, c.K_l, c.D_l, c.K_r, c.D_r, c.R, c.T)
    pipe = GearPipeline(bare)
    pipe.set_jaw_gap(gap)
    fr = pipe.process(left, right)
    assert pipe._in_jaws(fr.depth, np.ones(left.shape[:2], bool)) is None


def test_node_follows_the_clamp_status(bus_pair, held) -> None:
    a, b = bus_pair
    w, left, right, gap = held
    node = GearNode(a, Settings(dock="test"), VirtualClock(0.0), calibration=w.calibration)
    node.start()
    try:
        end = time.monotonic() + 20.0
        while node.pipeline.jaw_gap_m != pytest.approx(gap) and time.monotonic() < end:
            b.publish(CLAMP_STATUS, ClampStatus(stamp=1.0, gap_m=gap, load_n=20.0))
            time.sleep(0.05)
        assert node.pipeline.jaw_gap_m == pytest.approx(gap)
    finally:
        node.close()


def test_a_gear_under_a_net_is_measured_and_the_strands_in_the_sweep_reported() -> None:
    """A net drifting low over the gear, strands across the skids and hanging between them and
    the jaws: the gear is measured between the strands (the view was rejected whole before),
    and what lies in the jaws' sweep is reported, where it is, for the chart to refuse to close
    on."""
    from cormorant.sim import make_world

    w = make_world("uaav-gear-net", seed=3)
    while w.truth().phase != "landed" and w.t < 8.0:
        w.step(0.005)
    for _ in range(40):
        w.step(0.005)
    left, right = w.render_stereo()
    pipe = GearPipeline(w.calibration)
    pipe.set_jaw_gap(w.clamp_status().gap_m)
    r = pipe.process(left, right).result
    t = w.truth()
    assert r.detected, r.rejected
    assert np.linalg.norm(np.subtract(r.center_m, t.gear_center_m)) < 0.003
    assert r.sweep_checked and r.obstructions
    ob = r.obstructions[0]
    assert ob.kind == "strand"
    # between a skid and a jaw, under the jaws' height
    x, y, z = ob.center_platform_m
    assert 0.5 * r.target_gap_m < abs(x) < 0.5 * w.clamp_status().gap_m
    assert abs(y) < Settings().clamp.l_m and 0.0 < z < Settings().clamp.jaw_height_m


def test_offline_tool_takes_the_jaw_gap(held, tmp_path) -> None:
    import json

    import cv2
    from cormorant.cli import app
    from typer.testing import CliRunner

    w, left, right, gap = held
    cv2.imwrite(str(tmp_path / "L.png"), left)
    cv2.imwrite(str(tmp_path / "R.png"), right)
    w.calibration.save(tmp_path / "c.yaml")
    args = ["perceive", "gear", "--left", str(tmp_path / "L.png"), "--right"]
    args += [str(tmp_path / "R.png"), "--calib", str(tmp_path / "c.yaml")]
    runner = CliRunner()
    blind = runner.invoke(app, args)
    assert blind.exit_code == 1 and json.loads(blind.stdout)["detected"] is False
    seen = runner.invoke(app, [*args, "--jaw-gap-m", f"{gap:.4f}"])
    assert seen.exit_code == 0, seen.output
    assert json.loads(seen.stdout)["detected"] is True
    bad = runner.invoke(app, [*args, "--jaw-gap-m", "-1"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
