"""Which drivers are alive, from their Zenoh liveliness tokens."""

from __future__ import annotations

import threading
from collections.abc import Callable

from cormorant.bus.session import Bus
from cormorant.clock import Clock, WallClock


class AliveWatcher:
    """Tracks the liveliness tokens of a dock's drivers.

    ``alive`` maps driver name to True/False; a driver seen once and then lost stays in the map as
    False, with the time it was lost, so the dashboard and the charts can say which one went.
    """

    def __init__(
        self,
        bus: Bus,
        on_change: Callable[[str, bool], object] | None = None,  # its return is not read
        clock: Clock | None = None,
    ) -> None:
        self._clock = clock or WallClock()
        self._lock = threading.Lock()
        self.alive: dict[str, bool] = {}
        self.changed_at: dict[str, float] = {}
        self._on_change = on_change
        bus.watch_alive(self._update)

    def _update(self, driver: str, alive: bool) -> None:
        with self._lock:
            if self.alive.get(driver) == alive:
                return
            self.alive[driver] = alive
            self.changed_at[driver] = self._clock.now()
        if self._on_change is not None:
            self._on_change(driver, alive)

    def snapshot(self) -> dict[str, dict[str, object]]:
        with self._lock:
            return {d: {"alive": a, "since": self.changed_at.get(d)} for d, a in self.alive.items()}

    def is_alive(self, driver: str) -> bool:
        with self._lock:
            return self.alive.get(driver, False)
