"""Tracking: once the gear is found, the next frames are measured in a window around it."""

from __future__ import annotations

import numpy as np
import pytest
from cormorant.config import GearConfig
from cormorant.perception.gear.pipeline import GearPipeline
from cormorant.perception.masks.depth import Plane, height_map
from cormorant.perception.stereo import DepthFrame, back_project

FRAME_S = 1.0 / 30.0


def _landing(seed: int, x: float, y: float, yaw_deg: float, frames: int) -> tuple:
    """``frames`` pairs at 30 Hz from the last 5 cm of a descent on, with the world's truth."""
    from cormorant.sim import make_world

    w = make_world("uaav-nominal", seed=seed, offset_x_m=x, offset_y_m=y, angle_deg=yaw_deg)
    while (c := w.truth().gear_center_platform_m) is None or c[2] > 0.05:
        w.step(0.005)
    out = []
    for _ in range(frames):
        left, right = w.render_stereo()
        out.append((left, right, w.truth()))
        for _ in range(round(FRAME_S / 0.005)):
            w.step(0.005)
    return w.calibration, out


@pytest.fixture(scope="module")
def descent() -> tuple:
    return _landing(seed=4, x=0.03, y=-0.04, yaw_deg=20.0, frames=10)


@pytest.fixture(scope="module")
def elsewhere() -> tuple:
    """Another gear, landed at the other side of the platform (same camera)."""
    return _landing(seed=5, x=-0.04, y=0.06, yaw_deg=-25.0, frames=40)[1][-1]


def _rests(truth) -> bool:
    """The gear of ``truth`` rests on the deck, or is about to, as the pipeline tells it."""
    from cormorant.perception.gear.pipeline import LANDED_M

    z = truth.gear_center_platform_m[2]
    return z <= 0.008 + LANDED_M  # the scenario's skid radius


def _error_mm(result, truth) -> float:
    return float(np.linalg.norm(np.subtract(result.center_m, truth.gear_center_m))) * 1000.0


def test_a_window_measures_what_the_whole_frame_measures_there(descent) -> None:
    calib, frames = descent
    left, right, _ = frames[-1]
    pipe = GearPipeline(calib, GearConfig(track=False))
    pipe.process(left, right)  # the deck's plane: both use its band
    whole = pipe.stereo.compute(left, right)
    win = (150, 400, 120, 420)
    part = pipe.stereo.window_depth(left, right, win)
    y0, y1, x0, x1 = win
    ref = whole.disparity_px[y0:y1, x0:x1]
    assert part.disparity_px.shape == ref.shape == part.left.shape[:2]
    assert part.origin_px == (x0, y0)
    assert np.array_equal(part.left, whole.left[y0:y1, x0:x1])
    both = np.isfinite(ref) & np.isfinite(part.disparity_px)
    assert both.sum() > 0.99 * np.isfinite(ref).sum()
    diff = np.abs(ref - part.disparity_px)[both]
    assert np.median(diff) < 1e-3 and np.quantile(diff, 0.99) < 0.25  # SGBM's paths start anew
    # the window's K has the principal point moved: eq 8 gives the same camera-frame points
    sel = np.zeros(ref.shape, bool)
    sel[100:110, 50:60] = both[100:110, 50:60]
    full_sel = np.zeros(whole.depth_m.shape, bool)
    full_sel[y0:y1, x0:x1] = sel
    same = np.zeros(whole.depth_m.shape, np.float32)
    same[y0:y1, x0:x1] = part.depth_m
    np.testing.assert_allclose(
        back_project(part.depth_m, sel, part.K), back_project(same, full_sel, whole.K), atol=1e-6
    )
    with pytest.raises(ValueError, match="outside"):
        pipe.stereo.window_depth(left, right, (0, 500, 0, 100))


def test_a_plane_moved_to_a_window_gives_the_same_heights() -> None:
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    fb = 30.0
    abc = np.array([0.01, 0.08, 60.0])
    n = np.array([abc[0] * K[0, 0], abc[1] * K[1, 1], abc[0] * K[0, 2] + abc[1] * K[1, 2] + abc[2]])
    plane = Plane(abc, -n / np.linalg.norm(n), fb / np.linalg.norm(n), 0.9)
    x0, y0 = 200, 120
    moved = plane.moved(x0, y0)
    u, v = 37.0, 55.0  # a window pixel; (x0 + u, y0 + v) in the whole image
    assert moved.abc @ [u, v, 1.0] == pytest.approx(plane.abc @ [x0 + u, y0 + v, 1.0])
    assert moved.moved(-x0, -y0).abc == pytest.approx(plane.abc)
    np.testing.assert_array_equal(moved.normal, plane.normal)
    # the height map of a window equals the whole image's there
    d = np.full((240, 320), 50.0, np.float32)
    frame = DepthFrame(d, d, d, (fb / d).astype(np.float32), K, fb)
    Kw = K.copy()
    Kw[0, 2] -= x0
    Kw[1, 2] -= y0
    wd = d[y0:, x0:]
    part = DepthFrame(wd, wd, wd, (fb / wd).astype(np.float32), Kw, fb, None, (x0, y0))
    np.testing.assert_allclose(
        height_map(part, moved), height_map(frame, plane)[y0:, x0:], rtol=1e-4, atol=1e-6
    )


