"""The 3D scene follows the bus: cloud, skids, jaws, marker and vehicle frames, camera."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.link import CalibrationServer
from cormorant.charts.profiles import profile_of
from cormorant.clock import WallClock
from cormorant.config import Settings
from cormorant.dashboard.hub import Hub
from cormorant.dashboard.scene import Scene, default_camera_pose, skid_segments, wxyz_of
from cormorant.msgs.types import ClampStatus, GearResult, MarkerResult, PointCloud

from tests.conftest import free_port, wait_for


def wait_heard(hub: Hub, name: str, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and hub.latest(name) is None:
        time.sleep(0.02)
    assert hub.latest(name) is not None, f"the hub never heard {name}"


@pytest.fixture
def scene(bus_pair: tuple[Bus, Bus]) -> Any:
    door_bus, _ = bus_pair
    hub = Hub(door_bus, WallClock())
    hub.start()
    settings = Settings(dock="test", dashboard={"viser_port": free_port()})
    sc = Scene(hub, settings, settings.dashboard.viser_port)
    sc.start()
    yield sc
    sc.close()
    hub.close()


def test_scene_draws_what_the_pipelines_report(scene: Scene, bus_pair: tuple[Bus, Bus]) -> None:
    _, peer = bus_pair
    pts = [(0.01 * i, 0.0, 0.5) for i in range(50)]
    peer.publish("perception/gear/cloud", PointCloud(stamp=1.0, points_m=pts))
    th = math.radians(8.0)
    peer.publish(
        "perception/gear",
        GearResult(
            stamp=1.0,
            detected=True,
            center_m=(0.0, 0.05, 0.5),
            direction=(0.0, 1.0, 0.0),
            spacing_m=0.12,
            center_platform_m=(0.02, 0.01, 0.0),
            yaw_platform_rad=th,
        ),
    )
    peer.publish("actuator/clamp/status", ClampStatus(stamp=1.0, gap_m=0.2, load_n=15.0))
    peer.publish(
        "perception/marker",
        MarkerResult(
            stamp=1.0,
            detected=True,
            fitness=0.9,
            position_m=(0.0, 0.0, 0.6),
            quaternion_xyzw=(0.0, 0.0, 0.0, 1.0),
        ),
    )
    for name in ("cloud", "gear", "clamp", "marker"):
        wait_heard(scene.hub, name)
    scene.update()
    h = scene.handles
    assert len(h["/camera/gear_cloud"].points) == 50
    # each jaw's inner face at +-gap/2 (gap 0.2 m), standing on the deck (ClampConfig's sizes)
    c = scene.settings.clamp
    half = 0.1 + c.jaw_thickness_m / 2
    assert np.allclose(h["/platform/jaw_left"].position, (-half, 0.0, c.jaw_height_m / 2))
    assert np.allclose(h["/platform/jaw_right"].position, (half, 0.0, c.jaw_height_m / 2))
    segs = np.asarray(h["/platform/skids"].points)
    assert segs.shape == (2, 2, 3)
    # the two skid axes are 0.12 m apart, centred on the gear, turned by theta
    mids = segs.mean(axis=1)
    assert np.linalg.norm(mids[0] - mids[1]) == pytest.approx(0.12, abs=1e-3)
    assert np.allclose(mids.mean(axis=0), (0.02, 0.01, 0.0), atol=1e-3)
    d = segs[0, 1] - segs[0, 0]
    assert math.atan2(-d[0], d[1]) == pytest.approx(th, abs=1e-3)
    assert np.allclose(h["/platform/vehicle"].position, (0.02, 0.01, 0.0))
    assert np.allclose(h["/camera/marker"].wxyz, (1.0, 0.0, 0.0, 0.0))
    assert "/camera/frustum" in h
    # a lost marker hides its frame rather than leaving a stale one
    peer.publish("perception/marker", MarkerResult(stamp=2.0, detected=False, fitness=0.1))
    end = time.monotonic() + 5
    while time.monotonic() < end and scene.hub.latest("marker").msg.detected:
        time.sleep(0.02)
    scene.update()
    assert h["/camera/marker"].visible is False


def test_the_scene_takes_the_camera_from_its_driver(
    scene: Scene, bus_pair: tuple[Bus, Bus]
) -> None:
    """No camera on the bus: the scene and the page say so; the driver's calibration then moves
    the camera frame to where the calibration mounts it, and the page's camera is its."""
    _, peer = bus_pair
    assert scene.camera["heard"] is False and "no calibration heard" in scene.camera["source"]
    ptc = np.eye(4)
    ptc[:3, 3] = (0.02, -0.03, 0.12)
    cal = StereoCalibration.ideal(800, 600, 700.0, 0.08, platform_T_camera=ptc)
    cal.source = "calibration file stereo.yaml"
    server = CalibrationServer(peer, WallClock())
    handle = server.start()
    try:
        server.publish(cal)
        assert wait_for(lambda: np.allclose(scene.handles["/camera"].position, (0.02, -0.03, 0.12)))
        cam = scene.camera
        assert cam["heard"] is True and cam["source"] == "calibration file stereo.yaml"
        assert (cam["width"], cam["height"], cam["fx"]) == (800, 600, 700.0)
        assert cam is scene.hub.rig.camera  # the page's meta holds this same dict
    finally:
        handle.undeclare()


def test_the_scene_cannot_be_shared_around_the_door(scene: Scene) -> None:
    # viser's own request_share_url opens a tunnel to a public relay; ours is replaced
    assert "request_share_url" in vars(scene.server)
    assert scene.server.request_share_url() is None


def test_frames_and_segments() -> None:
    t = default_camera_pose(profile_of("uaav").camera_mount)
    assert np.allclose(t[:3, :3] @ np.array([0, 0, 1.0]), (0, 0, 1))  # looks up
    t = default_camera_pose(profile_of("auv").camera_mount)
    assert np.allclose(t[:3, :3] @ np.array([0, 0, 1.0]), (1, 0, 0))  # looks forward
    assert np.allclose(wxyz_of(np.eye(3)), (1, 0, 0, 0))
    segs = skid_segments(np.zeros(3), np.array([0, 1.0, 0]), 0.1, np.array([0, 0, 1.0]), 0.3)
    assert np.allclose(segs[:, :, 0], [[-0.05, -0.05], [0.05, 0.05]])
    assert np.allclose(segs[:, :, 1], [[-0.15, 0.15], [-0.15, 0.15]])
