"""The station's stereo rig as every view of it sees it: which calibration, and the left camera.

The pipelines decide which calibration they use (``calibration_for`` of the gear and marker
nodes: a file, else the simulator's camera, else an ideal rig); the dashboard's page and scene,
the trial logs and their exports must show that same camera, so they all ask here.
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

import numpy as np

from cormorant import frames
from cormorant.camera.calibration import StereoCalibration
from cormorant.config import Settings

log = logging.getLogger("cormorant.rig")


def rig_calibration(
    settings: Settings, profile: str | None = None
) -> tuple[StereoCalibration, str]:
    """(calibration, where it came from) of the profile's pipeline."""
    profile = profile or settings.sim.profile
    module = "gear_node" if profile == "uaav" else "marker_node"
    try:
        cal = importlib.import_module(f"cormorant.perception.{module}").calibration_for(settings)
        return cal, f"as cormorant.perception.{module}"
    except Exception as exc:
        log.warning("camera model of the %s pipeline unavailable (%s)", module, exc)
    return StereoCalibration.ideal(), "ideal camera (no calibration available)"


def platform_T_camera(cal: StereoCalibration, profile: str) -> np.ndarray:
    """The left camera's pose on the platform: the calibration's, else the profile's default."""
    ptc = getattr(cal, "platform_T_camera", None)
    if ptc is not None:
        return np.asarray(ptc, dtype=float)
    return frames.default_camera_pose(profile)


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
    }
