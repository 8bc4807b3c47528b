"""The stereo camera: two ``cv2.VideoCapture`` sources, or one side-by-side frame split in half.

A source is a device index (``"0"``), a device path (``/dev/video0``, or a udev name such as
``/dev/cormorant-stereo``), a file or a URL (GStreamer/RTSP as OpenCV supports). Both images of a
pair are grabbed first and decoded after (``grab`` then ``retrieve``), which keeps two USB
cameras as close in time as OpenCV allows, and share one stamp from the clock. A camera that is
absent or cannot be opened raises :class:`DeviceError` with a one-line reason.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.clock import Clock, WallClock
from cormorant.drivers.base import DeviceError
from cormorant.msgs.stereo import StereoPair
from cormorant.sim.interface import WorldPort
from cormorant.sim.link import WorldUnavailable


def _source(spec: str) -> int | str:
    return int(spec) if spec.strip().isdigit() else spec


def _open(spec: str) -> cv2.VideoCapture:
    src = _source(spec)
    if isinstance(src, str) and "://" not in src and not os.path.exists(src):
        raise DeviceError(f"camera {spec} does not exist")
    if isinstance(src, int) and not os.path.exists(f"/dev/video{src}"):
        raise DeviceError(f"camera {spec} is absent (no /dev/video{src})")
    cap = cv2.VideoCapture(src)
    if not cap.isOpened():
        cap.release()
        raise DeviceError(f"camera {spec} cannot be opened")
    return cap


class VideoStereoCamera:
    """A stereo pair from ``left`` and ``right`` sources, or from ``left`` alone when side by side.

    ``loop`` restarts a file at its end (for bench runs); otherwise ``read`` returns None there.
    """

    def __init__(
        self,
        left: str,
        right: str | None,
        clock: Clock,
        loop: bool = False,
        frame_id: str = "camera",
    ) -> None:
        self.clock = clock
        self.loop = loop
        self.frame_id = frame_id
        self.specs = (left, right)
        self._caps = [_open(left)]
        if right is not None:
            try:
                self._caps.append(_open(right))
            except DeviceError:
                self._caps[0].release()
                raise
        self._seq = 0
        self._first: StereoPair | None = None
        #: the calibration the images were checked against (the driver publishes it)
        self.calibration: StereoCalibration | None = None

    @property
    def side_by_side(self) -> bool:
        return len(self._caps) == 1

    def _grab_all(self) -> bool:
        return all(c.grab() for c in self._caps)

    def read(self) -> StereoPair | None:
        if self._first is not None:
            pair, self._first = self._first, None
            return pair
        stamp = self.clock.now()
        ok = self._grab_all()
        if not ok and self.loop:
            for c in self._caps:
                c.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok = self._grab_all()
        if not ok:
            return None
        frames = []
        for c in self._caps:
            good, img = c.retrieve()
            if not good or img is None:
                return None
            frames.append(img)
        if self.side_by_side:
            img = frames[0]
            w = img.shape[1]
            if w % 2:
                raise DeviceError(f"side-by-side frame of odd width {w} cannot be split")
            left, right = img[:, : w // 2], img[:, w // 2 :]
        else:
            left, right = frames
            if left.shape != right.shape:
                raise DeviceError(
                    f"left camera gives {left.shape[1]}x{left.shape[0]} but right gives "
                    f"{right.shape[1]}x{right.shape[0]}"
                )
        pair = StereoPair(
            stamp=stamp,
            left=np.ascontiguousarray(left),
            right=np.ascontiguousarray(right),
            seq=self._seq,
            frame_id=self.frame_id,
        )
        self._seq += 1
        return pair

    def check_calibration(self, calib: StereoCalibration) -> None:
        """DeviceError unless the camera's image size is the calibration's (reads one pair)."""
        pair = self.read()
        if pair is None:
            raise DeviceError(f"camera {self.specs[0]} gives no image")
        w, h = pair.size
        if (w, h) != calib.size:
            raise DeviceError(
                f"camera gives {w}x{h} images but the calibration is for "
                f"{calib.image_width}x{calib.image_height}"
            )
        self._first = pair  # not lost: the next read returns it
        self.calibration = calib

    def close(self) -> None:
        for c in self._caps:
            c.release()
        self._caps = []


class SimStereoCamera:
    """The simulated camera: the world's next pair, stamped at the world's instant.

    The world may step in this process (a ``LockedWorld``: stamped on the clock now) or in
    another (a ``RemoteWorld``: stamped with the instant the world's process captured)."""

    def __init__(
        self,
        world: WorldPort,
        clock: Clock | None = None,
        frame_id: str = "camera",
        frame_timeout_s: float = 0.1,
    ) -> None:
        self.world = world
        self.clock = clock or WallClock()
        self.frame_id = frame_id
        self.frame_timeout_s = frame_timeout_s
        self._seq = 0

    @property
    def calibration(self) -> StereoCalibration | None:
        """The world's camera (the driver publishes it; None before a remote world's scene)."""
        return self.world.calibration

    def read(self) -> StereoPair | None:
        now = self.clock.now()
        try:
            stamp, left, right = self.world.render_frame(self.frame_timeout_s)
        except WorldUnavailable as exc:
            raise DeviceError(str(exc)) from exc
        pair = StereoPair(
            stamp=now if stamp is None else stamp,
            left=left,
            right=right,
            seq=self._seq,
            frame_id=self.frame_id,
        )
        self._seq += 1
        return pair

    def close(self) -> None:
        pass
