"""The 3D mask source: what stands above the platform plane, from the depth map alone.

The platform plane is fitted robustly in disparity space. For a rectified pinhole pair a 3D plane
is exactly a plane ``d = a u + b v + c`` over the image, and SGBM's disparity noise is about the
same everywhere in pixels, so RANSAC there has one honest inlier band (``plane_tol_px``) at every
depth. The largest such plane is taken as the platform (the station camera looks at it); the fit
is then refined by least squares on its inliers. Its 3D form follows from ``Z d = f B``:
``n = (a fx, b fy, a cx + b cy + c)``, ``n . P = f B``, and a pixel's height above the plane
(towards the camera) is ``Z (d - d_plane(u, v)) / |n|``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from cormorant.perception.masks.base import InstanceMask, components
from cormorant.perception.stereo import DepthFrame


@dataclass
class Plane:
    """Platform plane: disparity coefficients (a, b, c) and its 3D form n . P = fb."""

    abc: np.ndarray
    normal: np.ndarray  # unit normal, pointing from the plane towards the camera
    offset_m: float  # distance from the camera centre to the plane, metres
    inlier_ratio: float

    def moved(self, dx_px: float, dy_px: float) -> Plane:
        """The same plane for pixel coordinates whose origin is at ``(dx, dy)`` of these (a
        window of the image, with ``K`` moved alike): only ``c`` changes, the 3D form not."""
        a, b, c = (float(t) for t in self.abc)
        abc = np.array([a, b, c + a * dx_px + b * dy_px])
        return Plane(abc, self.normal, self.offset_m, self.inlier_ratio)

    def height_m(self, P: np.ndarray) -> np.ndarray:
        """Height of camera-frame points (N, 3) above the plane, metres (towards the camera)."""
        return self.offset_m - P @ (-self.normal)


def _plane_from_disparity(abc: np.ndarray, K: np.ndarray, fb: float, ratio: float) -> Plane:
    a, b, c = (float(t) for t in abc)
    n = np.array([a * K[0, 0], b * K[1, 1], a * K[0, 2] + b * K[1, 2] + c])
    norm = float(np.linalg.norm(n))
    # points on the plane satisfy n . P = fb; the camera (P = 0) is on the side n . P < fb, so the
    # unit normal towards the camera is -n / |n|, at distance fb / |n|
    return Plane(np.array([a, b, c]), -n / norm, fb / norm, ratio)


def fit_platform_plane(
    frame: DepthFrame,
    tol_px: float = 0.5,
    iterations: int = 256,
    samples: int = 4000,
    rng: np.random.Generator | None = None,
    prior: Plane | None = None,
) -> Plane | None:
    """RANSAC plane in (u, v, d) over the valid disparities; None when there is too little.

    ``prior`` (the previous frame's plane): when it still holds at least 90 % of the inlier
    share it had, it seeds the least-squares refinement and the random hypotheses are skipped;
    it is re-verified on every frame, so a moved camera or a new scene falls back to RANSAC.
    """
    rng = rng or np.random.default_rng(0)
    d = frame.disparity_px
    h, w = d.shape
    # an even grid of about ``samples`` pixels (cheaper than drawing from every valid one, and
    # as good for a plane that fills the view); the valid ones among them
    step = max(1, int(np.sqrt(h * w / (2.0 * samples))))
    sub = d[::step, ::step]
    v, u = np.nonzero(np.isfinite(sub))
    if u.size < 200:
        v, u = np.nonzero(np.isfinite(d))  # a sparse disparity: all its valid pixels
        step = 1
        if u.size < 200:
            return None
    dd = (sub if step > 1 else d)[v, u].astype(np.float64)
    u, v = u * step, v * step
    if u.size > samples:
        pick = np.linspace(0, u.size - 1, samples).astype(np.int64)
        u, v, dd = u[pick], v[pick], dd[pick]
    A = np.stack([u, v, np.ones_like(u)], axis=1).astype(np.float64)
    if prior is not None:
        inl = np.abs(A @ prior.abc - dd) < tol_px
        if inl.mean() >= PRIOR_KEEP * prior.inlier_ratio and inl.sum() >= 3:
            return _refine(A, dd, inl, tol_px, frame)
    idx = rng.integers(0, u.size, size=(iterations, 3))
    M = A[idx]  # (it, 3, 3)
    y = dd[idx]
    ok = np.abs(np.linalg.det(M)) > 1e-6
    if not ok.any():
        return None
    H = np.linalg.solve(M[ok], y[ok][..., None])[..., 0]  # (k, 3)
    res = np.abs(A @ H.T - dd[:, None])  # (n, k)
    counts = (res < tol_px).sum(axis=0)
    best = H[int(np.argmax(counts))]
    inl = np.abs(A @ best - dd) < tol_px
    return _refine(A, dd, inl, tol_px, frame)


PRIOR_KEEP = 0.9  # a cached plane is kept while it holds this share of its inliers


def _refine(A: np.ndarray, dd: np.ndarray, inl: np.ndarray, tol_px: float, frame: DepthFrame):
    """Least squares on the inliers, then re-select, twice; the plane in 3D form."""
    for _ in range(2):
        best = np.linalg.lstsq(A[inl], dd[inl], rcond=None)[0]
        inl = np.abs(A @ best - dd) < tol_px
    return _plane_from_disparity(best, frame.K, frame.fb, float(inl.mean()))


def height_map(frame: DepthFrame, plane: Plane) -> np.ndarray:
    """Per-pixel height above the plane, metres (NaN where depth is invalid)."""
    h, w = frame.disparity_px.shape
    u = np.arange(w, dtype=np.float32)[None, :]
    v = np.arange(h, dtype=np.float32)[:, None]
    a, b, c = (np.float32(t) for t in plane.abc)
    d_plane = (a * u + b * v) + c  # broadcast: as a meshgrid would give, without its arrays
    n_len = np.float32(frame.fb / plane.offset_m)
    return frame.depth_m * (frame.disparity_px - d_plane) / n_len


class DepthMaskSource:
    """Instances of what stands ``height_min..height_max`` above the fitted platform plane.

    With ``min_width_m``, structure narrower than that where it stands is no instance (see
    :func:`structures_at_least`; the other half block of fattening is allowed for there): the
    gear pipeline asks for its thinnest skid, so that the twine of a net neither is a candidate
    nor joins the skids it crosses into one structure.

    ``fattening_px``: a block matcher gives the pixels within about half a block of a nearer
    structure that structure's disparity (foreground fattening), so the raw outline of what
    stands on the deck lies up to half a block outside its silhouette, and a thread narrower
    than the block looks a block wide. The instances keep their raw outline (where the 2D source
    sees the structure too, eq 7's intersection bounds it by the 2D outline); :func:`drawn_in`
    draws in an outline that rests on depth alone.

    Confidence of an instance: the share of its filled outline that has a valid depth, times how
    far above the depth noise it stands (height median over four times ``height_min``, capped at
    1). A thin mesh or a speckle cloud scores low, a solid structure high.
    """

    name = "3d-depth"

    def __init__(
        self,
        height_min_m: float,
        height_max_m: float,
        plane_tol_px: float = 0.5,
        min_area_px: int = 80,
        fattening_px: int = 0,
        min_width_m: float | None = None,
    ) -> None:
        self.height_min_m = height_min_m
        self.height_max_m = height_max_m
        self.plane_tol_px = plane_tol_px
        self.min_area_px = min_area_px
        self.fattening_px = fattening_px
        self.min_width_m = min_width_m
        self.plane: Plane | None = None
        self.height: np.ndarray | None = None

    def __call__(
        self,
        frame: DepthFrame,
        exclude: Callable[[np.ndarray], np.ndarray | None] | None = None,
    ) -> list[InstanceMask]:
        """Instances above the plane. ``exclude`` maps the candidate pixels (H, W bool) to
        those known to be something else (the jaws): kept out of the instances, not out of the
        plane fit."""
        self.plane = fit_platform_plane(frame, self.plane_tol_px, prior=self.plane)
        if self.plane is None:
            self.height = None
            return []
        hm = height_map(frame, self.plane)
        self.height = hm
        with np.errstate(invalid="ignore"):
            raw = (hm > self.height_min_m) & (hm < self.height_max_m)
        if exclude is not None:
            known = exclude(raw)
            if known is not None:
                raw &= ~known
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        binary = cv2.morphologyEx(raw.astype(np.uint8), cv2.MORPH_OPEN, k)
        if self.min_width_m is not None:
            # judged on the outline drawn in by the fattening; what is kept keeps its outline
            f = float(frame.K[0, 0])
            fat = _disc(self.fattening_px)
            inner = cv2.erode(binary, fat) > 0 if self.fattening_px > 0 else binary > 0
            wide = structures_at_least(inner, frame.depth_m, f, self.min_width_m, self.fattening_px)
            if self.fattening_px > 0:
                wide = cv2.dilate(wide.astype(np.uint8), fat) > 0
            binary = (wide & (binary > 0)).astype(np.uint8)
        valid = frame.valid
        kc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))

        def confidence(m: np.ndarray, box: tuple[int, int, int, int]) -> float:
            y0, y1 = max(0, box[0] - 5), box[1] + 5
            x0, x1 = max(0, box[2] - 5), box[3] + 5
            sub = m[y0:y1, x0:x1]
            filled = cv2.morphologyEx(sub.astype(np.uint8), cv2.MORPH_CLOSE, kc).astype(bool)
            cover = float(np.count_nonzero(sub & valid[y0:y1, x0:x1]))
            cover /= max(1, int(np.count_nonzero(filled)))
            lift = float(np.nanmedian(hm[y0:y1, x0:x1][sub])) / (4.0 * max(self.height_min_m, 1e-4))
            return cover * min(1.0, lift)

        return components(binary, self.name, confidence, self.min_area_px)


WIDE_SHARE = 0.8  # a core this share of the least half width from the outline


def structures_at_least(
    mask: np.ndarray,
    depth_m: np.ndarray,
    focal_px: float,
    width_m: float,
    margin_px: float = 0.0,
) -> np.ndarray:
    """The pixels of ``mask`` in structures at least ``width_m`` wide where they stand.

    At depth ``Z`` a structure ``width_m`` wide spans ``width_m f / Z`` pixels. The distance
    transform (pixels to the nearest pixel known to be outside the mask) is the half width of
    the structure around a pixel; the cores at least ``WIDE_SHARE`` of the half width, plus
    ``margin_px`` (what an outline may still lie outside the structure, as a block matcher's
    fattening), from the outline are kept and grown back to the outline (within the largest
    such distance), so a thin strand crossing a wide structure leaves at most a stub of that
    length on it.

    A pixel without a depth (NaN) does not bound a structure: beside a strand in front of a
    skid lies the strand's stereo shadow, where only one camera sees the skid and the matcher
    finds nothing, and the piece of skid between that shadow and its end looked as thin as a
    strand and was dropped, which shortened the skid and hid the gear's end there.
    """
    if not mask.any():
        return mask.copy()
    inside = mask | ~np.isfinite(depth_m)
    dt = cv2.distanceTransform(inside.astype(np.uint8), cv2.DIST_L2, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        need = np.float32(0.5 * WIDE_SHARE * width_m * focal_px) / depth_m
        need += np.float32(margin_px)
    core = mask & (dt >= need)  # NaN depth: no core
    if not core.any():
        return core
    grow = int(np.ceil(float(need[core].max()))) + 1
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1))
    return (cv2.dilate(core.astype(np.uint8), k) > 0) & mask


def _disc(radius_px: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))


def drawn_in(mask: np.ndarray, fattening_px: int) -> np.ndarray:
    """A depth-only outline drawn in by the block matcher's fattening (see DepthMaskSource).

    Left out, the rim's pixels are deck points lifted to the structure's depth: they widen a
    skid's fitted radius, lower its axis and lengthen its seen ends.
    """
    if fattening_px <= 0:
        return mask
    return cv2.erode(mask.astype(np.uint8), _disc(fattening_px)) > 0
