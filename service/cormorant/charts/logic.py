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
from typing import TYPE_CHECKING, Any, ClassVar

from cormorant.charts.losses import LossConfirmation
from cormorant.charts.outputs import Outputs
from cormorant.charts.timers import Timers
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.freshness import Change, FreshnessMonitor, deadlines
from cormorant.msgs.types import Event, Message

if TYPE_CHECKING:
    from cormorant.charts.runtime import ChartRuntime

log = logging.getLogger("cormorant.charts")
_counter = itertools.count(1)


class ChartLogic:
    profile = ""
    #: names the chart may call (guards and actions); everything else is hidden from the chart
    exported: tuple[str, ...] = (
        "begin_trial",
        "end_trial",
        "refuse",
        "note",
        "declare_emergency",
        "safe_state",
        "reset_allowed",
        "why_not_reset",
        "start_timer",
        "cancel_timer",
        "operator_release",
        "inputs_fresh",
        "stream_fresh",
        "hold_stale",
        "hold_stale_inputs",
        "hold_lost",
    )
    #: the streams the chart decides on: name -> message type (its key is the type's ``key``);
    #: each is watched for freshness
    consumes: ClassVar[dict[str, type[Message]]] = {}

    def __init__(self, settings: Settings, clock: Clock, outputs: Outputs) -> None:
        self.settings = settings
        self.clock = clock
        self.out = outputs
        self.timers = Timers()
        self.runtime: ChartRuntime | None = None
        self.scenario: str | None = None
        # decision bookkeeping of the current step
        self.reason: str | None = None
        self.values: dict[str, Any] = {}
        self.refusal: str | None = None
        # drivers
        self.watched: list[str] = []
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
        table = deadlines(settings)
        fcfg = settings.freshness
        self.freshness = FreshnessMonitor(
            {s: table[s].deadline_s for s in self.consumes},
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
        return {name: getattr(self, name) for name in self.exported}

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
    def note(self, text: str) -> None:
        self.reason = text

    def refuse(self, reason: str) -> None:
        """Record a refusal (the service replies with it); publish it at most 1 Hz per reason."""
        self.refusal = reason
        now = self.mono()
        if self._last_refusal and self._last_refusal[0] == reason:
            if now - self._last_refusal[1] < 1.0:
                return
        self._last_refusal = (reason, now)
        self.publish_event("refusal", "refusal", reason, **self.values)

    def start_timer(self, name: str, setting: str) -> None:
        """Start the named timeout; its duration is the setting ``setting`` (seconds)."""
        self.timers.start(name, self.mono() + self.duration(setting))

    def duration(self, setting: str) -> float:
        for section in (self.settings.charts, self.settings.control):
            if hasattr(section, setting):
                return float(getattr(section, setting))
        raise KeyError(f"no timeout setting {setting!r}")

    def cancel_timer(self, name: str) -> None:
        self.timers.cancel(name)

    def declare_emergency(self, reason: str) -> None:
        detail = f" ({', '.join(self.lost)})" if self.lost and "liveliness" in reason else ""
        self.emergency_reason = reason + detail
        self.emergency_values = dict(self.values)
        if self.lost:
            self.emergency_values["lost"] = list(self.lost)
        self.reason = self.emergency_reason

    def safe_state(self) -> None:
        """Entry of ``emergency``: the profile's safe actuator state, then say why."""
        why = self.emergency_reason or "emergency"
        self.end_holds("emergency")
        self.actuate_safe(why)
        self.publish_event("emergency", "emergency", why, **self.emergency_values)
        self.end_trial("emergency")

    def actuate_safe(self, why: str) -> None:  # pragma: no cover - profiles override
        raise NotImplementedError

    def reset_allowed(self) -> bool:
        return not self.why_not_reset()

    def why_not_reset(self) -> str:
        down = [
            d
            for d in self.watched
            if (d in self.alive and not self.alive[d]) or d in self.losses.pending
        ]
        return f"cannot reset: {', '.join(down)} still lost" if down else ""

    def operator_release(self) -> None:
        self.by_operator = True
        self.outcome = "operator_release"
        self.trial_marks.setdefault("intent", self.mono())
        self.reason = "operator command"

    # -- freshness and holding --------------------------------------------------------------------
    def stream_fresh(self, stream: str) -> bool:
        """Guard: the stream's last message arrived within its freshness deadline."""
        return self.freshness.fresh(stream, self.mono())

    def not_fresh(self) -> list[str]:
        """The consumed streams not heard within their deadlines."""
        now = self.mono()
        return [s for s in self.consumes if not self.freshness.fresh(s, now)]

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

    def hold_stale(self, stream: str) -> None:
        """Chart action: a stream went stale while the vehicle is held."""
        self.hold_vehicle(stream, f"{stream} stale")

    def hold_stale_inputs(self) -> None:
        """Chart action: hold for every consumed stream that is stale (or never heard)."""
        for stream in self.not_fresh():
            self.hold_stale(stream)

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
