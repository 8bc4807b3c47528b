"""Named timeouts on the clock the service is given.

A chart action starts ``start_timer('vision_timeout', ...)``; when the service's clock passes the
due time, :meth:`Timers.due` hands the name back and the service sends it to the chart as an
event. Sismic's own ``after()`` would read the library's clock inside guards; keeping the timers
here means time is ours (wall clock in production, virtual in tests) and every timeout is a named,
recorded event.
"""

from __future__ import annotations


class Timers:
    def __init__(self) -> None:
        self._due: dict[str, float] = {}

    def start(self, name: str, at: float) -> None:
        """(Re)start ``name`` to fire at time ``at`` (seconds, the service's clock)."""
        self._due[name] = at

    def cancel(self, name: str) -> None:
        self._due.pop(name, None)

    def clear(self) -> None:
        self._due.clear()

    def due(self, now: float) -> list[str]:
        """Names whose time has come, earliest first; they are removed."""
        fired = sorted((t, n) for n, t in self._due.items() if t <= now)
        for _, n in fired:
            del self._due[n]
        return [n for _, n in fired]

    def pending(self) -> dict[str, float]:
        return dict(self._due)
