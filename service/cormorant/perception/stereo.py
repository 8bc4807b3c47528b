"""Stereo depth of seed 000 Sec. II.C: rectification, optional flat-port refraction, SGBM-3way.

One :class:`StereoDepth` per calibration: the rectification maps (and the refraction remap, when
configured) are computed once in the constructor; :meth:`StereoDepth.compute` then rectifies a raw
pair, runs Semi-Global Block Matching with 3-way aggregation (eq 5, smoothness penalties P1/P2
from the configuration) and turns disparity into depth with eq 6, ``Z = f B / d``. Pixels without
a valid disparity are NaN, never zero: a zero would back-project to the camera centre.

Flat-port refraction (off unless ``GearConfig.refraction_index`` is set). A camera behind a thin
flat window sees a ray that leaves the water at angle ``theta_w`` from the optical axis arrive at
``theta_a`` with ``sin(theta_a) = n sin(theta_w)`` (Snell, ``n`` = water/air index ratio). With
the window close to the centre of projection (thin-port, single-viewpoint approximation; the error
grows with the camera-to-window distance over the scene depth), that is a radial remap: the
compensated image is a pinhole camera in water whose focal length is ``n f`` (same scale on the
axis), and its pixel at normalised radius ``r_w = tan(theta_w)`` is fetched from the rectified
air image at ``r_a = tan(asin(n sin(theta_w)))``. Leave it off when the calibration was made
in water: the lens distortion then already absorbs most of the refraction.

Deck band. The station camera looks at a known platform deck, and the gear stands at most a few
centimetres on it, so most of SGBM's disparity range is spent on depths where nothing of interest
can be. For a rectified pair a plane is a plane in disparity, ``d = a u + b v + c``; given the
deck's plane (:meth:`StereoDepth.deck_band`), each right-image pixel is fetched shifted by the
deck's disparity there, ``d_deck(u, v)``, so that the matcher only searches a narrow residual band
``d - d_deck`` from ``band_below_m`` below the deck to ``band_above_m`` above it. The shift is
folded into the right rectification map (one bilinear remap, as rectification itself), and
``d = residual + d_deck`` afterwards. Nothing outside the band is measured (it is invalid, NaN).

Windows. :meth:`StereoDepth.window_depth` measures only a window of the rectified left image (the
gear pipeline's tracking mode). Both images are rectified only where the window needs them: the
window, a few rows above and below for SGBM's block and paths, and on the left the columns its
disparities reach into the right image. The result is a :class:`DepthFrame` of the window's size
whose ``K`` is the whole image's with the principal point moved by the window's origin, so that
back-projection (eq 8) gives the same camera-frame points as for the whole frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.config import GearConfig
from cormorant.perception import kernels


@dataclass
class DepthFrame:
    """One rectified pair and its depth (left rectified camera = camera frame)."""

    left: np.ndarray  # rectified left image (BGR or grey), what the 2D mask source sees
    right: np.ndarray
    disparity_px: np.ndarray  # float32, NaN where invalid
    depth_m: np.ndarray  # float32, NaN where invalid
    K: np.ndarray  # 3x3 intrinsics of the rectified (compensated) left image
    fb: float  # focal length (px) times baseline (m)
    band: DeckBand | None = None  # the deck band searched, None = the whole configured range
    #: (x0, y0) of this frame's top-left pixel in the whole rectified image: a window of it
    #: (tracking) has ``K`` with its principal point moved by the same amount
    origin_px: tuple[int, int] = (0, 0)
    #: the grey pair SGBM matched (a window's with its context) and the (x, y) of this frame's
    #: pixel (0, 0) in it: what :meth:`StereoDepth.refine` re-matches; None = not kept
    matched: tuple[np.ndarray, np.ndarray, tuple[int, int]] | None = None

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.depth_m)


def depth_from_disparity(disparity_px: np.ndarray, fb: float) -> np.ndarray:
    """Eq 6: Z = f B / d; NaN where d is not a positive finite disparity."""
    d = np.asarray(disparity_px, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(fb) / d
    z[~(d > 0)] = np.nan
    return z


def back_project(depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Eq 8: P = Z(u, v) K^-1 [u, v, 1]^T for every masked pixel with a finite depth; (N, 3)."""
    sel = mask.astype(bool) & np.isfinite(depth_m)
    v, u = np.nonzero(sel)
    z = depth_m[v, u].astype(np.float64)
    Kinv = np.linalg.inv(K)
    uv1 = np.stack([u, v, np.ones_like(u)], axis=0).astype(np.float64)
    return (Kinv @ uv1 * z).T


