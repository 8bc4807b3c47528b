"""The station's stereo rig as every view of it sees it: the camera's calibration, and the left
camera the views project with.

The calibration is the camera driver's, from the bus (``sensor/stereo/calibration``,
:mod:`cormorant.camera.link`): the dashboard's page and scene, the trial logs and their exports
show the camera the pipelines use because they all take it from the same place. Until the driver
is heard (no camera on the bus yet) a view shows an ideal camera and says so in ``source``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from cormorant import frames
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.link import CalibrationFollower

log = logging.getLogger("cormorant.rig")
#: the ``source`` of the placeholder shown until the camera's driver is heard
NOT_HEARD = "ideal camera (no calibration heard from the camera yet)"


class RigCalibration:
    """The camera driver's calibration for a view, and :func:`camera_model` of it.

    :attr:`camera` is one dict updated in place when a calibration arrives (the page's meta and
    the scenes hold it); :attr:`version` counts the changes, and ``on_change`` is called after
    each one (from a bus thread)."""

    def __init__(
        self, bus: Bus, on_change: Callable[[StereoCalibration, str], None] | None = None
    ) -> None:
        self._lock = threading.Lock()
        self._on_change = on_change
        self._cal = StereoCalibration.ideal()
        self._source = NOT_HEARD
        self.heard = False
        self.version = 0
        self.camera: dict[str, Any] = camera_model(self._cal, self._source)
        self.follower = CalibrationFollower(bus, self._take)

    def start(self) -> None:
        self.follower.start()

    def current(self) -> tuple[StereoCalibration, str]:
        """(calibration, where it came from)."""
        with self._lock:
            return self._cal, self._source

    def _take(self, cal: StereoCalibration) -> None:
        source = cal.source or "the camera's driver"
        model = camera_model(cal, source)
        with self._lock:
            self._cal, self._source, self.heard = cal, source, True
            self.camera.clear()
            self.camera.update(model)
            self.version += 1
        if self._on_change is not None:
            self._on_change(cal, source)

    def close(self) -> None:
        self.follower.close()


def platform_T_camera(cal: StereoCalibration, mount: frames.CameraMount) -> np.ndarray:
    """The left camera's pose on the platform: the calibration's, else the default of the
    camera's ``mount`` (a profile's :attr:`~cormorant.charts.profile.Profile.camera_mount`)."""
    ptc = getattr(cal, "platform_T_camera", None)
    if ptc is not None:
        return np.asarray(ptc, dtype=float)
    return frames.default_camera_pose(mount)


def camera_model(cal: StereoCalibration, source: str) -> dict[str, Any]:
    """The left camera a view projects with onto the raw image: results are in the rectified
    left frame, so a point is turned back by R1^T into the raw camera and projected with K_l
    (distortion ignored: a few pixels)."""
    k = np.asarray(cal.K_l, dtype=float)
    r1 = np.asarray(cal.rectification.R1, dtype=float)
    ptc = getattr(cal, "platform_T_camera", None)
    return {
        "raw_R_rect": r1.T.tolist(),
        "fx": float(k[0, 0]),
        "fy": float(k[1, 1]),
        "cx": float(k[0, 2]),
        "cy": float(k[1, 2]),
        "width": int(cal.size[0]),
        "height": int(cal.size[1]),
        "platform_T_camera": None if ptc is None else np.asarray(ptc, dtype=float).tolist(),
        "source": source,
        "heard": source != NOT_HEARD,
    }
