"""What the door has heard on the bus, kept so that any number of clients can read it cheaply.

The bus callbacks only validate a message, serialise it once and append it to a bounded ring (O(1)
under a short lock): nothing a browser does can slow them, and so nothing a browser does can slow
the service. Each client reads the rings at its own pace through cursors (:mod:`.live`).

Streams have one of three policies:

* ``all`` — every message (state, events): small and rare, a late joiner gets the recent ones;
* ``batch`` — every message since the client's cursor, thinned to the client's rate (pressure,
  tactile); a tactile result that carries events is never thinned away;
* ``latest`` — only the newest one, at the client's rate (gear, marker, clamp, nav, thruster
  commands, the station's processes, the recorder's status, image).

Other parts of the dashboard (the alarm board) hear every message as it is kept through
:meth:`Hub.listen`; a listener must be as quick as the hub itself.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.freshness import deadlines
from cormorant.msgs.stereo import StereoDecodeError, decode_stereo
from cormorant.msgs.types import (
    ClampStatus,
    Event,
    GearResult,
    MarkerResult,
    Message,
    NavPose,
    NodesStatus,
    OperatorCommand,
    PointCloud,
    PressureSample,
    RecorderStatus,
    SimTruth,
    StateMsg,
    TactileResult,
    ThrusterCmd,
)
from cormorant.rig import RigCalibration

Policy = Literal["all", "batch", "latest"]
log = logging.getLogger("cormorant.dashboard")


@dataclass
class Item:
    seq: int
    t: float  # when the door received it (monotonic seconds of its clock)
    json: str
    msg: Any
    keep: bool = False  # never thinned away


@dataclass
class Stream:
    """One bounded ring of serialised messages."""

    name: str
    suffix: str
    policy: Policy
    maxlen: int
    live: bool = True  # sent over the WebSocket
    items: deque[Item] = field(default_factory=deque)
    seq: int = 0
    last_t: float | None = None
    count: int = 0

    def __post_init__(self) -> None:
        self.items = deque(maxlen=self.maxlen)


#: name, key suffix, message type, policy, ring length, sent on the live stream
STREAMS: list[tuple[str, str, type[Message] | None, Policy, int, bool]] = [
    ("state", K.STATE, StateMsg, "all", 50, True),
    ("event", K.EVENT, Event, "all", 500, True),
    ("operator", K.OPERATOR_CMD, OperatorCommand, "all", 100, True),
    ("pressure", K.PRESSURE, PressureSample, "batch", 4000, True),
    ("tactile", K.TACTILE, TactileResult, "batch", 4000, True),
    ("gear", K.GEAR, GearResult, "latest", 4, True),
    ("marker", K.MARKER, MarkerResult, "latest", 4, True),
    ("clamp", K.CLAMP_STATUS, ClampStatus, "latest", 4, True),
    ("nav", K.NAV, NavPose, "latest", 4, True),
    ("thrusters", K.THRUSTERS_CMD, ThrusterCmd, "latest", 4, True),
    ("nodes", K.NODES, NodesStatus, "latest", 4, True),
    ("recorder", K.RECORDER_STATUS, RecorderStatus, "latest", 4, True),
    ("cloud", K.GEAR_CLOUD, PointCloud, "latest", 2, False),
    ("truth", K.SIM_TRUTH, SimTruth, "latest", 2, False),
    ("image", K.STEREO, None, "latest", 2, True),
    ("envelope", "", None, "latest", 4, True),  # derived from gear / marker (.envelope)
]


def stale_after_s(settings: Settings) -> dict[str, float]:
    """Seconds of silence after which each stream is marked stale: the freshness deadline the
    charts use for their inputs (the image is the stereo stream), ``dashboard.stale_s`` for the
    streams that have none (state, events)."""
    table = deadlines(settings)
    out = {}
    for name, *_ in STREAMS:
        src = "stereo" if name == "image" else name
        out[name] = table[src].deadline_s if src in table else settings.dashboard.stale_s
    return out


def envelope_of(msg: Message, control_cfg: Any) -> dict[str, Any] | None:
    """The docking envelope a gear or marker result gives (None for other messages), as the
    live page and the replay show it; never raises."""
    from cormorant.control.envelope import auv_envelope, uaav_envelope

    try:
        if isinstance(msg, MarkerResult):
            return None if control_cfg is None else auv_envelope(msg, control_cfg)
        if isinstance(msg, GearResult):
            return uaav_envelope(msg)
    except Exception as exc:  # a bad value must not stop the stream it came with
        return {"go": False, "why": f"envelope not computable: {exc}", "rows": []}
    return None


class Hub:
    """Subscribes the door to the bus and keeps the recent past of every stream."""

    def __init__(
        self, bus: Bus, clock: Clock, image_width_px: int = 480, control_cfg: Any = None
    ) -> None:
        self.bus = bus
        self.control_cfg = control_cfg
        self.clock = clock
        self.image_width_px = image_width_px
        self._lock = threading.Lock()
        self.streams: dict[str, Stream] = {}
        for name, suffix, _t, policy, maxlen, live in STREAMS:
            self.streams[name] = Stream(name, suffix, policy, maxlen, live)
        self._raw_stereo: tuple[int, Any] | None = None
        self._jpeg: tuple[int, float, str] | None = None  # (stereo seq, encoded at, json)
        self._jpeg_lock = threading.Lock()
        self._bad_seq = -1
        self._subs: list[Any] = []
        self._listeners: list[Callable[[str, Any], None]] = []
        #: the camera's calibration, from its driver (the page's and the scene's camera)
        self.rig = RigCalibration(bus)

    def listen(self, listener: Callable[[str, Any], None]) -> None:
        """Call ``listener(stream, message)`` for every message the hub keeps from now on."""
        self._listeners.append(listener)

    def start(self) -> None:
        for name, suffix, msg_type, _p, _n, _l in STREAMS:
            if msg_type is None:
                continue
            self._subs.append(self.bus.subscribe(suffix, msg_type, self._make_cb(name)))
        # stereo pairs are big (up to ~2 MB at 30 Hz): keep a reference to Zenoh's buffer and copy
        # it only when a client wants an image (a few per second), not every frame
        self._subs.append(self.bus.subscribe_payload(self.bus.keys.stereo, self._on_stereo))
        self.rig.start()

    def _make_cb(self, name: str) -> Any:
        def cb(msg: Message) -> None:
            keep = bool(getattr(msg, "events", None))
            self.push(name, msg.model_dump_json(), msg, keep)
            if name in ("gear", "marker"):
                self._envelope(msg)
            for listener in self._listeners:
                try:
                    listener(name, msg)
                except Exception:  # a listener's bug must not cost the stream its messages
                    log.exception("hub listener failed on %s", name)

        return cb

    def push(self, name: str, js: str, msg: Any, keep: bool = False) -> None:
        """Append one serialised message to a stream (called from bus threads)."""
        now = self.clock.monotonic()
        with self._lock:
            s = self.streams[name]
            s.seq += 1
            s.count += 1
            s.last_t = now
            s.items.append(Item(s.seq, now, js, msg, keep))

    def _envelope(self, msg: Message) -> None:
        import json

        env = envelope_of(msg, self.control_cfg)
        if env is not None:
            self.push("envelope", json.dumps(env), env)

    def _on_stereo(self, payload: Any) -> None:
        """Keep the newest pair's payload (bytes or ZBytes); decoded lazily, when asked for."""
        now = self.clock.monotonic()
        with self._lock:
            s = self.streams["image"]
            s.seq += 1
            s.count += 1
            s.last_t = now
            self._raw_stereo = (s.seq, payload)

    # -- reading ------------------------------------------------------------------------------
    def since(self, name: str, cursor: int) -> list[Item]:
        """Items of a stream newer than ``cursor`` (oldest first)."""
        with self._lock:
            s = self.streams[name]
            if s.seq <= cursor:
                return []
            out = []
            for i in reversed(s.items):  # from the newest: cost is what is new, not the ring
                if i.seq <= cursor:
                    break
                out.append(i)
        out.reverse()
        return out

    def latest(self, name: str) -> Item | None:
        with self._lock:
            s = self.streams[name]
            return s.items[-1] if s.items else None

    def seq(self, name: str) -> int:
        with self._lock:
            return self.streams[name].seq

    def ages(self) -> dict[str, float | None]:
        """Seconds since each stream's last message (None = never heard), monotonic."""
        now = self.clock.monotonic()
        with self._lock:
            return {
                n: (None if s.last_t is None else max(0.0, now - s.last_t))
                for n, s in self.streams.items()
            }

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {n: s.count for n, s in self.streams.items()}

    # -- images -------------------------------------------------------------------------------
    def jpeg(self, min_period_s: float) -> tuple[int, bytes, dict[str, Any]] | None:
        """The newest left image as JPEG (seq, bytes, info); encoded at most once a period."""
        import base64
        import json

        with self._lock:
            raw = self._raw_stereo
        if raw is None:
            return None
        seq, payload = raw
        if not isinstance(payload, bytes | bytearray):
            payload = payload.to_bytes()
        with self._jpeg_lock:
            now = self.clock.monotonic()
            cached = self._jpeg
            if cached is not None and (cached[0] == seq or now - cached[1] < min_period_s):
                return self._jpeg_bytes
            if seq == self._bad_seq:  # rejected (and counted) already
                return None
            try:
                pair = decode_stereo(payload)
            except StereoDecodeError as exc:
                self._bad_seq = seq
                self.bus.rejections.reject(self.bus.keys.stereo, str(exc))
                return None
            left = pair.left
            h, w = left.shape[:2]
            scale = min(1.0, self.image_width_px / float(w))
            if scale < 1.0:
                left = cv2.resize(left, (int(w * scale), int(h * scale)), cv2.INTER_AREA)
            if left.ndim == 2:
                left = cv2.cvtColor(left, cv2.COLOR_GRAY2BGR)
            ok, buf = cv2.imencode(
                ".jpg", np.ascontiguousarray(left), [cv2.IMWRITE_JPEG_QUALITY, 70]
            )
            if not ok:
                return None
            data = buf.tobytes()
            info = {
                "stamp": pair.stamp,
                "seq": pair.seq,
                "width": w,
                "height": h,
                "scale": scale,
            }
            js = json.dumps({**info, "jpeg_b64": base64.b64encode(data).decode()})
            self._jpeg = (seq, now, js)
            self._jpeg_bytes = (seq, data, info)
            return self._jpeg_bytes

    def jpeg_json(self, min_period_s: float) -> tuple[int, str] | None:
        """The newest left image as a JSON object with base64 JPEG, and its sequence number."""
        got = self.jpeg(min_period_s)
        if got is None or self._jpeg is None:
            return None
        return self._jpeg[0], self._jpeg[2]

    def close(self) -> None:
        self.rig.close()
        subs, self._subs = self._subs, []
        self.bus.undeclare(subs)
