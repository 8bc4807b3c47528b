"""Dual-Domain Mask Fusion, seed 000 eq 7.

Masks count only when their confidence exceeds tau. For a candidate pair (M2D_i, M3D_j):

    f_fuse = M2D_i ∩ M3D_j   if they overlap   (precision: both domains agree)
             M2D_i ∪ M3D_j   if they do not    (recall: each domain keeps what it saw)

Pairing. A candidate pair is two masks of the same object: a valid 2D and a valid 3D instance
whose overlap is at least ``pair_iou`` of their union (10 % by default; a speck of marine snow
that touches a skid's depth mask is not the skid's 2D mask, and intersecting with it would erase
the skid). Each such pair contributes its intersection, and a 3D instance's fused mask is the
union of its pairs' intersections (a skid that the 2D source split in two is still one structure,
and one 2D blob over both skids still yields two). A valid instance that overlaps no instance
of the other domain forms a pair with an empty intersection, so the union branch keeps it whole.
The fused instances keep the branch that made them, so the reconstruction can tell which
evidence each region rests on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cormorant.perception.masks.base import InstanceMask


def fuse_pair(m2d: np.ndarray, m3d: np.ndarray) -> np.ndarray:
    """Eq 7 for one pair of boolean masks."""
    inter = m2d & m3d
    return inter if inter.any() else (m2d | m3d)


@dataclass
class FusedInstance:
    mask: np.ndarray
    branch: str  # "intersection" | "union"
    confidence_2d: float | None
    confidence_3d: float | None
    parts: list[str] = field(default_factory=list)
    bbox: tuple[int, int, int, int] | None = None  # (y0, y1, x0, x1) holding the mask, if known

    @property
    def area(self) -> int:
        return int(np.count_nonzero(self.mask))


def fuse(
    masks_2d: list[InstanceMask],
    masks_3d: list[InstanceMask],
    tau: float,
    pair_iou: float = 0.1,
) -> list[FusedInstance]:
    """Eq 7 over all instances of both domains (pairing as in the module doc)."""
    v2 = [m for m in masks_2d if m.confidence > tau]
    v3 = [m for m in masks_3d if m.confidence > tau]
    out: list[FusedInstance] = []
    if not v2 and not v3:
        return out
    overlap = np.zeros((len(v2), len(v3)), dtype=bool)
    box2 = [m.bbox or mask_bbox(m.mask) for m in v2]
    box3 = [m.bbox or mask_bbox(m.mask) for m in v3]
    for i, a in enumerate(v2):
        for j, b in enumerate(v3):
            (ay0, ay1, ax0, ax1), (by0, by1, bx0, bx1) = box2[i], box3[j]
            y0, y1, x0, x1 = max(ay0, by0), min(ay1, by1), max(ax0, bx0), min(ax1, bx1)
            if y0 >= y1 or x0 >= x1:
                continue
            inter = int(np.count_nonzero(a.mask[y0:y1, x0:x1] & b.mask[y0:y1, x0:x1]))
            if inter:
                union = a.area + b.area - inter
                overlap[i, j] = inter >= pair_iou * union
    for j, b in enumerate(v3):
        mine = [i for i in range(len(v2)) if overlap[i, j]]
        if mine:
            m = np.zeros_like(b.mask)
            for i in mine:
                m |= fuse_pair(v2[i].mask, b.mask)
            c2 = max(v2[i].confidence for i in mine)
            parts = [f"{v2[i].source}#{i}" for i in mine] + [f"{b.source}#{j}"]
            box = _union_box([box3[j], *(box2[i] for i in mine)])
            out.append(FusedInstance(m, "intersection", c2, b.confidence, parts, box))
        else:
            parts = [f"{b.source}#{j}"]
            out.append(FusedInstance(b.mask.copy(), "union", None, b.confidence, parts, box3[j]))
    for i, a in enumerate(v2):
        if not overlap[i].any():
            parts = [f"{a.source}#{i}"]
            out.append(FusedInstance(a.mask.copy(), "union", a.confidence, None, parts, box2[i]))
    return out


def _union_box(boxes: list[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    return (
        min(b[0] for b in boxes),
        max(b[1] for b in boxes),
        min(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )


def mask_bbox(m: np.ndarray) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1), end exclusive; empty masks give an empty box."""
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if rows.size == 0:
        return 0, 0, 0, 0
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def fused_mask(instances: list[FusedInstance], shape: tuple[int, int]) -> np.ndarray:
    """M_fused: the union of all fused instances (what eq 8 back-projects)."""
    m = np.zeros(shape, dtype=bool)
    for f in instances:
        if f.bbox is None:
            m |= f.mask
        else:
            y0, y1, x0, x1 = f.bbox
            m[y0:y1, x0:x1] |= f.mask[y0:y1, x0:x1]
    return m
