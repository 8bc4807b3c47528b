"""Stereo calibration: the OpenCV FileStorage YAML of ``docs/formats.md``, and rectification.

The file holds ``image_width``, ``image_height``, ``K_l``, ``D_l``, ``K_r``, ``D_r``, ``R``, ``T``
(metres; ``X_r = R @ X_l + T``, the ``cv2.stereoCalibrate`` convention) and, optionally,
``platform_T_camera``: the 4x4 pose of the left camera optical frame in the platform frame (see
``docs/bus.md``), which lets perception express results on the platform. Rectification maps are
computed once per calibration and cached. The camera's driver loads the file and publishes it on
the bus (:mod:`cormorant.camera.link`); everything else takes it from there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np


class CalibrationError(ValueError):
    """A calibration file that cannot be used; the message says why."""


@dataclass
class Rectification:
    """Maps and matrices from ``cv2.stereoRectify`` (alpha 0: only valid pixels)."""

    map_l: tuple[np.ndarray, np.ndarray]
    map_r: tuple[np.ndarray, np.ndarray]
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray

    @property
    def focal_px(self) -> float:
        return float(self.P1[0, 0])

    @property
    def baseline_m(self) -> float:
        return float(-self.P2[0, 3] / self.P2[0, 0])

    @property
    def K_rect(self) -> np.ndarray:
        """Intrinsics of the rectified left image (used by eq 8's back-projection)."""
        return self.P1[:3, :3].copy()

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lr = cv2.remap(left, self.map_l[0], self.map_l[1], cv2.INTER_LINEAR)
        rr = cv2.remap(right, self.map_r[0], self.map_r[1], cv2.INTER_LINEAR)
        return lr, rr


@dataclass
class StereoCalibration:
    image_width: int
    image_height: int
    K_l: np.ndarray
    D_l: np.ndarray
    K_r: np.ndarray
    D_r: np.ndarray
    R: np.ndarray
    T: np.ndarray
    platform_T_camera: np.ndarray | None = field(default=None)
    #: where it came from (the file, the simulated camera), for the people reading a log
    source: str = field(default="", compare=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), pixels."""
        return self.image_width, self.image_height

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.T))

    @cached_property
    def rectification(self) -> Rectification:
        size = self.size
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            self.K_l,
            self.D_l,
            self.K_r,
            self.D_r,
            size,
            self.R,
            self.T,
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=0,
        )
        ml = cv2.initUndistortRectifyMap(self.K_l, self.D_l, R1, P1, size, cv2.CV_16SC2)
        mr = cv2.initUndistortRectifyMap(self.K_r, self.D_r, R2, P2, size, cv2.CV_16SC2)
        return Rectification(ml, mr, R1, R2, P1, P2, Q)

    def check_image(self, img: np.ndarray, which: str = "image") -> None:
        h, w = img.shape[:2]
        if (w, h) != self.size:
            raise CalibrationError(
                f"{which} is {w}x{h} but the calibration is for "
                f"{self.image_width}x{self.image_height}"
            )

    # -- files ------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> StereoCalibration:
        p = Path(path)
        if not p.is_file():
            raise CalibrationError(f"calibration file {p} does not exist")
        try:
            fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError) as exc:  # SystemError: a non-FileStorage file
            raise CalibrationError(
                f"calibration file {p} is not OpenCV FileStorage: {exc}"
            ) from exc
        if not fs.isOpened():
            raise CalibrationError(f"calibration file {p} cannot be read as OpenCV FileStorage")
        try:

            def mat(name: str, shape: tuple[int, ...] | None) -> np.ndarray:
                node = fs.getNode(name)
                if node.empty():
                    raise CalibrationError(f"calibration file {p} lacks {name}")
                m = node.mat()
                if m is None:
                    raise CalibrationError(f"calibration {name} in {p} is not a matrix")
                m = np.asarray(m, dtype=np.float64)
                if shape is not None and m.size != int(np.prod(shape)):
                    raise CalibrationError(f"calibration {name} in {p} must be {shape}")
                return m.reshape(shape) if shape is not None else m.ravel()

            w, h = fs.getNode("image_width"), fs.getNode("image_height")
            if w.empty() or h.empty():
                raise CalibrationError(f"calibration file {p} lacks image_width/image_height")
            ptc = None
            if not fs.getNode("platform_T_camera").empty():
                ptc = mat("platform_T_camera", (4, 4))
            return cls(
                image_width=int(w.real()),
                image_height=int(h.real()),
                K_l=mat("K_l", (3, 3)),
                D_l=mat("D_l", None),
                K_r=mat("K_r", (3, 3)),
                D_r=mat("D_r", None),
                R=mat("R", (3, 3)),
                T=mat("T", (3, 1)),
                platform_T_camera=ptc,
                source=f"calibration file {p}",
            )
        finally:
            fs.release()

    def save(self, path: str | Path) -> None:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", int(self.image_width))
        fs.write("image_height", int(self.image_height))
        for name in ("K_l", "D_l", "K_r", "D_r", "R", "T"):
            fs.write(name, np.asarray(getattr(self, name), dtype=np.float64))
        if self.platform_T_camera is not None:
            fs.write("platform_T_camera", np.asarray(self.platform_T_camera, dtype=np.float64))
        fs.release()

    @classmethod
    def ideal(
        cls,
        width: int = 640,
        height: int = 480,
        focal_px: float = 600.0,
        baseline_m: float = 0.06,
        platform_T_camera: np.ndarray | None = None,
    ) -> StereoCalibration:
        """A distortion-free, already rectified rig (the simulator's default camera)."""
        K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1]])
        return cls(
            width,
            height,
            K.copy(),
            np.zeros(5),
            K.copy(),
            np.zeros(5),
            np.eye(3),
            np.array([[-baseline_m], [0.0], [0.0]]),
            platform_T_camera,
            f"ideal {width}x{height} camera",
        )
