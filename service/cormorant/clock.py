"""Clocks that charts, detectors and the simulator are given.

Nothing in Cormorant reads the wall clock directly: every component that needs time takes a
``Clock``. Production uses :class:`WallClock`; tests and faster-than-real-time simulation use
:class:`VirtualClock`, which only moves when told to, so runs are deterministic.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """Seconds as a float, monotonic within one run."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    """Real time: ``time.time()`` for stamps, ``time.sleep`` for waiting."""

    def now(self) -> float:
        return time.time()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class ScaledClock:
    """Wall time running ``speed`` times faster, starting at ``start`` (for fast simulation)."""

    def __init__(self, speed: float = 1.0, start: float | None = None) -> None:
        if speed <= 0:
            raise ValueError("speed must be > 0")
        self.speed = speed
        self._t0_wall = time.monotonic()
        self._t0 = time.time() if start is None else start

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._t0_wall) * self.speed

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.speed)


class VirtualClock:
    """A clock that moves only through :meth:`advance` (or :meth:`sleep`, which advances it).

    Thread-safe, so a simulator thread may advance it while others read it.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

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
