"""Bus samples as log channels: which topic, schema and encoding each message is written with.

One :class:`Translator` serves one log, a trial file (:class:`cormorant.record.mcap_writer.
McapLog`) or a live Foxglove session (:class:`cormorant.foxglove.node.FoxgloveNode`), so both
show exactly the same channels:

- every JSON key as it came, on its full key, ``json`` with the type's JSON Schema
  (``cormorant.<Type>``), or schemaless when the key has no known type;
- a payload that is not JSON, ``application/octet-stream``;
- a stereo pair as two protobuf ``foxglove.CompressedImage`` (:mod:`cormorant.record.images`);
- liveliness changes on ``cormorant/{dock}/alive`` (``cormorant.Alive``);
- and, beside them, the ``foxglove.*`` channels of a :class:`cormorant.foxglove.view.FoxgloveView`
  (protobuf, the schemas foxglove-sdk ships).

``log_ns`` is when the recorder received the message; ``pub_ns`` the message's own ``stamp``
when it has one.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from dataclasses import dataclass
from typing import Any

from cormorant.bus.codec import CodecError, parse_json
from cormorant.bus.keys import ROOT, STEREO
from cormorant.foxglove.view import FoxgloveView
from cormorant.msgs.schema import json_schema_bytes
from cormorant.msgs.types import MESSAGE_TYPES
from cormorant.record import images

log = logging.getLogger("cormorant.record")

ALIVE_SCHEMA: dict[str, Any] = {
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


@dataclass(frozen=True, slots=True)
class SchemaDef:
    name: str
    encoding: str  # "jsonschema" | "protobuf"
    data: bytes


@dataclass(slots=True)
class Record:
    """One message for the log."""

    topic: str
    encoding: str  # "json" | "protobuf" | "application/octet-stream"
    schema: SchemaDef | None
    data: bytes
    log_ns: int
    pub_ns: int
    seq: int = 0


def split_key(key: str) -> tuple[str, str] | None:
    """(dock, suffix) of a Cormorant key, or None."""
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == ROOT:
        return parts[1], parts[2]
    return None


def to_ns(seconds: float) -> int:
    return max(0, int(round(seconds * 1e9)))


_ALIVE = SchemaDef("cormorant.Alive", "jsonschema", json.dumps(ALIVE_SCHEMA).encode())
_TYPE_SCHEMAS: dict[str, SchemaDef] = {}
_SDK_SCHEMAS: dict[type, SchemaDef] = {}


def _type_schema(suffix: str) -> SchemaDef | None:
    mtype = MESSAGE_TYPES.get(suffix)
    if mtype is None:
        return None
    sd = _TYPE_SCHEMAS.get(suffix)
    if sd is None:
        sd = SchemaDef(f"cormorant.{mtype.__name__}", "jsonschema", json_schema_bytes(mtype))
        _TYPE_SCHEMAS[suffix] = sd
    return sd


def sdk_schema(msg: Any) -> SchemaDef:
    """The schema foxglove-sdk ships for a message of its ``foxglove.messages``."""
    cls = type(msg)
    sd = _SDK_SCHEMAS.get(cls)
    if sd is None:
        s = cls.get_schema()
        sd = _SDK_SCHEMAS[cls] = SchemaDef(s.name, s.encoding, bytes(s.data))
    return sd


class Translator:
    """Bus samples of one log as :class:`Record` lists (not thread-safe: one writer)."""

    def __init__(self, jpeg_quality: int = 80, view: FoxgloveView | None = None) -> None:
        self.jpeg_quality = jpeg_quality
        self.view = view
        self.errors: Counter[str] = Counter()

    def derived(self, dock: str, out: list[tuple[str, Any]], log_ns: int) -> list[Record]:
        """Records of the view's messages ``out`` (topic suffix, SDK message) of ``dock``."""
        recs = []
        for suffix, msg in out:
            stamp = getattr(getattr(msg, "timestamp", None), "sec", None)
            pub_ns = log_ns
            if stamp is not None:
                pub_ns = stamp * 1_000_000_000 + msg.timestamp.nsec
            recs.append(
                Record(
                    f"{ROOT}/{dock}/{suffix}",
                    "protobuf",
                    sdk_schema(msg),
                    msg.encode(),
                    log_ns,
                    pub_ns,
                )
            )
        return recs

    def begin(self, dock: str, t: float) -> list[Record]:
        """What a log starts with (the view's calibration, frames and scene)."""
        if self.view is None:
            return []
        return self.derived(dock, self.view.begin(t), to_ns(t))

    def sample(self, key: str, payload: bytes, t: float) -> list[Record]:
        """One bus sample received at ``t`` seconds; bad payloads are counted, never raised."""
        log_ns = to_ns(t)
        parsed = split_key(key)
        if parsed is not None and parsed[1] == STEREO and payload[:4] == images.MAGIC:
            return self._stereo(key, payload, log_ns)
        try:
            obj = parse_json(payload)
        except CodecError:
            return [Record(key, "application/octet-stream", None, payload, log_ns, log_ns)]
        pub_ns = log_ns
        if isinstance(obj, dict) and isinstance(obj.get("stamp"), int | float):
            try:
                pub_ns = to_ns(float(obj["stamp"]))
            except (ValueError, OverflowError):
                pass
        schema = _type_schema(parsed[1]) if parsed else None
        out = [Record(key, "json", schema, payload, log_ns, pub_ns)]
        if self.view is not None and parsed is not None:
            try:
                due = self.view.feed(parsed[1], obj, t)
            except Exception:  # a view bug must never cost the raw log a message
                self.errors["foxglove"] += 1
                log.exception("foxglove view failed on %s", key)
                due = []
            out += self.derived(parsed[0], due, log_ns)
        return out

    def _stereo(self, key: str, payload: bytes, log_ns: int) -> list[Record]:
        try:
            pair = images.compress_pair(payload, self.jpeg_quality)
        except images.StereoDecodeError as exc:
            self.errors[key] += 1
            log.debug("stereo pair on %s not logged: %s", key, exc)
            return []
        pub_ns = to_ns(pair.stamp)
        out = []
        for side in images.SIDES:
            msg = images.image_message(pair, side)
            out.append(
                Record(
                    f"{key}/{side}",
                    "protobuf",
                    sdk_schema(msg),
                    msg.encode(),
                    log_ns,
                    pub_ns,
                    pair.seq,
                )
            )
        return out

    def alive(self, dock: str, driver: str, alive: bool, t: float) -> Record:
        data = json.dumps({"stamp": t, "driver": driver, "alive": alive}).encode()
        ns = to_ns(t)
        return Record(f"{ROOT}/{dock}/alive", "json", _ALIVE, data, ns, ns)
