"""Stereo pairs in the log: two ``foxglove.CompressedImage`` JSON messages per kept pair.

The bus carries a stereo pair as one binary payload (``cormorant.msgs.stereo``, often raw
``bgr8``, 1.8 MB at 640x480). The log keeps ``RecordConfig.image_rate_hz`` pairs a second, each as
two messages, on ``cormorant/{dock}/sensor/stereo/left`` and ``.../right``, JSON-encoded with the
Foxglove ``CompressedImage`` JSON schema so Foxglove shows them without plugins::

    {"timestamp": {"sec": s, "nsec": ns}, "frame_id": "camera_left", "format": "jpeg",
     "data": "<base64 JPEG>"}

``raw`` images are JPEG-compressed at ``jpeg_quality``; ``jpeg``/``png`` payloads are kept as they
came. The MCAP ``sequence`` of both messages is the pair's ``seq``, and both have the same log
time, which is how :mod:`cormorant.record.replay` puts the pair back together.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from dataclasses import dataclass

import cv2
import numpy as np

from cormorant.msgs.stereo import MAGIC, StereoDecodeError, decode_stereo_header

SCHEMA_NAME = "foxglove.CompressedImage"

#: the Foxglove CompressedImage JSON schema (github.com/foxglove/schemas, jsonschema flavour)
COMPRESSED_IMAGE_SCHEMA: dict = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of image",
        },
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for the image: the camera's optical frame "
            "(x right, y down, z forward)",
        },
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "Compressed image data",
        },
        "format": {
            "type": "string",
            "description": "Image format: jpeg or png",
        },
    },
}

SIDES = ("left", "right")


def schema_bytes() -> bytes:
    return json.dumps(COMPRESSED_IMAGE_SCHEMA, sort_keys=True).encode()


def split_time(stamp: float) -> tuple[int, int]:
    """Seconds as (sec, nsec), nsec in [0, 1e9)."""
    sec = math.floor(stamp)
    nsec = int(round((stamp - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), nsec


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


def image_message(pair: LoggedPair, side: str) -> bytes:
    """The CompressedImage JSON of one side of a pair."""
    sec, nsec = split_time(pair.stamp)
    data = pair.left if side == "left" else pair.right
    return json.dumps(
        {
            "timestamp": {"sec": sec, "nsec": nsec},
            "frame_id": f"{pair.frame_id}_{side}",
            "format": pair.fmt,
            "data": base64.b64encode(data).decode("ascii"),
        }
    ).encode()


def parse_image_message(data: bytes) -> tuple[float, str, str, bytes]:
    """(stamp s, frame_id, format, image bytes) of a logged CompressedImage JSON."""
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
