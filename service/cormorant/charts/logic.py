"""What the charts call: the base of each profile's guards and actions.

The chart files name guards after the paper's conditions and actions after what the station does;
this class and its two profile subclasses (:mod:`cormorant.charts.uaav`,
:mod:`cormorant.charts.auv`) implement them in plain Python. Guards never raise and never act;
they may record the values that decided them (``self.decide``), which the runtime attaches to the
published transition event.
Actions send actuator commands through :class:`~cormorant.charts.outputs.Outputs`.
"""

from __future__ import annotations

import itertools
import logging
import uuid
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

from cormorant.charts.losses import LossConfirmation
from cormorant.charts.outputs import Outputs
from cormorant.charts.profile import Profile
from cormorant.charts.timers import Timers
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.freshness import Change, FreshnessMonitor
from cormorant.msgs.types import Event, OperatorCommand, ProfileName

log = logging.getLogger("cormorant.charts")
_counter = itertools.count(1)
_F = TypeVar("_F", bound=Callable[..., Any])
#: the attribute that marks a method the chart may call: "guard" or "action"
_CHART_CALL = "_chart_call"


def guard(fn: _F) -> _F:
    """Marks a condition the chart reads by its name: a guard, or the reason one does not hold.
    It never raises and never acts; it may record the values that decided it (``decide``)."""
    setattr(fn, _CHART_CALL, "guard")
    return fn


def action(fn: _F) -> _F:
    """Marks something the chart does by its name (on a transition, entering or leaving a
    state): it changes the logic's state or sends commands."""
    setattr(fn, _CHART_CALL, "action")
    return fn


def chart_calls(cls: type) -> dict[str, str]:
    """The guards and actions of ``cls`` (name -> "guard" / "action"), its bases' included: what
    the chart may call; every other name is hidden from it."""
    calls: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        for name, value in vars(klass).items():
            kind = getattr(value, _CHART_CALL, None)
            if isinstance(kind, str):
                calls[name] = kind
    return calls


class ChartView(Protocol):
    """What the logic reads of the chart that runs it (:class:`~cormorant.charts.runtime.
    ChartRuntime`, which imports this module): the active states, and the innermost one."""

    @property
    def configuration(self) -> list[str]: ...

    @property
    def leaf(self) -> str: ...


