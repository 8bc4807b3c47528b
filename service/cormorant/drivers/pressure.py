"""The pressure array: four piezoresistive sensors under the platform, read by the ESP32.

:class:`Esp32PressureArray` drains the ``$P`` samples of the shared ESP32 link (stamped with the
device clock mapped to the host's, with dropped-sample counting from the sequence numbers);
:class:`SimPressureArray` samples ``world.pressure_forces_n()`` at the configured rate on the
clock, so that a virtual clock gives exactly ``rate_hz`` samples a simulated second.
"""

from __future__ import annotations

import threading

from cormorant.clock import Clock
from cormorant.config import DriversConfig
from cormorant.drivers.base import DeviceError
from cormorant.drivers.esp32 import Esp32Link, acquire_link, release_link
from cormorant.msgs.types import PressureSample
from cormorant.sim.interface import WorldPort
from cormorant.sim.link import WorldUnavailable


class Esp32PressureArray:
    """The ESP32's pressure stream; ``read`` raises DeviceError when the line fails or is silent."""

    def __init__(self, port: str, cfg: DriversConfig, clock: Clock) -> None:
        self.link: Esp32Link = acquire_link(
            port,
            cfg.serial_baud,
            clock,
            heartbeat_s=cfg.esp32_heartbeat_s,
            watchdog_ms=cfg.esp32_watchdog_ms,
            comm_timeout_s=cfg.comm_timeout_s,
        )
        self._closed = False

    def read(self) -> list[PressureSample]:
        samples = self.link.drain_samples()
        if not samples:
            self.link.check()
        return samples

    @property
    def dropped(self) -> int:
        return self.link.dropped

    def stats(self) -> dict[str, object]:
        return self.link.stats()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            release_link(self.link)


class SimPressureArray:
    """Samples the simulated platform sensors at ``rate_hz`` of the clock's time."""

    def __init__(
        self, world: WorldPort, rate_hz: float, clock: Clock, external_pump: bool = False
    ) -> None:
        self.world = world
        self.period = 1.0 / rate_hz
        self.clock = clock
        self.external_pump = external_pump  # the station calls pump() after each physics step
        self._t0: float | None = None
        self._k = 0  # samples since _t0: stamps are t0 + k * period, without accumulated error
        self._seq = 0
        self._lock = threading.Lock()
        self._buffer: list[PressureSample] = []

    def pump(self, now: float, forces_n: tuple[float, float, float, float] | None = None) -> None:
        """Take the samples due up to ``now``: the world's forces, or ``forces_n`` when the
        caller has the step's reading already (a world in another process). The world is read
        outside this object's lock, so a reader draining the buffer never waits for it."""
        due: list[tuple[float, int]] = []
        with self._lock:
            behind = None if self._t0 is None else now - (self._t0 + self._k * self.period)
            if behind is None or behind > 1.0:
                # first call, or the caller stalled: do not backfill. The board's counter counts
                # the periods it did not send, as a real one would: a gap in the counter is lost
                # samples, where an unbroken counter with the stamps jumping would read as a
                # clock step
                if behind is not None:
                    self._seq = (self._seq + int(behind / self.period)) % 2**32
                self._t0, self._k = now, 0
            while self._t0 + self._k * self.period <= now + 1e-9:
                due.append((self._t0 + self._k * self.period, self._seq))
                self._seq = (self._seq + 1) % 2**32
                self._k += 1
        samples = []
        for stamp, seq in due:
            try:
                f = self.world.pressure_forces_n() if forces_n is None else forces_n
            except WorldUnavailable as exc:
                raise DeviceError(str(exc)) from exc
            forces = (float(f[0]), float(f[1]), float(f[2]), float(f[3]))
            samples.append(PressureSample(stamp=stamp, forces_n=forces, seq=seq))
        if samples:
            with self._lock:
                self._buffer.extend(samples)

    def read(self) -> list[PressureSample]:
        if not self.external_pump:  # standalone: sample on the caller's clock
            self.pump(self.clock.now())
        with self._lock:
            out, self._buffer = self._buffer, []
        return out

    def close(self) -> None:
        pass
