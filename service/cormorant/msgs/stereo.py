"""The binary stereo-pair payload of ``cormorant/{dock}/sensor/stereo``.

Layout (little-endian)::

    b"CST1"                 4 bytes magic
    header_len              uint32
    header                  UTF-8 JSON: {"stamp": s, "width": px, "height": px,
                            "encoding": "bgr8" | "mono8" | "jpeg" | "png",
                            "left_len": n, "right_len": n, "seq": k, "frame_id": "camera"}
    left                    left_len bytes
    right                   right_len bytes

``bgr8``/``mono8`` are raw row-major pixels (height x width x 3 or x 1); ``jpeg``/``png`` are
encoded images. Both images share one stamp. Images are unrectified; the calibration says how to
rectify them.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

MAGIC = b"CST1"
#: the largest image side a pair may declare, pixels (a 16k sensor is far beyond any dock camera)
MAX_SIDE_PX = 16384
Encoding = Literal["bgr8", "mono8", "jpeg", "png"]


class StereoDecodeError(ValueError):
    """A payload that is not a valid stereo pair; the message says why."""


@dataclass
class StereoPair:
    stamp: float
    left: np.ndarray
    right: np.ndarray
    seq: int = 0
    frame_id: str = "camera"

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.left.shape[1], self.left.shape[0]


def encode_stereo(pair: StereoPair, encoding: Encoding = "bgr8", jpeg_quality: int = 90) -> bytes:
    return b"".join(stereo_parts(pair, encoding, jpeg_quality))


def stereo_parts(
    pair: StereoPair, encoding: Encoding = "bgr8", jpeg_quality: int = 90
) -> tuple[bytes, bytes | memoryview, bytes | memoryview]:
    """The payload in its three parts (magic + header, left, right), which a writer may copy
    straight into a buffer of its own (shared memory) instead of joining them first."""
    if pair.left.shape != pair.right.shape:
        raise ValueError("left and right images must have the same shape")
    h, w = pair.left.shape[:2]
    lb: bytes | memoryview
    rb: bytes | memoryview
    if encoding in ("bgr8", "mono8"):
        want = 3 if encoding == "bgr8" else 1
        ch = 1 if pair.left.ndim == 2 else pair.left.shape[2]
        if ch != want:
            raise ValueError(f"{encoding} needs {want} channel(s), image has {ch}")
        # memoryviews, not .tobytes(): the join below is then the only copy of the pixels
        lb = np.ascontiguousarray(pair.left, dtype=np.uint8).data.cast("B")
        rb = np.ascontiguousarray(pair.right, dtype=np.uint8).data.cast("B")
    else:
        ext = ".jpg" if encoding == "jpeg" else ".png"
        params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if encoding == "jpeg" else []
        ok_l, el = cv2.imencode(ext, pair.left, params)
        ok_r, er = cv2.imencode(ext, pair.right, params)
        if not (ok_l and ok_r):
            raise ValueError(f"cannot encode images as {encoding}")
        lb, rb = el.tobytes(), er.tobytes()
    header = json.dumps(
        {
            "stamp": pair.stamp,
            "width": w,
            "height": h,
            "encoding": encoding,
            "left_len": len(lb),
            "right_len": len(rb),
            "seq": pair.seq,
            "frame_id": pair.frame_id,
        }
    ).encode()
    return MAGIC + struct.pack("<I", len(header)) + header, lb, rb


def decode_stereo_header(payload: bytes | memoryview) -> tuple[dict[str, Any], int]:
    """The header dict and the offset of the left image, without decoding the images."""
    buf = memoryview(payload)
    if len(buf) < 8 or bytes(buf[:4]) != MAGIC:
        raise StereoDecodeError("not a stereo pair: bad magic")
    (hlen,) = struct.unpack("<I", buf[4:8])
    if hlen > 65536 or 8 + hlen > len(buf):
        raise StereoDecodeError("stereo header length out of range")
    try:
        header = json.loads(bytes(buf[8 : 8 + hlen]))
    except (ValueError, RecursionError) as exc:  # bad UTF-8 or JSON, or nested too deep
        raise StereoDecodeError(f"stereo header is not JSON: {exc}") from exc
    if not isinstance(header, dict):
        raise StereoDecodeError(f"stereo header is not a JSON object but {type(header).__name__}")
    for f, typ in (
        ("stamp", (int, float)),
        ("width", int),
        ("height", int),
        ("encoding", str),
        ("left_len", int),
        ("right_len", int),
    ):
        if not isinstance(header.get(f), typ) or isinstance(header.get(f), bool):
            raise StereoDecodeError(f"stereo header field {f!r} missing or of the wrong type")
    if not (0 < header["width"] <= MAX_SIDE_PX and 0 < header["height"] <= MAX_SIDE_PX):
        raise StereoDecodeError(
            f"stereo image size {header['width']}x{header['height']} out of range"
            f" (1 to {MAX_SIDE_PX} px a side)"
        )
    if header["left_len"] < 0 or header["right_len"] < 0:
        raise StereoDecodeError("stereo image length negative")
    if not math.isfinite(header["stamp"]):
        raise StereoDecodeError("stereo stamp is not a finite number")
    if header["encoding"] not in ("bgr8", "mono8", "jpeg", "png"):
        raise StereoDecodeError(f"unknown stereo encoding {header['encoding']!r}")
    if 8 + hlen + header["left_len"] + header["right_len"] != len(buf):
        raise StereoDecodeError("stereo payload length does not match its header")
    return header, 8 + hlen


def decode_stereo(payload: bytes | memoryview) -> StereoPair:
    header, off = decode_stereo_header(payload)
    buf = memoryview(payload)
    w, h, enc = header["width"], header["height"], header["encoding"]
    lb = buf[off : off + header["left_len"]]
    rb = buf[off + header["left_len"] :]
    left: np.ndarray | None
    right: np.ndarray | None
    if enc in ("bgr8", "mono8"):
        ch = 3 if enc == "bgr8" else 1
        if len(lb) != w * h * ch or len(rb) != w * h * ch:
            raise StereoDecodeError("raw image size does not match width x height")
        shape = (h, w, 3) if ch == 3 else (h, w)
        left = np.frombuffer(lb, np.uint8).reshape(shape)
        right = np.frombuffer(rb, np.uint8).reshape(shape)
    else:
        left = cv2.imdecode(np.frombuffer(lb, np.uint8), cv2.IMREAD_UNCHANGED)
        right = cv2.imdecode(np.frombuffer(rb, np.uint8), cv2.IMREAD_UNCHANGED)
        if left is None or right is None:
            raise StereoDecodeError(f"cannot decode {enc} images")
        if left.shape[:2] != (h, w) or right.shape[:2] != (h, w):
            raise StereoDecodeError("decoded image size does not match the header")
    return StereoPair(
        stamp=float(header["stamp"]),
        left=left,
        right=right,
        seq=int(header.get("seq", 0)),
        frame_id=str(header.get("frame_id", "camera")),
    )
