"""Republish a recorded MCAP file onto the bus, so a trial can be re-run through new code.

Messages go out in file order (the order the recorder received them), each on the key of its
channel's topic, paced by their log times divided by ``speed`` (``speed=0``: as fast as possible).
JSON payloads are republished byte for byte, stamps included. The two logged images of a stereo
pair (``.../sensor/stereo/left`` and ``/right``, same log time and sequence) become one stereo
payload again, ``jpeg`` (or ``png``) encoded, on ``.../sensor/stereo``. The ``alive`` channel is
not replayed (liveliness tokens belong to living processes), nor is the recorder's own status
(the disk of the recording station, not a fact about the trial), nor are the ``foxglove/*``
channels (drawn from the others when the file was written). ``dock`` moves every key to another
dock id, e.g. to replay a station's trial beside the live one.
"""

from __future__ import annotations

import fnmatch
import logging
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from cormorant.bus.keys import ALIVE, RECORDER_STATUS, ROOT, STEREO, Keys
from cormorant.bus.session import Bus
from cormorant.clock import Clock, WallClock
from cormorant.foxglove.view import PREFIX as FOXGLOVE_PREFIX
from cormorant.record import images
from cormorant.record.channels import split_key
from cormorant.record.reader import (
    LoggedMessage,
    LogReadError,
    ProtobufDecoder,
    ReadStatus,
    iter_messages,
)

log = logging.getLogger("cormorant.record")


@dataclass
class ReplayStats:
    published: int = 0
    skipped: int = 0
    errors: int = 0
    per_key: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0
    truncated: bool = False


def _glob_match(suffix: str, patterns: Iterable[str]) -> bool:
    return any(fnmatch.fnmatchcase(suffix, p.replace("**", "*")) for p in patterns)


class Replayer:
    """Plays one file onto ``bus``; :meth:`run` blocks, :meth:`start` runs it on a thread."""

    def __init__(
        self,
        bus: Bus,
        path: Path | str,
        *,
        speed: float = 1.0,
        dock: str | None = None,
        include: list[str] | None = None,
        exclude: list[str] | None = None,
        clock: Clock | None = None,
        on_publish: Callable[[str, bytes], None] | None = None,
        on_bytes: Callable[[int], None] | None = None,
    ) -> None:
        if speed < 0:
            raise ValueError("speed must be >= 0 (0 = as fast as possible)")
        self.bus = bus
        self.path = Path(path)
        self.speed = speed
        self.dock = Keys(dock).dock if dock else None
        self.include = include or []
        self.exclude = exclude or []
        self.clock = clock or WallClock()
        self.stats = ReplayStats()
        self._on_publish = on_publish
        self._on_bytes = on_bytes  # how far into the file it has read (a progress bar's)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._decode = ProtobufDecoder()

    # -- keys ---------------------------------------------------------------------------------
    def _target(self, topic: str) -> tuple[str, str] | None:
        """(key to publish on, kind) for a logged topic, or None to skip it."""
        parsed = split_key(topic)
        if parsed is None:
            return None
        dock, suffix = parsed
        kind = "json"
        if suffix in (f"{STEREO}/left", f"{STEREO}/right"):
            kind, suffix = suffix.rsplit("/", 1)[1], STEREO
        elif suffix in (ALIVE, RECORDER_STATUS) or suffix.startswith(FOXGLOVE_PREFIX):
            return None  # liveliness belongs to living processes; foxglove/* is derived
        if self.include and not _glob_match(suffix, self.include):
            return None
        if self.exclude and _glob_match(suffix, self.exclude):
            return None
        return f"{ROOT}/{self.dock or dock}/{suffix}", kind

    def _put(self, key: str, payload: bytes, encoding: zenoh.Encoding) -> None:
        self.bus.publish_raw(key, payload, encoding)
        self.stats.published += 1
        self.stats.per_key[key] = self.stats.per_key.get(key, 0) + 1
        if self._on_publish is not None:
            self._on_publish(key, payload)

    # -- playing ------------------------------------------------------------------------------
    def run(self) -> ReplayStats:
        status = ReadStatus()
        t_wall0 = self.clock.monotonic()  # the pace is an interval: never the wall clock
        log0: int | None = None
        pending: dict[str, tuple[LoggedMessage, float, str, str, bytes]] = {}
        try:
            for m in iter_messages(self.path, status, self._on_bytes):
                if self._stop.is_set():
                    break
                target = self._target(m.topic)
                if target is None:
                    self.stats.skipped += 1
                    continue
                key, kind = target
                if log0 is None:
                    log0 = m.log_time_ns
                if self.speed > 0:
                    due = t_wall0 + (m.log_time_ns - log0) * 1e-9 / self.speed
                    wait = due - self.clock.monotonic()
                    if wait > 0:
                        self._sleep(wait)
                if kind == "json":
                    enc = (
                        zenoh.Encoding.APPLICATION_JSON
                        if m.encoding == "json"
                        else zenoh.Encoding.APPLICATION_OCTET_STREAM
                    )
                    self._put(key, m.data, enc)
                    continue
                self._stereo_half(key, kind, m, pending)
        finally:
            self.stats.truncated = status.truncated
            self.stats.duration_s = self.clock.monotonic() - t_wall0
        return self.stats

    def _sleep(self, seconds: float) -> None:
        if isinstance(self.clock, WallClock):
            self._stop.wait(seconds)  # interruptible by stop()
        else:
            self.clock.sleep(seconds)

    def _stereo_half(
        self,
        key: str,
        side: str,
        m: LoggedMessage,
        pending: dict[str, tuple[LoggedMessage, float, str, str, bytes]],
    ) -> None:
        try:
            stamp, frame_id, fmt, data = images.parse_image_message(
                m.data, m.encoding, self._decode.decoder_for(m)
            )
        except (ValueError, KeyError, TypeError, LogReadError) as exc:
            self.stats.errors += 1
            log.debug("logged image on %s unreadable: %s", m.topic, exc)
            return
        other = pending.pop(key, None)
        if (
            other is None
            or other[0].sequence != m.sequence
            or other[0].log_time_ns != (m.log_time_ns)
        ):
            if other is not None:
                self.stats.errors += 1  # a half pair without its other half
            pending[key] = (m, stamp, frame_id, fmt, data)
            return
        halves = {side: data, _other_side(side): other[4]}
        base = frame_id.rsplit("_", 1)[0] if frame_id.endswith(f"_{side}") else frame_id
        try:
            payload = images.stereo_payload(
                stamp, m.sequence, base, fmt, halves["left"], halves["right"]
            )
        except images.StereoDecodeError as exc:
            self.stats.errors += 1
            log.debug("logged pair on %s unreadable: %s", key, exc)
            return
        self._put(key, payload, zenoh.Encoding.APPLICATION_OCTET_STREAM)

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name="replay", daemon=True)
        self._thread.start()

    def wait(self, timeout: float | None = None) -> bool:
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def stop(self) -> None:
        self._stop.set()


def _other_side(side: str) -> str:
    return "right" if side == "left" else "left"
