"""Factories of the hardware adapters from the configuration (``Settings.drivers``).

One place that knows how each real device is opened, so the CLI's startup checks, the device
nodes (``XNode(bus, settings, clock)`` without a factory) and any other process open them the
same way. Each factory raises :class:`~cormorant.drivers.base.DeviceError` (or
``CalibrationError``) with a one-line reason.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cormorant.camera.calibration import CalibrationError, StereoCalibration
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.drivers.base import DeviceError

HARDWARE_DEVICES = ("stereo", "pressure", "clamp", "nav", "thrusters")


def load_calibration(settings: Settings) -> StereoCalibration:
    """The stereo calibration of the configuration, or DeviceError saying what is wrong."""
    path = settings.drivers.calibration
    if path is None:
        raise DeviceError("no stereo calibration: set drivers.calibration or --calib FILE")
    try:
        return StereoCalibration.load(path)
    except CalibrationError as exc:
        raise DeviceError(str(exc).splitlines()[0]) from exc


def hardware_factory(device: str, settings: Settings, clock: Clock) -> Callable[[], Any]:
    """A zero-argument opener of the real ``device``; each call opens it anew."""
    d = settings.drivers
    if device == "stereo":
        from cormorant.drivers.camera import VideoStereoCamera

        calib = load_calibration(settings)

        def camera() -> Any:
            # the image size is checked on every open: a camera replugged in another mode must
            # not pass silently with a calibration of another resolution
            cam = VideoStereoCamera(d.camera_left, d.camera_right, clock)
            try:
                cam.check_calibration(calib)
            except DeviceError:
                cam.close()
                raise
            return cam

        return camera
    if device == "pressure":
        from cormorant.drivers.pressure import Esp32PressureArray

        return lambda: Esp32PressureArray(d.serial_port, d, clock)
    if device == "clamp":
        from cormorant.drivers.clamp import Esp32Clamp

        return lambda: Esp32Clamp(d.serial_port, d, settings.clamp, clock)
    if device == "nav":
        from cormorant.drivers.nav import SerialNav

        return lambda: SerialNav(d.nav_port, d.nav_baud, clock, d.comm_timeout_s)
    if device == "thrusters":
        from cormorant.drivers.thrusters import SerialThrusters

        return lambda: SerialThrusters(d.thrusters_port, d.thrusters_baud, clock, d.comm_timeout_s)
    raise ValueError(f"unknown device {device!r}; known: {', '.join(HARDWARE_DEVICES)}")
