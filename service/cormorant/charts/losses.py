"""A driver's liveliness token gone, confirmed before the charts act on it.

Zenoh reports a token gone when the link to the session that holds it has been silent past its
lease. The service sees exactly that of every driver at once when it is the one that was not
running (stopped, or starved of the CPU past the lease): on resuming, its own side of each link
finds the lease long expired, drops the links and their tokens with them, and the tokens come
back as the links reconnect, a fraction of a second later. The drivers were fine all along.

So a loss is acted on (the chart's ``driver_lost``) only once the token has stayed gone for
``confirm_s`` of the service's own running time. A gap between two of the service's ticks longer
than ``stall_s`` means the service itself was not running, and starts that count again: the
service must have run for a moment, with its links back, before it blames a driver. A token back
within the count cancels it. Times are monotonic seconds, passed in, so the confirmation runs the
same on a virtual clock.

Not thread-safe: its owner (the chart service) serialises calls.
"""

from __future__ import annotations


class LossConfirmation:
    """Pending liveliness losses, each with the time its confirmation count started."""

    def __init__(self, confirm_s: float, stall_s: float, now: float) -> None:
        self.confirm_s = confirm_s
        self.stall_s = stall_s
        self.pending: dict[str, float] = {}
        self._last_tick = now

    def lost(self, driver: str, now: float) -> None:
        """The watcher says ``driver``'s token went."""
        self.pending.setdefault(driver, now)

    def back(self, driver: str) -> bool:
        """The token is back; True when its loss was still unconfirmed (never acted on)."""
        return self.pending.pop(driver, None) is not None

    def due(self, now: float) -> list[str]:
        """One tick of the service: the drivers whose loss is confirmed now (each once)."""
        if now - self._last_tick > self.stall_s:  # the service was not running: count again
            for driver in self.pending:
                self.pending[driver] = now
        self._last_tick = max(self._last_tick, now)
        confirmed = [d for d, t in self.pending.items() if now - t >= self.confirm_s - 1e-9]
        for driver in confirmed:
            del self.pending[driver]
        return confirmed
