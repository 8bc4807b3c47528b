"""The platform plane fit and its cache between frames (re-verified on every frame)."""

from __future__ import annotations

import numpy as np
from cormorant.perception.masks.depth import fit_platform_plane
from cormorant.perception.stereo import DepthFrame, depth_from_disparity

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
FB = 36.0


def frame(abc: tuple[float, float, float], seed: int) -> DepthFrame:
    """A 640x480 disparity plane d = a u + b v + c with 0.1 px noise and 10 % outliers."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:480, 0:640].astype(np.float32)
    d = abc[0] * u + abc[1] * v + abc[2] + rng.normal(0, 0.1, u.shape).astype(np.float32)
    out = rng.random(u.shape) < 0.1
    d[out] += rng.uniform(3, 30, out.sum()).astype(np.float32)
    img = np.zeros((480, 640), np.uint8)
    return DepthFrame(img, img, d, depth_from_disparity(d, FB), K, FB)


def test_cached_plane_is_kept_while_it_holds_and_replaced_when_the_scene_changes() -> None:
    a = (0.0, 0.12, 50.0)
    b = (0.02, -0.05, 90.0)  # another plane (the camera moved)
    first = fit_platform_plane(frame(a, 1))
    assert first is not None
    assert np.allclose(first.abc, a, atol=[1e-3, 1e-3, 0.2])
    # the same scene again: the cached plane seeds the refinement, the result is that plane
    again = fit_platform_plane(frame(a, 2), prior=first)
    assert again is not None
    assert np.allclose(again.abc, a, atol=[1e-3, 1e-3, 0.2])
    # a new scene: the cached plane no longer holds, RANSAC finds the new one
    moved = fit_platform_plane(frame(b, 3), prior=first)
    assert moved is not None
    assert np.allclose(moved.abc, b, atol=[1e-3, 1e-3, 0.2])
    assert moved.inlier_ratio > 0.8
