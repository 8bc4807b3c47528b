"""Stereo depth: eq 6, invalid disparities, eq 8, SGBM-3way on a known plane, refraction model."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from cormorant.camera.calibration import CalibrationError, StereoCalibration
from cormorant.config import GearConfig
from cormorant.perception.stereo import (
    StereoDepth,
    back_project,
    depth_from_disparity,
    refraction_maps,
    sgbm_disparity_range,
)


def test_eq6_depth_and_invalid_is_nan_not_zero() -> None:
    d = np.array([[36.0, 72.0], [0.0, np.nan]], np.float32)
    z = depth_from_disparity(d, fb=600.0 * 0.06)
    assert z[0, 0] == pytest.approx(1.0) and z[0, 1] == pytest.approx(0.5)
    assert np.isnan(z[1, 0]) and np.isnan(z[1, 1])


def test_eq8_back_projection_by_hand() -> None:
    K = np.array([[500.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), np.nan, np.float32)
    depth[250, 420] = 2.0  # u = 420, v = 250
    depth[10, 10] = 1.0  # not in the mask
    mask = np.zeros((480, 640), bool)
    mask[250, 420] = mask[100, 100] = True  # (100, 100) has no depth: skipped
    P = back_project(depth, mask, K)
    assert P.shape == (1, 3)
    # X = Z (u - cx) / fx = 2 * 100 / 500, Y = 2 * 10 / 400
    assert P[0] == pytest.approx([0.4, 0.05, 2.0])


def test_disparity_range_covers_the_depth_range() -> None:
    lo, num = sgbm_disparity_range(36.0, 0.25, 1.2)
    assert lo == 30 and num % 16 == 0 and lo + num >= 144


def _textured(seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((480, 640), np.float32)
    for s in (2, 8, 32):
        small = rng.random((480 // s + 1, 640 // s + 1)).astype(np.float32)
        img += cv2.resize(small, (640, 480), interpolation=cv2.INTER_CUBIC)[:480, :640]
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def test_sgbm_3way_on_a_fronto_parallel_plane() -> None:
    calib = StereoCalibration.ideal(640, 480, 600.0, 0.06)
    left = _textured()
    right = np.roll(left, -72, axis=1)  # disparity 72 px -> Z = 36 / 72 = 0.5 m
    sd = StereoDepth(calib, GearConfig())
    fr = sd.compute(cv2.cvtColor(left, cv2.COLOR_GRAY2BGR), cv2.cvtColor(right, cv2.COLOR_GRAY2BGR))
    core = fr.depth_m[40:440, 260:560]
    assert np.isfinite(core).mean() > 0.95
    assert float(np.nanmedian(core)) == pytest.approx(0.5, abs=1e-3)
    # the left band without a match is invalid (NaN), not zero
    assert np.isnan(fr.depth_m[:, :20]).all()
    assert not (fr.depth_m == 0).any()
    assert sd.sgbm.getMode() == cv2.StereoSGBM_MODE_SGBM_3WAY
    assert sd.sgbm.getP1() == 8 * 25 and sd.sgbm.getP2() == 32 * 25


def test_p1_p2_are_configurable() -> None:
    sd = StereoDepth(StereoCalibration.ideal(), GearConfig(sgbm_p1=100, sgbm_p2=1500))
    assert (sd.sgbm.getP1(), sd.sgbm.getP2()) == (100, 1500)


def test_size_mismatch_is_a_clear_error() -> None:
    sd = StereoDepth(StereoCalibration.ideal(640, 480))
    img = np.zeros((240, 320, 3), np.uint8)
    with pytest.raises(CalibrationError, match="320x240 but the calibration is for 640x480"):
        sd.compute(img, img)


def test_flat_port_refraction_model() -> None:
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    n = 1.333
    mx, my, K_out = refraction_maps(K, (640, 480), n)
    assert K_out[0, 0] == pytest.approx(600 * n)
    # the principal point maps onto itself
    assert mx[239, 319] == pytest.approx(319.0, abs=0.6) and my[239, 319] == pytest.approx(
        239.0, abs=0.6
    )
    # an off-axis pixel: water angle from the compensated pinhole, Snell, air pixel
    u = 600
    th_w = math.atan((u - 319.5) / K_out[0, 0])
    th_a = math.asin(n * math.sin(th_w))
    assert mx[239, u] == pytest.approx(319.5 + 600 * math.tan(th_a), abs=1e-2)
    sd = StereoDepth(StereoCalibration.ideal(), GearConfig(refraction_index=n))
    assert sd.fb == pytest.approx(600 * n * 0.06, rel=1e-6)
    assert sd.K[0, 0] == pytest.approx(600 * n, rel=1e-6)


def test_calibration_round_trip_with_distortion(tmp_path) -> None:
    calib = StereoCalibration.ideal()
    calib.D_l = np.array([0.05, -0.01, 0, 0, 0])
    p = tmp_path / "c.yaml"
    calib.save(p)
    sd = StereoDepth(StereoCalibration.load(p))
    left = cv2.cvtColor(_textured(), cv2.COLOR_GRAY2BGR)
    lr, _ = sd.rectify(left, left)
    assert lr.shape == left.shape
