"""The learned 2D mask source: a YOLO-style instance segmentation model (ONNX) through cv2.dnn.

Used when ``GearConfig.onnx_model`` names a file. The model follows the YOLOv8-seg export layout:

* input ``(1, 3, S, S)``: RGB, 0..1, the image letterboxed into S x S (padding grey 114);
* output 0 ``(1, 4 + nc + nm, N)``: per candidate ``cx, cy, w, h`` (input pixels), ``nc`` class
  scores, ``nm`` mask coefficients (a ``(1, N, 4 + nc + nm)`` layout is accepted too);
* output 1 ``(1, nm, mh, mw)``: mask prototypes.

Decoding: best class score per candidate, keep those above ``score_min``, non-maximum suppression,
instance mask = sigmoid(coefficients . prototypes) upsampled to S x S, cropped to the box, cut at
0.5, then the letterbox is undone back to the image size. The confidence is the class score.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cormorant.perception.masks.base import InstanceMask


class OnnxModelError(ValueError):
    """A model file that cannot be loaded or whose outputs do not have the YOLO-seg layout."""


def letterbox(img: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Resize keeping the aspect ratio into size x size, grey padding; (image, scale, (dx, dy))."""
    h, w = img.shape[:2]
    s = min(size / w, size / h)
    nw, nh = int(round(w * s)), int(round(h * s))
    out = np.full((size, size, 3), 114, np.uint8)
    dx, dy = (size - nw) // 2, (size - nh) // 2
    src = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    out[dy : dy + nh, dx : dx + nw] = cv2.resize(src, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return out, s, (dx, dy)


def decode_yolo_seg(
    preds: np.ndarray,
    protos: np.ndarray,
    image_size: tuple[int, int],
    input_size: int,
    scale: float,
    pad: tuple[int, int],
    score_min: float = 0.25,
    iou_max: float = 0.5,
    class_id: int | None = None,
    max_instances: int = 16,
) -> list[InstanceMask]:
    """YOLO-seg raw outputs to instance masks in image pixels (see the module doc)."""
    p = np.asarray(preds, np.float32)
    pr = np.asarray(protos, np.float32)
    if p.ndim != 3 or pr.ndim != 4:
        raise OnnxModelError(
            f"expected outputs (1, C, N) and (1, nm, mh, mw), got {p.shape} and {pr.shape}"
        )
    nm, mh, mw = pr.shape[1:]
    p = p[0]
    # (C, N) is the export layout; (N, C) is accepted. C = 4 + nc + nm is the smaller side
    # unless only one side can hold it.
    if p.shape[0] < 5 + nm or (p.shape[1] >= 5 + nm and p.shape[1] < p.shape[0]):
        p = p.T
    if p.shape[0] < 5 + nm:
        raise OnnxModelError(f"output 0 has {p.shape[0]} rows, needs 4 + classes + {nm}")
    nc = p.shape[0] - 4 - nm
    boxes, scores_all, coefs = p[:4].T, p[4 : 4 + nc].T, p[4 + nc :].T
    cls = np.argmax(scores_all, axis=1)
    score = scores_all[np.arange(cls.size), cls]
    keep = score >= score_min
    if class_id is not None:
        keep &= cls == class_id
    if not keep.any():
        return []
    boxes, score, coefs, cls = boxes[keep], score[keep], coefs[keep], cls[keep]
    xywh = [[float(cx - w / 2), float(cy - h / 2), float(w), float(h)] for cx, cy, w, h in boxes]
    idx = cv2.dnn.NMSBoxes(xywh, score.tolist(), score_min, iou_max)
    idx = np.array(idx).reshape(-1)[:max_instances]
    W, H = image_size
    dx, dy = pad
    nw, nh = int(round(W * scale)), int(round(H * scale))
    out: list[InstanceMask] = []
    proto_flat = pr[0].reshape(nm, -1)
    for i in idx:
        m = 1.0 / (1.0 + np.exp(-(coefs[i] @ proto_flat)))
        m = cv2.resize(m.reshape(mh, mw), (input_size, input_size), interpolation=cv2.INTER_LINEAR)
        x, y, w, h = xywh[i]
        box = np.zeros_like(m, dtype=bool)
        x0, y0 = max(0, int(np.floor(x))), max(0, int(np.floor(y)))
        x1, y1 = min(input_size, int(np.ceil(x + w))), min(input_size, int(np.ceil(y + h)))
        box[y0:y1, x0:x1] = True
        inst = (m > 0.5) & box
        inst = inst[dy : dy + nh, dx : dx + nw].astype(np.uint8)
        inst = cv2.resize(inst, (W, H), interpolation=cv2.INTER_NEAREST).astype(bool)
        if inst.any():
            out.append(InstanceMask(inst, float(score[i]), OnnxMaskSource.name, f"class{cls[i]}"))
    return out


class OnnxMaskSource:
    """Run a YOLO-seg ONNX model with cv2.dnn on the rectified left image."""

    name = "2d-onnx"

    def __init__(
        self,
        model_path: str | Path,
        input_size: int = 640,
        class_id: int | None = None,
        score_min: float = 0.25,
    ) -> None:
        path = Path(model_path)
        if not path.is_file():
            raise OnnxModelError(f"ONNX model {path} does not exist")
        try:
            self.net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            first = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unreadable"
            raise OnnxModelError(f"cannot load ONNX model {path}: {first}") from exc
        self.input_size = input_size
        self.class_id = class_id
        self.score_min = score_min
        self.out_names = self.net.getUnconnectedOutLayersNames()

    def __call__(self, bgr: np.ndarray) -> list[InstanceMask]:
        img, s, pad = letterbox(bgr, self.input_size)
        blob = cv2.dnn.blobFromImage(img, 1.0 / 255.0, swapRB=True)
        self.net.setInput(blob)
        outs = self.net.forward(self.out_names)
        if len(outs) < 2:
            raise OnnxModelError("the model must have two outputs: predictions and prototypes")
        # export order is (predictions, prototypes); the prototypes are the 4-D one
        preds, protos = outs[0], outs[1]
        if preds.ndim == 4 and protos.ndim == 3:
            preds, protos = protos, preds
        h, w = bgr.shape[:2]
        return decode_yolo_seg(
            preds, protos, (w, h), self.input_size, s, pad, self.score_min, class_id=self.class_id
        )