class ChartLogic:
    """The guards and actions common to the profiles, built by their :class:`Profile`
    (``profile.make``), which says what the logic decides on and whom it watches."""

    def __init__(
        self, settings: Settings, clock: Clock, outputs: Outputs, profile: Profile[Any]
    ) -> None:
        self.spec = profile
        self.profile: ProfileName = profile.name
        self.settings = settings
        self.clock = clock
        self.out = outputs
        self.timers = Timers()
        self.runtime: ChartView | None = None  # set by the runtime that runs this logic
        self.scenario: str | None = None
        # decision bookkeeping of the current step
        self.reason: str | None = None
        self.values: dict[str, Any] = {}
        self.refusal: str | None = None
        # drivers
        self.watched: list[str] = list(profile.watched(settings))
        self.alive: dict[str, bool] = {}
        self.lost: list[str] = []
        # emergency
        self.emergency_reason: str | None = None
        self.emergency_values: dict[str, Any] = {}
        # trials
        self.trial_id: str | None = None
        self.trial_start: float | None = None
        self.trial_marks: dict[str, float] = {}
        self.outcome: str | None = None
        self.by_operator = False
        self.trials_done: list[dict[str, Any]] = []
        self._last_refusal: tuple[str, float] | None = None
        # freshness of the consumed streams, and what the vehicle is held for (input -> why)
        fcfg = settings.freshness
        self.freshness = FreshnessMonitor(
            profile.deadlines_s(settings),
            clock.monotonic(),
            grace_s=fcfg.startup_grace_s,
            stall_s=fcfg.self_stall_s,
        )
        self.holds: dict[str, str] = {}
        #: liveliness losses not yet confirmed (cormorant.charts.losses); the service ticks them
        self.losses = LossConfirmation(
            settings.charts.driver_lost_confirm_s, fcfg.self_stall_s, clock.monotonic()
        )

    # -- wiring --------------------------------------------------------------------------------
    def context(self) -> dict[str, Any]:
        """The names the chart's guards and actions call, bound to this logic."""
        return {name: getattr(self, name) for name in chart_calls(type(self))}

    def now(self) -> float:
        """Wall time: the stamps of messages and events."""
        return self.clock.now()

    def mono(self) -> float:
        """Monotonic time: timeouts, ages and deadlines (a wall clock step moves none of them)."""
        return self.clock.monotonic()

    def active(self, state: str) -> bool:
        return self.runtime is not None and state in self.runtime.configuration

    def take_decision(self) -> tuple[str | None, dict[str, Any]]:
        r, v = self.reason, self.values
        self.reason, self.values = None, {}
        return r, v

    def decide(self, **values: Any) -> None:
        """Record values that decided a guard (attached to the transition event)."""
        self.values.update(values)

    def publish_event(self, kind: str, name: str, reason: str = "", **values: Any) -> None:
        self.out.event(
            Event(
                stamp=self.now(),
                kind=kind,
                name=name,
                source=self.runtime.leaf if self.runtime else None,
                reason=reason,
                values=values,
                trial_id=self.trial_id,
            )
        )

    # -- common guards and actions ----------------------------------------------------------------
    @action
    def note(self, text: str) -> None:
        self.reason = text

    @action
    def refuse(self, reason: str) -> None:
        """Record a refusal (the service replies with it); publish it at most 1 Hz per reason."""
        self.refusal = reason
        now = self.mono()
        if self._last_refusal and self._last_refusal[0] == reason:
            if now - self._last_refusal[1] < 1.0:
                return
        self._last_refusal = (reason, now)
        self.publish_event("refusal", "refusal", reason, **self.values)

    @action
    def start_timer(self, name: str, setting: str) -> None:
        """Start the named timeout; its duration is the setting ``setting`` (seconds)."""
        self.timers.start(name, self.mono() + self.duration(setting))

    def duration(self, setting: str) -> float:
        for section in (self.settings.charts, self.settings.control):
            if hasattr(section, setting):
                return float(getattr(section, setting))
        raise KeyError(f"no timeout setting {setting!r}")

    @action
    def cancel_timer(self, name: str) -> None:
        self.timers.cancel(name)

    @action
    def declare_emergency(self, reason: str) -> None:
        detail = f" ({', '.join(self.lost)})" if self.lost and "liveliness" in reason else ""
        self.emergency_reason = reason + detail
        self.emergency_values = dict(self.values)
        if self.lost:
            self.emergency_values["lost"] = list(self.lost)
        self.reason = self.emergency_reason

    @action
    def safe_state(self) -> None:
        """Entry of ``emergency``: the profile's safe actuator state, then say why."""
        why = self.emergency_reason or "emergency"
        self.end_holds("emergency")
        self.actuate_safe(why)
        self.publish_event("emergency", "emergency", why, **self.emergency_values)
        self.end_trial("emergency")

    def actuate_safe(self, why: str) -> None:  # pragma: no cover - profiles override
        raise NotImplementedError

    @guard
    def reset_allowed(self) -> bool:
        return not self.why_not_reset()

    @guard
    def why_not_reset(self) -> str:
        down = [
            d
            for d in self.watched
            if (d in self.alive and not self.alive[d]) or d in self.losses.pending
        ]
        return f"cannot reset: {', '.join(down)} still lost" if down else ""

    def operator_command(self, cmd: OperatorCommand) -> None:
        """An operator command, before the chart hears it: what the profile takes from its
        fields (nothing by default)."""

    @action
    def operator_release(self) -> None:
        self.by_operator = True
        self.outcome = "operator_release"
        self.trial_marks.setdefault("intent", self.mono())
        self.reason = "operator command"

    # -- freshness and holding --------------------------------------------------------------------
    @guard
    def stream_fresh(self, stream: str) -> bool:
        """Guard: the stream's last message arrived within its freshness deadline."""
        return self.freshness.fresh(stream, self.mono())

    def not_fresh(self) -> list[str]:
        """The consumed streams not heard within their deadlines."""
        now = self.mono()
        return [s for s in self.freshness.streams if not self.freshness.fresh(s, now)]

    @guard
    def inputs_fresh(self) -> bool:
        """Guard: every stream the chart decides on is fresh (a decision never rests on a stream
        that has stopped, or that has not been heard yet)."""
        missing = self.not_fresh()
        if missing:
            self.decide(not_fresh=missing)
        return not missing

    def on_freshness(self, change: Change) -> None:
        """A stream went stale or came back (before the chart hears of it)."""
        if not change.stale:
            self.clear_hold(change.stream, change.reason)

    def hold_vehicle(self, what: str, why: str) -> None:
        """Keep the vehicle held while ``what`` (an input, a driver) is missing, and raise the
        alarm once: only an operator's command, or the rules that stand, open the clamp."""
        self.reason = f"holding: {why}"
        if what in self.holds:
            return
        self.holds[what] = why
        self.publish_event("alarm", "holding", f"holding the vehicle: {why}", input=what)

    def clear_hold(self, what: str, why: str = "") -> None:
        """``what`` is back: its alarm clears."""
        if self.holds.pop(what, None) is not None:
            self.publish_event("alarm", "hold_cleared", why or f"{what} back", input=what)

    def end_holds(self, why: str) -> None:
        """The station no longer holds the vehicle (the clamp opens, the vehicle leaves)."""
        for what in list(self.holds):
            self.clear_hold(what, f"{what}: {why}")

    @action
    def hold_stale(self, stream: str) -> None:
        """Chart action: a stream went stale while the vehicle is held."""
        self.hold_vehicle(stream, f"{stream} stale")

    @action
    def hold_stale_inputs(self) -> None:
        """Chart action: hold for every consumed stream that is stale (or never heard)."""
        for stream in self.not_fresh():
            self.hold_stale(stream)

    @action
    def hold_lost(self) -> None:
        """Chart action: a watched driver's liveliness token went while the vehicle is held."""
        for driver in self.lost:
            self.hold_vehicle(driver, f"driver {driver} lost (liveliness)")

    # -- drivers ---------------------------------------------------------------------------------
    def driver_alive(self, driver: str, alive: bool) -> bool:
        """Record a liveliness change; True when it is a watched driver lost (the chart's
        ``driver_lost``)."""
        was = self.alive.get(driver)
        self.alive[driver] = alive
        if driver not in self.watched:
            return False
        if alive:
            if driver in self.lost:
                self.lost.remove(driver)
                self.clear_hold(driver, f"driver {driver} back (liveliness)")
            return False
        if was and driver not in self.lost:
            self.lost.append(driver)
            self.decide(driver=driver)
            return True
        return False

    # -- trials -----------------------------------------------------------------------------------
    @action
    def begin_trial(self, **values: Any) -> None:
        if self.trial_id is not None:
            return
        now = self.now()
        self.trial_id = f"{self.profile}-{uuid.uuid4().hex[:8]}-{next(_counter)}"
        self.trial_start = now
        self.trial_marks = {}
        self.outcome = None
        self.by_operator = False
        self.out.event(
            Event(
                stamp=now,
                kind="trial",
                name="start",
                trial_id=self.trial_id,
                values={"profile": self.profile, "scenario": self.scenario, **values},
            )
        )

    def trial_values(self) -> dict[str, Any]:  # profiles add their timings
        return {}

    @action
    def end_trial(self, outcome: str | None = None) -> None:
        if self.trial_id is None:
            return
        outcome = outcome or self.outcome or "done"
        values = {"outcome": outcome, **self.trial_values()}
        self.out.event(
            Event(stamp=self.now(), kind="trial", name="end", trial_id=self.trial_id, values=values)
        )
        self.trials_done.append({"trial_id": self.trial_id, **values})
        self.trial_id = None
        self.trial_start = None
        self.outcome = None

    def mark(self, name: str) -> None:
        """A trial's instant, on the monotonic clock: its timings are spans between marks."""
        self.trial_marks[name] = self.mono()

    def span(self, a: str, b: str) -> float | None:
        if a in self.trial_marks and b in self.trial_marks:
            return round(self.trial_marks[b] - self.trial_marks[a], 3)
        return None

    # -- control loop ---------------------------------------------------------------------------
    def control_tick(self, now: float) -> None:
        """Periodic outputs (thrusters in the auv profile); nothing by default."""
