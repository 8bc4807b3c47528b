"""The decision core of the service, without the bus: messages in, chart, outputs out.

:class:`ChartService` is what ``ServiceNode`` runs on the bus and what the in-process scenario
runner drives on a virtual clock, so both exercise exactly the same code. It is thread-safe (one
lock): bus callbacks, the tick thread and operator queries may call it concurrently.

Every message of a stream the profile consumes is noted on arrival (monotonic clock); each tick
checks the freshness deadlines, and a stream silent past its deadline becomes a ``sensor_stale``
event (published, and sent to the chart with the stream's name), its return a ``sensor_fresh``.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from cormorant.charts.logic import ChartLogic
from cormorant.charts.outputs import Outputs
from cormorant.charts.profiles import profile_of
from cormorant.charts.runtime import ChartRuntime, StepOutcome
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.freshness import Change
from cormorant.msgs.types import CommandReply, Message, OperatorCommand


class ChartService:
    def __init__(
        self,
        settings: Settings,
        clock: Clock,
        outputs: Outputs,
        profile: str = "uaav",
        scenario: str | None = None,
        charts_dir: Path | None = None,
    ) -> None:
        self.settings = settings
        self.clock = clock
        self.out = outputs
        self.profile = profile
        #: the profile's declaration: its streams, input handlers, control tick
        self.spec = profile_of(profile)
        self._lock = threading.RLock()
        self.logic: ChartLogic = self.spec.make(settings, clock, outputs)
        self.logic.scenario = scenario
        self._stream_of = self.spec.stream_of()
        self._handlers = self.spec.handlers(self.logic)
        period = self.spec.control_period_s
        self._control_period_s = None if period is None else period(settings)
        with self._lock:
            self.runtime = ChartRuntime(self.logic, clock, charts_dir or settings.charts.charts_dir)
        self._last_state_t = float("-inf")
        self._last_leaf: str | None = None
        self._last_timers: tuple[str, ...] = ()
        self._next_control = clock.monotonic()
        self.events_sent = 0
        self.publish_state(force=True)

    # -- inputs ------------------------------------------------------------------------------------
    def handle(self, msg: Message) -> list[StepOutcome]:
        """One bus message: note its arrival, update the logic's view, send the chart events it
        implies."""
        with self._lock:
            outs: list[StepOutcome] = []
            stream = self._stream_of.get(type(msg))
            if stream is not None:
                back = self.logic.freshness.note(stream, self.clock.monotonic())
                step = None if back is None else self._freshness(back)
                if step is not None:
                    outs.append(step)
            handler = self._handlers.get(type(msg))
            if handler is None:  # only its arrival counts (the 200 Hz pressure samples)
                return outs
            outs += [self._send(n) for n in handler(msg)]
            self.tick()
            return outs

    def send(self, name: str) -> StepOutcome:
        """Send a raw chart event (tests and tools)."""
        with self._lock:
            return self._send(name)

    def _send(self, name: str, **data: object) -> StepOutcome:
        self.events_sent += 1
        out = self.runtime.send(name, **data)
        self.publish_state()
        return out

    def _freshness(self, change: Change) -> StepOutcome | None:
        """A stream went stale or came back: say so on the event key, then tell the chart.

        A stream never heard (stale after the start-up grace, and its first message) is
        reported but is no chart event: every state that reacts to staleness is entered only
        with all its inputs fresh, so none can depend on a stream never heard."""
        lg = self.logic
        lg.publish_event(
            "fault",
            change.name,
            change.reason,
            stream=change.stream,
            key=self.spec.streams[change.stream].key,
            age_s=None if change.age_s is None else round(change.age_s, 3),
            deadline_s=change.deadline_s,
        )
        lg.on_freshness(change)
        if change.age_s is None:
            return None
        return self._send(change.name, stream=change.stream)

    def liveliness(self, driver: str, alive: bool) -> StepOutcome | None:
        """A liveliness token came or went, as the bus's watcher says: a return counts at once,
        a loss once confirmed by the ticks (:mod:`cormorant.charts.losses`)."""
        with self._lock:
            losses = self.logic.losses
            if alive:
                if losses.back(driver):
                    self.logic.publish_event(
                        "info",
                        "driver_loss_unconfirmed",
                        f"liveliness of {driver} went and came back before it was confirmed",
                        driver=driver,
                    )
                return self.driver_alive(driver, True)
            if losses.confirm_s <= 0:
                return self.driver_alive(driver, False)
            losses.lost(driver, self.clock.monotonic())
            return None

    def driver_alive(self, driver: str, alive: bool) -> StepOutcome | None:
        """A driver is alive, or confirmed lost (the in-process runner's losses are real)."""
        with self._lock:
            if self.logic.driver_alive(driver, alive):
                self.logic.publish_event(
                    "info", "driver_lost", f"liveliness of {driver} lost", driver=driver
                )
                return self._send("driver_lost")
            return None

    def command(self, cmd: OperatorCommand) -> CommandReply:
        """An operator command, through the chart: accepted, or refused with the reason."""
        with self._lock:
            lg = self.logic
            lg.publish_event(
                "operator",
                cmd.command,
                f"operator command from {cmd.operator}",
                operator=cmd.operator,
                request_id=cmd.request_id,
                target_gap_m=cmd.target_gap_m,
            )
            lg.operator_command(cmd)
            before = self.runtime.leaf
            out = self._send(f"op_{cmd.command}")
            if out.error:
                accepted, reason = False, f"chart error: {out.error}"
            elif out.refusal:
                accepted, reason = False, out.refusal
            elif not out.transitions:
                accepted = False
                reason = f"{cmd.command!r} is not allowed in {before}"
                lg.publish_event("refusal", cmd.command, reason, operator=cmd.operator)
            else:
                accepted, reason = True, f"{before} -> {self.runtime.leaf}"
            return CommandReply(
                stamp=self.clock.now(),
                accepted=accepted,
                reason=reason,
                state=self.runtime.leaf,
                request_id=cmd.request_id,
            )

    # -- time --------------------------------------------------------------------------------------
    def tick(self) -> None:
        """Check the freshness deadlines, fire due timeouts, run the control loop at its rate,
        republish the state at 1 Hz."""
        with self._lock:
            now, mono = self.clock.now(), self.clock.monotonic()
            for change in self.logic.freshness.check(mono):
                self._freshness(change)
            for name in self.logic.timers.due(mono):
                self._send(name)
            for driver in self.logic.losses.due(mono):
                self.driver_alive(driver, False)
            period = self._control_period_s
            if period is not None and mono >= self._next_control:
                self.logic.control_tick(now)
                self._next_control = max(self._next_control + period, mono - period)
            self.publish_state()

    def publish_state(self, force: bool = False) -> None:
        """On a change of the leaf or of the pending timeouts, and every ``state_period_s``."""
        now = self.clock.monotonic()
        leaf = self.runtime.leaf
        timers = tuple(sorted(self.logic.timers.pending()))
        if (
            force
            or leaf != self._last_leaf
            or timers != self._last_timers
            or now - self._last_state_t >= (self.settings.charts.state_period_s)
        ):
            self._last_leaf = leaf
            self._last_timers = timers
            self._last_state_t = now
            self.out.state(self.runtime.state_msg())

    # -- views -------------------------------------------------------------------------------------
    @property
    def leaf(self) -> str:
        return self.runtime.leaf

    def leaf_and_timers(self) -> tuple[str, dict[str, float]]:
        """The leaf state and the pending timeouts (seconds left), read together."""
        with self._lock:
            return self.runtime.leaf, self.runtime.timers_left()

    @property
    def configuration(self) -> list[str]:
        return self.runtime.configuration

    def info(self) -> dict[str, Any]:
        with self._lock:
            return {
                "profile": self.profile,
                "active": self.configuration,
                "trial_id": self.logic.trial_id,
                "trials": list(self.logic.trials_done),
                "timers": self.logic.timers.pending(),
                "freshness": self.logic.freshness.snapshot(self.clock.monotonic()),
                "holding": dict(self.logic.holds),
            }


__all__ = ["ChartService"]
