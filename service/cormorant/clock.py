"""Clocks that charts, detectors and the simulator are given.

Nothing in Cormorant reads the wall clock directly: every component that needs time takes a
``Clock``. Production uses :class:`WallClock`; tests and faster-than-real-time simulation use
:class:`VirtualClock`, which only moves when told to, so runs are deterministic.

A clock gives two times. :meth:`Clock.now` is the stamp that goes into messages and logs: wall
time (UTC seconds since the epoch) on a real station. :meth:`Clock.monotonic` is what deadlines,
timeouts and staleness are measured on: it never jumps when the wall clock is stepped (NTP, an
operator setting the date), so an hour's step neither fires every timer nor freezes them.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Protocol

#: environment variable that carries a :class:`ScaledClock`'s epoch to the processes of one
#: station, so that every node of a faster-than-real-time simulation reads the same time
EPOCH_ENV = "CORMORANT_CLOCK_EPOCH"


class Clock(Protocol):
    """Seconds as floats: ``now`` for stamps, ``monotonic`` for measuring intervals."""

    def now(self) -> float: ...

    def monotonic(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    """Real time: ``time.time()`` for stamps, ``time.monotonic()`` for intervals."""

    def now(self) -> float:
        return time.time()

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class ScaledClock:
    """Wall time running ``speed`` times faster from an epoch (for fast simulation).

    The epoch is the pair (``start``, ``mono_start``): the clock reads ``start`` when
    ``time.monotonic()`` reads ``mono_start``. ``CLOCK_MONOTONIC`` is one clock for every process
    of a machine, so processes given the same epoch (:attr:`epoch`, :func:`clock_for`) agree.
    """

    def __init__(
        self, speed: float = 1.0, start: float | None = None, mono_start: float | None = None
    ) -> None:
        if speed <= 0:
            raise ValueError("speed must be > 0")
        self.speed = speed
        self._t0_wall = time.monotonic() if mono_start is None else mono_start
        self._t0 = time.time() if start is None else start

    @property
    def epoch(self) -> str:
        """``speed,start,mono_start``: what :func:`clock_for` needs to build the same clock."""
        return f"{self.speed!r},{self._t0!r},{self._t0_wall!r}"

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._t0_wall) * self.speed

    def monotonic(self) -> float:
        return (time.monotonic() - self._t0_wall) * self.speed

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.speed)


def clock_for(speed: float = 1.0, epoch: str | None = None) -> WallClock | ScaledClock:
    """The clock of a process of a station running at ``speed``.

    ``epoch`` (default: the ``CORMORANT_CLOCK_EPOCH`` environment variable) is the
    :attr:`ScaledClock.epoch` of the station's supervisor; with none, a scaled clock starts now.
    """
    epoch = os.environ.get(EPOCH_ENV) if epoch is None else epoch
    if epoch:
        try:
            s, start, mono = (float(v) for v in epoch.split(","))
        except ValueError:
            raise ValueError(f"{EPOCH_ENV}={epoch!r}: expected speed,start,mono_start") from None
        return WallClock() if s == 1.0 else ScaledClock(s, start, mono)
    return WallClock() if speed == 1.0 else ScaledClock(speed)


class VirtualClock:
    """A clock that moves only through :meth:`advance` (or :meth:`sleep`, which advances it).

    Its monotonic time is its time. Thread-safe, so a simulator thread may advance it while
    others read it.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def monotonic(self) -> float:
        return self.now()

    def advance(self, seconds: float) -> float:
        if seconds < 0:
            raise ValueError("a clock does not go backwards")
        with self._lock:
            self._t += seconds
            return self._t

    def set(self, t: float) -> None:
        with self._lock:
            if t < self._t:
                raise ValueError("a clock does not go backwards")
            self._t = float(t)

    def sleep(self, seconds: float) -> None:
        self.advance(max(0.0, seconds))
