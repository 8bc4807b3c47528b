"""Model-based matching of the 3D marker: image preparation and the fitness of eq 1 (seed 001).

We work on RECTIFIED images: each stereo pair is remapped once with the calibration's maps (or left
as is when the rig is already rectified, like the simulator's), and candidate models are projected
with ``P1``/``P2``. A marker-frame point ``X_m`` of a pose ``(p, q)`` lands at
``X_c = R(q) X_m + p`` in the left optical frame, ``X_rect = R1 X_c`` in the rectified frame.

Hue: OpenCV's H (0-179) times 2 gives degrees; a pixel has a hue only when its saturation and value
pass the gates (``min_saturation``, ``min_value``), so dark water and grey haze never count. Each
ball gets its own binary mask per camera, from its own hue range (Table 2: ranges differ by camera).

Fitness (eq 1). Each ball of an assumed model is projected into each image as an inner disc
``S_in`` of the ball's own projected radius and an envelope ring ``S_out`` around it, sampled at
fixed points (36 inner + 24 outer by default, Fig. 7). An inner point scores ``p = +1`` when the
pixel has the ball's hue and ``-1`` when it has not (``0`` on glare: a bright colourless pixel, a
bubble or a speck in front of the ball, which hides rather than contradicts); an envelope point
counts against the model when the pixel has the ball's hue. With ``N_in`` and ``N_out`` points::

    F_cam = mean over balls of ( sum_in p / N_in  -  sum_out [hue] / N_out )
    F     = (F_L + F_R) / 2                      clipped to [-1, 1]

so a perfect overlap (ball inside, background around) gives 1, a model over empty water gives -1
and a model lying inside a large blob of the right colour gives 0: a blob cannot be matched by a
model that is too small or too far. (Eq 1 as printed divides both sums by one ``N``; normalising
each region by its own point count is what makes "perfect overlap = 1, miss = -1" hold for any
point counts, and keeps the paper's threshold of 0.3 meaningful.) Points outside the image have no
hue: each region is averaged over its points inside the image; a ball with less than a third of
its disc in view scores 0 (it is not observed, as at the end of a docking where the marker fills
the view), and a model with fewer than two balls in view of a camera scores -1 there (one blob
must not be "recognised"). All of it is vectorised over the population.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.marker_model import MarkerModel, hue_in_range
from cormorant.perception.marker.pose import transform_points

CAMERAS = ("left", "right")


# -- geometry of the rectified rig ----
class StereoGeometry:
    """Rectification and projection of one calibration, computed once."""

    def __init__(self, calib: StereoCalibration) -> None:
        self.calib = calib
        rect = calib.rectification
        self.rect = rect
        self.R1 = np.asarray(rect.R1, dtype=np.float64)
        self.P = {"left": np.asarray(rect.P1, dtype=np.float64), "right": rect.P2.astype(float)}
        self.focal_px = float(rect.P1[0, 0])
        self.baseline_m = rect.baseline_m
        self.size = calib.size

    @cached_property
    def identity(self) -> bool:
        """True when rectification would not move a pixel (the rig is already rectified)."""
        w, h = self.size
        gx, gy = np.meshgrid(np.arange(w), np.arange(h))
        for m in (self.rect.map_l, self.rect.map_r):
            xy = m[0].astype(np.float64)  # CV_16SC2 integer part (fixed point, good to 1/32 px)
            if np.abs(xy[..., 0] - gx).max() > 0 or np.abs(xy[..., 1] - gy).max() > 0:
                return False
            if m[1] is not None and np.count_nonzero(m[1]):
                return False
        return True

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.identity:
            return left, right
        return self.rect.rectify(left, right)

    def to_rect(self, pts_cam: np.ndarray) -> np.ndarray:
        """Left-optical points ``(..., 3)`` in the rectified left frame."""
        return pts_cam @ self.R1.T

    def project(self, pts_cam: np.ndarray, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(..., 2)`` of left-optical points ``(..., 3)`` and their depth ``(...)``."""
        xr = self.to_rect(pts_cam)
        P = self.P[camera]
        h = xr @ P[:, :3].T + P[:, 3]
        z = h[..., 2]
        zs = np.where(np.abs(z) > 1e-9, z, 1e-9)
        return h[..., :2] / zs[..., None], xr[..., 2]


