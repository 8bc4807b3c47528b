"""The ESP32 line protocol (pressure array + clamp stepper), host side. Spec: ``docs/hardware.md``.

Device to host::

    $P,<seq>,<t_ms>,<f1_n>,<f2_n>,<f3_n>,<f4_n>*CS          pressure sample, 200 Hz
    $C,<seq>,<t_ms>,<gap_mm>,<target_mm|->,<speed_mm_s>,<load_n>,<flags_hex>,<fault|->*CS
                                                           clamp status, 50 Hz and on change
    $A,<id>,OK|ERR,<reason|->*CS                          reply to every command but K
    $F,<kind>,<detail|->*CS                               fault raised (stall, limit, watchdog...)
    $H,<t_ms>,<firmware>,<protocol>,<watchdog_ms>*CS      hello: at boot and in reply to V

Host to device::

    $M,<id>,<target_gap_mm>,<speed_mm_s>,<max_load_n>*CS   move the jaws to a gap, stop at a load
    $O,<id>,<speed_mm_s>*CS                              open to the open limit switch
    $S,<id>*CS                                           stop (hold position)
    $R,<id>*CS                                           clear a latched fault
    $K,<id>*CS                                           keep-alive (every 100 ms, not answered)
    $W,<id>,<watchdog_ms>*CS                             set the watchdog (100..5000 ms)
    $V,<id>*CS                                           ask for the hello

``flags`` bits: 1 moving, 2 open limit switch, 4 closed limit switch, 8 stepper enabled. ``seq``
counts samples (uint32, wraps) so the host counts dropped ones. The firmware stops the stepper
and latches fault ``watchdog`` when it hears no valid sentence for ``watchdog_ms``.

:class:`Esp32Link` owns the serial port; the pressure array and the clamp (``pressure.py``,
``clamp.py``) share one link per port through :func:`acquire_link`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

from cormorant.clock import Clock, WallClock
from cormorant.drivers.base import DeviceError
from cormorant.drivers.lineproto import Sentence, encode_sentence, fnum, fopt
from cormorant.drivers.serial_line import SerialLine
from cormorant.msgs.types import ClampStatus, PressureSample

log = logging.getLogger("cormorant.drivers")

PROTOCOL_VERSION = "1"
FLAG_MOVING, FLAG_LIMIT_OPEN, FLAG_LIMIT_CLOSED, FLAG_ENABLED = 1, 2, 4, 8
FAULT_KINDS = ("stall", "limit", "watchdog", "estop", "sensor", "driver")
SEQ_MOD = 2**32


# -- sentences ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PressureLine:
    seq: int
    t_ms: int
    forces_n: tuple[float, float, float, float]


@dataclass(frozen=True)
class ClampLine:
    seq: int
    t_ms: int
    gap_mm: float
    target_mm: float | None
    speed_mm_s: float
    load_n: float
    flags: int
    fault: str | None


@dataclass(frozen=True)
class AckLine:
    id: int
    ok: bool
    reason: str


@dataclass(frozen=True)
class FaultLine:
    kind: str
    detail: str


@dataclass(frozen=True)
class HelloLine:
    t_ms: int
    firmware: str
    protocol: str
    watchdog_ms: int


DeviceLine = PressureLine | ClampLine | AckLine | FaultLine | HelloLine


def _uint(text: str, mod: int = SEQ_MOD) -> int:
    v = int(text)
    if not 0 <= v < mod:
        raise ValueError("out of range")
    return v


def _flags(text: str) -> int:
    if not 1 <= len(text) <= 2 or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise ValueError("flags must be one or two hex digits")
    return int(text, 16)


def decode_device(s: Sentence) -> DeviceLine | str:
    """A device sentence, or the reason it is not a valid one (never raises)."""
    f = s.fields
    try:
        if s.type == "P":
            if len(f) != 6:
                return "bad_fields"
            forces = (fnum(f[2]), fnum(f[3]), fnum(f[4]), fnum(f[5]))
            return PressureLine(_uint(f[0]), _uint(f[1]), forces)
        if s.type == "C":
            if len(f) != 8:
                return "bad_fields"
            fault = None if f[7] == "-" else f[7]
            return ClampLine(
                _uint(f[0]),
                _uint(f[1]),
                fnum(f[2]),
                fopt(f[3]),
                fnum(f[4]),
                fnum(f[5]),
                _flags(f[6]),
                fault,
            )
        if s.type == "A":
            if len(f) != 3 or f[1] not in ("OK", "ERR"):
                return "bad_fields"
            return AckLine(_uint(f[0]), f[1] == "OK", "" if f[2] == "-" else f[2])
        if s.type == "F":
            if len(f) != 2 or not f[0]:
                return "bad_fields"
            return FaultLine(f[0], "" if f[1] == "-" else f[1])
        if s.type == "H":
            if len(f) != 4:
                return "bad_fields"
            return HelloLine(_uint(f[0]), f[1], f[2], _uint(f[3]))
    except ValueError:
        return "bad_fields"
    return "unknown_type"


def encode_pressure(line: PressureLine) -> bytes:
    return encode_sentence("P", line.seq, line.t_ms, *(f"{v:.3f}" for v in line.forces_n))


def encode_clamp(c: ClampLine) -> bytes:
    return encode_sentence(
        "C",
        c.seq,
        c.t_ms,
        f"{c.gap_mm:.2f}",
        None if c.target_mm is None else f"{c.target_mm:.2f}",
        f"{c.speed_mm_s:.2f}",
        f"{c.load_n:.2f}",
        f"{c.flags:X}",
        c.fault,
    )


def clamp_status_of(c: ClampLine, stamp: float) -> ClampStatus:
    """The bus message of a clamp line (mm to metres)."""
    return ClampStatus(
        stamp=stamp,
        gap_m=c.gap_mm / 1000.0,
        target_gap_m=None if c.target_mm is None else c.target_mm / 1000.0,
        speed_mps=c.speed_mm_s / 1000.0,
        load_n=c.load_n,
        moving=bool(c.flags & FLAG_MOVING),
        limit_open=bool(c.flags & FLAG_LIMIT_OPEN),
        limit_closed=bool(c.flags & FLAG_LIMIT_CLOSED),
        fault=c.fault,
    )


# -- device time to host time -------------------------------------------------------------------
class TimeMap:
    """Maps the device's millisecond counter to the host clock.

    The offset is the smallest (host - device) seen — the sample with the least transport delay —
    relaxed by 1 µs a sample so that a few hundred ppm of clock drift is followed. A device
    counter that goes back (reset, wrap) or a host clock that jumps by more than 2 s (a stepped
    wall clock) starts again; a late burst (a loaded host) keeps the device's spacing.
    """

    def __init__(self) -> None:
        self._offset: float | None = None
        self._last_ms: int | None = None

    def stamp(self, t_ms: int, host_now: float) -> float:
        dev = t_ms / 1000.0
        cand = host_now - dev
        if (
            self._offset is None
            or self._last_ms is None
            or t_ms < self._last_ms
            or cand < self._offset
            or cand - self._offset > 2.0
        ):
            self._offset = cand
        else:
            self._offset += 1e-6
        self._last_ms = t_ms
        return dev + self._offset


# -- the link -----------------------------------------------------------------------------------
class Esp32Link:
    """The open serial line to one ESP32: samples in, status in, commands out, keep-alive.

    Thread-safe. ``comm_timeout_s`` without a valid sentence makes :attr:`comm_lost` true.
    """

    def __init__(
        self,
        port: str,
        baud: int = 921600,
        clock: Clock | None = None,
        heartbeat_s: float = 0.1,
        watchdog_ms: int = 500,
        comm_timeout_s: float = 0.5,
        max_samples: int = 4000,
    ) -> None:
        self.port = port
        self.clock = clock or WallClock()
        self.heartbeat_s = heartbeat_s
        self.watchdog_ms = watchdog_ms
        self.comm_timeout_s = comm_timeout_s
        self._lock = threading.Condition()
        self._samples: deque[PressureSample] = deque(maxlen=max_samples)
        self._acks: dict[int, AckLine] = {}
        self._next_id = 1
        self._last_seq: int | None = None
        self.dropped = 0
        self.received = 0
        self.overflowed = 0
        self.faults: deque[FaultLine] = deque(maxlen=50)
        self.hello: HelloLine | None = None
        self.clamp: ClampLine | None = None
        self.clamp_stamp = 0.0
        self.clamp_updates = 0
        self._pmap, self._cmap = TimeMap(), TimeMap()
        self._stop = threading.Event()
        self.line = SerialLine(port, baud, self._on_sentence, name="esp32")
        self.refs = 0
        self._hb = threading.Thread(target=self._heartbeat, name="esp32-keepalive", daemon=True)
        try:
            self.send("W", watchdog_ms)
            self.send("V")
        except DeviceError:
            self.line.close()
            raise
        self._hb.start()

    # rx
    def _on_sentence(self, s: Sentence) -> None:
        msg = decode_device(s)
        if isinstance(msg, str):
            self.line.parser.reject(msg)
            return
        now = self.clock.now()
        with self._lock:
            if isinstance(msg, PressureLine):
                if self._last_seq is not None:
                    gap = (msg.seq - self._last_seq - 1) % SEQ_MOD
                    if gap < 100000:  # a larger gap is a device restart, not a loss
                        self.dropped += gap
                self._last_seq = msg.seq
                self.received += 1
                if len(self._samples) == self._samples.maxlen:
                    self.overflowed += 1
                self._samples.append(
                    PressureSample(
                        stamp=self._pmap.stamp(msg.t_ms, now), forces_n=msg.forces_n, seq=msg.seq
                    )
                )
            elif isinstance(msg, ClampLine):
                self.clamp = msg
                self.clamp_stamp = self._cmap.stamp(msg.t_ms, now)
                self.clamp_updates += 1
            elif isinstance(msg, AckLine):
                self._acks[msg.id] = msg
                if len(self._acks) > 256:
                    for k in sorted(self._acks)[:128]:
                        del self._acks[k]
            elif isinstance(msg, FaultLine):
                self.faults.append(msg)
                log.warning("ESP32 on %s reports fault %s %s", self.port, msg.kind, msg.detail)
            elif isinstance(msg, HelloLine):
                self.hello = msg
            self._lock.notify_all()

    # tx
    def send(self, type_: str, *fields: object) -> int:
        """Send a command with a fresh id; returns the id (replies come as ``$A,<id>``)."""
        with self._lock:
            cid = self._next_id
            self._next_id = self._next_id % 999999 + 1
        self.line.write(encode_sentence(type_, cid, *fields))
        return cid

    def request(self, type_: str, *fields: object, timeout_s: float = 0.3) -> AckLine:
        """Send a command and wait for its reply (wall time); DeviceError when none comes."""
        cid = self.send(type_, *fields)
        end = time.monotonic() + timeout_s
        with self._lock:
            while cid not in self._acks:
                left = end - time.monotonic()
                if left <= 0 or self.line.error:
                    raise DeviceError(
                        f"ESP32 on {self.port} did not answer ${type_} within {timeout_s:.2f} s"
                    )
                self._lock.wait(left)
            return self._acks.pop(cid)

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                self.send("K")
            except DeviceError:
                return

    # state
    def drain_samples(self) -> list[PressureSample]:
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
            return out

    @property
    def comm_lost(self) -> bool:
        return self.line.error is not None or self.line.silent_for() > self.comm_timeout_s

    def check(self) -> None:
        """Raise DeviceError when the line failed or the device has gone silent."""
        if self.line.error:
            raise DeviceError(self.line.error)
        silent = self.line.silent_for()
        if silent > self.comm_timeout_s:
            raise DeviceError(f"ESP32 on {self.port} silent for {silent:.2f} s")

    def stats(self) -> dict[str, object]:
        return {
            "received": self.received,
            "dropped": self.dropped,
            "overflowed": self.overflowed,
            "parser": self.line.parser.snapshot(),
            "faults": [f.kind for f in self.faults],
            "firmware": self.hello.firmware if self.hello else None,
        }

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        if self._hb.is_alive():
            self._hb.join(timeout=1.0)
        self.line.close()


_links: dict[str, Esp32Link] = {}
_links_lock = threading.Lock()


def acquire_link(
    port: str, baud: int = 921600, clock: Clock | None = None, **kw: object
) -> Esp32Link:
    """The shared link of ``port`` (opened on first use): one ESP32 serves pressure and clamp."""
    with _links_lock:
        link = _links.get(port)
        if link is None or link.line.error:
            if link is not None:  # a failed line: free the port before opening it again
                _links.pop(port, None)
                link.close()
            # the ignore below: kw are Esp32Link's keyword options, passed through untyped by the
            # callers' drivers
            link = Esp32Link(port, baud, clock, **kw)  # type: ignore[arg-type]
            _links[port] = link
        link.refs += 1
        return link


def release_link(link: Esp32Link) -> None:
    """Give back a link from :func:`acquire_link`; the last user closes the port."""
    with _links_lock:
        link.refs -= 1
        if link.refs > 0:
            return
        if _links.get(link.port) is link:
            del _links[link.port]
    link.close()
