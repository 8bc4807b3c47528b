"""The whole landing-gear pipeline: stereo pair -> GearResult (seed 000 Sec. II.B-C).

rectify + SGBM-3way depth (eqs 5-6) -> 2D mask source (classical, or ONNX when configured) and 3D
mask source (height above the RANSAC platform plane) -> DDMF (eq 7) -> back-projection (eq 8) ->
statistical outlier removal -> two-skid model fit with the gear priors -> clamp feasibility
(eqs 1-4) and closure target when the calibration places the camera on the platform -> what else
lies in the jaws' sweep (``gear_clutter``), the chart's condition to close.

The fit runs in the rectified left camera frame; results are rotated back into the left camera's
optical frame (``R1^T``), which is the camera frame of the bus contract.

State kept between frames: the platform plane, which steers the next frame's deck band (see
``stereo``); the jaw gap last heard (:meth:`GearPipeline.set_jaw_gap`), which leaves the jaws'
own points out; and where the gear was last found, which makes the next frame a window around
it (``gear.track``): only the window is rectified, matched, masked and fitted. The window's result
stands only if it found the gear clear of the window's sides; otherwise the same frame is
measured whole at once, as it is at least every ``gear.track_full_every`` frames and whenever no
gear is being tracked. Once the gear rests on the deck in the touchdown zone the window holds the
jaws' sweep too (in practice: whole frames), since the chart may close on the next result, and a
result whose window did not hold the sweep says ``sweep_checked: false``. The 2D source runs on a
second thread beside SGBM (``gear.parallel_2d``); :meth:`GearPipeline.close` stops it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.config import ClampConfig, GearConfig
from cormorant.control.clamp import (
    ClampGeometry,
    JawSweep,
    feasibility,
    in_touchdown_zone,
    target_gap,
)
from cormorant.msgs.types import GearResult
from cormorant.perception.ddmf import FusedInstance, fuse, fused_mask, mask_bbox
from cormorant.perception.gear import kernels as gear_kernels
from cormorant.perception.gear.clutter import find_obstructions
from cormorant.perception.gear.fit import GearFit, grid_sor, reconstruct
from cormorant.perception.masks.appearance import AppearanceMaskSource
from cormorant.perception.masks.base import InstanceMask
from cormorant.perception.masks.depth import (
    PRIOR_KEEP,
    DepthMaskSource,
    Plane,
    drawn_in,
    structures_at_least,
)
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
        self.source_3d = DepthMaskSource(
            cfg.height_min_m,
            cfg.height_max_m,
            cfg.plane_tol_px,
            fattening_px=cfg.block_size // 2,
            min_width_m=2.0 * cfg.skid_radius_min_m,
        )
        # rectified left frame -> left camera optical frame
        self._cam_R_rect = calibration.rectification.R1.T.copy()
        #: rectified left frame -> platform frame (None without the platform pose)
        self._platform_T_rect: np.ndarray | None = None
        if calibration.platform_T_camera is not None:
            T = np.eye(4)
            T[:3, :3] = calibration.platform_T_camera[:3, :3] @ self._cam_R_rect
            T[:3, 3] = calibration.platform_T_camera[:3, 3]
            self._platform_T_rect = T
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
        if fr.result.detected and fr.result.in_touchdown_zone and _landed(fr):
            # the chart may close on this gear at its contact: the next frames must see the
            # jaws' sweep too
            box = _union_box(box, self._sweep_box(fr.result))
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
        for f in fused:
            if f.confidence_2d is None:  # an outline from depth alone (eq 7's union branch)
                f.mask = drawn_in(f.mask, self.source_3d.fattening_px)
        mask = fused_mask(fused, depth.depth_m.shape) & depth.valid
        # the points exist only inside the mask's box: the point image, the jaws' test and the
        # outlier removal (whose neighbours are masked pixels) need no more than that box
        box = mask_bbox(mask)
        crop = (slice(box[0], box[1]), slice(box[2], box[3]))
        xyz = _xyz_image(depth, mask, box)
        jaws = self._jaws_in_xyz(xyz, mask[crop], depth.K, box)
        if jaws is not None:
            mask[crop] &= ~jaws
            xyz[jaws] = np.nan
        keep = np.zeros_like(mask)
        keep[crop] = grid_sor(
            xyz,
            mask[crop],
            cfg.sor_neighbours,
            cfg.sor_std,
            max_points=cfg.max_points,
            rng=np.random.default_rng(0),
        )
        # candidate structures: what is at least a thin skid wide, one per connected region
        f_px = float(depth.K[0, 0])
        wide = structures_at_least(
            mask, depth.depth_m, f_px, 2.0 * cfg.skid_radius_min_m, self.source_3d.fattening_px
        )
        both = np.zeros(mask.shape, bool)  # pixels whose mask both domains confirmed
        for f in fused:
            if f.branch == "intersection":
                y0, y1, x0, x1 = f.bbox or (0, mask.shape[0], 0, mask.shape[1])
                both[y0:y1, x0:x1] |= f.mask[y0:y1, x0:x1]
        label_img = _structures(wide, depth.disparity_px, both)
        cand = keep & (label_img > 0)
        if cfg.refine_disparity:
            # the points the fit takes, re-matched over the mask without the jaws (a window
            # takes no jaw's texture); the outlier removal and the structures were judged on
            # SGBM's disparity, as its neighbours' are
            depth = self.stereo.refine(depth, mask, cand)
            cand &= depth.valid
            P = back_project(depth.depth_m, cand, depth.K)
        else:
            P = xyz[cand[crop]].astype(np.float64)
        t4 = time.perf_counter()
        ms["fuse_sor"] = (t4 - t3) * 1000.0
        end_slack = None if plane is None else _EndProbe(depth, plane)
        fit = reconstruct(
            P,
            plane,
            cfg,
            labels=label_img[cand],
            confirmed=both[cand],
            end_slack=end_slack,
            skid_place=self._skid_place if self._frame_gap is not None else None,
        )
        t5 = time.perf_counter()
        ms["fit"] = (t5 - t4) * 1000.0
        res = self._result(fit, stamp)
        sweep = self._sweep(res)
        if (
            sweep is not None
            and fit.detected
            and self.source_3d.height is not None
            and _inside(self._sweep_box(res), window, self.calibration.size)
        ):
            res.obstructions = find_obstructions(
                self.source_3d.height,
                depth,
                _skid_axes(fit),
                sweep,
                self._platform_T_rect,
                self._cam_R_rect,
                cfg.height_min_m,
                self.source_3d.fattening_px,
            )
            res.sweep_checked = True
        t6 = time.perf_counter()
        ms["sweep"] = (t6 - t5) * 1000.0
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
        T = self._platform_T_rect
        if T is None or self._frame_gap is None:
            return None
        c, m = self.clamp, self.cfg.jaw_margin_m
        P = P_rect @ T[:3, :3].T + T[:3, 3]
        ax = np.abs(P[:, 0])
        return (
            (ax >= 0.5 * self._frame_gap - m)
            & (ax <= 0.5 * self._frame_gap + c.jaw_thickness_m + m)
            & (np.abs(P[:, 1]) <= c.l_m + m)
            & (P[:, 2] <= c.jaw_height_m + m)
            & (P[:, 2] >= -DECK_DEPTH_M)
        )

    def _skid_place(self, a: np.ndarray, b: np.ndarray, radius_m: float) -> str | None:
        """Why a skid cannot run from a to b (rectified camera frame): the gear lies between the
        jaws, so no skid stands in a jaw or beyond its inner face (None: it can)."""
        T = self._platform_T_rect
        if T is None or self._frame_gap is None:
            return None
        x = np.abs((np.stack([a, b]) @ T[:3, :3].T + T[:3, 3])[:, 0])
        reach = float(x.max()) + radius_m - self.cfg.jaw_margin_m
        if reach > 0.5 * self._frame_gap:
            return f"a skid-like structure reaches {reach * 1000:.0f} mm from the axis: in a jaw"
        return None

    def _in_jaws(self, depth: DepthFrame, pixels: np.ndarray) -> np.ndarray | None:
        """Which of ``pixels`` (H, W bool) show a point inside a jaw; None = jaws unknown."""
        if self.calibration.platform_T_camera is None or self._frame_gap is None:
            return None
        sel = pixels & np.isfinite(depth.depth_m)
        return self._jaws_at(
            sel, depth.K, (0, 0), lambda m: back_project(depth.depth_m, m, depth.K)
        )

    def _jaws_in_xyz(
        self, xyz: np.ndarray, mask: np.ndarray, K: np.ndarray, box: tuple[int, int, int, int]
    ) -> np.ndarray | None:
        """The same for the points of an (h, w, 3) image already back-projected: the part of
        the frame (intrinsics ``K``) from row ``box[0]``, column ``box[2]`` on."""
        if self.calibration.platform_T_camera is None or self._frame_gap is None:
            return None
        sel = mask & np.isfinite(xyz[..., 2])
        return self._jaws_at(sel, K, (box[0], box[2]), lambda m: xyz[m].astype(np.float64))

    def _jaws_at(
        self,
        sel: np.ndarray,
        K: np.ndarray,
        origin: tuple[int, int],
        points: Callable[[np.ndarray], np.ndarray],
    ) -> np.ndarray:
        """(h, w) bool: which of the ``sel`` pixels show a point inside a jaw; ``points(m)``
        gives the rectified-camera points (N, 3) of the pixels ``m`` in their row-major order.
        ``sel``'s pixel (0, 0) is pixel ``origin`` (row, column) of the frame whose intrinsics
        are ``K``. Only the pixels where a jaw's box can appear in the image are tested."""
        out = np.zeros(sel.shape, bool)
        near = sel & self._jaw_region(sel.shape, K, origin)
        if near.any():
            out[near] = self._jaw_test(points(near))
        return out

    def _jaw_region(
        self, shape: tuple[int, ...], K: np.ndarray, origin: tuple[int, int]
    ) -> np.ndarray:
        """(h, w) bool: the pixels (as in :meth:`_jaws_at`) inside the image boxes of the
        jaws' boxes (with ``jaw_margin_m``), where alone a point can lie in a jaw. A box is
        convex, so its picture lies inside the box around its corners' pictures; all pixels
        when a corner is not in front of the camera."""
        h, w = shape[0], shape[1]
        T = self._platform_T_rect
        region = np.zeros((h, w), bool)
        if T is None or self._frame_gap is None:
            return region
        c, m = self.clamp, self.cfg.jaw_margin_m
        x_in, x_out = 0.5 * self._frame_gap - m, 0.5 * self._frame_gap + c.jaw_thickness_m + m
        y_max, z_top = c.l_m + m, c.jaw_height_m + m
        z_low = -DECK_DEPTH_M
        for sx in (-1.0, 1.0):
            corners = np.array(
                [
                    [sx * x, y, z]
                    for x in (x_in, x_out)
                    for y in (-y_max, y_max)
                    for z in (z_low, z_top)
                ]
            )
            P = (corners - T[:3, 3]) @ T[:3, :3]  # platform -> rectified camera
            if (P[:, 2] <= 1e-3).any():
                region[:] = True
                return region
            u = K[0, 0] * P[:, 0] / P[:, 2] + K[0, 2] - origin[1]
            v = K[1, 1] * P[:, 1] / P[:, 2] + K[1, 2] - origin[0]
            u0, u1 = max(0, int(np.floor(u.min())) - 1), min(w, int(np.ceil(u.max())) + 2)
            v0, v1 = max(0, int(np.floor(v.min())) - 1), min(h, int(np.ceil(v.max())) + 2)
            if u0 < u1 and v0 < v1:
                region[v0:v1, u0:u1] = True
        return region

    def _sweep_box(self, res: GearResult) -> tuple[float, float, float, float] | None:
        """(u0, v0, u1, v1): the box of the jaws' sweep in the whole rectified image."""
        sweep = self._sweep(res)
        if sweep is None or self._platform_T_rect is None:
            return None
        corners = np.array(
            [
                [sx * x, sy * sweep.half_length_m, z]
                for sx in (-1.0, 1.0)
                for x in (sweep.inner_m, sweep.outer_m)
                for sy in (-1.0, 1.0)
                for z in (0.0, sweep.height_m)
            ]
        )
        T = self._platform_T_rect
        uv = self._pixels_of((corners - T[:3, 3]) @ T[:3, :3])  # platform -> rectified camera
        if uv is None:
            return None
        (u0, v0), (u1, v1) = uv.min(axis=0), uv.max(axis=0)
        return float(u0), float(v0), float(u1), float(v1)

    def _sweep(self, res: GearResult) -> JawSweep | None:
        """The jaws' sweep for this result: from the jaw gap now (the open gap while none was
        heard) to its closure target; None without the platform pose or a target."""
        if self.calibration.platform_T_camera is None or res.target_gap_m is None:
            return None
        gap = self._frame_gap if self._frame_gap is not None else self.clamp.gap_open_m
        return JawSweep.of(gap, res.target_gap_m, self.clamp)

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
            f = feasibility(float(cp[0]), float(cp[1]), yaw, self.geometry)
            gap, _outer = target_gap(fit.spacing_m, fit.radius_m, self.clamp)
            res.center_platform_m = tuple(float(t) for t in cp)
            res.yaw_platform_rad = yaw
            res.feasible = f.feasible
            res.phi_m = f.phi_m
            res.theta_max_rad = f.theta_max_rad
            res.target_gap_m = gap
            res.in_touchdown_zone = in_touchdown_zone(res.center_platform_m, self.cfg)
        return res


