"""How long each input stream may be silent before it is stale, and a monitor that says when.

The charts decide on what perception and the drivers last said; a stream that has stopped must
not go on deciding by its last message. Every input the charts rely on therefore has a freshness
deadline derived from its nominal rate (:func:`deadlines`; parameters in ``freshness`` of the
configuration). The charts' service and the dashboard read the same table.

:class:`FreshnessMonitor` measures silence from the *arrival* of a stream's last message on a
monotonic clock (``Clock.monotonic``), never from message stamps, which are wall time: a wall
clock stepped by an hour neither fires nor masks staleness. Times are passed in, so the monitor
runs the same on a virtual clock.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from cormorant.config import ConfigError, Settings


@dataclass(frozen=True)
class Deadline:
    """One stream's deadline: ``deadline_s = max(floor_s, periods / rate_hz)`` unless overridden."""

    stream: str
    rate_hz: float
    deadline_s: float
    overridden: bool = False


def nominal_rates(settings: Settings) -> dict[str, float]:
    """Each stream's nominal rate (Hz), from the setting that makes or paces it."""
    d = settings.drivers
    return {
        "pressure": d.pressure_rate_hz,
        "tactile": settings.tactile.publish_rate_hz,
        "clamp": d.clamp_status_rate_hz,
        "nav": d.nav_rate_hz,
        "gear": settings.gear.result_rate_hz,
        "marker": settings.marker.result_rate_hz,
        "stereo": d.stereo_rate_hz,
    }


def deadlines(settings: Settings) -> dict[str, Deadline]:
    """The freshness deadline of every stream that has one (the one place it is computed)."""
    cfg = settings.freshness
    rates = nominal_rates(settings)
    unknown = sorted(set(cfg.deadline_s) - set(rates))
    if unknown:
        raise ConfigError(
            f"freshness.deadline_s names unknown streams {', '.join(unknown)} "
            f"(known: {', '.join(rates)})"
        )
    table = {}
    for stream, rate in rates.items():
        if stream in cfg.deadline_s:
            table[stream] = Deadline(stream, rate, float(cfg.deadline_s[stream]), True)
        else:
            table[stream] = Deadline(stream, rate, max(cfg.floor_s, cfg.periods / rate))
    return table


@dataclass(frozen=True)
class Change:
    """A stream went stale (``stale``) or came back.

    ``age_s`` is the silence in seconds: when it went stale, since its last message (None: never
    heard since the monitor started); when it came back, the whole gap.
    """

    stream: str
    stale: bool
    age_s: float | None
    deadline_s: float

    @property
    def name(self) -> str:
        """The event name: ``sensor_stale`` or ``sensor_fresh``."""
        return "sensor_stale" if self.stale else "sensor_fresh"

    @property
    def reason(self) -> str:
        if self.stale:
            heard = f"nothing for {self.age_s:.2f} s" if self.age_s is not None else "never heard"
            return f"{self.stream} stale: {heard} (deadline {self.deadline_s:.2f} s)"
        gap = f" after {self.age_s:.2f} s" if self.age_s is not None else ""
        return f"{self.stream} fresh again{gap}"


class FreshnessMonitor:
    """Which of some streams are stale, from their arrival times (monotonic seconds).

    A stream is *stale* (an alarm, reported once as a :class:`Change`) when it has been silent
    longer than its deadline; a stream never heard is stale only once ``grace_s`` has passed
    since the monitor started, so start-up is not a fault. A stream is *fresh* when its last
    message arrived within its deadline: what a decision that reads it requires.

    Silence is counted only while the monitor itself runs. When two of its checks are more than
    ``stall_s`` apart, its own process was not running (starved, stopped, a long pause of the
    interpreter) and so were the callbacks that note arrivals; the messages queued meanwhile are
    still to be delivered, so the count starts again at that check. A stream is thus stale only
    after a full deadline of silence the monitor was there to see.

    Not thread-safe: its owner serialises calls (the service holds its lock).
    """

    def __init__(
        self,
        deadlines_s: Mapping[str, float],
        now: float,
        grace_s: float = 10.0,
        stall_s: float = 0.25,
    ) -> None:
        self.deadlines_s = dict(deadlines_s)
        self.grace_s = grace_s
        self.stall_s = stall_s
        self.started = now
        self._awake_since = now
        self._last_check = now
        self._last: dict[str, float] = {}
        self._stale_since: dict[str, float] = {}

    @property
    def streams(self) -> list[str]:
        return list(self.deadlines_s)

    def note(self, stream: str, now: float) -> Change | None:
        """A message of ``stream`` arrived; a :class:`Change` when it had been stale."""
        if stream not in self.deadlines_s:
            return None
        last = self._last.get(stream)
        self._last[stream] = now
        if stream not in self._stale_since:
            return None
        del self._stale_since[stream]
        gap = None if last is None else now - last
        return Change(stream, False, gap, self.deadlines_s[stream])

    def check(self, now: float) -> list[Change]:
        """Streams that went stale since the last check."""
        if now - self._last_check > self.stall_s:
            self._awake_since = now
        self._last_check = max(self._last_check, now)
        changes = []
        for stream, deadline in self.deadlines_s.items():
            if stream in self._stale_since:
                continue
            last = self._last.get(stream)
            if last is None:
                stale = now - self.started > self.grace_s and now - self._awake_since > deadline
            else:
                stale = now - max(last, self._awake_since) > deadline
            if stale:
                self._stale_since[stream] = now
                changes.append(Change(stream, True, self.age(stream, now), deadline))
        return changes

    def age(self, stream: str, now: float) -> float | None:
        """Seconds since the stream's last message (None: never heard)."""
        last = self._last.get(stream)
        return None if last is None else max(0.0, now - last)

    def fresh(self, stream: str, now: float) -> bool:
        """Heard within its deadline (a stream this monitor does not watch is not fresh)."""
        age = self.age(stream, now)
        return age is not None and age <= self.deadlines_s.get(stream, -1.0)

    def all_fresh(self, streams: Iterable[str], now: float) -> bool:
        return all(self.fresh(s, now) for s in streams)

    def stale(self, stream: str) -> bool:
        """Reported stale and not back yet."""
        return stream in self._stale_since

    @property
    def stale_streams(self) -> list[str]:
        return [s for s in self.deadlines_s if s in self._stale_since]

    def snapshot(self, now: float) -> dict[str, dict[str, float | bool | None]]:
        """Per stream: age, deadline, fresh, stale (JSON-able, for status views)."""
        return {
            s: {
                "age_s": None if (a := self.age(s, now)) is None else round(a, 3),
                "deadline_s": d,
                "fresh": self.fresh(s, now),
                "stale": s in self._stale_since,
            }
            for s, d in self.deadlines_s.items()
        }
