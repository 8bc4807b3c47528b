"""The pre-trial checklist: is the station ready for the next trial?

Run by an operator from the page (*checklist*) or the terminal (``cormorant selftest``), both
through ``POST /api/checklist``; it runs in the dashboard, which hears every stream, and takes a
few seconds (the clamp check a few more). It checks, in order:

1. **drivers**: every driver the profile watches holds its liveliness token and its stream is
   fresh (within the freshness deadline the charts use);
2. **calibration**: the camera's driver has told its calibration, and it is for the image size
   the camera sends;
3. **pressure tare**: the tactile pipeline reads an empty platform with every channel healthy, an
   aggregate that is valid and an empty-platform offset within ``selftest.tare_max_n``;
4. **disk**: the recorder's disk has room for the planned trials (the largest trial of the index,
   else ``selftest.trial_bytes``, each) and stays above its nearly-full threshold;
5. **clamp** (uaav, when the operator asks for it, holding the control lease): the statechart
   service closes the empty clamp to its closed limit and opens it again (the ``clamp_test``
   command, through the chart like any other: refused with a vehicle, a contact or a load on the
   platform, or a gear in the touchdown zone); the gap the clamp reports on
   ``actuator/clamp/status`` must reach ``clamp.gap_min_m`` and then ``clamp.gap_open_m``, each
   way within ``selftest.clamp_margin`` times its nominal time at full speed (on the service's
   clock).

The result is published as an event (``kind: selftest``), so it is in the event log, and the
recorder keeps it with the trial being recorded or, between trials, with the next one.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, Field

from cormorant.bus import keys as K
from cormorant.charts.profiles import profile_of
from cormorant.clock import Clock
from cormorant.config import ClampConfig
from cormorant.control.clamp import at_closed_limit, at_open_limit
from cormorant.msgs.types import ClampStatus, Event, RecorderStatus, TactileResult

if TYPE_CHECKING:
    from cormorant.dashboard.context import Dashboard

log = logging.getLogger("cormorant.dashboard")
#: the stream that shows each driver talking (thrusters take commands: their token is all)
DRIVER_STREAM = {"stereo": "image", "pressure": "pressure", "clamp": "clamp", "nav": "nav"}


class Check(BaseModel):
    name: str = Field(description="drivers | calibration | tare | disk | clamp")
    ok: bool | None = Field(description="passed, failed, or None: not run (and why in detail)")
    detail: str = Field("", description="what was found, in words")
    values: dict[str, Any] = Field(default_factory=dict, description="the figures it judged")


class ChecklistResult(BaseModel):
    id: str = Field(description="this run's id")
    operator: str = Field(description="who asked")
    profile: str
    started: float = Field(description="when it started, seconds (wall time)")
    finished: float | None = Field(None, description="when it ended, None while it runs")
    running: bool
    ok: bool | None = Field(None, description="every check run passed; None while it runs")
    planned_trials: int
    clamp: bool = Field(description="the clamp check was asked for")
    checks: list[Check] = Field(default_factory=list, description="the checks done so far")


class ChecklistBusy(RuntimeError):
    """A checklist is already running."""


class Checklist:
    """Runs the checklist in a thread; one at a time."""

    def __init__(self, dash: Dashboard) -> None:
        self.dash = dash
        self._lock = threading.Lock()
        self.latest: ChecklistResult | None = None
        self._thread: threading.Thread | None = None
        self._watch: ClampWatch | None = None  # a clamp run under way
        dash.hub.listen(self._heard)

    def result(self) -> ChecklistResult | None:
        with self._lock:
            return None if self.latest is None else self.latest.model_copy(deep=True)

    def start(self, operator: str, planned_trials: int | None, clamp: bool) -> ChecklistResult:
        s = self.dash.settings
        with self._lock:
            if self.latest is not None and self.latest.running:
                raise ChecklistBusy(f"a checklist asked by {self.latest.operator} is running")
            self.latest = ChecklistResult(
                id=uuid.uuid4().hex[:12],
                operator=operator,
                profile=s.sim.profile,
                started=self.dash.door_clock.now(),
                running=True,
                planned_trials=planned_trials or s.selftest.planned_trials,
                clamp=clamp,
            )
            out = self.latest.model_copy(deep=True)
            self._thread = threading.Thread(
                target=self._run, args=(out.id,), name="dashboard-checklist", daemon=True
            )
            self._thread.start()
        return out

    def _add(self, run_id: str, check: Check) -> None:
        with self._lock:
            if self.latest is not None and self.latest.id == run_id:
                self.latest.checks.append(check)

    def _run(self, run_id: str) -> None:
        cur = self.result()
        assert cur is not None
        steps: list[Callable[[], Check]] = [
            self.check_drivers,
            self.check_calibration,
            self.check_tare,
            lambda: self.check_disk(cur.planned_trials),
        ]
        if cur.clamp:
            steps.append(lambda: self.check_clamp(cur.operator))
        time.sleep(self.dash.settings.selftest.listen_s)  # hear every stream for a while first
        for step in steps:
            try:
                check = step()
            except Exception as exc:  # a bug in one check must not hide the others
                log.exception("checklist step failed")
                check = Check(name=getattr(step, "__name__", "check"), ok=False, detail=str(exc))
            self._add(run_id, check)
        with self._lock:
            res = self.latest
            if res is None or res.id != run_id:
                return
            res.running = False
            res.finished = self.dash.door_clock.now()
            res.ok = all(c.ok is not False for c in res.checks)
            final = res.model_copy(deep=True)
        self._publish(final)

    def _publish(self, res: ChecklistResult) -> None:
        failed = [c.name for c in res.checks if c.ok is False]
        why = (
            "pre-trial checklist passed"
            if res.ok
            else f"pre-trial checklist: {', '.join(failed)} failed"
        )
        ev = Event(
            stamp=self.dash.door_clock.now(),
            kind="selftest",
            name="checklist",
            source="dashboard",
            reason=f"{why} (asked by {res.operator})",
            values=res.model_dump(mode="json"),
        )
        try:
            self.dash.bus.publish(K.EVENT, ev)
        except Exception:
            log.exception("checklist result not published")

    # -- the checks ---------------------------------------------------------------------------
    def _watched(self) -> list[str]:
        s = self.dash.settings
        return list(profile_of(s.sim.profile).watched(s))

    def check_drivers(self) -> Check:
        dash = self.dash
        tokens = dash.alive.snapshot()
        ages = dash.hub.ages()
        bad, seen = [], {}
        for d in self._watched():
            tok = tokens.get(d)
            stream = DRIVER_STREAM.get(d)
            age = ages.get(stream) if stream else None
            status = dash.stream_status(stream, age) if stream else None
            seen[d] = {"token": None if tok is None else bool(tok["alive"]), "stream": status}
            if tok is None or not tok["alive"]:
                bad.append(f"{d}: no liveliness token")
            elif stream is not None and status != "live":
                bad.append(f"{d}: its stream is {status}")
        ok = not bad
        detail = "every watched driver alive, its stream fresh" if ok else "; ".join(bad)
        return Check(name="drivers", ok=ok, detail=detail, values=seen)

    def check_calibration(self) -> Check:
        cam = self.dash.camera
        got = self.dash.hub.jpeg(0.0)
        want = {"width": cam["width"], "height": cam["height"]}
        if not cam.get("heard", True):
            detail = "no calibration heard from the camera's driver (sensor/stereo/calibration)"
            return Check(name="calibration", ok=False, detail=detail, values=want)
        if got is None:
            return Check(name="calibration", ok=False, detail="no camera image heard", values=want)
        info = got[2]
        size = {"width": info["width"], "height": info["height"]}
        ok = size == want
        detail = (
            f"calibration for {want['width']}x{want['height']} px, camera sends the same"
            if ok
            else f"calibration for {want['width']}x{want['height']} px, camera sends "
            f"{size['width']}x{size['height']}"
        )
        return Check(
            name="calibration", ok=ok, detail=detail, values={"calibration": want, "image": size}
        )

    def check_tare(self) -> Check:
        item = self.dash.hub.latest("tactile")
        age = self.dash.hub.ages().get("tactile")
        if item is None or self.dash.stream_status("tactile", age) != "live":
            return Check(name="tare", ok=False, detail="no fresh tactile result")
        t: TactileResult = item.msg
        limit = self.dash.settings.selftest.tare_max_n
        vals = {
            "tare_n": round(t.tare_n, 3),
            "total_n": round(t.total_n, 3),
            "state": t.state,
            "channels_ok": list(t.channels_ok),
            "valid": t.valid,
            "tare_max_n": limit,
        }
        bad = []
        if not all(t.channels_ok):
            dead = [str(i + 1) for i, ok in enumerate(t.channels_ok) if not ok]
            bad.append(f"channel {', '.join(dead)} unhealthy")
        if not t.valid:
            bad.append("aggregate not valid")
        if t.state != "empty":
            bad.append(f"platform not empty ({t.state}, {t.total_n:.2f} N)")
        if abs(t.tare_n) > limit:
            bad.append(f"tare {t.tare_n:.2f} N beyond {limit:g} N")
        ok = not bad
        detail = (
            f"empty platform, tare {t.tare_n:.2f} N, 4 channels healthy" if ok else "; ".join(bad)
        )
        return Check(name="tare", ok=ok, detail=detail, values=vals)

    def check_disk(self, planned: int) -> Check:
        item = self.dash.hub.latest("recorder")
        if item is None:
            return Check(name="disk", ok=False, detail="no recorder status heard")
        st: RecorderStatus = item.msg
        per_trial = self.dash.settings.selftest.trial_bytes
        basis = "selftest.trial_bytes"
        try:
            sizes = [t.bytes for t in self.dash.trials.list() if t.end is not None and t.bytes]
        except Exception:
            sizes = []
        if sizes:
            per_trial, basis = max(sizes), "the largest recorded trial"
        need = planned * per_trial + st.low_free_bytes
        ok = st.free_bytes >= need
        gib = 1024**3
        detail = (
            f"{st.free_bytes / gib:.1f} GiB free, {planned} trials of {per_trial / gib:.2f} GiB "
            f"({basis}) and the {st.low_free_bytes / gib:.1f} GiB reserve need {need / gib:.1f} GiB"
        )
        vals = {
            "free_bytes": st.free_bytes,
            "need_bytes": need,
            "trial_bytes": per_trial,
            "planned_trials": planned,
        }
        return Check(name="disk", ok=ok, detail=detail, values=vals)

    def check_clamp(self, operator: str) -> Check:
        dash = self.dash
        s = dash.settings
        if "clamp" not in profile_of(s.sim.profile).devices:
            why = f"the {s.sim.profile} profile has no clamp"
            return Check(name="clamp", ok=None, detail=why)
        from cormorant.dashboard.commands import send_command

        c = s.clamp
        nominal = (c.gap_open_m - c.gap_min_m) / c.speed_max_mps
        limit = nominal * s.selftest.clamp_margin + 1.0
        vals: dict[str, Any] = {
            "nominal_s": round(nominal, 2),
            "limit_s": round(limit, 2),
            "gap_min_m": c.gap_min_m,
            "gap_open_m": c.gap_open_m,
        }
        # the clamp moves: the lease is renewed as for any command (it may have been taken
        # since the run was asked for)
        ok, why = dash.lease.acquire(operator)
        if not ok:
            return Check(name="clamp", ok=False, detail=f"not run: {why}", values=vals)
        watch = ClampWatch(c, dash.clock)
        with self._lock:
            self._watch = watch
        try:
            out = send_command(
                dash.bus, dash.clock, "clamp_test", operator, dash.cfg.command_timeout_s
            )
            if out.status != 200:
                return Check(name="clamp", ok=False, detail=f"refused: {out.reason}", values=vals)
            return self._judge_clamp(watch, nominal, limit, vals)
        finally:
            with self._lock:
                self._watch = None

    def _judge_clamp(
        self, watch: ClampWatch, nominal: float, limit: float, vals: dict[str, Any]
    ) -> Check:
        t0 = watch.started
        for reached, missed in (
            (lambda w: w.closed_at is not None, "did not reach its closed limit"),
            (lambda w: w.opened_at is not None, "did not open again"),
        ):
            ok = watch.wait(reached, limit)
            vals.update(watch.figures())
            if not ok:
                why = watch.stopped or f"the clamp {missed} in {limit:.1f} s"
                return Check(
                    name="clamp", ok=False, detail=f"{why} (gap {watch.last_gap()})", values=vals
                )
        assert watch.closed_at is not None and watch.opened_at is not None
        vals["close_s"] = round(watch.closed_at - t0, 2)
        vals["open_s"] = round(watch.opened_at - watch.closed_at, 2)
        detail = (
            f"closed to {vals['min_gap_m'] * 1000:.0f} mm in {vals['close_s']} s and opened to "
            f"{vals['open_gap_m'] * 1000:.0f} mm in {vals['open_s']} s "
            f"(nominal {nominal:.1f} s each way, at most {limit:.1f} s)"
        )
        return Check(name="clamp", ok=True, detail=detail, values=vals)

    def _heard(self, stream: str, msg: Any) -> None:
        """The hub's listener: while a clamp run watches, every clamp status and event."""
        watch = self._watch
        if watch is None:
            return
        if stream == "clamp":
            watch.status(msg)
        elif stream == "event":
            watch.event(msg)