def _landed(fr: GearFrame) -> bool:
    """The gear rests on the deck or is about to (the chart may close at its contact): its skid
    axes at most ``LANDED_M`` above a skid's radius."""
    c, r = fr.result.center_platform_m, fr.fit.radius_m
    return c is not None and r is not None and c[2] <= r + LANDED_M


def _inside(
    box: tuple[float, float, float, float] | None,
    window: tuple[int, int, int, int] | None,
    size: tuple[int, int],
) -> bool:
    """Whether the measured region (a window, None = the whole image) holds ``box`` (clipped to
    the image)."""
    if box is None:
        return False
    if window is None:
        return True
    w, h = size
    u0, v0 = max(0.0, box[0]), max(0.0, box[1])
    u1, v1 = min(w - 1.0, box[2]), min(h - 1.0, box[3])
    y0, y1, x0, x1 = window
    return x0 <= u0 and u1 <= x1 - 1 and y0 <= v0 and v1 <= y1 - 1


def _union_box(a, b):
    """The box holding two (u0, v0, u1, v1) boxes; either may be None."""
    if a is None or b is None:
        return a if b is None else b
    return min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])


LANDED_M = 0.02  # a gear this little above resting on its skids is landing: contact is near
MIN_DECK_SHARE = 0.5  # the platform plane steers the next band while it holds this share
WINDOW_DECK_SHARE = 0.3  # a window's deck refines the whole frame's plane while it holds this
WINDOW_MAX_SHARE = 0.6  # a window this large a share of the image: measure the whole frame
TRACK_EDGE_PX = 4  # the gear's points keep this far from a window's side, pixels
#: a point this far under the deck is no jaw's (nothing is seen through the deck), metres
DECK_DEPTH_M = 0.5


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