REFINE_HALF_PX = 3  # half the side of the refinement's matching window (7 x 7), pixels
REFINE_REACH_PX = 2  # the refinement searches this far either side of SGBM's disparity, pixels
REFINE_MIN_ZNCC = 0.5  # a match this poorly correlated is left as SGBM had it
REFINE_MIN_SUPPORT = 0.5  # share of a refinement window that must lie on the mask


def refine_disparity(
    left: np.ndarray,
    right: np.ndarray,
    disparity_px: np.ndarray,
    mask: np.ndarray,
    offset_px: np.ndarray | float = 0.0,
    origin_px: tuple[int, int] = (0, 0),
    half_px: int = REFINE_HALF_PX,
    reach_px: int = REFINE_REACH_PX,
    min_zncc: float = REFINE_MIN_ZNCC,
    min_support: float = REFINE_MIN_SUPPORT,
    max_contrast: float = math.inf,
    at: np.ndarray | None = None,
) -> np.ndarray:
    """SGBM's disparity re-matched at the ``mask`` pixels with a local cost: a copy of
    ``disparity_px`` (float32, pixels) where those pixels hold the refined value.

    The pair is rectified: a left pixel (u, v) of matching disparity ``m = d - offset`` shows
    what the right image has at (u - m, v) (``offset_px``: the deck disparity a banded right
    image was shifted by, else 0). ``disparity_px``, ``mask`` and ``offset_px`` may cover a
    part of the images: their pixel (0, 0) is the images' ``origin_px`` (x, y). ``at`` (bool,
    the shape of ``mask``) chooses which masked pixels are re-matched (default: all; the gear
    pipeline re-matches only the points its fit takes, at most ``gear.max_points``).

    For each masked pixel, the zero-mean normalised cross-correlation of its (2 half + 1)^2
    window with the right one is taken at the integer shifts within ``reach_px`` of round(m),
    over the window's masked pixels only (at least ``min_support`` of it): a window at a
    skid's side then holds no deck beyond its silhouette and no jaw beside it, which would pull
    the match towards their disparities. The sub-pixel disparity is the vertex of the parabola
    through the best shift and its two neighbours. It replaces SGBM's where that best shift is
    inside the search, the curve bends down there and the correlation is at least ``min_zncc``.
    Only windows whose grey levels vary by at most ``max_contrast`` (standard deviation) are
    re-matched: where the texture stands well above the noise SGBM's cost is strong and its
    value stays.

    Why: SGBM's smoothness (eq 5, P1/P2) is weighed against its matching cost, and on a
    low-contrast pair (turbid water: texture hardly above the sensor noise) the cost is weak,
    so a narrow raised surface such as a skid is pulled towards the disparity of the deck
    around it (about 0.7 px low on the simulated murky frames, 2-3 mm of the skid's top, exact
    on the deck). The normalised correlation of a window is blind to the contrast's scale and
    offset (backscatter), and nothing pulls it towards a neighbour.
    """
    d = np.array(disparity_px, dtype=np.float32, copy=True)
    sel = mask.astype(bool) & np.isfinite(d)
    v, u = np.nonzero(sel if at is None else sel & at)
    if v.size == 0:
        return d
    off = np.broadcast_to(np.asarray(offset_px, np.float32), d.shape)
    m = d[v, u] - off[v, u]
    k0 = np.round(m).astype(np.intp)
    gl = np.ascontiguousarray(_grey(left), np.float32)
    gr = np.ascontiguousarray(_grey(right), np.float32)
    ox, oy = origin_px
    vv, uu = np.ascontiguousarray(v + oy, np.intp), np.ascontiguousarray(u + ox, np.intp)
    support = np.zeros(gl.shape, np.bool_)
    h, w = sel.shape
    support[oy : oy + h, ox : ox + w] = sel
    c = kernels.zncc_curve(
        gl,
        gr,
        support,
        vv,
        uu,
        k0,
        int(half_px),
        int(reach_px),
        float(min_support),
        float(max_contrast),
    )
    best = np.argmax(np.where(np.isfinite(c), c, -np.inf), axis=1)
    inner = (best > 0) & (best < c.shape[1] - 1)
    b = np.clip(best, 1, c.shape[1] - 2)
    rows = np.arange(c.shape[0])
    cm, c0, cp = c[rows, b - 1], c[rows, b], c[rows, b + 1]
    bend = cm - 2.0 * c0 + cp
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = inner & (bend < 0.0) & (c0 >= min_zncc) & np.isfinite(cm + cp)
        delta = np.where(ok, 0.5 * (cm - cp) / np.where(ok, bend, -1.0), 0.0)
    refined = k0 + (b - reach_px) + delta
    d[v[ok], u[ok]] = (refined[ok] + off[v[ok], u[ok]]).astype(np.float32)
    return d


