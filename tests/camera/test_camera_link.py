"""The camera's calibration on the bus (``sensor/stereo/calibration``), over real Zenoh sessions:
the message round trip, the twin that publishes its world's camera, a pipeline that waits for
the calibration and asks again when the camera's driver comes back, and the image-size check."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from cormorant.bus import keys as K
from cormorant.bus.codec import encode
from cormorant.bus.session import Bus
from cormorant.camera.calibration import CalibrationError, StereoCalibration
from cormorant.camera.link import (
    CalibrationFollower,
    CalibrationServer,
    calibration_of,
    info_of,
)
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import GearResult, StereoCameraInfo
from cormorant.perception.gear.node import GearNode

from tests.conftest import wait_for
from tests.perception.gear.test_gear_synth import Scene


def _rig() -> StereoCalibration:
    cal = StereoCalibration.ideal(800, 600, 700.0, 0.08, platform_T_camera=np.eye(4))
    cal.D_l = np.array([-0.1, 0.02, 0.001, -0.001, 0.0])
    cal.R = np.array([[1.0, 0.0, 0.01], [0.0, 1.0, 0.0], [-0.01, 0.0, 1.0]])
    cal.source = "calibration file rig.yaml"
    return cal


def test_a_calibration_survives_its_message() -> None:
    cal = _rig()
    info = info_of(cal, 5.0, "camera")
    assert (info.width_px, info.height_px) == (
        800,
        600,
    ) and info.left.distortion_model == "plumb_bob"
    assert info.baseline_m == pytest.approx(0.08) and info.source == cal.source
    # the rectified projection travels as camera_info's P: the right one carries -f * B
    assert info.right.p[3] == pytest.approx(-info.right.p[0] * 0.08)
    back = calibration_of(StereoCameraInfo.model_validate_json(encode(info)))
    assert back.size == cal.size and back.source == cal.source
    for name in ("K_l", "D_l", "K_r", "D_r", "R", "T", "platform_T_camera"):
        assert np.array_equal(getattr(back, name), getattr(cal, name)), name
    assert np.allclose(back.rectification.P2, cal.rectification.P2)
    bad = info.model_copy(update={"left": info.left.model_copy(update={"d": [0.0] * 6})})
    with pytest.raises(CalibrationError, match="coefficients"):
        calibration_of(bad)


def test_a_late_follower_asks_and_a_bad_calibration_is_rejected(
    bus_pair: tuple[Bus, Bus],
) -> None:
    driver_bus, user_bus = bus_pair
    server = CalibrationServer(driver_bus, VirtualClock(3.0))
    handle = server.start()
    follower = CalibrationFollower(user_bus)
    try:
        server.publish(_rig())  # before anyone listens: only the query can bring it
        follower.start()
        assert wait_for(lambda: follower.calibration is not None)
        assert follower.calibration is not None and follower.calibration.size == (800, 600)
        assert server.answered >= 1 and follower.updates == 1
        # a query that carries something is garbage: no answer, counted by the driver
        key = user_bus.keys.stereo_calibration
        assert user_bus.query(key, b"\x00junk", timeout_s=2.0) == []
        assert "no payload" in str(driver_bus.rejections.snapshot()[key]["last_reason"])
        # a calibration that cannot be used is counted and logged; the one held stays
        info = info_of(_rig(), 4.0)
        bad = info.model_copy(update={"right": info.right.model_copy(update={"d": [1.0] * 7})})
        driver_bus.publish(K.STEREO_CALIBRATION, bad)
        assert wait_for(lambda: key in user_bus.rejections.snapshot())
        assert "coefficients" in str(user_bus.rejections.snapshot()[key]["last_reason"])
        assert follower.calibration.size == (800, 600) and follower.updates == 1
    finally:
        follower.close()
        handle.undeclare()


def test_the_camera_twin_publishes_its_scenes_calibration(bus_pair: tuple[Bus, Bus]) -> None:
    from cormorant.drivers.station import SimStation

    station_bus, user_bus = bus_pair
    s = Settings(dock="test")
    s.sim.scenario = "uaav-nominal"
    s.drivers.stereo_rate_hz = 10.0
    clock = VirtualClock(0.0)
    station = SimStation(station_bus, s, clock, devices=("stereo",))
    heard: list[StereoCameraInfo] = []
    user_bus.subscribe(K.STEREO_CALIBRATION, StereoCameraInfo, heard.append)
    follower = CalibrationFollower(user_bus)
    try:
        station.start()
        station.run_for(0.5)  # a few pairs: the calibration goes out before the first
        server = station.nodes["stereo"].calibration_server  # type: ignore[attr-defined]
        assert server.published == 1  # once, not with every pair
        assert wait_for(lambda: heard)
        # a node started now gets it by asking (the driver answers with the newest)
        follower.start()
        assert wait_for(lambda: follower.calibration is not None)
        cal, world = follower.calibration, station.world.world.calibration
        assert cal is not None and cal.size == world.size
        assert np.array_equal(cal.K_l, world.K_l) and np.array_equal(cal.T, world.T)
        assert np.array_equal(cal.platform_T_camera, world.platform_T_camera)
        assert cal.source == "simulated camera of scenario uaav-nominal" == heard[0].source
    finally:
        follower.close()
        station.close()


def _send_until(bus: Bus, pair: StereoPair, done: object, tries: int = 20) -> bool:
    """Publish ``pair`` until ``done()`` (a large sample may be dropped by a loaded link, and
    the first pair through a pipeline may take seconds); ``done`` is what the caller asserts."""
    for _ in range(tries):
        bus.publish_stereo(pair)
        if wait_for(done, 5.0):
            return True
    return False


def test_a_pipeline_waits_for_the_calibration_and_asks_again_when_the_driver_returns(
    bus_pair: tuple[Bus, Bus],
) -> None:
    node_bus, driver_bus = bus_pair
    sc = Scene(center_xy=(-0.02, 0.01), yaw_rad=np.radians(-8))
    left, right = sc.pair()
    clock = VirtualClock(50.0)
    node = GearNode(node_bus, Settings(dock="test"), clock)
    results: list[GearResult] = []
    lock = threading.Lock()

    def on_gear(m: GearResult) -> None:
        with lock:
            results.append(m)

    driver_bus.subscribe(K.GEAR, GearResult, on_gear)
    node.start()
    handles: list[object] = []
    try:
        # no camera driver yet: pairs are dropped and counted, nothing is made of them
        assert _send_until(driver_bus, StereoPair(1.0, left, right, 1), lambda: node.unusable)
        assert node.before_calibration >= 1 and node.size_rejected == 0
        assert node.calibration is None and node.frames == 0 and node.pipeline is None

        # the driver comes: it holds the calibration and its token appears (nothing published:
        # the node asks when it sees the token)
        server = CalibrationServer(driver_bus, clock)
        handles += [server.start()]
        server.hold(sc.calib)
        handles.append(driver_bus.declare_alive("stereo"))
        assert _send_until(
            driver_bus,
            StereoPair(2.0, left, right, 2),
            lambda: any(r.frame_stamp == 2.0 for r in results),
        )
        with lock:
            first = [r for r in results if r.frame_stamp == 2.0][0]
        assert first.detected and node.calibration is not None
        assert node.calibration.size == (640, 480)

        # the driver restarts with a camera of another size: its token goes and comes back
        for h in handles:
            h.undeclare()  # type: ignore[attr-defined]
        handles.clear()
        small = StereoCalibration.ideal(320, 240, 300.0, 0.06)
        small.source = "calibration file small.yaml"
        server = CalibrationServer(driver_bus, clock)
        handles.append(server.start())
        server.hold(small)
        handles.append(driver_bus.declare_alive("stereo"))
        follower = node._follower
        assert follower is not None
        assert wait_for(lambda: follower.updates == 2, 20)
        # the old camera's pairs are now of the wrong size: a counted rejection with a reason
        assert _send_until(driver_bus, StereoPair(3.0, left, right, 3), lambda: node.size_rejected)
        reason = str(node_bus.rejections.snapshot()[node_bus.keys.stereo]["last_reason"])
        assert "640x480 px" in reason and "small.yaml" in reason and "320x240 px" in reason
        assert node.calibration is not None and node.calibration.size == (320, 240)
        with lock:
            assert not any(r.frame_stamp == 3.0 for r in results)
        # and the new camera's own pairs are processed again
        tiny = StereoPair(4.0, left[::2, ::2].copy(), right[::2, ::2].copy(), 4)
        assert _send_until(driver_bus, tiny, lambda: any(r.frame_stamp == 4.0 for r in results))
    finally:
        node.close()
        for h in handles:
            h.undeclare()  # type: ignore[attr-defined]
