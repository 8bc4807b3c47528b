"""One MCAP file of bus traffic, written so that Foxglove opens it and a crash loses little.

Layout of a Cormorant MCAP file:

- one channel per key; the topic is the full key (``cormorant/dock1/sensor/pressure``);
- JSON messages: ``message_encoding="json"``, schema = the message type's JSON Schema
  (``schema_encoding="jsonschema"``, name ``cormorant.<Type>``); keys without a known type get a
  schemaless JSON channel (or ``application/octet-stream`` when the payload is not JSON);
- stereo pairs: two ``foxglove.CompressedImage`` channels ``.../sensor/stereo/left|right``
  (:mod:`cormorant.record.images`);
- liveliness changes: ``cormorant/{dock}/alive`` with ``{"stamp", "driver", "alive"}``;
- ``log_time`` = when the recorder received the message (ns), ``publish_time`` = the message's own
  ``stamp`` (ns) when it has one, else the log time.

Chunks are closed at ``chunk_size_bytes`` and at the latest ``chunk_max_s`` after they were opened,
then flushed to the OS: a recorder killed with SIGKILL leaves a file without a summary whose
complete chunks the streaming reader (:func:`cormorant.record.reader.iter_messages`) reads.
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from cormorant.bus.keys import ROOT, STEREO
from cormorant.msgs.schema import json_schema_bytes
from cormorant.msgs.types import MESSAGE_TYPES
from cormorant.record import images

log = logging.getLogger("cormorant.record")

PROFILE = "cormorant"
ALIVE_SCHEMA: dict = {
    "title": "cormorant.Alive",
    "description": "A liveliness token appeared (alive=true) or went away (alive=false)",
    "type": "object",
    "properties": {
        "stamp": {"type": "number", "description": "when the recorder saw it, seconds"},
        "driver": {"type": "string"},
        "alive": {"type": "boolean"},
    },
    "required": ["stamp", "driver", "alive"],
}

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def split_key(key: str) -> tuple[str, str] | None:
    """(dock, suffix) of a Cormorant key, or None."""
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == ROOT:
        return parts[1], parts[2]
    return None


def _to_ns(seconds: float) -> int:
    return max(0, int(round(seconds * 1e9)))


class McapLog:
    """Writes bus samples into one MCAP file; not thread-safe (one writer thread owns it)."""

    def __init__(
        self,
        path: Path | str,
        *,
        jpeg_quality: int = 80,
        compression: str = "zstd",
        chunk_size_bytes: int = 768 * 1024,
        chunk_max_s: float = 1.0,
        metadata: dict[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.jpeg_quality = jpeg_quality
        self.chunk_max_s = chunk_max_s
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(
            self._fh, chunk_size=chunk_size_bytes, compression=_COMPRESSION[compression]
        )
        self._writer.start(profile=PROFILE, library="cormorant")
        if metadata:
            self._writer.add_metadata("cormorant", {k: str(v) for k, v in metadata.items()})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self._dirty_since: float | None = None
        self._closed = False

    # -- channels -----------------------------------------------------------------------------
    def _schema(self, name: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema_id: int, encoding: str = "json") -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id
            )
            self._channels[topic] = cid
        return cid

    def _json_channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        parsed = split_key(key)
        mtype = MESSAGE_TYPES.get(parsed[1]) if parsed else None
        sid = 0
        if mtype is not None:
            sid = self._schema(f"cormorant.{mtype.__name__}", json_schema_bytes(mtype))
        return self._channel(key, sid)

    # -- writing ------------------------------------------------------------------------------
    def _add(
        self, cid: int, topic: str, log_ns: int, data: bytes, pub_ns: int, seq: int = 0
    ) -> None:
        self._writer.add_message(
            channel_id=cid, log_time=log_ns, data=data, publish_time=pub_ns, sequence=seq
        )
        self.counts[topic] += 1
        if self._dirty_since is None:
            self._dirty_since = time.monotonic()

    def write(self, key: str, payload: bytes, log_time_s: float) -> None:
        """Write one bus sample received at ``log_time_s``; bad payloads are counted, not raised."""
        log_ns = _to_ns(log_time_s)
        parsed = split_key(key)
        if parsed is not None and parsed[1] == STEREO and payload[:4] == images.MAGIC:
            self.write_stereo(key, payload, log_ns)
            return
        pub_ns = log_ns
        encoding = "json"
        try:
            obj = json.loads(payload)
            if isinstance(obj, dict) and isinstance(obj.get("stamp"), int | float):
                pub_ns = _to_ns(float(obj["stamp"]))
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError, OverflowError):
            encoding = "application/octet-stream"
        if encoding == "json":
            cid = self._json_channel(key)
        else:
            topic_cid = self._channels.get(key)
            cid = topic_cid if topic_cid is not None else self._channel(key, 0, encoding)
        self._add(cid, key, log_ns, payload, pub_ns)

    def write_stereo(self, key: str, payload: bytes, log_ns: int) -> None:
        try:
            pair = images.compress_pair(payload, self.jpeg_quality)
        except images.StereoDecodeError as exc:
            self.errors[key] += 1
            log.debug("stereo pair on %s not logged: %s", key, exc)
            return
        sid = self._schema(images.SCHEMA_NAME, images.schema_bytes())
        pub_ns = _to_ns(pair.stamp)
        for side in images.SIDES:
            topic = f"{key}/{side}"
            cid = self._channel(topic, sid)
            self._add(cid, topic, log_ns, images.image_message(pair, side), pub_ns, pair.seq)

    def write_alive(self, dock: str, driver: str, alive: bool, log_time_s: float) -> None:
        topic = f"{ROOT}/{dock}/alive"
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema("cormorant.Alive", json.dumps(ALIVE_SCHEMA).encode())
            cid = self._channel(topic, sid)
        data = json.dumps({"stamp": log_time_s, "driver": driver, "alive": alive}).encode()
        ns = _to_ns(log_time_s)
        self._add(cid, topic, ns, data, ns)

    def maybe_flush(self) -> None:
        """Close the open chunk when it has been open ``chunk_max_s`` (bounds loss on a crash)."""
        if self._dirty_since is not None and time.monotonic() - self._dirty_since >= (
            self.chunk_max_s
        ):
            self.flush()

    def flush(self) -> None:
        flush: Any = getattr(self._writer, "flush", None)
        if flush is not None:  # mcap >= 1.2: closes the chunk and flushes the stream
            flush()
        else:  # older mcap: the same two steps by hand
            self._writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
            self._fh.flush()
        self._dirty_since = None

    @property
    def bytes_written(self) -> int:
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def close(self) -> None:
        """Write the summary (indexes, statistics) and close the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._fh.close()
