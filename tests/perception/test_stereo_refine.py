"""The disparity refinement: SGBM's disparity re-matched with a local cost where the pair has
little contrast (a skid in turbid water), and left as it is where the texture is strong."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from cormorant.camera.calibration import StereoCalibration
from cormorant.config import GearConfig
from cormorant.perception.stereo import StereoDepth, refine_disparity

W, H = 640, 480
DECK_PX = 60.0  # disparity of the flat deck, pixels
ROWS = slice(100, 380)  # the skid's rows


def _texture(seed: int) -> np.ndarray:
    """Zero-mean, unit-variance texture at three scales."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W), np.float32)
    for s in (2, 8, 32):
        small = rng.random((H // s + 1, W // s + 1)).astype(np.float32)
        img += cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)[:H, :W]
    return (img - img.mean()) / img.std()


def _skid(width_px: float, height_px: float) -> tuple[np.ndarray, float]:
    """Disparity of a deck with a round skid along the image's rows: (disparity, centre u)."""
    d = np.full((H, W), DECK_PX, np.float32)
    r = 0.5 * width_px
    cx = 320.0 + r
    u = np.arange(W, dtype=np.float32)
    d[ROWS, :] += (np.sqrt(np.clip(r * r - (u - cx) ** 2, 0.0, None)) / r * height_px)[None, :]
    return d, cx


def _pair(d: np.ndarray, contrast: float, noise: float, seed: int = 7):
    """Left = texture, right = it moved by d per left pixel; grey levels 128 +- contrast sigma,
    plus sensor noise of ``noise`` grey levels (seeded)."""
    tex = _texture(seed)
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    x = u.copy()
    for _ in range(6):  # right(u - d(u)) = left(u), by fixed-point iteration
        x = u + cv2.remap(d, x, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    right = cv2.remap(tex, x, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    rng = np.random.default_rng(seed + 1)

    def grey(img: np.ndarray) -> np.ndarray:
        out = 128.0 + contrast * img + rng.normal(0.0, noise, img.shape)
        return np.clip(out, 0, 255).astype(np.uint8)

    return grey(tex), grey(right)


def _core(cx: float, width_px: float) -> tuple[slice, slice]:
    r = 0.5 * width_px
    return slice(ROWS.start + 10, ROWS.stop - 10), slice(int(cx - 0.6 * r), int(cx + 0.6 * r) + 1)


def test_a_low_contrast_skid_is_low_in_sgbm_and_not_after_the_refinement() -> None:
    truth, cx = _skid(16.0, 3.0)
    left, right = _pair(truth, contrast=3.0, noise=1.0)
    sd = StereoDepth(StereoCalibration.ideal(W, H), GearConfig())
    fr = sd.compute(left, right)
    mask = np.zeros((H, W), bool)
    mask[ROWS, int(cx - 8) : int(cx + 8) + 1] = True
    refined = sd.refine(fr, mask)
    core = _core(cx, 16.0)
    e_sgbm = float(np.nanmedian(fr.disparity_px[core] - truth[core]))
    e_ref = float(np.nanmedian(refined.disparity_px[core] - truth[core]))
    # SGBM's smoothness pulls the faint raised skid towards the deck around it
    assert e_sgbm < -0.2
    assert abs(e_ref) < 0.15 and abs(e_ref) < 0.5 * abs(e_sgbm)
    # most of the skid was re-matched, the deck outside the mask not at all, and the depth
    # follows the disparity (eq 6)
    assert (refined.disparity_px[core] != fr.disparity_px[core]).mean() > 0.7
    np.testing.assert_array_equal(refined.disparity_px[~mask], fr.disparity_px[~mask])
    ok = np.isfinite(refined.disparity_px[core])
    np.testing.assert_allclose(
        refined.depth_m[core][ok], sd.fb / refined.disparity_px[core][ok], rtol=1e-5
    )


def test_the_refinement_in_a_deck_band_matches_the_whole_range_one() -> None:
    # the banded right image is shifted by the deck's disparity: the refinement must take the
    # residual's matching disparity and add the deck back, as SGBM's result does
    truth, cx = _skid(16.0, 3.0)
    left, right = _pair(truth, contrast=3.0, noise=1.0)
    mask = np.zeros((H, W), bool)
    mask[ROWS, int(cx - 8) : int(cx + 8) + 1] = True
    core = _core(cx, 16.0)
    sd = StereoDepth(StereoCalibration.ideal(W, H), GearConfig())
    band = sd.deck_band(np.array([0.0, 0.0, DECK_PX]))
    assert band is not None
    sd.use_band(band)
    fr = sd.compute(left, right)
    assert fr.band is band
    refined = sd.refine(fr, mask)
    err = float(np.nanmedian(refined.disparity_px[core] - truth[core]))
    assert abs(err) < 0.15
    # and a window of the frame (tracking) refines its pixels the same way
    window = (60, 420, 250, 450)
    wfr = sd.window_depth(left, right, window)
    y0, y1, x0, x1 = window
    wref = sd.refine(wfr, mask[y0:y1, x0:x1])
    rows, cols = core
    wcore = (slice(rows.start - y0, rows.stop - y0), slice(cols.start - x0, cols.stop - x0))
    werr = float(np.nanmedian(wref.disparity_px[wcore] - truth[core]))
    assert abs(werr) < 0.15


def test_strong_texture_keeps_sgbm_disparity() -> None:
    truth, cx = _skid(16.0, 3.0)
    left, right = _pair(truth, contrast=30.0, noise=1.0)
    sd = StereoDepth(StereoCalibration.ideal(W, H), GearConfig())
    fr = sd.compute(left, right)
    mask = np.zeros((H, W), bool)
    mask[ROWS, int(cx - 8) : int(cx + 8) + 1] = True
    refined = sd.refine(fr, mask)
    core = _core(cx, 16.0)
    # the texture stands far above the noise: SGBM's cost is strong, its value stays
    assert (refined.disparity_px[core] != fr.disparity_px[core]).mean() < 0.1
    assert float(np.nanmedian(fr.disparity_px[core] - truth[core])) == pytest.approx(0.0, abs=0.1)


def test_refine_disparity_without_contrast_or_mask_changes_nothing() -> None:
    flat = np.full((40, 60), 128, np.uint8)
    d = np.full((40, 60), 5.0, np.float32)
    mask = np.ones((40, 60), bool)
    np.testing.assert_array_equal(refine_disparity(flat, flat, d, mask), d)
    tex = np.clip(128 + 20 * _texture(1)[:40, :60], 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(refine_disparity(tex, tex, d, np.zeros_like(mask)), d)
