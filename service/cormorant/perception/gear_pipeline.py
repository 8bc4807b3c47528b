"""The whole landing-gear pipeline: stereo pair -> GearResult (seed 000 Sec. II.B-C).

rectify + SGBM-3way depth (eqs 5-6) -> 2D mask source (classical, or ONNX when configured) and 3D
mask source (height above the RANSAC platform plane) -> DDMF (eq 7) -> back-projection (eq 8) ->
statistical outlier removal -> two-skid model fit with the gear priors -> clamp feasibility
(eqs 1-4) and closure target when the calibration places the camera on the platform.

The fit runs in the rectified left camera frame; results are rotated back into the left camera's
optical frame (``R1^T``), which is the camera frame of the bus contract.

State kept between frames: the platform plane, which steers the next frame's deck band (see
``stereo``); the jaw gap last heard (:meth:`GearPipeline.set_jaw_gap`), which leaves the jaws'
own points out; and where the gear was last found, which makes the next frame a window around
it (``gear.track``): only the window is rectified, matched, masked and fitted. The window's result
stands only if it found the gear clear of the window's sides; otherwise the same frame is
measured whole at once, as it is at least every ``gear.track_full_every`` frames and whenever no
gear is being tracked. The 2D source runs on a second thread beside SGBM
(``gear.parallel_2d``); :meth:`GearPipeline.close` stops it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from cormorant.config import ClampConfig, GearConfig
from cormorant.msgs.types import GearResult
from cormorant.perception import gear_kernels
from cormorant.perception.calibration import StereoCalibration
from cormorant.perception.clamp_geometry import ClampGeometry, feasibility, target_gap
from cormorant.perception.ddmf import FusedInstance, fuse, fused_mask
from cormorant.perception.gear import GearFit, grid_sor, reconstruct
from cormorant.perception.masks.appearance import AppearanceMaskSource
from cormorant.perception.masks.base import InstanceMask
from cormorant.perception.masks.depth import PRIOR_KEEP, DepthMaskSource, Plane
from cormorant.perception.stereo import DepthFrame, StereoDepth, back_project


@dataclass
class GearFrame:
    """Everything one frame produced (for tools, tests and the dashboard cloud)."""

    result: GearResult
    depth: DepthFrame
    masks_2d: list[InstanceMask]
    masks_3d: list[InstanceMask]
    fused: list[FusedInstance]
    fit: GearFit
    cloud_m: np.ndarray  # (n, 3) fitted points, camera frame
    stage_ms: dict[str, float] = field(default_factory=dict)  # time per stage, milliseconds
    #: (y0, y1, x0, x1) of the rectified image measured (tracking), None = the whole frame;
    #: ``depth`` and the masks are of this window
    window: tuple[int, int, int, int] | None = None


class GearPipeline:
    def __init__(
        self,
        calibration: StereoCalibration,
        cfg: GearConfig | None = None,
        clamp: ClampConfig | None = None,
    ) -> None:
        self.cfg = cfg = cfg or GearConfig()
        self.clamp = clamp or ClampConfig()
        self.calibration = calibration
        gear_kernels.warm_up()  # the compiled fits: ready before the first frame is timed
        self.stereo = StereoDepth(calibration, cfg)
        if cfg.onnx_model is not None:
            from cormorant.perception.masks.onnx_seg import OnnxMaskSource

            self.source_2d = OnnxMaskSource(cfg.onnx_model, cfg.onnx_input_px, cfg.onnx_class)
        else:
            self.source_2d = AppearanceMaskSource()
        self.source_3d = DepthMaskSource(cfg.height_min_m, cfg.height_max_m, cfg.plane_tol_px)
        # rectified left frame -> left camera optical frame
        self._cam_R_rect = calibration.rectification.R1.T.copy()
        self.geometry = ClampGeometry.from_config(self.clamp)
        self._pool: ThreadPoolExecutor | None = None
        self._closed = False
        #: the jaw gap from ``actuator/clamp/status`` (metres), None = not known
        self.jaw_gap_m: float | None = None
        self._frame_gap: float | None = None
        self._calib_deck = _calibrated_deck(calibration, self.stereo.K, self.stereo.fb)
        self._calib_deck_failed = False
        self._full_plane: Plane | None = None  # the platform plane of the last whole frame
        self._track: tuple[int, int, int, int] | None = None  # the next frame's window
        self._since_full = 0  # windowed frames since the last whole one

    def _next_band(self, depth: DepthFrame) -> None:
        """Choose the deck band of the next frame from what this one found (module doc of
        ``stereo``): the measured platform plane while it is trusted, else the calibrated deck
        (once: if the deck is not where the calibration says, the whole range is searched)."""
        if not self.cfg.deck_band:
            return
        plane = self.source_3d.plane
        if plane is not None and plane.inlier_ratio >= MIN_DECK_SHARE:
            current = self.stereo.band
            size = self.calibration.size
            if current is not None and _deck_moved_px(current.deck_abc, plane.abc, size) < 0.5:
                return  # the same band: keep its maps
            self.stereo.use_band(self.stereo.deck_band(plane.abc))
            return
        if depth.band is not None and self._calib_deck is not None:
            self._calib_deck_failed = True
        self.stereo.use_band(None)

    def _first_band(self) -> None:
        """Before any plane was measured: the calibrated deck's band, if there is one."""
        if (
            self.cfg.deck_band
            and self.stereo.band is None
            and self.source_3d.plane is None
            and self._calib_deck is not None
            and not self._calib_deck_failed
        ):
            self.stereo.use_band(self.stereo.deck_band(self._calib_deck))

    def process(self, left: np.ndarray, right: np.ndarray, stamp: float = 0.0) -> GearFrame:
        """One stereo pair -> GearFrame; a window around the tracked gear when there is one (see
        the module doc), the whole frame otherwise or when the window does not hold the gear."""
        t0 = time.perf_counter()
        window = self._next_window()
        fr = None
        if window is not None:
            fr = self._frame(left, right, stamp, window)
            box = self._inliers_box(fr)
            if not (fr.result.detected and self._holds(box, window)):
                fr = None  # lost or at the window's edge: this frame again, whole, at once
        if fr is None:
            fr = self._frame(left, right, stamp, None)
            box = self._inliers_box(fr)
            self._since_full = 0
        else:
            self._since_full += 1
        self._track = self._window_around(box) if fr.result.detected else None
        fr.result.ms = (time.perf_counter() - t0) * 1000.0  # a window tried first counts too
        return fr

    def forget_track(self) -> None:
        """Start over: the next frame is measured whole (a new scene, or independent frames)."""
        self._track = None

    def _next_window(self) -> tuple[int, int, int, int] | None:
        cfg = self.cfg
        if not cfg.track or self._track is None or self._full_plane is None:
            return None
        if self._since_full + 1 >= cfg.track_full_every:
            return None
        return self._track

    def _inliers_box(self, fr: GearFrame) -> tuple[float, float, float, float] | None:
        """(u0, v0, u1, v1): the box of the fitted points' pixels in the whole rectified image;
        None without fitted points."""
        uv = self._pixels_of(fr.fit.inliers)
        if uv is None:
            return None
        (u0, v0), (u1, v1) = uv.min(axis=0), uv.max(axis=0)
        return float(u0), float(v0), float(u1), float(v1)

    def _window_around(
        self, box: tuple[float, float, float, float] | None
    ) -> tuple[int, int, int, int] | None:
        """The window (y0, y1, x0, x1) of the next frame: the fitted points' ``box`` in the
        image, with ``track_margin_px`` around it; None when that is hardly smaller than the
        image."""
        if box is None:
            return None
        w, h = self.calibration.size
        u0, v0, u1, v1 = box
        m = self.cfg.track_margin_px
        y0, y1 = max(0, int(v0 - m)), min(h, int(np.ceil(v1 + m)) + 1)
        x0, x1 = max(0, int(u0 - m)), min(w, int(np.ceil(u1 + m)) + 1)
        if (y1 - y0) * (x1 - x0) >= WINDOW_MAX_SHARE * w * h:
            return None  # hardly smaller than the whole frame
        return y0, y1, x0, x1

    def _pixels_of(self, P_rect: np.ndarray | None) -> np.ndarray | None:
        """(N, 2) pixels (u, v) of rectified-camera points in the whole rectified image."""
        if P_rect is None or len(P_rect) == 0:
            return None
        P = P_rect[P_rect[:, 2] > 1e-6]
        if len(P) == 0:
            return None
        K = self.stereo.K
        return np.stack(
            [K[0, 0] * P[:, 0] / P[:, 2] + K[0, 2], K[1, 1] * P[:, 1] / P[:, 2] + K[1, 2]], axis=1
        )

    def _holds(
        self, box: tuple[float, float, float, float] | None, window: tuple[int, int, int, int]
    ) -> bool:
        """Whether the window held the whole gear: its fitted points' ``box`` keeps
        ``TRACK_EDGE_PX`` from every side of the window that is not also the image's side (else
        part of it may be cut off, and the fit would be of what is left)."""
        if box is None:
            return False
        y0, y1, x0, x1 = window
        w, h = self.calibration.size
        e = TRACK_EDGE_PX
        u0, v0, u1, v1 = box
        return (
            (x0 == 0 or u0 >= x0 + e)
            and (y0 == 0 or v0 >= y0 + e)
            and (x1 == w or u1 <= x1 - 1 - e)
            and (y1 == h or v1 <= y1 - 1 - e)
        )

    def _frame(
        self,
        left: np.ndarray,
        right: np.ndarray,
        stamp: float,
        window: tuple[int, int, int, int] | None,
    ) -> GearFrame:
        t0 = time.perf_counter()
        cfg = self.cfg
        ms: dict[str, float] = {}
        self._frame_gap = self.jaw_gap_m  # one gap for the whole frame (set from another thread)
        # the 2D source needs only the left image: it runs beside SGBM, which leaves part of a
        # second core idle (its time is reported, but it overlaps the depth stage)
        if window is None:
            self._first_band()
            lr, rr = self.stereo.rectified(left, right)
            pending = self._beside(self._timed_2d, lr)
            depth = self.stereo.measure(lr, rr)
        else:
            wp = self.stereo.rectified_window(left, right, window)
            lr = wp.left
            pending = self._beside(self._timed_2d, lr)
            depth = self.stereo.measure_window(wp)
        t1 = time.perf_counter()
        ms["depth"] = (t1 - t0) * 1000.0
        if window is None:
            m3 = self.source_3d(depth, exclude=lambda raw: self._in_jaws(depth, raw))
            plane = self._full_plane = self.source_3d.plane
            self._next_band(depth)
        else:
            # the window's deck is the whole frame's, refined; the whole frame's plane stays the
            # prior of the next frame (and steers the band)
            x0, y0 = depth.origin_px
            prior = self._full_plane.moved(x0, y0)
            prior.inlier_ratio = WINDOW_DECK_SHARE / PRIOR_KEEP
            self.source_3d.plane = prior
            m3 = self.source_3d(depth, exclude=lambda raw: self._in_jaws(depth, raw))
            plane = self.source_3d.plane
            self.source_3d.plane = self._full_plane
        t2 = time.perf_counter()
        ms["mask_3d"] = (t2 - t1) * 1000.0
        m2, ms["mask_2d"] = pending.result() if pending is not None else self._timed_2d(lr)
        t3 = time.perf_counter()
        ms["mask_2d_wait"] = (t3 - t2) * 1000.0
        fused = fuse(m2, m3, cfg.tau)
        mask = fused_mask(fused, depth.depth_m.shape) & depth.valid
        xyz = _xyz_image(depth, mask)
        jaws = self._jaws_in_xyz(xyz, mask)
        if jaws is not None:
            mask &= ~jaws
            xyz[jaws] = np.nan
        keep = grid_sor(
            xyz,
            mask,
            cfg.sor_neighbours,
            cfg.sor_std,
            max_points=cfg.max_points,
            rng=np.random.default_rng(0),
        )
        P = xyz[keep].astype(np.float64)
        label_img = np.zeros(mask.shape, np.int32)
        both = np.zeros(mask.shape, bool)  # pixels whose mask both domains confirmed
        for k, f in enumerate(fused):
            y0, y1, x0, x1 = f.bbox or (0, mask.shape[0], 0, mask.shape[1])
            sub = f.mask[y0:y1, x0:x1]
            label_img[y0:y1, x0:x1][sub] = k + 1
            if f.branch == "intersection":
                both[y0:y1, x0:x1] |= sub
        t4 = time.perf_counter()
        ms["fuse_sor"] = (t4 - t3) * 1000.0
        fit = reconstruct(P, plane, cfg, labels=label_img[keep], confirmed=both[keep])
        t5 = time.perf_counter()
        ms["fit"] = (t5 - t4) * 1000.0
        res = self._result(fit, stamp)
        cloud = fit.inliers @ self._cam_R_rect.T if fit.inliers is not None else np.empty((0, 3))
        res.ms = (time.perf_counter() - t0) * 1000.0
        return GearFrame(res, depth, m2, m3, fused, fit, cloud, ms, window)

    def _timed_2d(self, lr: np.ndarray) -> tuple[list[InstanceMask], float]:
        t = time.perf_counter()
        masks = self.source_2d(lr)
        return masks, (time.perf_counter() - t) * 1000.0

    def _beside(self, fn, *args) -> Future | None:
        """``fn(*args)`` on the pipeline's second thread (``gear.parallel_2d``), else None."""
        if not self.cfg.parallel_2d or self._closed:
            return None
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="gear-2d")
        return self._pool.submit(fn, *args)

    def close(self) -> None:
        """Stop the second thread (idempotent; the pipeline still works afterwards, serially)."""
        self._closed = True
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def set_jaw_gap(self, gap_m: float | None) -> None:
        """The measured jaw gap (metres), so the jaws' own points are left out of the fit."""
        self.jaw_gap_m = gap_m

    def _jaw_test(self, P_rect: np.ndarray) -> np.ndarray | None:
        """Which rectified-camera points (N, 3) lie inside a jaw (``jaw_margin_m`` around its
        box); None when the jaws are not known.

        The jaws stand on the deck beside the skids and hold them once locked: left in, the two
        merge into one structure that breaks the gear priors. Their boxes come from the
        calibration's platform pose, the measured gap and the jaw size in ``ClampConfig``.
        """
        T = self.calibration.platform_T_camera
        if T is None or self._frame_gap is None:
            return None
        c, m = self.clamp, self.cfg.jaw_margin_m
        R = T[:3, :3] @ self._cam_R_rect  # rectified camera -> platform
        P = P_rect @ R.T + T[:3, 3]
        ax = np.abs(P[:, 0])
        return (
            (ax >= 0.5 * self._frame_gap - m)
            & (ax <= 0.5 * self._frame_gap + c.jaw_thickness_m + m)
            & (np.abs(P[:, 1]) <= c.l_m + m)
            & (P[:, 2] <= c.jaw_height_m + m)
        )

    def _in_jaws(self, depth: DepthFrame, pixels: np.ndarray) -> np.ndarray | None:
        """Which of ``pixels`` (H, W bool) show a point inside a jaw; None = jaws unknown."""
        if self.calibration.platform_T_camera is None or self._frame_gap is None:
            return None
        sel = pixels & np.isfinite(depth.depth_m)
        return self._jaws_at(sel, lambda: back_project(depth.depth_m, sel, depth.K))

    def _jaws_in_xyz(self, xyz: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """The same for the points of an (H, W, 3) image already back-projected."""
        if self.calibration.platform_T_camera is None or self._frame_gap is None:
            return None
        sel = mask & np.isfinite(xyz[..., 2])
        return self._jaws_at(sel, lambda: xyz[sel].astype(np.float64))

    def _jaws_at(self, sel: np.ndarray, points: Callable[[], np.ndarray]) -> np.ndarray:
        """(H, W) bool: which of the ``sel`` pixels show a point inside a jaw; ``points()`` gives
        their rectified-camera points (N, 3) in the row-major order of ``sel``."""
        out = np.zeros(sel.shape, bool)
        if sel.any():
            out[sel] = self._jaw_test(points())
        return out

    def _result(self, fit: GearFit, stamp: float) -> GearResult:
        if not fit.detected:
            return GearResult(
                stamp=stamp,
                detected=False,
                points=fit.points,
                rejected=fit.rejected,
                frame_stamp=stamp,
            )
        R = self._cam_R_rect
        c = R @ fit.center_m
        u = R @ fit.direction
        u = u if u[1] >= 0 else -u  # a fixed sign: the skids have no front in the image
        res = GearResult(
            stamp=stamp,
            detected=True,
            center_m=tuple(float(t) for t in c),
            direction=tuple(float(t) for t in u),
            spacing_m=fit.spacing_m,
            points=fit.points,
            fit_rmse_m=fit.fit_rmse_m,
            frame_stamp=stamp,
        )
        T = self.calibration.platform_T_camera
        if T is not None:
            cp = T[:3, :3] @ c + T[:3, 3]
            up = T[:3, :3] @ u
            yaw = float(np.arctan2(-up[0], up[1]))
            yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # skids have no front: (-90, 90] deg
            f = feasibility(self.geometry, float(cp[0]), float(cp[1]), yaw)
            gap, _outer = target_gap(fit.spacing_m, fit.radius_m, self.clamp)
            res.center_platform_m = tuple(float(t) for t in cp)
            res.yaw_platform_rad = yaw
            res.feasible = f.feasible
            res.phi_m = f.phi
            res.theta_max_rad = f.theta_max_rad
            res.target_gap_m = gap
            res.in_touchdown_zone = bool(
                np.hypot(cp[0], cp[1]) <= self.cfg.touchdown_radius_m
                and cp[2] <= self.cfg.touchdown_height_m
            )
        return res


MIN_DECK_SHARE = 0.5  # the platform plane steers the next band while it holds this share
WINDOW_DECK_SHARE = 0.3  # a window's deck refines the whole frame's plane while it holds this
WINDOW_MAX_SHARE = 0.6  # a window this large a share of the image: measure the whole frame
TRACK_EDGE_PX = 4  # the gear's points keep this far from a window's side, pixels


def _calibrated_deck(calib: StereoCalibration, K: np.ndarray, fb: float) -> np.ndarray | None:
    """The deck (platform z = 0) as a disparity plane (a, b, c) of the rectified left image."""
    T = calib.platform_T_camera
    if T is None:
        return None
    n_cam = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # platform z axis in the camera frame
    k = -float(T[2, 3])  # n_cam . P = k on the deck
    if abs(k) < 1e-6:
        return None
    n_rect = calib.rectification.R1 @ n_cam
    return fb / k * (np.linalg.inv(K).T @ n_rect)


def _deck_moved_px(abc_old, abc_new, size: tuple[int, int]) -> float:
    """Greatest change of the deck's disparity over the image's corners, pixels."""
    w, h = size
    diff = np.asarray(abc_new, float) - np.asarray(abc_old, float)
    return max(abs(diff[0] * u + diff[1] * v + diff[2]) for u in (0, w - 1) for v in (0, h - 1))


def _xyz_image(depth: DepthFrame, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) camera-frame points (eq 8) at masked pixels, NaN elsewhere."""
    H, W = mask.shape
    xyz = np.full((H, W, 3), np.nan, np.float32)
    sel = mask & np.isfinite(depth.depth_m)
    xyz[sel] = back_project(depth.depth_m, sel, depth.K)  # same row-major order as sel
    return xyz