class ClampWatch:
    """What the clamp said during one clamp run, from every ``actuator/clamp/status`` the
    dashboard hears (not a polled latest value: the jaws rest at their closed limit for only a
    status or two before the chart opens them), and the chart's word if it stopped the test."""

    def __init__(self, cfg: ClampConfig, clock: Clock) -> None:
        self.cfg = cfg
        self.clock = clock
        self.started = clock.monotonic()
        self._cond = threading.Condition()
        self.closed_at: float | None = None  # clock.monotonic() seconds
        self.opened_at: float | None = None
        self.closed_gap_m: float | None = None
        self.open_gap_m: float | None = None
        self.min_gap_m: float | None = None
        self.gap_m: float | None = None
        self.stopped: str | None = None  # the chart's reason, when it ended the test early

    def status(self, st: ClampStatus) -> None:
        with self._cond:
            now = self.clock.monotonic()
            self.gap_m = st.gap_m
            self.min_gap_m = st.gap_m if self.min_gap_m is None else min(self.min_gap_m, st.gap_m)
            if self.closed_at is None and at_closed_limit(st, self.cfg):
                self.closed_at, self.closed_gap_m = now, st.gap_m
            elif (
                self.closed_at is not None
                and self.opened_at is None
                and at_open_limit(st, self.cfg)
            ):
                self.opened_at, self.open_gap_m = now, st.gap_m
            self._cond.notify_all()

    def event(self, ev: Event) -> None:
        """The chart ends a test early with a refusal (load, contact, its timeout) or an
        operator's stop; both say ``clamp test`` first."""
        if not ev.reason.startswith("clamp test") or "refused" in ev.reason:
            return
        if ev.kind == "refusal" or "stopped" in ev.reason:
            with self._cond:
                self.stopped = ev.reason
                self._cond.notify_all()

    def wait(self, reached: Callable[[ClampWatch], bool], seconds: float) -> bool:
        """Until ``reached(self)``, the chart stopping the test, or ``seconds`` (on the
        service's clock) have passed since the last step was reached."""
        since = self.closed_at if self.closed_at is not None else self.started
        with self._cond:
            while not reached(self):
                left = since + seconds - self.clock.monotonic()
                if self.stopped is not None or left <= 0:
                    return False
                self._cond.wait(min(left, 0.2))
            return True

    def last_gap(self) -> str:
        return "never heard" if self.gap_m is None else f"{self.gap_m * 1000:.0f} mm"

    def figures(self) -> dict[str, Any]:
        """The gaps it saw (metres, rounded to 0.1 mm), for the check's values."""
        out: dict[str, Any] = {}
        for name in ("closed_gap_m", "open_gap_m", "min_gap_m"):
            v = getattr(self, name)
            if v is not None:
                out[name] = round(v, 4)
        return out