# -- sample pattern (Fig. 7) ----
def inner_pattern(n: int) -> np.ndarray:
    """``n`` unit-disc points on concentric rings, denser outwards (radius 0.2-0.85)."""
    rings = [0.25, 0.55, 0.85] if n >= 12 else [0.6]
    weights = np.array(rings) / np.sum(rings)
    counts = np.maximum(1, np.round(weights * n).astype(int))
    counts[-1] += n - counts.sum()
    pts = []
    for k, (r, c) in enumerate(zip(rings, counts, strict=True)):
        a = 2 * np.pi * (np.arange(c) + 0.5 * (k % 2)) / c
        pts.append(np.stack([r * np.cos(a), r * np.sin(a)], axis=1))
    return np.concatenate(pts)


def outer_pattern(n: int, ratio: float) -> np.ndarray:
    """``n`` points on the envelope ring at ``ratio`` times the ball radius."""
    a = 2 * np.pi * (np.arange(n) + 0.5) / n
    return ratio * np.stack([np.cos(a), np.sin(a)], axis=1)


# -- one prepared stereo pair ----
@dataclass
class HueGates:
    """Saturation and value (0-1) a pixel needs to have a hue; glare: bright but colourless."""

    min_saturation: float = 0.25
    min_value: float = 0.2
    glare_value: float = 0.55

    @classmethod
    def of(cls, cfg: object) -> HueGates:
        """The gates of a :class:`~cormorant.config.MarkerConfig`."""
        # the ignore below: cfg is a MarkerConfig, taken as object so that perception's kernels do
        # not import the configuration
        return cls(cfg.min_saturation, cfg.min_value, cfg.glare_value)  # type: ignore[attr-defined]


#: mask values: no hue of this ball / glare (a bubble, a speck, a highlight) / this ball's hue /
#: beyond the image edge (only in the border of :attr:`MarkerFrame.stack`)
NONE, GLARE, HUE, OUT = 0, 1, 2, 3
#: border of :attr:`MarkerFrame.stack` around each mask, pixels
PAD = 2
#: hue-channel codes (OpenCV hue is 0-179) for pixels without a hue and for glare
_NO_HUE, _GLARE_CODE = 255, 254


def hue_lut(lo_deg: float, hi_deg: float, value: int = 1) -> np.ndarray:
    """256-entry lookup over OpenCV hue 0-179 (2 degrees a step): ``value`` where in range."""
    lut = np.zeros(256, dtype=np.uint8)
    lut[:180] = hue_in_range(np.arange(180) * 2.0, lo_deg, hi_deg) * value
    return lut