class _EndProbe:
    """How far a skid may go on hidden beyond where it is seen to end: :data:`gear.EndSlack`.

    A skid really ends where the camera sees past it: probe points every few millimetres along
    the line of its top beyond the end must show something behind them (a disparity at least
    ``JUMP_PX`` below the probe's own: the deck, or open water), with nothing in front. A probe
    whose line of sight meets the skid itself is skipped (beyond a far end the skid hides what
    lies just past it; beyond a near end the line of sight runs into its round end). Something
    in front (a strand, a pebble), the same skid going on (a piece left out of the fit: about
    the probe's disparity) or a pixel where nothing could be matched is not a clear view. The
    slack is 0 when most of the first ``END_PROBES_USED`` probes in view are clear, else the
    distance to the first two clear ones in a row (the skid may go on hidden up to there), and
    inf when there are none or the probes leave the image.
    """

    def __init__(self, depth: DepthFrame, plane: Plane) -> None:
        self.d = depth.disparity_px
        self.K = depth.K
        self.fb = depth.fb
        self.plane = plane
        self.up = plane.normal  # from the deck towards the camera

    def _look(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(in the image, observed disparity (NaN: none or outside), the probes' own)."""
        z = np.maximum(Q[:, 2], 1e-3)
        K = self.K
        u = np.round(K[0, 0] * Q[:, 0] / z + K[0, 2]).astype(np.int64)
        v = np.round(K[1, 1] * Q[:, 1] / z + K[1, 2]).astype(np.int64)
        h, w = self.d.shape
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (Q[:, 2] > 1e-3)
        d_obs = np.full(len(Q), np.nan)
        d_obs[inside] = self.d[v[inside], u[inside]]
        return inside, d_obs, self.fb / z

    def __call__(self, end_m: np.ndarray, outward: np.ndarray, radius_m: float) -> float:
        Q = end_m + radius_m * self.up + np.outer(radius_m + END_PROBES_M, outward)
        # lines of sight from the camera through each probe and on behind it
        own = _ray_segment_distance(3.0 * Q, end_m, end_m - 0.2 * outward) <= 1.05 * radius_m
        dist, Q = END_PROBES_M[~own], Q[~own]
        if len(Q) < END_PROBES_USED:
            return math.inf
        inside, d_obs, d_own = self._look(Q)
        if not inside[:END_PROBES_USED].all():
            return math.inf
        clear = np.isfinite(d_obs) & (d_obs <= d_own - JUMP_PX)
        foot_h = float(self.plane.height_m(end_m[None])[0])
        if foot_h <= 2.0 * radius_m:
            # a skid on the deck: what lies on the deck beyond its end is in front of the deck
            # (the probes' feet, where the skid itself does not hide them)
            F = Q - self.up * (foot_h + radius_m)
            seen = _ray_segment_distance(F, end_m, end_m - 0.2 * outward) > 1.05 * radius_m
            f_in, f_obs, f_own = self._look(F)
            deck = np.isfinite(f_obs) & (np.abs(f_obs - f_own) <= JUMP_PX)
            clear &= deck | ~seen | ~f_in
        if clear[:END_PROBES_USED].mean() > 0.5:
            return 0.0
        for k in range(len(clear) - 1):
            if not inside[k + 1]:
                break
            if clear[k] and clear[k + 1]:
                return float(dist[k])
        return math.inf


def _ray_segment_distance(Q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of the segment a-b to each segment from the camera centre to Q (N, 3): the
    closest points of two segments, clamped to both (all at once)."""
    d1 = np.asarray(Q, float)
    d2 = b - a
    r = -a  # the camera centre minus a
    a11 = np.einsum("ij,ij->i", d1, d1)
    a22 = float(d2 @ d2)
    a12 = d1 @ d2
    b1 = d1 @ r
    b2 = float(d2 @ r)
    den = a11 * a22 - a12 * a12
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(den > 1e-18, (a12 * b2 - a22 * b1) / den, 0.0)
    s = np.clip(s, 0.0, 1.0)
    t = (a12 * s + b2) / max(a22, 1e-18)
    lo, hi = t < 0.0, t > 1.0
    t = np.clip(t, 0.0, 1.0)
    s = np.where(lo, np.clip(-b1 / a11, 0.0, 1.0), s)
    s = np.where(hi, np.clip((a12 - b1) / a11, 0.0, 1.0), s)
    gap = s[:, None] * d1 - (a + t[:, None] * d2)
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


END_PROBES_M = np.arange(0.003, 0.0451, 0.003)  # deck points beyond a skid's end, metres
END_PROBES_USED = 3
JUMP_PX = 1.5  # neighbouring disparities further apart than this are two surfaces


def _disparity_jumps(d: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels beside a neighbour (4-connected) whose disparity differs by more
    than ``JUMP_PX``. The block matcher's smoothness term (eq 5: P2 for steps over one pixel)
    keeps one surface's disparities within about a pixel of their neighbours, so such a step is
    where one structure stands in front of another (a strand over a skid)."""
    out = np.zeros(d.shape, bool)
    with np.errstate(invalid="ignore"):
        dx = np.abs(d[:, 1:] - d[:, :-1]) > JUMP_PX
        dy = np.abs(d[1:, :] - d[:-1, :]) > JUMP_PX
    out[:, 1:] |= dx
    out[:, :-1] |= dx
    out[1:, :] |= dy
    out[:-1, :] |= dy
    return out


def _skid_axes(fit: GearFit) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The fitted skids as (axis start, axis end, radius), rectified camera frame: the axis
    between the centres of their round ends (a flat end is taken as round: a little more is
    the skid's)."""
    c, u, v = fit.center_m, fit.direction, fit.across
    if c is None or u is None or v is None or fit.spacing_m is None or fit.radius_m is None:
        return []
    r = fit.radius_m
    half = max(0.5 * (fit.length_m or 0.0) - r, 0.0)
    out = []
    for sv in (-0.5, 0.5):
        mid = c + sv * fit.spacing_m * v
        out.append((mid - half * u, mid + half * u, r))
    return out


def _structures(mask: np.ndarray, d: np.ndarray, outlined: np.ndarray) -> np.ndarray:
    """(H, W) int32 labels of the mask's structures (0: none): regions connected in the image
    and in depth (a step of more than ``JUMP_PX`` between neighbours separates two).

    A pixel at a step is where the block matcher's fattening puts a nearer structure's
    disparity on what lies behind it: where the 2D source outlines the structure too
    (``outlined``) it joins the neighbouring structure nearest to it in disparity; where the
    outline rests on depth alone it is left out."""
    jumps = _disparity_jumps(d) & mask
    _n, labels = cv2.connectedComponents((mask & ~jumps).astype(np.uint8), connectivity=8)
    v, u = np.nonzero(jumps & outlined)
    if v.size:
        h, w = mask.shape
        best = np.full(v.size, np.inf)
        lab = np.zeros(v.size, np.int32)
        for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)):
            vv, uu = np.clip(v + dv, 0, h - 1), np.clip(u + du, 0, w - 1)
            nl = labels[vv, uu]
            with np.errstate(invalid="ignore"):
                gap = np.abs(d[vv, uu] - d[v, u])
            take = (nl > 0) & (gap < best)
            best[take], lab[take] = gap[take], nl[take]
        labels[v, u] = lab
    return labels


def _xyz_image(depth: DepthFrame, mask: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """(h, w, 3) camera-frame points (eq 8) at masked pixels, NaN elsewhere, over the ``box``
    (y0, y1, x0, x1) of the frame."""
    y0, y1, x0, x1 = box
    sub = mask[y0:y1, x0:x1]
    xyz = np.full((y1 - y0, x1 - x0, 3), np.nan, np.float32)
    sel = sub & np.isfinite(depth.depth_m[y0:y1, x0:x1])
    K = depth.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    xyz[sel] = back_project(depth.depth_m[y0:y1, x0:x1], sel, K)  # row-major order, as sel
    return xyz
