"""The stereo camera's calibration on the bus (``sensor/stereo/calibration``), as ROS's
``camera_info`` travels beside its images.

The camera's driver owns the calibration: the file it was configured with, or the simulated
camera its twin films with. :class:`CalibrationServer` (the driver's side) publishes a
:class:`~cormorant.msgs.types.StereoCameraInfo` when the camera opens or its calibration changes,
and answers a query on the key with the newest one. :class:`CalibrationFollower` (perception,
the dashboard) subscribes, asks once at start, and asks again whenever the driver's liveliness
token comes back (a driver restarted, or one that started after the follower), so nobody needs
to be started in order. A message that is no usable calibration is rejected and counted on the
bus (``bus/report``) like any malformed payload, and the calibration held stays.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from cormorant.bus.codec import CodecError, decode, encode
from cormorant.bus.keys import STEREO_CALIBRATION
from cormorant.bus.session import Bus
from cormorant.camera.calibration import CalibrationError, StereoCalibration
from cormorant.clock import Clock
from cormorant.msgs.types import CameraIntrinsics, StereoCameraInfo

log = logging.getLogger("cormorant.camera")
#: the liveliness token of the stereo camera's driver (``alive/stereo``)
STEREO_DRIVER = "stereo"


def _flat(a: Any) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def info_of(cal: StereoCalibration, stamp: float, frame_id: str = "camera") -> StereoCameraInfo:
    """The calibration as its message (rectification included, as ``camera_info`` carries it)."""
    rect = cal.rectification

    def one(k: np.ndarray, d: np.ndarray, r: np.ndarray, p: np.ndarray) -> CameraIntrinsics:
        dist = _flat(d)
        model = "plumb_bob" if len(dist) <= 5 else "rational_polynomial"
        return CameraIntrinsics(distortion_model=model, k=_flat(k), d=dist, r=_flat(r), p=_flat(p))

    ptc = cal.platform_T_camera
    return StereoCameraInfo(
        stamp=stamp,
        frame_id=frame_id,
        width_px=int(cal.image_width),
        height_px=int(cal.image_height),
        left=one(cal.K_l, cal.D_l, rect.R1, rect.P1),
        right=one(cal.K_r, cal.D_r, rect.R2, rect.P2),
        right_R_left=_flat(cal.R),
        right_t_left_m=tuple(_flat(cal.T)),  # three, by its shape (3, 1)
        baseline_m=cal.baseline_m,
        platform_T_camera=None if ptc is None else _flat(ptc),
        source=cal.source,
    )


def calibration_of(info: StereoCameraInfo) -> StereoCalibration:
    """The calibration a message describes, or :class:`CalibrationError` saying why it cannot be
    used (distortion OpenCV does not know, a rig that cannot be rectified)."""
    if len(info.left.d) not in (4, 5, 8, 12, 14) or len(info.right.d) not in (4, 5, 8, 12, 14):
        raise CalibrationError("distortion must have 4, 5, 8, 12 or 14 coefficients")
    cal = StereoCalibration(
        image_width=info.width_px,
        image_height=info.height_px,
        K_l=np.array(info.left.k, np.float64).reshape(3, 3),
        D_l=np.array(info.left.d, np.float64),
        K_r=np.array(info.right.k, np.float64).reshape(3, 3),
        D_r=np.array(info.right.d, np.float64),
        R=np.array(info.right_R_left, np.float64).reshape(3, 3),
        T=np.array(info.right_t_left_m, np.float64).reshape(3, 1),
        platform_T_camera=None
        if info.platform_T_camera is None
        else np.array(info.platform_T_camera, np.float64).reshape(4, 4),
        source=info.source,
    )
    try:
        rect = cal.rectification  # computed here, once, rather than at the first pair
    except cv2.error as exc:
        raise CalibrationError(
            f"calibration cannot rectify: {str(exc).strip().splitlines()[-1]}"
        ) from exc
    if not np.isfinite(rect.P2).all() or rect.focal_px <= 0:
        raise CalibrationError("calibration rectifies to a degenerate camera")
    return cal


def same(a: StereoCameraInfo | None, b: StereoCameraInfo | None) -> bool:
    """The two messages describe one calibration (their stamps aside)."""
    if a is None or b is None:
        return a is b
    return a.model_dump(exclude={"stamp"}) == b.model_dump(exclude={"stamp"})


class CalibrationServer:
    """The driver's side: publish the camera's calibration, and answer for the newest one."""

    def __init__(self, bus: Bus, clock: Clock) -> None:
        self.bus = bus
        self.clock = clock
        self._lock = threading.Lock()
        self._info: StereoCameraInfo | None = None
        self.published = 0
        self.answered = 0

    def start(self) -> Any:
        """Declare the queryable; returns its handle (undeclared by the owner)."""
        return self.bus.queryable(self.bus.keys.stereo_calibration, self._answer)

    @property
    def info(self) -> StereoCameraInfo | None:
        with self._lock:
            return self._info

    def hold(self, cal: StereoCalibration, frame_id: str = "camera") -> StereoCameraInfo:
        """Answer queries with ``cal`` from now on (without telling the bus)."""
        info = info_of(cal, self.clock.now(), frame_id)
        with self._lock:
            self._info = info
        return info

    def publish(self, cal: StereoCalibration, frame_id: str = "camera") -> StereoCameraInfo:
        """Hold ``cal`` and tell the bus (the camera opened, or its calibration changed)."""
        info = self.hold(cal, frame_id)
        self.bus.publish(STEREO_CALIBRATION, info)
        self.published += 1
        return info

    def _answer(self, key: str, payload: bytes) -> bytes | None:
        if payload:  # the question carries nothing: anything else is garbage, counted
            self.bus.rejections.reject(
                key, f"a calibration query carries no payload ({len(payload)} bytes)"
            )
            return None
        with self._lock:
            info = self._info
        if info is None:  # no camera opened yet: no answer, the follower asks again later
            return None
        self.answered += 1
        return encode(info)


class CalibrationFollower:
    """The user's side: the camera driver's calibration, as soon as it can be had.

    ``on_calibration(cal)`` is called (from a bus thread) with the first calibration and with
    each one that differs from the last; :attr:`calibration` holds the newest. It asks the
    driver at :meth:`start` and whenever the driver's token ``alive/stereo`` appears, on a thread
    of its own (a query waits for its replies; a bus callback must not)."""

    def __init__(
        self,
        bus: Bus,
        on_calibration: Callable[[StereoCalibration], None] | None = None,
        driver: str = STEREO_DRIVER,
        query_timeout_s: float = 2.0,
    ) -> None:
        self.bus = bus
        self.on_calibration = on_calibration
        self.driver = driver
        self.query_timeout_s = query_timeout_s
        self._lock = threading.Lock()
        self._info: StereoCameraInfo | None = None
        self.calibration: StereoCalibration | None = None
        #: calibrations taken (the first and each change), queries sent
        self.updates = 0
        self.queries = 0
        self._ask = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: list[Any] = []

    def start(self) -> list[Any]:
        """Subscribe, watch the driver's token, ask once; returns the bus handles (idempotent)."""
        if self._thread is not None:
            return []
        self._thread = threading.Thread(target=self._run, name="calibration-follower", daemon=True)
        self._thread.start()
        self._handles = [
            self.bus.subscribe(STEREO_CALIBRATION, StereoCameraInfo, self.take),
            self.bus.watch_alive(self._on_alive),
        ]
        self.ask()
        return list(self._handles)

    def ask(self) -> None:
        """Query the driver for its calibration now (on the follower's thread)."""
        self._ask.set()

    def _on_alive(self, driver: str, alive: bool) -> None:
        if driver == self.driver and alive:
            self.ask()  # a driver that (re)started: its calibration may be another

    def _run(self) -> None:
        key = self.bus.keys.stereo_calibration
        while not self._stop.is_set():
            if not self._ask.wait(timeout=0.5):
                continue
            self._ask.clear()
            if self._stop.is_set():
                return
            self.queries += 1
            try:
                replies = self.bus.query(key, timeout_s=self.query_timeout_s)
            except Exception as exc:  # the session closing under us
                log.debug("calibration query failed: %s", exc)
                continue
            for payload in replies:
                try:
                    info = decode(payload, StereoCameraInfo)
                except CodecError as exc:
                    self.bus.rejections.reject(key, str(exc))
                    continue
                self.take(info)

    def take(self, info: StereoCameraInfo) -> None:
        """A calibration heard (published, or a query's answer): kept when it is usable."""
        with self._lock:
            if same(info, self._info):
                return
        try:
            cal = calibration_of(info)
        except CalibrationError as exc:
            self.bus.rejections.reject(self.bus.keys.stereo_calibration, str(exc))
            log.warning("camera calibration rejected: %s", exc)
            return
        with self._lock:
            if same(info, self._info):  # the same one by the other path meanwhile
                return
            self._info, self.calibration = info, cal
            self.updates += 1
        log.info(
            "camera calibration %dx%d px from %s", cal.image_width, cal.image_height, cal.source
        )
        if self.on_calibration is not None:
            self.on_calibration(cal)

    @property
    def info(self) -> StereoCameraInfo | None:
        with self._lock:
            return self._info

    def close(self) -> None:
        handles, self._handles = self._handles, []
        self.bus.undeclare(handles)
        self._stop.set()
        self._ask.set()
        if self._thread is not None:
            self._thread.join(timeout=self.query_timeout_s + 1.0)
            self._thread = None
