"""A plain stereo drawing of the marker: lit discs on dark water, from a calibration and a pose.

For unit tests and self-checks that must not depend on the simulator's renderer: each ball is
drawn (anti-aliased, far ones first) at the projection of its centre with the radius of its
angular size, in the RAW images of the calibration (distortion included), with the colour of its
nominal hue. Optional Gaussian noise. This is not the simulator (no turbidity, no bubbles).
"""

from __future__ import annotations

import cv2
import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.marker_model import MarkerModel
from cormorant.perception.marker.pose import transform_points

BACKGROUND_BGR = (38, 26, 8)  # dark blue-green water


def _hue_bgr(hue_deg: float) -> tuple[int, int, int]:
    hsv = np.uint8([[[int(round(hue_deg / 2)) % 180, 230, 240]]])
    b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def _mid_hue(lo: float, hi: float) -> float:
    return (lo + hi) / 2 if lo <= hi else ((lo + hi + 360) / 2) % 360


def render_marker_pair(
    calib: StereoCalibration,
    model: MarkerModel,
    position_m: np.ndarray,
    quat_xyzw: np.ndarray,
    noise_sigma: float = 0.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Raw left and right BGR images of the marker at a pose (marker frame in the left camera)."""
    w, h = calib.size
    pts = transform_points(
        np.asarray(position_m, float)[None], np.asarray(quat_xyzw, float)[None], model.positions_m
    )[0]
    rng = np.random.default_rng(seed)
    images = []
    shift = 4  # sub-pixel drawing: coordinates in 1/16 px
    for cam in ("left", "right"):
        if cam == "left":
            k, d, rvec, tvec = calib.K_l, calib.D_l, np.zeros(3), np.zeros(3)
            pc = pts
        else:
            k, d = calib.K_r, calib.D_r
            rvec, _ = cv2.Rodrigues(calib.R)
            tvec = calib.T.ravel()
            pc = pts @ calib.R.T + tvec
        uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, tvec, k, d)
        uv = uv.reshape(-1, 2)
        img = np.empty((h, w, 3), np.uint8)
        img[:] = BACKGROUND_BGR
        dist = np.linalg.norm(pc, axis=1)
        for b in np.argsort(-dist):
            if pc[b, 2] <= 0.02:
                continue
            r_m = model.spheres[b].radius_m
            rad = k[0, 0] * r_m / np.sqrt(max(dist[b] ** 2 - r_m**2, 1e-9))
            colour = _hue_bgr(_mid_hue(*model.spheres[b].hue_deg(cam)))
            centre = (int(round(uv[b, 0] * 2**shift)), int(round(uv[b, 1] * 2**shift)))
            cv2.circle(img, centre, int(round(rad * 2**shift)), colour, -1, cv2.LINE_AA, shift)
        if noise_sigma > 0:
            noisy = img.astype(np.float32) + rng.normal(0, noise_sigma, img.shape)
            img = np.clip(noisy, 0, 255).astype(np.uint8)
        images.append(img)
    return images[0], images[1]