def test_tracking_follows_a_descent_in_windows_as_well_as_whole_frames(descent) -> None:
    calib, frames = descent
    tracked = GearPipeline(calib)
    whole = GearPipeline(calib, GearConfig(track=False))
    windows, err_tracked, err_whole = [], [], []
    for left, right, truth in frames:
        a, b = tracked.process(left, right), whole.process(left, right)
        assert a.result.detected and b.result.detected, (a.result.rejected, b.result.rejected)
        windows.append(a.window)
        err_tracked.append(_error_mm(a.result, truth))
        err_whole.append(_error_mm(b.result, truth))
        cos = abs(float(np.dot(a.result.direction, truth.gear_direction)))
        assert np.degrees(np.arccos(min(1.0, cos))) < 0.5
        if a.window is not None:
            y0, y1, x0, x1 = a.window
            assert a.depth.depth_m.shape == (y1 - y0, x1 - x0)
            assert (y1 - y0) * (x1 - x0) < 0.5 * left.shape[0] * left.shape[1]
    # single frames differ by which pixels the subsample keeps; on the whole, no worse
    assert max(err_tracked) < 3.0
    assert np.mean(err_tracked) < np.mean(err_whole) + 0.3, (err_tracked, err_whole)
    assert windows[0] is None  # found on a whole frame
    # then followed in windows while it comes down; once it rests on the deck in the touchdown
    # zone the chart may close on it, so the next frames are whole: they see the jaws' sweep
    after = list(zip(windows[1:], [_rests(t) for _, _, t in frames[:-1]], strict=True))
    assert all(w is not None for w, landed in after if not landed)
    assert any(landed for _, landed in after)
    assert all(w is None for w, landed in after if landed)
    tracked.close()
    whole.close()


def test_a_gear_that_is_not_in_the_window_is_found_in_the_whole_frame(descent, elsewhere) -> None:
    calib, frames = descent
    pipe = GearPipeline(calib)
    for left, right, _ in frames[:3]:
        pipe.process(left, right)
    window = pipe._track
    assert window is not None
    left, right, truth = elsewhere
    fr = pipe.process(left, right)
    assert fr.window is None and fr.result.detected  # the window missed it: the whole frame
    assert _error_mm(fr.result, truth) < 3.0
    # and its time counts the window tried first
    assert fr.result.ms >= sum(v for k, v in fr.stage_ms.items() if k != "mask_2d")


def test_a_window_that_cuts_the_gear_is_not_trusted(descent) -> None:
    calib, frames = descent
    pipe = GearPipeline(calib)
    left, right, truth = frames[2]  # still coming down: followed in a window
    first = pipe.process(left, right)
    y0, y1, x0, x1 = pipe._track
    pipe._track = (y0, y1, x0, (x0 + x1) // 2)  # half the gear left out
    fr = pipe.process(left, right)
    assert fr.window is None and fr.result.detected
    assert _error_mm(fr.result, truth) == pytest.approx(_error_mm(first.result, truth), abs=0.3)


def test_whole_frames_come_back_every_track_full_every_frames(descent) -> None:
    calib, frames = descent
    pipe = GearPipeline(calib, GearConfig(track_full_every=3))
    kinds = [pipe.process(left, right).window is None for left, right, _ in frames[:7]]
    assert kinds == [True, False, False, True, False, False, True]
    pipe.forget_track()
    assert pipe.process(*frames[7][:2]).window is None


def test_a_landed_gear_is_measured_whole_and_its_sweep_searched(descent) -> None:
    """Resting in the touchdown zone, the gear is what the chart may close on: the frames after
    the first landed one are whole and look at the jaws' sweep; a window never claims to."""
    calib, frames = descent
    pipe = GearPipeline(calib)
    results = [pipe.process(left, right) for left, right, _ in frames]
    for fr in results:
        assert fr.result.sweep_checked == (fr.window is None)
    assert results[-1].window is None and results[-1].result.sweep_checked
    assert not results[-1].result.obstructions  # nothing but the gear on this deck