def sgbm_disparity_range(fb: float, depth_min_m: float, depth_max_m: float) -> tuple[int, int]:
    """(minDisparity, numDisparities) covering [depth_min, depth_max]; num a multiple of 16."""
    if depth_max_m <= depth_min_m:
        raise ValueError("depth_max_m must be greater than depth_min_m")
    d_min = max(0, int(np.floor(fb / depth_max_m)))
    d_max = int(np.ceil(fb / depth_min_m))
    num = max(16, int(np.ceil((d_max - d_min + 1) / 16.0)) * 16)
    return d_min, num


def refraction_maps(K: np.ndarray, size: tuple[int, int], n: float):
    """Flat-port maps (see the module doc): output pixel -> rectified air pixel; and the new K."""
    w, h = size
    K_out = K.astype(np.float64).copy()
    K_out[0, 0] *= n
    K_out[1, 1] *= n
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xw = (u - K_out[0, 2]) / K_out[0, 0]
    yw = (v - K_out[1, 2]) / K_out[1, 1]
    rw = np.hypot(xw, yw)
    sin_a = n * np.sin(np.arctan(rw))
    ok = sin_a < 1.0
    ra = np.tan(np.arcsin(np.clip(sin_a, 0.0, 0.999999)))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(rw > 1e-12, ra / rw, n)
    xa, ya = xw * s, yw * s
    mx = np.where(ok, K[0, 0] * xa + K[0, 2], -1.0).astype(np.float32)
    my = np.where(ok, K[1, 1] * ya + K[1, 2], -1.0).astype(np.float32)
    return mx, my, K_out


WINDOW_ROWS = 8  # context rows above and below a window, pixels (SGBM block and paths)
WINDOW_COLS = 8  # context columns right of a window, pixels


