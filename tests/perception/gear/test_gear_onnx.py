"""The learned 2D source: a tiny YOLO-seg-shaped ONNX model built here, run through cv2.dnn.

The model's prototypes are computed from the image (a strided convolution that lights up red
pixels), its predictions are constant candidates: one box over the red patch (score 0.9, mask
coefficient on that prototype), a near duplicate (0.8, removed by NMS), a box over an empty
region (0.7, whose mask is empty) and low-score background.
"""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from cormorant.perception.masks.onnx_seg import OnnxMaskSource, OnnxModelError, letterbox
from onnx import TensorProto, helper, numpy_helper

S, NM, N = 64, 2, 8  # input size, prototypes, candidates


def build_model(path) -> None:
    w = np.zeros((NM, 3, 4, 4), np.float32)
    w[0, 0] = 8.0 / 16.0  # mean of the R channel (RGB input) over 4x4, times 8
    b = np.array([-4.0, 0.0], np.float32)
    preds = np.zeros((1, 4 + 1 + NM, N), np.float32)
    preds[0, :, 0] = [32, 32, 36, 28, 0.9, 1.0, 0.0]
    preds[0, :, 1] = [33, 32, 36, 28, 0.8, 1.0, 0.0]
    preds[0, :, 2] = [12, 56, 10, 8, 0.7, 1.0, 0.0]
    preds[0, 4, 3:] = 0.01
    nodes = [
        helper.make_node("Conv", ["images", "W", "B"], ["protos"], strides=[4, 4]),
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=1),
        helper.make_node("Reshape", ["m", "shape3"], ["m3"]),
        helper.make_node("Mul", ["m3", "zero"], ["m0"]),
        helper.make_node("Add", ["P", "m0"], ["preds"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny-yolo-seg",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, S, S])],
        [
            helper.make_tensor_value_info("preds", TensorProto.FLOAT, [1, 4 + 1 + NM, N]),
            helper.make_tensor_value_info("protos", TensorProto.FLOAT, [1, NM, S // 4, S // 4]),
        ],
        initializer=[
            numpy_helper.from_array(w, "W"),
            numpy_helper.from_array(b, "B"),
            numpy_helper.from_array(np.zeros((1, 1, 1), np.float32), "zero"),
            numpy_helper.from_array(np.array([1, 1, 1], np.int64), "shape3"),
            numpy_helper.from_array(preds.reshape(1, 4 + 1 + NM, N), "P"),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def test_yolo_seg_model_decodes_to_instance_masks(tmp_path) -> None:
    path = tmp_path / "tiny.onnx"
    build_model(path)
    src = OnnxMaskSource(path, input_size=S)
    img = np.zeros((96, 128, 3), np.uint8)
    img[24:72, 32:96] = (0, 0, 255)  # red (BGR)
    masks = src(img)
    assert len(masks) == 1  # duplicate suppressed, empty-mask candidate dropped
    m = masks[0]
    assert m.confidence == pytest.approx(0.9, abs=1e-5) and m.source == "2d-onnx"
    truth = np.zeros((96, 128), bool)
    truth[24:72, 32:96] = True
    iou = (m.mask & truth).sum() / (m.mask | truth).sum()
    assert m.mask.shape == (96, 128) and iou > 0.8


def test_class_filter_and_letterbox(tmp_path) -> None:
    path = tmp_path / "tiny.onnx"
    build_model(path)
    src = OnnxMaskSource(path, input_size=S, class_id=3)
    assert src(np.zeros((96, 128, 3), np.uint8)) == []
    out, s, pad = letterbox(np.zeros((96, 128, 3), np.uint8), 64)
    assert out.shape == (64, 64, 3) and s == 0.5 and pad == (0, 8)


def test_missing_or_bad_model_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(OnnxModelError, match="does not exist"):
        OnnxMaskSource(tmp_path / "nope.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(OnnxModelError, match="cannot load"):
        OnnxMaskSource(bad)
