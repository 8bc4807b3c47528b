"""ASCII line framing shared by the ESP32, nav and thruster protocols (``docs/hardware.md``).

A sentence is ``$<TYPE>,<field>,<field>...*<CS>\\n``: printable ASCII between ``$`` and ``*``, the
checksum ``CS`` being two upper-case hex digits of the XOR of every byte between ``$`` and ``*``
(exclusive), as in NMEA 0183. ``\\r`` before ``\\n`` is allowed. Lines are at most
:data:`MAX_LINE` bytes. Fields never contain ``,``, ``*`` or ``$``.

:class:`LineParser` turns a byte stream into sentences. It never raises: a line that is not a valid
sentence is dropped and counted under a short reason (``rejected``), so a noisy serial line shows up
as counters rather than as exceptions in a reader thread.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass

MAX_LINE = 160
_FORBIDDEN = frozenset(b",*$\r\n")


class ProtocolError(ValueError):
    """A sentence that cannot be built (bad field content); raised only on the sending side."""


@dataclass(frozen=True)
class Sentence:
    """One parsed sentence: its type (``P``, ``C``, ``CNNAV``...) and its fields as text."""

    type: str
    fields: tuple[str, ...]


def checksum(body: bytes) -> int:
    """XOR of the bytes of ``body`` (what lies between ``$`` and ``*``)."""
    cs = 0
    for b in body:
        cs ^= b
    return cs


def encode_sentence(type_: str, *fields: object) -> bytes:
    """The framed line of a sentence, newline included."""
    parts = [type_] + [_field_text(f) for f in fields]
    for p in parts:
        raw = p.encode("ascii", "strict") if p.isascii() else None
        if raw is None or any(b in _FORBIDDEN or b < 0x20 or b > 0x7E for b in raw):
            raise ProtocolError(f"field {p!r} is not printable ASCII without , * $")
    body = ",".join(parts).encode("ascii")
    line = b"$" + body + b"*" + f"{checksum(body):02X}".encode() + b"\n"
    if len(line) > MAX_LINE:
        raise ProtocolError(f"sentence longer than {MAX_LINE} bytes")
    return line


def _field_text(f: object) -> str:
    if f is None:
        return "-"
    if isinstance(f, bool):
        return "1" if f else "0"
    if isinstance(f, float):
        text = f"{f:.4f}".rstrip("0")
        return text + "0" if text.endswith(".") else text
    return str(f)


def parse_line(line: bytes) -> Sentence | str:
    """A sentence, or the reason (a short word) why ``line`` is not one. Never raises."""
    if line.endswith(b"\n"):
        line = line[:-1]
    if line.endswith(b"\r"):
        line = line[:-1]
    if not line:
        return "empty"
    if len(line) > MAX_LINE:
        return "too_long"
    if line[:1] != b"$":
        return "no_start"
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        return "no_checksum"
    body, cs_text = line[1:star], line[star + 1 :]
    if any(b < 0x20 or b > 0x7E or b in (0x24, 0x2A) for b in body):
        return "not_ascii"
    try:
        cs = int(cs_text.decode("ascii"), 16)
    except (UnicodeDecodeError, ValueError):
        return "no_checksum"
    if cs != checksum(body):
        return "bad_checksum"
    parts = body.decode("ascii").split(",")
    if not parts[0] or not parts[0].isalnum():
        return "bad_type"
    return Sentence(parts[0], tuple(parts[1:]))


class LineParser:
    """Splits a byte stream into lines and parses them, counting what it rejects.

    Thread-safe counters; :meth:`feed` returns the valid sentences of the bytes given (bytes of an
    incomplete last line are kept for the next call). A line longer than :data:`MAX_LINE` is
    discarded up to its newline.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False
        self._lock = threading.Lock()
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.last_reason = ""

    def feed(self, data: bytes) -> list[Sentence]:
        out: list[Sentence] = []
        self._buf.extend(data)
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                if len(self._buf) > MAX_LINE:
                    self._buf.clear()
                    if not self._skipping:
                        self.reject("too_long")
                    self._skipping = True
                break
            line = bytes(self._buf[: nl + 1])
            del self._buf[: nl + 1]
            if self._skipping:
                self._skipping = False
                continue
            res = parse_line(line)
            if isinstance(res, str):
                if res != "empty":
                    self.reject(res)
            else:
                with self._lock:
                    self.accepted += 1
                out.append(res)
        return out

    def reject(self, reason: str) -> None:
        """Count a rejection (also used by protocol layers for well-framed but invalid fields)."""
        with self._lock:
            self.rejected[reason] += 1
            self.last_reason = reason

    @property
    def rejected_total(self) -> int:
        with self._lock:
            return sum(self.rejected.values())

    def snapshot(self) -> dict[str, object]:
        with self._lock:
            return {
                "accepted": self.accepted,
                "rejected": dict(self.rejected),
                "last_reason": self.last_reason,
            }


def fnum(text: str) -> float:
    """A finite float field, or ValueError."""
    v = float(text)
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError("not finite")
    return v


def fopt(text: str) -> float | None:
    """An optional float field (``-`` = none)."""
    return None if text == "-" else fnum(text)