def hue_masks(
    bgr: np.ndarray,
    model: MarkerModel,
    camera: str,
    gates: HueGates,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """``(B, H, W)`` uint8 masks per ball: :data:`HUE` (2), :data:`GLARE` (1) or :data:`NONE`.

    Glare pixels (bright and colourless: bubbles, marine snow, highlights) hide what is behind
    them, so the fitness counts them as no evidence either way rather than as "not the ball".
    The gates are folded into the hue channel first (code 255: no hue, 254: glare), so each ball
    costs one table lookup. ``out`` may be given (a view into a larger array is fine).
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError("marker matching needs colour (BGR) images")
    hue, sat, val = cv2.split(cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV))
    s_min = int(round(gates.min_saturation * 255))
    v_min = int(round(gates.min_value * 255))
    v_glare = int(round(gates.glare_value * 255))
    # thresholds on single channels (SIMD) rather than inRange on three
    _, grey = cv2.threshold(sat, s_min - 1, 255, cv2.THRESH_BINARY_INV)  # s < s_min
    _, dark = cv2.threshold(val, v_min - 1, 255, cv2.THRESH_BINARY_INV)  # v < v_min
    _, bright = cv2.threshold(val, v_glare - 1, 255 - _GLARE_CODE, cv2.THRESH_BINARY)
    code = cv2.bitwise_or(hue, cv2.bitwise_or(grey, dark))  # 255 where there is no hue
    # glare: bright and grey, so 255 before the subtraction
    code = cv2.subtract(code, cv2.bitwise_and(bright, grey))
    if out is None:
        out = np.empty((len(model.spheres),) + code.shape, dtype=np.uint8)
    for b, sph in enumerate(model.spheres):
        lut = hue_lut(*sph.hue_deg(camera), HUE)
        lut[_GLARE_CODE] = GLARE
        cv2.LUT(code, lut, dst=out[b])
    return out


@dataclass
class MarkerFrame:
    """A stereo pair ready for matching: rectified images and per-ball hue masks per camera.

    ``stack`` holds both cameras' masks in one array ``(2, B, H + 2 PAD, W + 2 PAD)`` with a
    border of :data:`OUT`, so that sampling needs no bounds test: a point is clipped into the
    border and reads "outside". ``masks[cam]`` are views of its interior.
    """

    stamp: float
    images: dict[str, np.ndarray]
    masks: dict[str, np.ndarray]  # camera -> (B, H, W) uint8
    prepare_ms: float = 0.0
    stack: np.ndarray | None = field(default=None, repr=False)
    _flat: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    _pixels: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.stack is None:
            nb, h, w = self.masks["left"].shape
            self.stack = np.full((2, nb, h + 2 * PAD, w + 2 * PAD), OUT, dtype=np.uint8)
            for i, cam in enumerate(CAMERAS):
                self.stack[i, :, PAD:-PAD, PAD:-PAD] = self.masks[cam]

    @property
    def size(self) -> tuple[int, int]:
        h, w = self.masks["left"].shape[1:]
        return w, h

    @property
    def stack_flat(self) -> np.ndarray:
        """:attr:`stack` flattened (a view)."""
        # the ignore below: stack is set in __post_init__ and never None after it
        return self.stack.reshape(-1)  # type: ignore[union-attr]

    def hue_pixels(self, camera: str, ball: int) -> np.ndarray:
        """Flat indices (row * width + column) of pixels with ball ``ball``'s hue, cached."""
        key = f"{camera}/{ball}"
        idx = self._pixels.get(key)
        if idx is None:
            idx = np.flatnonzero(self.masks[camera][ball] == HUE)
            if len(idx) > 4000:
                idx = idx[:: len(idx) // 4000 + 1]
            self._pixels[key] = idx
        return idx

    def flat(self, camera: str) -> np.ndarray:
        """One camera's masks ``(B, H, W)`` flattened (a copy, made once)."""
        f = self._flat.get(camera)
        if f is None:
            f = np.ascontiguousarray(self.masks[camera]).reshape(-1)
            self._flat[camera] = f
        return f


#: a region of interest per camera: (x0, y0, x1, y1) pixels, x1 and y1 exclusive
Roi = dict[str, tuple[int, int, int, int]]


def prepare_frame(
    left: np.ndarray,
    right: np.ndarray,
    geom: StereoGeometry,
    model: MarkerModel,
    gates: HueGates | None = None,
    stamp: float = 0.0,
    roi: Roi | None = None,
) -> MarkerFrame:
    """Rectify a raw pair (once) and build the hue masks every candidate will be scored on.

    With ``roi`` (a tracker's window around the marker it holds, :meth:`RMGA.roi`) the masks are
    made only inside each camera's window and are :data:`NONE` elsewhere: a tracked marker
    needs a fifth of the image, and the colour conversion is most of a frame's preparation.
    """
    t0 = time.perf_counter()
    geom.calib.check_image(left, "left image")
    geom.calib.check_image(right, "right image")
    gates = gates or HueGates()
    lr, rr = geom.rectify(left, right)
    h, w = lr.shape[:2]
    nb = len(model.spheres)
    if roi is None:
        stack = np.empty((2, nb, h + 2 * PAD, w + 2 * PAD), dtype=np.uint8)
    else:
        stack = np.zeros((2, nb, h + 2 * PAD, w + 2 * PAD), dtype=np.uint8)
    stack[:, :, :PAD], stack[:, :, -PAD:] = OUT, OUT
    stack[:, :, :, :PAD], stack[:, :, :, -PAD:] = OUT, OUT
    masks = {}
    for i, (cam, img) in enumerate((("left", lr), ("right", rr))):
        masks[cam] = stack[i, :, PAD:-PAD, PAD:-PAD]
        x0, y0, x1, y1 = (0, 0, w, h) if roi is None else _clip_roi(roi[cam], w, h)
        if x1 > x0 and y1 > y0:
            hue_masks(img[y0:y1, x0:x1], model, cam, gates, out=masks[cam][:, y0:y1, x0:x1])
    ms = (time.perf_counter() - t0) * 1000.0
    return MarkerFrame(stamp, {"left": lr, "right": rr}, masks, ms, stack)


def _clip_roi(r: tuple[int, int, int, int], w: int, h: int) -> tuple[int, int, int, int]:
    return max(0, int(r[0])), max(0, int(r[1])), min(w, int(r[2])), min(h, int(r[3]))


# -- projection of candidate models ----
@dataclass
class Projection:
    """Where each ball of each candidate lands: ``centres[cam]`` (N, B, 2), ``radius`` (N, B)."""

    centres: dict[str, np.ndarray]
    radius: dict[str, np.ndarray]
    depth: np.ndarray  # (N, B) rectified z, metres

    @property
    def valid(self) -> np.ndarray:
        return self.depth > 0.02

    def pixels(self, candidate: int = 0) -> dict[str, list[tuple[float, float, float]]]:
        """Per camera, (u, v, radius) of each ball of one candidate, pixels (for drawing)."""
        return {
            cam: [
                (float(u), float(v), float(r))
                for (u, v), r in zip(
                    self.centres[cam][candidate], self.radius[cam][candidate], strict=True
                )
            ]
            for cam in self.centres
        }


def silhouette(
    xc: np.ndarray, radius_m: np.ndarray, focal_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centre (offset from the principal point) and mean radius of a sphere's image, pixels.

    A sphere off the optical axis images as an ellipse stretched radially, whose centre lies a
    little outside the projection of the sphere's centre (1-2 px at 0.2 m near the image edge).
    Along the radial direction the silhouette spans the angles ``alpha +- rho`` (``rho`` the
    angular radius), so its centre is at ``f (tan(alpha + rho) + tan(alpha - rho)) / 2`` and its
    radial half-axis ``f (tan(alpha + rho) - tan(alpha - rho)) / 2``; the tangential half-axis is
    ``f tan(rho) / cos(alpha)``. The disc used for matching has the mean of the two half-axes.
    ``xc`` is ``(..., 3)`` in a (rectified) camera frame.
    """
    centre, radial, tangential = silhouette_axes(xc, radius_m, focal_px)
    return centre, 0.5 * (radial + tangential)


def silhouette_axes(
    xc: np.ndarray, radius_m: np.ndarray, focal_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre offset ``(..., 2)``, radial and tangential half-axes of a sphere's image, pixels."""
    x, y, z = xc[..., 0], xc[..., 1], np.maximum(xc[..., 2], 1e-6)
    lat = np.hypot(x, y)
    d = np.sqrt(lat * lat + z * z)
    rho = np.arcsin(np.clip(radius_m / np.maximum(d, 1e-9), 0.0, 0.999))
    alpha = np.arctan2(lat, z)
    t_hi, t_lo = np.tan(np.minimum(alpha + rho, 1.5)), np.tan(alpha - rho)
    r_img = 0.5 * focal_px * (t_hi + t_lo)
    radial = 0.5 * focal_px * (t_hi - t_lo)
    tangential = focal_px * np.tan(rho) / np.cos(alpha)
    scale = np.where(lat > 1e-12, r_img / np.maximum(lat, 1e-12), focal_px / z)
    return np.stack([x * scale, y * scale], axis=-1), radial, tangential


def project_model(
    positions_m: np.ndarray,
    quats: np.ndarray,
    model: MarkerModel,
    geom: StereoGeometry,
) -> Projection:
    """Project the balls of poses ``(N, 3)``, ``(N, 4)`` into both rectified images.

    Centres and radii are those of the balls' silhouettes (:func:`silhouette`).
    """
    pts = transform_points(
        np.atleast_2d(positions_m), np.atleast_2d(quats), model.positions_m
    )  # (N, B, 3)
    xr_left = geom.to_rect(pts)
    # each camera's frame: rectified frames share orientation, the right one sits at +B x
    xr = np.stack([xr_left, xr_left])
    pl, pr = geom.P["left"], geom.P["right"]
    xr[1, ..., 0] += pr[0, 3] / pr[0, 0]
    off, r_img = silhouette(xr, model.radii_m, geom.focal_px)
    centres = {
        "left": off[0] + np.array([pl[0, 2], pl[1, 2]]),
        "right": off[1] + np.array([pr[0, 2], pr[1, 2]]),
    }
    return Projection(centres, {"left": r_img[0], "right": r_img[1]}, xr_left[..., 2])


# -- the fitness of eq 1 ----
#: an inner point's score by mask value: none -1, glare 0, hue +1, outside the image 0
_INNER_SCORE = np.array([-1, 0, 1, 0], dtype=np.int8)


class Fitness:
    """Eq 1 for a whole population at once, on one :class:`MarkerFrame`."""

    def __init__(
        self,
        model: MarkerModel,
        geom: StereoGeometry,
        inner_points: int = 36,
        outer_points: int = 24,
        outer_radius_ratio: float = 1.4,
    ) -> None:
        self.model = model
        self.geom = geom
        self.u_in = inner_pattern(inner_points)
        self.u_out = outer_pattern(outer_points, outer_radius_ratio)
        self.n_in = len(self.u_in)
        self.n_out = len(self.u_out)
        self.pattern = np.concatenate([self.u_in, self.u_out])  # (K, 2)
        self._px, self._py = self.pattern[:, 0], self.pattern[:, 1]
        self.evaluations = 0

    def per_ball(self, frame: MarkerFrame, proj: Projection) -> dict[str, np.ndarray]:
        """Score of each ball in each camera, ``(N, B)``, in [-2, 1].

        Both cameras at once: sample points are clipped into the :data:`OUT` border of
        ``frame.stack`` and rounded to the nearest pixel, so one gather reads every mask value.
        """
        w, h = frame.size
        stack = frame.stack
        # the ignore below: a prepared frame's stack is set in its __post_init__, never None
        _, nb, hp, wp = stack.shape  # type: ignore[union-attr]
        c = np.stack([proj.centres[cam] for cam in CAMERAS])  # (2, N, B, 2)
        r = np.stack([proj.radius[cam] for cam in CAMERAS])[..., None]  # (2, N, B, 1)
        # x + PAD + 0.5 >= 0.5 after the clip, so truncation is rounding to the nearest pixel
        x = np.clip(c[..., 0:1] + r * self._px, -PAD, w - 1 + PAD)
        y = np.clip(c[..., 1:2] + r * self._py, -PAD, h - 1 + PAD)
        x += PAD + 0.5
        y += PAD + 0.5
        idx = y.astype(np.intp)
        idx *= wp
        idx += x.astype(np.intp)
        idx += np.arange(2 * nb).reshape(2, 1, nb, 1) * (hp * wp)
        m = frame.stack_flat[idx]  # (2, N, B, K) NONE / GLARE / HUE / OUT
        # inner point: +1 hue, 0 glare, -1 otherwise; envelope point: 1 against when hue.
        # Points beyond the image edge are not evidence either way: each region is averaged
        # over its points inside the image; a ball with under a third of its disc in view
        # scores 0 (unobserved), and a model with fewer than two balls in view scores -1
        m_in, m_out = m[..., : self.n_in], m[..., self.n_in :]
        s_in = _INNER_SCORE[m_in].sum(axis=-1, dtype=np.int32)
        n_in = np.count_nonzero(m_in != OUT, axis=-1)
        hit_out = np.count_nonzero(m_out == HUE, axis=-1)
        n_out = np.count_nonzero(m_out != OUT, axis=-1)
        score = s_in / np.maximum(n_in, 1) - hit_out / np.maximum(n_out, 1)
        seen = n_in * 3 >= self.n_in
        score = np.where(seen, score, 0.0)
        # a model is only judged on what is in view, and needs two balls in view
        score = np.where((seen.sum(axis=2) >= 2)[..., None], score, -1.0)
        return {"left": score[0], "right": score[1]}

    def __call__(
        self, frame: MarkerFrame, positions_m: np.ndarray, quats: np.ndarray
    ) -> np.ndarray:
        """Fitness ``(N,)`` in [-1, 1] of poses ``(N, 3)``, ``(N, 4)``."""
        proj = project_model(positions_m, quats, self.model, self.geom)
        return self.from_projection(frame, proj)

    def from_projection(self, frame: MarkerFrame, proj: Projection) -> np.ndarray:
        balls = self.per_ball(frame, proj)
        f = 0.5 * (balls["left"].mean(axis=1) + balls["right"].mean(axis=1))
        f = np.where(proj.valid.all(axis=1), f, -1.0)
        self.evaluations += len(f)
        return np.clip(f, -1.0, 1.0)
