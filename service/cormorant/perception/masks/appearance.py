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
            m2 = np.einsum("ij,jk,ik->i", diff, np.linalg.inv(cov), diff)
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
        m2 = cv2.multiply(z, z).sum(axis=2, dtype=np.float32)
        m2[~valid] = 0.0
        return m2

    def __call__(self, bgr: np.ndarray) -> list[InstanceMask]:
        c = self.contrast_map(bgr)
        self.contrast = c
        binary = (c > self.chi2).astype(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, k)

        def confidence(m: np.ndarray) -> float:
            med = float(np.median(c[m]))
            return (med - self.chi2) / (2.0 * self.chi2)

        return components(binary, self.name, confidence, self.min_area_px)
