"""Runs one loaded chart with sismic, on the clock the service is given.

:class:`ChartRuntime` feeds named events to a sismic ``Interpreter`` whose clock reads our
:class:`~cormorant.clock.Clock`, turns every state-changing transition into an ``Event`` message
with its reason and the values that decided it, fires the named timeouts, and answers whether an
operator command was accepted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import sismic.clock
from sismic.interpreter import Interpreter

from cormorant.charts.loader import load_chart
from cormorant.charts.logic import ChartLogic
from cormorant.clock import Clock
from cormorant.msgs.types import Event, StateMsg

log = logging.getLogger("cormorant.charts")


class _SismicClock(sismic.clock.Clock):
    """Sismic reads time from this: our monotonic clock, so ``after()`` would agree with our
    timers (and a wall clock step would move neither)."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock

    @property
    def time(self) -> float:
        return self._clock.monotonic()


@dataclass
class StepOutcome:
    event: str
    transitions: list[tuple[str, str | None]] = field(default_factory=list)
    refusal: str | None = None
    error: str | None = None

    @property
    def changed(self) -> bool:
        return any(t is not None for _, t in self.transitions)

    @property
    def handled(self) -> bool:
        return bool(self.transitions) and self.refusal is None and self.error is None


class ChartRuntime:
    def __init__(self, logic: ChartLogic, clock: Clock, charts_dir: Path | None = None) -> None:
        self.profile = logic.profile
        self.logic = logic
        self.clock = clock
        self.statechart = load_chart(self.profile, charts_dir)
        logic.runtime = self
        self.last_event: str | None = None
        self.since: float = clock.now()
        self.steps = 0
        self._guards = {
            (t.source, t.target, t.event, t.guard): t.guard for t in self.statechart.transitions
        }
        self.interp = Interpreter(
            self.statechart, initial_context=logic.context(), clock=_SismicClock(clock)
        )
        self._run(None)

    # -- configuration ----------------------------------------------------------------------------
    @property
    def configuration(self) -> list[str]:
        return self.interp.configuration

    @property
    def leaf(self) -> str:
        conf = self.interp.configuration
        return conf[-1] if conf else ""

    def timers_left(self) -> dict[str, float]:
        """The pending named timeouts: seconds left, by name (never below zero)."""
        mono = self.clock.monotonic()
        return {n: round(max(0.0, due - mono), 3) for n, due in self.logic.timers.pending().items()}

    def state_msg(self) -> StateMsg:
        return StateMsg(
            stamp=self.clock.now(),
            profile=self.profile,
            active=self.configuration,
            leaf=self.leaf,
            last_event=self.last_event,
            since=self.since,
            trial_id=self.logic.trial_id,
            timers_s=self.timers_left(),
        )

    # -- events -----------------------------------------------------------------------------------
    def send(self, name: str, **data: Any) -> StepOutcome:
        """Send one named event and run the chart to stability."""
        self.logic.refusal = None
        self.interp.queue(name, **data)
        return self._run(name)

    def tick(self) -> list[StepOutcome]:
        """Fire the timeouts whose time has come."""
        return [self.send(n) for n in self.logic.timers.due(self.clock.monotonic())]

    def _run(self, name: str | None) -> StepOutcome:
        out = StepOutcome(event=name or "")
        before = self.leaf
        try:
            steps = self.interp.execute()
        except Exception as exc:  # a bug in a guard or action must not kill the service
            log.exception("chart %s failed on %s", self.profile, name)
            out.error = f"{type(exc).__name__}: {exc}"
            self.logic.publish_event("info", "chart_error", out.error)
            return out
        self.steps += len(steps)
        for macro in steps:
            ev = macro.event.name if macro.event is not None else None
            for t in macro.transitions:
                out.transitions.append((t.source, t.target))
                if t.target is None:
                    continue
                reason, values = self.logic.take_decision()
                if reason is None:
                    reason = f"[{t.guard}]" if t.guard else (ev or "initial")
                self.logic.out.event(
                    Event(
                        stamp=self.clock.now(),
                        kind="transition",
                        name=ev or "",
                        source=macro.exited_states[0] if macro.exited_states else t.source,
                        target=macro.entered_states[-1] if macro.entered_states else t.target,
                        reason=reason,
                        values=_jsonable(values),
                        trial_id=self.logic.trial_id,
                    )
                )
            if not macro.transitions:
                self.logic.take_decision()
        if name is not None:
            self.last_event = name
        if self.leaf != before:
            self.since = self.clock.now()
        out.refusal = self.logic.refusal
        self.logic.reason, self.logic.values = None, {}
        return out


def _jsonable(values: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
        elif isinstance(v, (list, tuple)):
            out[k] = [x if isinstance(x, (str, int, float, bool)) else str(x) for x in v]
        else:
            out[k] = str(v)
    return out
