"""The deck band: SGBM searched only around the platform deck, and the pipeline that steers it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from cormorant.camera.calibration import StereoCalibration
from cormorant.config import GearConfig
from cormorant.perception.gear.pipeline import GearPipeline, _calibrated_deck
from cormorant.perception.stereo import StereoDepth

from tests.perception.test_stereo import _textured

W, H = 640, 480
DECK = (0.004, 0.12, 47.0)  # disparity plane d = a u + b v + c, pixels (a tilted deck)


def _scene(raised_px: float) -> np.ndarray:
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    d = (DECK[0] * u + DECK[1] * v + DECK[2]).astype(np.float32)
    d[200:280, 250:400] += np.float32(raised_px)  # a block standing on the deck
    return d


def _stereo_pair(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left = texture, right = the texture moved by d per left pixel (forward warp by remap)."""
    tex = _textured(7)
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    # right(u - d(u)) = left(u): for a smooth d, right(x) ~ left(x + d(x + d(x)))
    x = u.copy()
    for _ in range(4):
        x = u + cv2.remap(d, x, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    right = cv2.remap(tex, x, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    g = cv2.COLOR_GRAY2BGR
    return cv2.cvtColor(tex, g), cv2.cvtColor(right, g)


def test_band_measures_the_deck_like_the_whole_range_with_a_narrower_search() -> None:
    truth = _scene(4.0)
    left, right = _stereo_pair(truth)
    sd = StereoDepth(StereoCalibration.ideal(W, H), GearConfig())
    full = sd.compute(left, right)
    band = sd.deck_band(np.array(DECK))
    assert band is not None
    assert band.num_disparities < sd.num_disparities
    assert band.min_disparity < 0  # it reaches below the deck
    sd.use_band(band)
    banded = sd.compute(left, right)
    assert banded.band is band
    core = (slice(40, 440), slice(200, 600))
    for fr in (full, banded):
        err = np.abs(fr.disparity_px[core] - truth[core])
        assert np.isfinite(err).mean() > 0.9
        assert float(np.nanmedian(err)) < 0.15
    # the raised block is measured inside the band too
    blk = banded.disparity_px[210:270, 270:380]
    assert float(np.nanmedian(blk - truth[210:270, 270:380])) == pytest.approx(0.0, abs=0.2)
    sd.use_band(None)
    assert sd.compute(left, right).band is None


def test_what_stands_above_the_band_is_not_measured() -> None:
    cfg = GearConfig(band_above_m=0.03)
    sd = StereoDepth(StereoCalibration.ideal(W, H), cfg)
    band = sd.deck_band(np.array(DECK))
    assert band is not None
    tall = 3.0 * (band.min_disparity + band.num_disparities)  # far above the band's top
    truth = _scene(tall)
    left, right = _stereo_pair(truth)
    sd.use_band(band)
    fr = sd.compute(left, right)
    blk = fr.disparity_px[215:265, 280:370]
    # never a wrong depth of the tall block passed off as valid near its true disparity
    ok = np.abs(blk - truth[215:265, 280:370]) < 1.0
    assert ok.mean() < 0.05
    deck = fr.disparity_px[350:440, 100:600]
    assert np.isfinite(deck).mean() > 0.9


def test_no_band_when_it_cannot_apply() -> None:
    sd = StereoDepth(StereoCalibration.ideal(W, H), GearConfig(band_above_m=0.5))
    assert sd.deck_band(np.array(DECK)) is None  # the band would reach the camera
    sd = StereoDepth(StereoCalibration.ideal(W, H), GearConfig())
    assert sd.deck_band(np.array([0.0, -0.2, 20.0])) is None  # deck behind the camera at the bottom


def test_calibrated_deck_is_the_platform_plane_seen_by_the_camera() -> None:
    from cormorant.sim import make_world

    w = make_world("uaav-nominal", seed=3)
    cal = w.calibration
    pipe = GearPipeline(cal)
    abc = _calibrated_deck(cal, pipe.stereo.K, pipe.stereo.fb)
    assert abc is not None
    # a deck point of the platform frame projects where the plane's disparity says
    T = np.linalg.inv(cal.platform_T_camera)
    for x, y in ((0.0, 0.0), (0.1, -0.05), (-0.12, 0.1)):
        p = T[:3, :3] @ np.array([x, y, 0.0]) + T[:3, 3]
        u = cal.K_l[0, 0] * p[0] / p[2] + cal.K_l[0, 2]
        v = cal.K_l[1, 1] * p[1] / p[2] + cal.K_l[1, 2]
        d = pipe.stereo.fb / p[2]
        assert abc[0] * u + abc[1] * v + abc[2] == pytest.approx(d, abs=1e-6)
    # and the pipeline measures that plane in a rendered frame, searching only the band
    left, right = w.render_stereo()
    pipe.process(left, right)
    assert pipe.stereo.band is not None
    plane = pipe.source_3d.plane
    assert plane is not None and plane.inlier_ratio > 0.5
    assert np.allclose(plane.abc, abc, atol=[2e-3, 2e-3, 0.5])


def test_a_deck_that_is_not_where_the_calibration_says_falls_back_to_the_whole_range() -> None:
    from cormorant.sim import make_world

    w = make_world("uaav-nominal", seed=3)
    cal = w.calibration
    wrong = cal.platform_T_camera.copy()
    wrong[2, 3] += 0.15  # the calibration puts the camera 15 cm higher than it is
    cal_wrong = StereoCalibration(
        cal.image_width, cal.image_height, cal.K_l, cal.D_l, cal.K_r, cal.D_r, cal.R, cal.T, wrong
    )
    pipe = GearPipeline(cal_wrong)
    left, right = w.render_stereo()
    pipe.process(left, right)  # searched around the wrong deck: no trusted plane
    pipe.process(left, right)  # the whole range: the deck is found
    plane = pipe.source_3d.plane
    assert plane is not None and plane.inlier_ratio > 0.5
    true_deck = _calibrated_deck(cal, pipe.stereo.K, pipe.stereo.fb)
    assert np.allclose(plane.abc, true_deck, atol=[2e-3, 2e-3, 0.5])
    # from then on the band follows the measured deck
    fr = pipe.process(left, right)
    assert fr.depth.band is not None
    assert np.allclose(fr.depth.band.deck_abc, plane.abc, atol=0.5)
