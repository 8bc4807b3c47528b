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


def test_a_piece_of_skid_beside_a_stereo_shadow_is_not_taken_for_a_thin_strand() -> None:
    from cormorant.perception.masks.depth import structures_at_least

    f_px, z = 600.0, 0.5
    width_m = 0.006  # the thinnest skid: 7.2 px at 0.5 m
    depth = np.full((120, 160), z, np.float32)
    mask = np.zeros(depth.shape, bool)
    mask[10:110, 20:40] = True  # a skid 20 px wide ...
    depth[60:68, 20:40] = np.nan  # ... crossed by the stereo shadow of a strand (no depth)
    mask[60:68, 20:40] = False
    mask[100:110, 20:40] = True
    mask[10:110, 80:84] = True  # a strand 4 px wide, with depth on both sides
    mask[30:34, 100:150] = True  # and one across the rows
    kept = structures_at_least(mask, depth, f_px, width_m)
    # the whole skid is kept on both sides of the shadow, to its edge at the shadow
    assert kept[10:60, 20:40].all() and kept[68:110, 20:40].all()
    # a piece of it as short as the strand is thin, between the shadow and its end, too
    piece = mask.copy()
    piece[10:56, 20:40] = False  # the skid now ends 4 rows before the shadow
    kept = structures_at_least(piece, depth, f_px, width_m)
    assert kept[56:60, 20:40].all()
    # a strand with depth on both sides is no structure
    assert not kept[10:110, 80:84].any() and not kept[30:34, 100:150].any()