def _grey(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


@dataclass(frozen=True)
class DeckBand:
    """A disparity search band around a deck plane (see the module doc)."""

    deck_abc: tuple[float, float, float]  # deck disparity plane d = a u + b v + c, pixels
    deck_px: np.ndarray  # (H, W) float32, the deck's disparity at each pixel
    min_disparity: int  # residual band searched, pixels
    num_disparities: int


@dataclass
class WindowPair:
    """A rectified pair around a window, with the context SGBM needs (see the module doc)."""

    window: tuple[int, int, int, int]  # (y0, y1, x0, x1) in the whole rectified image
    left_ext: np.ndarray  # rectified left image over the window and its context
    right_ext: np.ndarray  # the right one (deck-shifted with a band), same extent
    origin_ext: tuple[int, int]  # (x, y) of the context's top-left pixel in the whole image
    black_cols: int  # black columns SGBM needs left of the context (the image ends there)
    band: DeckBand | None

    @property
    def left(self) -> np.ndarray:
        """The window of the rectified left image."""
        y0, y1, x0, x1 = self.window
        ox, oy = self.origin_ext
        return self.left_ext[y0 - oy : y1 - oy, x0 - ox : x1 - ox]


class StereoDepth:
    """Rectify + (refraction) + SGBM-3way + eq 6 for one calibration and one configuration."""

    def __init__(self, calibration: StereoCalibration, cfg: GearConfig | None = None) -> None:
        self.cfg = cfg = cfg or GearConfig()
        self.calibration = calibration
        rect = calibration.rectification
        size = calibration.size
        self.K = rect.K_rect
        self.fb = rect.focal_px * rect.baseline_m
        # float maps so that the optional refraction remap composes with rectification exactly
        ml = cv2.initUndistortRectifyMap(
            calibration.K_l, calibration.D_l, rect.R1, rect.P1, size, cv2.CV_32FC1
        )
        mr = cv2.initUndistortRectifyMap(
            calibration.K_r, calibration.D_r, rect.R2, rect.P2, size, cv2.CV_32FC1
        )
        if cfg.refraction_index is not None:
            rx, ry, K_out = refraction_maps(self.K, size, cfg.refraction_index)
            ml = tuple(cv2.remap(m, rx, ry, cv2.INTER_LINEAR, borderValue=-1) for m in ml)
            mr = tuple(cv2.remap(m, rx, ry, cv2.INTER_LINEAR, borderValue=-1) for m in mr)
            self.K = K_out
            self.fb = float(K_out[0, 0]) * rect.baseline_m
        self._map_l = cv2.convertMaps(ml[0], ml[1], cv2.CV_16SC2)
        self._map_r = cv2.convertMaps(mr[0], mr[1], cv2.CV_16SC2)
        self._map_r_float = (mr[0], mr[1])
        self._band: DeckBand | None = None
        self._band_map_r: tuple[np.ndarray, np.ndarray] | None = None
        self._band_sgbm: cv2.StereoSGBM | None = None
        self._band_span: tuple[int, int] | None = None  # (min, num) disparities of that matcher
        self.min_disparity, self.num_disparities = sgbm_disparity_range(
            self.fb, cfg.depth_min_m, cfg.depth_max_m
        )
        #: the matcher over the whole configured depth range (no deck band)
        self.sgbm = self._matcher(self.min_disparity, self.num_disparities)

    def _matcher(self, min_disparity: int, num_disparities: int) -> cv2.StereoSGBM:
        cfg = self.cfg
        bs = cfg.block_size | 1
        return cv2.StereoSGBM_create(
            minDisparity=min_disparity,
            numDisparities=num_disparities,
            blockSize=bs,
            P1=cfg.sgbm_p1 if cfg.sgbm_p1 is not None else 8 * bs * bs,
            P2=cfg.sgbm_p2 if cfg.sgbm_p2 is not None else 32 * bs * bs,
            disp12MaxDiff=cfg.disp12_max_diff_px,
            uniquenessRatio=cfg.uniqueness_ratio,
            speckleWindowSize=cfg.speckle_window_px,
            speckleRange=cfg.speckle_range_px,
            preFilterCap=63,
            mode=cv2.StereoSGBM_MODE_SGBM_3WAY,
        )

    def deck_band(self, deck_abc: np.ndarray) -> DeckBand | None:
        """The band around the deck plane ``d = a u + b v + c``; None when it does not apply.

        It does not apply when the deck is not in front of the camera over the whole image
        (a deck disparity <= 0 in some row), or when the band would reach the camera.
        """
        cfg = self.cfg
        a, b, c = (float(t) for t in deck_abc)
        w, h = self.calibration.size
        corners = [a * u + b * v + c for u in (0, w - 1) for v in (0, h - 1)]
        d_lo, d_hi = min(corners), max(corners)
        n_len = float(np.linalg.norm([a * self.K[0, 0], b * self.K[1, 1], 0.0]))
        n_len = float(np.hypot(n_len, a * self.K[0, 2] + b * self.K[1, 2] + c))
        if d_lo <= 0.0 or n_len <= 0.0:
            return None
        offset_m = self.fb / n_len  # camera centre to deck plane
        if cfg.band_above_m >= offset_m:
            return None
        # residual disparity of a point h above the deck: d_deck h / (offset - h)
        above = d_hi * cfg.band_above_m / (offset_m - cfg.band_above_m)
        below = d_hi * cfg.band_below_m / (offset_m + cfg.band_below_m)
        margin = 0.5  # for the plane's own error, pixels
        lo = int(np.floor(-below - margin))
        hi = int(np.ceil(above + margin))
        num = max(16, int(np.ceil((hi - lo + 1) / 16.0)) * 16)
        if num >= self.num_disparities:
            return None  # no narrower than the whole range
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        deck = (np.float32(a) * u + np.float32(b) * v + np.float32(c)).astype(np.float32)
        return DeckBand((a, b, c), deck, lo, num)

    def use_band(self, band: DeckBand | None) -> None:
        """Search ``band`` from the next frame on (None = the whole configured range)."""
        if band is None:
            self._band = self._band_map_r = None
            return
        old = self._band
        if old is not None and old.deck_abc == band.deck_abc:
            return
        # right map fetching right'(u, v) = right(u - d_deck(u, v), v), one remap of the maps
        mx, my = self._map_r_float
        h, w = mx.shape[:2]
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        sx = u - band.deck_px
        bx = cv2.remap(mx, sx, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
        by = cv2.remap(my, sx, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
        self._band_map_r = cv2.convertMaps(bx, by, cv2.CV_16SC2)
        span = (band.min_disparity, band.num_disparities)
        if self._band_sgbm is None or self._band_span != span:
            self._band_sgbm = self._matcher(*span)
            self._band_span = span
        self._band = band

    @property
    def band(self) -> DeckBand | None:
        return self._band

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified pair (no deck shift, whatever the band)."""
        return self._remap_pair(left, right, self._map_r)

    def _remap_pair(
        self, left: np.ndarray, right: np.ndarray, map_r: tuple[np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        self.calibration.check_image(left, "left image")
        self.calibration.check_image(right, "right image")
        lr = cv2.remap(left, self._map_l[0], self._map_l[1], cv2.INTER_LINEAR)
        rr = cv2.remap(right, map_r[0], map_r[1], cv2.INTER_LINEAR)
        return lr, rr

    def disparity(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        """SGBM-3way disparity in pixels (float32), NaN where SGBM found none."""
        # SGBM leaves the first minDisparity + numDisparities columns empty, because it cannot
        # search the whole range there; a black band of numDisparities columns on the left of
        # both images lets it match every pixel whose partner is in the right image (a pixel
        # whose partner would be in the band finds only black: no unique match, invalid)
        return self._match(left_rect, right_rect, None, self.num_disparities)

    def compute(self, left: np.ndarray, right: np.ndarray) -> DepthFrame:
        return self.measure(*self.rectified(left, right))

    def rectified(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified pair as :meth:`measure` wants it (the right one deck-shifted when a
        band is in use); the left one is what the 2D mask source sees."""
        map_r = self._map_r if self._band is None else self._band_map_r
        return self._remap_pair(left, right, map_r)

    def measure(self, lr: np.ndarray, rr: np.ndarray) -> DepthFrame:
        """Disparity and depth (eqs 5-6) of a pair from :meth:`rectified`."""
        band = self._band
        gl, gr = _grey(lr), _grey(rr)
        d = self.disparity(gl, gr) if band is None else self._band_disparity(gl, gr, band)
        z = depth_from_disparity(d, self.fb)
        return DepthFrame(lr, rr, d, z, self.K, self.fb, band, matched=(gl, gr, (0, 0)))

    def refine(
        self, depth: DepthFrame, mask: np.ndarray, at: np.ndarray | None = None
    ) -> DepthFrame:
        """``depth`` with the disparity and depth of its ``at`` pixels (default: the ``mask``'s)
        re-matched with a local cost over the ``mask`` (:func:`refine_disparity`) in the pair
        SGBM matched; ``depth`` itself when that pair was not kept or nothing is masked."""
        if depth.matched is None or not mask.any():
            return depth
        gl, gr, origin = depth.matched
        offset: np.ndarray | float = 0.0
        if depth.band is not None:
            x0, y0 = depth.origin_px
            h, w = depth.disparity_px.shape
            offset = depth.band.deck_px[y0 : y0 + h, x0 : x0 + w]
        cfg = self.cfg
        d = refine_disparity(
            gl,
            gr,
            depth.disparity_px,
            mask,
            offset,
            origin,
            max_contrast=cfg.refine_contrast_max,
            at=at,
        )
        return replace(depth, disparity_px=d, depth_m=depth_from_disparity(d, self.fb))

    def _span(self, band: DeckBand | None) -> tuple[int, int]:
        """(minDisparity, numDisparities) searched: the band's, or the whole configured range."""
        if band is None:
            return self.min_disparity, self.num_disparities
        return band.min_disparity, band.num_disparities

    def window_depth(
        self, left: np.ndarray, right: np.ndarray, window: tuple[int, int, int, int]
    ) -> DepthFrame:
        """Depth of the window ``(y0, y1, x0, x1)`` of the rectified left image only (module
        doc): a DepthFrame of the window's size, ``origin_px = (x0, y0)``."""
        return self.measure_window(self.rectified_window(left, right, window))

    def rectified_window(
        self, left: np.ndarray, right: np.ndarray, window: tuple[int, int, int, int]
    ) -> WindowPair:
        """The rectified pair around ``window`` as :meth:`measure_window` wants it; its
        ``left`` is the window of the rectified left image (what the 2D mask source sees)."""
        self.calibration.check_image(left, "left image")
        self.calibration.check_image(right, "right image")
        w, h = self.calibration.size
        y0, y1, x0, x1 = (int(v) for v in window)
        if not (0 <= y0 < y1 <= h and 0 <= x0 < x1 <= w):
            raise ValueError(f"window {window} outside the {w}x{h} image")
        band = self._band
        lo, num = self._span(band)
        map_r = self._band_map_r if band else self._map_r
        # rows: SGBM's block and its vertical paths need context beyond the window's edges;
        # columns: a left pixel at x matches right x - d for d in [lo, lo + num), and the matcher
        # leaves its first lo + num columns empty, so that many real columns go left of x0
        # (black ones where the image ends, as in :meth:`disparity`), and -lo more on the right
        ya, yb = max(0, y0 - WINDOW_ROWS), min(h, y1 + WINDOW_ROWS)
        reach = max(0, lo + num)
        xa, xb = max(0, x0 - reach), min(w, x1 + max(0, -lo) + WINDOW_COLS)
        ml = self._map_l
        lr = cv2.remap(left, ml[0][ya:yb, xa:xb], ml[1][ya:yb, xa:xb], cv2.INTER_LINEAR)
        rr = cv2.remap(right, map_r[0][ya:yb, xa:xb], map_r[1][ya:yb, xa:xb], cv2.INTER_LINEAR)
        return WindowPair((y0, y1, x0, x1), lr, rr, (xa, ya), reach - (x0 - xa), band)

    def measure_window(self, wp: WindowPair) -> DepthFrame:
        """Disparity and depth (eqs 5-6) of a pair from :meth:`rectified_window`."""
        y0, y1, x0, x1 = wp.window
        band = wp.band
        cy, cx = y0 - wp.origin_ext[1], x0 - wp.origin_ext[0]
        crop = (slice(cy, cy + (y1 - y0)), slice(cx, cx + (x1 - x0)))
        deck = band.deck_px[y0:y1, x0:x1] if band is not None else None
        gl, gr = _grey(wp.left_ext), _grey(wp.right_ext)
        d = self._match(gl, gr, band, wp.black_cols, crop, deck)
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        rw = wp.right_ext[cy : cy + (y1 - y0), cx : cx + (x1 - x0)]
        z = depth_from_disparity(d, self.fb)
        return DepthFrame(wp.left, rw, d, z, K, self.fb, band, (x0, y0), (gl, gr, (cx, cy)))

    def _band_disparity(self, lr: np.ndarray, rr: np.ndarray, band: DeckBand) -> np.ndarray:
        return self._match(lr, rr, band, max(0, band.min_disparity + band.num_disparities))

    def _match(
        self,
        left: np.ndarray,
        right: np.ndarray,
        band: DeckBand | None,
        black: int,
        crop: tuple[slice, slice] = (slice(None), slice(None)),
        deck: np.ndarray | None = None,
    ) -> np.ndarray:
        """SGBM disparity of a rectified pair, pixels (float32, NaN where none).

        ``black`` black columns go left of both images first (SGBM leaves its first columns
        empty); the result is cut to ``crop`` of the input. With a band: its matcher, and the
        deck's disparity added back (``deck``, cut alike; else the band's whole map).
        """
        lo, _ = self._span(band)
        sgbm = self.sgbm if band is None else self._band_sgbm
        gl, gr = _grey(left), _grey(right)
        if black:
            gl = cv2.copyMakeBorder(gl, 0, 0, black, 0, cv2.BORDER_CONSTANT, value=0)
            gr = cv2.copyMakeBorder(gr, 0, 0, black, 0, cv2.BORDER_CONSTANT, value=0)
        d16 = sgbm.compute(gl, gr)[:, black:][crop]
        d = d16.astype(np.float32) * np.float32(1.0 / 16.0)
        if band is not None:
            d += band.deck_px if deck is None else deck
        d[d16 < lo * 16] = np.nan
        if band is not None:
            d[d <= 0] = np.nan  # residual + deck at or below zero: nothing in front of the camera
        return d
