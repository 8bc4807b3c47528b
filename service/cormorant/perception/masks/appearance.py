"""The classical 2D mask source: what does not look like the platform, from the left image only.

No weights, no scene tuning. The platform fills most of the station camera's view, so the
dominant appearance of the image is the platform's. The left image is smoothed at the scale of its
texture (so a textured deck becomes its mean colour), converted to CIE Lab, and a robust colour
model (mean and covariance after trimming the least typical pixels twice) describes the
background. A pixel's squared Mahalanobis distance to that model is its appearance contrast;
pixels beyond ``chi2`` (99 % of a 3-dof chi-square by default) form the mask, split into
connected instances. An instance's confidence rises with its median contrast above the threshold
(saturating at three times the threshold): a faint blob scores low, a skid that stands out high.
"""

from __future__ import annotations

import cv2
import numpy as np

from cormorant.perception.masks.base import InstanceMask, components


class AppearanceMaskSource:
    name = "2d-classical"

    def __init__(
        self,
        smooth_px: int = 7,
        chi2: float = 11.34,
        trim: float = 0.25,
        min_area_px: int = 80,
        stride: int = 4,
    ) -> None:
        self.smooth_px = smooth_px | 1
        self.chi2 = chi2
        self.trim = trim
        self.min_area_px = min_area_px
        self.stride = stride
        self.contrast: np.ndarray | None = None

    def contrast_map(self, bgr: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance of each pixel to the dominant (platform) colour model."""
        img = bgr if bgr.ndim == 3 else cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
        blur = cv2.GaussianBlur(img, (self.smooth_px, self.smooth_px), 0)
        lab = cv2.cvtColor(blur, cv2.COLOR_BGR2LAB).astype(np.float32)
        valid = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) > 0  # black rectification borders
        sample = lab[:: self.stride, :: self.stride][valid[:: self.stride, :: self.stride]]
        if sample.shape[0] < 50:
            return np.zeros(img.shape[:2], np.float32)
        keep = sample
        mean = keep.mean(axis=0)
        cov = np.cov(keep.T) + np.eye(3) * 1.0
        for _ in range(2):
            diff = sample - mean
            m2 = ((diff @ np.linalg.inv(cov)) * diff).sum(axis=1)
            keep = sample[m2 <= np.quantile(m2, 1.0 - self.trim)]
            mean = keep.mean(axis=0)
            # a trimmed sample underestimates the spread; rescale so that the kept share is
            # what a normal model would expect inside that quantile (3 dof)
            cov = np.cov(keep.T) + np.eye(3) * 1.0
            cov *= 1.0 / max(0.3, 1.0 - self.trim) ** 0.7
        # whiten with the Cholesky factor (cov = L L^T): |L^-1 (x - mean)|^2, in one cv2 pass
        Linv = np.linalg.inv(np.linalg.cholesky(cov))
        M = np.hstack([Linv, (-Linv @ mean)[:, None]]).astype(np.float32)
        z = cv2.transform(lab, M)
        m2 = cv2.transform(cv2.multiply(z, z), np.ones((1, 3), np.float32))
        m2[~valid] = 0.0
        return m2

    def __call__(self, bgr: np.ndarray) -> list[InstanceMask]:
        c = self.contrast_map(bgr)
        self.contrast = c
        binary = (c > self.chi2).astype(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, k)

        def confidence(m: np.ndarray, box: tuple[int, int, int, int]) -> float:
            y0, y1, x0, x1 = box
            med = float(np.median(c[y0:y1, x0:x1][m[y0:y1, x0:x1]]))
            return (med - self.chi2) / (2.0 * self.chi2)

        out = components(binary, self.name, confidence, self.min_area_px)
        for inst in out:
            inst.mask, inst.bbox = self._half_contrast(c, inst.mask, inst.bbox)
        return out

    def _half_contrast(
        self, c: np.ndarray, m: np.ndarray, bbox: tuple[int, int, int, int] | None
    ) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        """The instance's outline where its contrast falls to half its typical amplitude.

        A fixed threshold on a smoothed image puts a high-contrast outline outside the true edge
        (and a faint one inside); half the amplitude is where a blurred step really is. The
        contrast is a squared distance, so half the amplitude is a quarter of it.
        """
        if bbox is None:
            ys, xs = np.nonzero(m)
            bbox = (int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1)
        y0, y1 = max(0, bbox[0] - 4), min(m.shape[0], bbox[1] + 4)
        x0, x1 = max(0, bbox[2] - 4), min(m.shape[1], bbox[3] + 4)
        sub_m = m[y0:y1, x0:x1].astype(np.uint8)
        sub_c = c[y0:y1, x0:x1]
        amp = float(np.median(sub_c[sub_m > 0]))
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
        near = cv2.dilate(sub_m, k) > 0
        refined = near & (sub_c >= 0.25 * amp)
        out = np.zeros_like(m)
        out[y0:y1, x0:x1] = refined
        return out, (y0, y1, x0, x1)
