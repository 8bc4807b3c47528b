"""Mask sources for Dual-Domain Mask Fusion (seed 000 eq 7).

Each source turns one rectified frame into instance masks with confidences:
:mod:`.appearance` (2D, classical, from the left image), :mod:`.onnx_seg` (2D, a YOLO-style
segmentation model through ``cv2.dnn``) and :mod:`.depth` (3D, height above the platform plane).
"""

from __future__ import annotations

from cormorant.perception.masks.base import InstanceMask, components

__all__ = ["InstanceMask", "components"]
