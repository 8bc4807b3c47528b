"""The instance mask every source produces, and connected components into instances."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class InstanceMask:
    """One instance: a boolean image mask, its confidence in [0, 1], which source made it."""

    mask: np.ndarray
    confidence: float
    source: str
    label: str = ""
    bbox: tuple[int, int, int, int] | None = None  # (y0, y1, x0, x1), end exclusive, if known

    @property
    def area(self) -> int:
        return int(np.count_nonzero(self.mask))


def components(
    binary: np.ndarray,
    source: str,
    confidence: Callable[[np.ndarray, tuple[int, int, int, int]], float],
    min_area_px: int = 80,
    max_instances: int = 16,
) -> list[InstanceMask]:
    """Connected components of ``binary`` (8-connected) as instances, largest first.

    ``confidence(mask, bbox)`` scores one instance; ``bbox`` = (y0, y1, x0, x1), end exclusive,
    so that it need not scan the whole image.
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary.astype(np.uint8), connectivity=8)
    order = sorted(range(1, n), key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    out: list[InstanceMask] = []
    for i in order[:max_instances]:
        if stats[i, cv2.CC_STAT_AREA] < min_area_px:
            break
        x0, y0 = int(stats[i, cv2.CC_STAT_LEFT]), int(stats[i, cv2.CC_STAT_TOP])
        box = (
            y0,
            y0 + int(stats[i, cv2.CC_STAT_HEIGHT]),
            x0,
            x0 + int(stats[i, cv2.CC_STAT_WIDTH]),
        )
        m = np.zeros(labels.shape, bool)
        m[box[0] : box[1], box[2] : box[3]] = labels[box[0] : box[1], box[2] : box[3]] == i
        inst = InstanceMask(m, 0.0, source, bbox=box)
        inst.confidence = float(np.clip(confidence(m, box), 0.0, 1.0))
        out.append(inst)
    return out
