"""JSON codecs that validate, and a counter of what they rejected.

A malformed or wrong-schema payload is rejected with a logged reason and counted per key; it is
never raised into a subscriber's callback.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter
from typing import Any, TypeVar

from pydantic import ValidationError

from cormorant.msgs.types import Message

M = TypeVar("M", bound=Message)
log = logging.getLogger("cormorant.bus")


class CodecError(ValueError):
    """A payload that is not a valid message; the message says why."""


def encode(msg: Message) -> bytes:
    return msg.model_dump_json(exclude_none=False).encode()


def parse_json(payload: bytes | bytearray | memoryview) -> Any:
    """The JSON value of a payload of unknown shape, or :class:`CodecError`: bad UTF-8, bad JSON,
    or nested deeper than Python's recursion limit (``json.loads`` raises RecursionError for
    that, which a reader catching only JSON errors lets through)."""
    try:
        return json.loads(bytes(payload))
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError, JSONDecodeError are these
        raise CodecError(f"not JSON: {str(exc)[:200]}") from exc


def decode(payload: bytes | bytearray | memoryview, msg_type: type[M]) -> M:
    """Parse and validate one JSON message, or raise :class:`CodecError` with the reason."""
    raw = bytes(payload)
    try:  # the fast path: pydantic parses and validates in one pass (4x faster than below)
        return msg_type.model_validate_json(raw)
    except ValidationError:
        pass  # the slow path below says precisely what is wrong
    data = parse_json(raw)
    if not isinstance(data, dict):
        raise CodecError(f"not a JSON object but {type(data).__name__}")
    try:
        return msg_type.model_validate(data)
    except ValidationError as exc:
        errs = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}" for e in exc.errors()
        )
        raise CodecError(f"not a valid {msg_type.__name__}: {errs}") from exc


class Rejections:
    """Counts rejected payloads per key and logs each reason (at most once a second per key)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.last_reason: dict[str, str] = {}
        self._last_log: dict[str, float] = {}

    def reject(self, key: str, reason: str) -> None:
        with self._lock:
            self.counts[key] += 1
            self.last_reason[key] = reason
            now = time.monotonic()
            quiet = now - self._last_log.get(key, -10.0) < 1.0
            if not quiet:
                self._last_log[key] = now
            n = self.counts[key]
        if not quiet:
            log.warning("rejected message on %s (%d so far): %s", key, n, reason)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())

    def snapshot(self) -> dict[str, dict[str, object]]:
        with self._lock:
            return {
                k: {"count": c, "last_reason": self.last_reason.get(k, "")}
                for k, c in self.counts.items()
            }
