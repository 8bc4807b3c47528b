"""Stereo pairs in the log: two ``foxglove.CompressedImage`` messages per kept pair.

The bus carries a stereo pair as one binary payload (``cormorant.msgs.stereo``, often raw
``bgr8``, 1.8 MB at 640x480). The log keeps ``RecordConfig.image_rate_hz`` pairs a second, each as
two messages, on ``cormorant/{dock}/sensor/stereo/left`` and ``.../right``: protobuf-encoded
``foxglove.CompressedImage`` with the schema foxglove-sdk ships (Foxglove's published one), so
Foxglove shows them without plugins and the JPEG bytes are stored as they are (no base64).

``raw`` images are JPEG-compressed at ``jpeg_quality``; ``jpeg``/``png`` payloads are kept as they
came. The MCAP ``sequence`` of both messages is the pair's ``seq``, and both have the same log
time, which is how :mod:`cormorant.record.replay` puts the pair back together. Files written
before the protobuf images (JSON ``CompressedImage`` with base64 data) are still read.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from foxglove.messages import CompressedImage

from cormorant.foxglove import convert
from cormorant.msgs.stereo import MAGIC, StereoDecodeError, decode_stereo_header

SCHEMA_NAME = "foxglove.CompressedImage"
SIDES = ("left", "right")


@dataclass
class LoggedPair:
    """One stereo pair as it goes into (and comes out of) the log."""

    stamp: float
    seq: int
    frame_id: str
    fmt: str  # "jpeg" | "png"
    left: bytes
    right: bytes


def compress_pair(payload: bytes, jpeg_quality: int) -> LoggedPair:
    """A bus stereo payload as two compressed images (JPEG for raw pixels, as-is otherwise)."""
    header, off = decode_stereo_header(payload)
    buf = memoryview(payload)
    lb = bytes(buf[off : off + header["left_len"]])
    rb = bytes(buf[off + header["left_len"] :])
    enc = header["encoding"]
    if enc in ("jpeg", "png"):
        fmt = enc
    else:
        w, h = header["width"], header["height"]
        shape = (h, w, 3) if enc == "bgr8" else (h, w)
        if len(lb) != w * h * (3 if enc == "bgr8" else 1) or len(rb) != len(lb):
            raise StereoDecodeError("raw image size does not match width x height")
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
        out = []
        for raw in (lb, rb):
            ok, jpg = cv2.imencode(".jpg", np.frombuffer(raw, np.uint8).reshape(shape), params)
            if not ok:
                raise StereoDecodeError("cannot JPEG-encode the image")
            out.append(jpg.tobytes())
        lb, rb, fmt = out[0], out[1], "jpeg"
    return LoggedPair(
        stamp=float(header["stamp"]),
        seq=int(header.get("seq", 0)),
        frame_id=str(header.get("frame_id", "camera")),
        fmt=fmt,
        left=lb,
        right=rb,
    )


def image_message(pair: LoggedPair, side: str) -> CompressedImage:
    """The ``foxglove.CompressedImage`` of one side of a pair."""
    data = pair.left if side == "left" else pair.right
    return convert.compressed_image(pair.stamp, f"{pair.frame_id}_{side}", pair.fmt, data)


def parse_image_message(
    data: bytes, encoding: str = "json", decode: Callable[[bytes], Any] | None = None
) -> tuple[float, str, str, bytes]:
    """(stamp s, frame_id, format, image bytes) of a logged CompressedImage: protobuf, decoded
    with ``decode`` (the file's own schema), or the JSON of older files."""
    if encoding == "protobuf":
        if decode is None:
            raise ValueError("a protobuf image needs its schema's decoder")
        msg = decode(data)
        ts = msg.timestamp
        return ts.seconds + ts.nanos * 1e-9, msg.frame_id, msg.format, bytes(msg.data)
    obj = json.loads(data)
    ts = obj["timestamp"]
    stamp = int(ts["sec"]) + int(ts["nsec"]) * 1e-9
    return stamp, str(obj.get("frame_id", "")), str(obj["format"]), base64.b64decode(obj["data"])


def stereo_payload(
    stamp: float, seq: int, frame_id: str, fmt: str, left: bytes, right: bytes
) -> bytes:
    """A bus stereo payload (``CST1`` layout of ``cormorant.msgs.stereo``) from encoded images.

    The image size goes into the header, so the images are decoded once to read it.
    """
    img = cv2.imdecode(np.frombuffer(left, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise StereoDecodeError(f"cannot decode the logged {fmt} image")
    h, w = img.shape[:2]
    header = json.dumps(
        {
            "stamp": stamp,
            "width": int(w),
            "height": int(h),
            "encoding": fmt,
            "left_len": len(left),
            "right_len": len(right),
            "seq": seq,
            "frame_id": frame_id,
        }
    ).encode()
    return b"".join([MAGIC, struct.pack("<I", len(header)), header, left, right])


class Decimator:
    """Keeps at most ``rate_hz`` stereo pairs a second (by receive time), evenly spaced."""

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._next = -math.inf
        self.kept = 0
        self.skipped = 0

    def keep(self, t: float) -> bool:
        # 5 % slack, so that 30 Hz decimated to 5 Hz keeps every 6th frame despite jitter
        if t + 0.05 * self.period >= self._next:
            # stay on the grid unless we fell behind by more than a period (or just started)
            behind = t - self._next >= self.period
            self._next = t + self.period if behind else self._next + self.period
            self.kept += 1
            return True
        self.skipped += 1
        return False
