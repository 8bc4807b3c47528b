"""Guards and actions of the ``uaav`` chart (seed 000): vision + touch confirm, then clamp.

Bus messages become chart events here, filtered: every *detected* gear result is a ``gear`` event
(frame rate), tactile results contribute only their detector events (``contact``, ``settled``,
``release_intent``, ``detached``, ``static_load``; the 200 Hz samples are state, not events), and
clamp status becomes ``clamp_reached`` / ``clamp_load`` / ``clamp_opened`` / ``clamp_fault`` edges.

No result is not a negative result: "no gear seen" (T_v while locked) counts only gear results
that arrive without a gear, never a silence of the gear stream (a dead or late gear process).
"""

from __future__ import annotations

import math
from typing import Any

from cormorant.charts.logic import ChartLogic, action, guard
from cormorant.charts.outputs import Outputs
from cormorant.charts.profile import Profile
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.control.clamp import at_open_limit, closure_target_m, feasibility
from cormorant.freshness import Change
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    GearResult,
    OperatorCommand,
    PressureSample,
    TactileResult,
)

_REACH_TOL_M = 0.003


class UaavLogic(ChartLogic):
    def __init__(
        self, settings: Settings, clock: Clock, outputs: Outputs, profile: Profile[UaavLogic]
    ) -> None:
        super().__init__(settings, clock, outputs, profile)
        self.gear: GearResult | None = None
        self.gear_t: float | None = None  # arrival of the last detected gear, monotonic s
        # since when gear results have kept arriving without a gear (monotonic s); None after
        # a silence of the gear stream, which is no evidence either way
        self.no_gear_since: float | None = None
        self.last_negative_t: float | None = None  # the newest result without the gear
        self.negatives = 0  # results without the gear since the last one with it
        self.tactile: TactileResult | None = None
        self.contact_t: float | None = None  # monotonic s
        self.clamp_status: ClampStatus | None = None
        self.phase = "idle"  # idle | fast | slow | holding | opening | open
        self.cmd_gap: float | None = None
        self._seen_moving = False
        self._reached_sent = True
        self._load_sent = False
        self._fault: str | None = None
        self.target_gap_m: float | None = None
        self.baseline_n: float | None = None
        self.detached_flag = False
        self.confirmed = False  # both confirmed since this touchdown began
        #: after a release: the departing gear has not yet left the touchdown zone (and no fresh
        #: contact came), so it is no new landing
        self.awaiting_departure = False
        self._zone_seen_t: float | None = None  # the departing gear last seen in the zone
        #: the last gear result that reported something in the jaws' sweep, and when
        self._obstruction: tuple[GearResult, float] | None = None
        self.closed_without_confirmation = 0  # a safety counter the tests watch; must stay 0

    # -- inputs: messages to filtered chart events ------------------------------------------------
    def on_gear(self, msg: GearResult) -> list[str]:
        now = self.mono()
        if msg.obstructions:
            self._obstruction = (msg, now)
        if self.awaiting_departure and msg.detected:
            if msg.in_touchdown_zone:
                self._zone_seen_t = now
            else:
                self.awaiting_departure = False  # it left the zone
        if not msg.detected:
            if self.no_gear_since is None:
                self.no_gear_since = now
            self.last_negative_t = now
            self.negatives += 1
            if self.active("locked") and self.vision_negative(record=False):
                return ["vision_timeout"]  # the frames themselves have shown no gear for T_v
            return []
        self.gear, self.gear_t = msg, now
        self.no_gear_since = now  # a run without the gear starts after this frame
        self.last_negative_t = None
        self.negatives = 0
        self.clear_hold("vision", "gear seen again")
        return ["gear"]

    def on_freshness(self, change: Change) -> None:
        super().on_freshness(change)
        if change.stream == "gear" and change.stale:
            self.no_gear_since = self.last_negative_t = None
            self.negatives = 0

    def on_tactile(self, msg: TactileResult) -> list[str]:
        self.tactile = msg
        events: list[str] = []
        for ev in msg.events:
            if ev.type == "contact":
                self.contact_t = self.mono()
                self.awaiting_departure = False  # a fresh landing
            elif ev.type == "detached":
                self.contact_t = None
            events.append(ev.type)
        return events

    def on_clamp_status(self, st: ClampStatus) -> list[str]:
        self.clamp_status = st
        events: list[str] = []
        if self.active("starting"):
            events.append("clamp_heard")  # what a (re)started service waits for
        if st.fault and st.fault != self._fault:
            self._fault = st.fault
            self.decide(fault=st.fault, load_n=st.load_n, gap_m=st.gap_m)
            events.append("clamp_fault")
        elif not st.fault:
            if self._fault is not None:
                self.clear_hold("clamp_fault", "clamp fault cleared")
            self._fault = None
        closing = self.phase in ("fast", "slow")
        if closing and st.moving:
            self._seen_moving = True
        if closing and not self._load_sent and st.load_n >= self.settings.clamp.hold_load_n:
            self._load_sent = True
            self.decide(load_n=round(st.load_n, 2), gap_m=round(st.gap_m, 4))
            events.append("clamp_load")
        if closing and not self._reached_sent and not st.moving:
            near = self.cmd_gap is not None and abs(st.gap_m - self.cmd_gap) <= _REACH_TOL_M
            if self._seen_moving or near:
                self._reached_sent = True
                self.decide(gap_m=round(st.gap_m, 4), load_n=round(st.load_n, 2))
                events.append("clamp_reached")
        if self.phase == "opening" and self._is_open(st):
            self.phase = "open"
            events.append("clamp_opened")
        return events

    def _is_open(self, st: ClampStatus) -> bool:
        return at_open_limit(st, self.settings.clamp)

    # -- guards ----------------------------------------------------------------------------------
    def _gear_fresh(self) -> bool:
        return (
            self.gear is not None
            and self.gear_t is not None
            and self.mono() - self.gear_t <= self.settings.charts.vision_confirm_age_s
        )

    @guard
    def gear_in_touchdown_zone(self) -> bool:
        ok = self._gear_fresh() and bool(self.gear and self.gear.in_touchdown_zone)
        self.decide(in_touchdown_zone=ok)
        return ok

    def _feasibility(self) -> tuple[bool, dict[str, Any]]:
        g = self.gear
        if g is None:
            return False, {"feasible": False, "why": "no gear"}
        if g.feasible is not None:
            vals: dict[str, Any] = {"feasible": g.feasible}
            if g.phi_m is not None:
                vals["phi"] = round(g.phi_m, 4)
            if g.theta_max_rad is not None:
                vals["theta_max_deg"] = round(math.degrees(g.theta_max_rad), 1)
            if g.yaw_platform_rad is not None:
                vals["theta_deg"] = round(math.degrees(g.yaw_platform_rad), 1)
            return bool(g.feasible), vals
        if g.center_platform_m is None or g.yaw_platform_rad is None:
            return False, {"feasible": False, "why": "gear pose in the platform frame unknown"}
        f = feasibility(
            g.center_platform_m[0], g.center_platform_m[1], g.yaw_platform_rad, self.settings.clamp
        )
        return f.feasible, {
            "feasible": f.feasible,
            "phi": round(f.phi_m, 4),
            "theta_max_deg": round(math.degrees(f.theta_max_rad), 1),
            "theta_deg": round(math.degrees(g.yaw_platform_rad), 1),
        }

    @guard
    def clamp_feasible(self) -> bool:
        ok, vals = self._feasibility()
        self.decide(**vals)
        return ok

    @guard
    def vision_confirms(self) -> bool:
        return self.gear_in_touchdown_zone() and self.clamp_feasible()

    @guard
    def tactile_confirms(self) -> bool:
        """A contact not yet followed by a detachment, and a load now: the tactile state is of
        a result within its freshness deadline, not the last word of a stopped detector."""
        t = self.tactile
        ok = (
            self.contact_t is not None
            and t is not None
            and t.state != "empty"
            and self.stream_fresh("tactile")
        )
        self.decide(tactile_contact=ok, total_n=round(t.total_n, 2) if t else None)
        return ok

    @guard
    def vision_and_tactile_confirm(self) -> bool:
        v = self.vision_confirms()
        t = self.tactile_confirms()
        if v and t and not self.not_fresh():
            self.confirmed = True
        return v and t

    @guard
    def why_not_confirmed(self) -> str:
        missing = []
        if not self.vision_confirms():
            missing.append("vision (gear feasible in the touchdown zone)")
        if not self.tactile_confirms():
            missing.append("tactile contact")
        stale = self.not_fresh()
        if stale:
            missing.append(f"fresh inputs ({', '.join(stale)} not fresh)")
        return "cannot close without " + " and ".join(missing)

    @guard
    def vision_negative(self, record: bool = True) -> bool:
        """T_v of processed frames without the gear: results kept arriving (no silence of the
        gear stream longer than its deadline) and none saw the gear, from the last frame that
        saw it to the newest one that did not, and there were enough of them
        (``charts.vision_lost_frames``). A silence is not a negative, and neither is the time
        since the last result, nor two results a second apart that span T_v: a dead gear
        process or a slow station holds the vehicle."""
        since, last = self.no_gear_since, self.last_negative_t
        t_v = self.settings.charts.vision_lost_s
        fresh = self.stream_fresh("gear")
        span = None if since is None or last is None else last - since
        enough = self.negatives >= self.settings.charts.vision_lost_frames
        if record:
            self.decide(
                no_gear_s=None if span is None else round(span, 3),
                frames=self.negatives,
                gear_fresh=fresh,
            )
        return fresh and enough and span is not None and span >= t_v - 1e-9

    def _recent_obstruction(self) -> GearResult | None:
        """The last result reporting something in the jaws' sweep, if within ``sweep_clear_s``."""
        if self._obstruction is None:
            return None
        msg, t = self._obstruction
        return msg if self.mono() - t <= self.settings.charts.sweep_clear_s else None

    @guard
    def sweep_clear(self) -> bool:
        """The latest gear result looked at the jaws' sweep, and nothing but the gear has been
        reported in it for ``sweep_clear_s``: the jaws would trap a net strand or a shell."""
        g = self.gear
        ok = g is not None and g.sweep_checked and self._recent_obstruction() is None
        self.decide(sweep_clear=ok)
        return ok

    @guard
    def obstruction_seen(self) -> bool:
        """A gear result reported something in the jaws' sweep within ``sweep_clear_s``."""
        seen = self._recent_obstruction() is not None
        self.decide(obstruction_seen=seen)
        return seen

    @guard
    def why_blocked(self) -> str:
        g = self.gear
        if g is None or not g.sweep_checked:
            return "cannot close: the latest gear result did not look at the jaws' sweep"
        g = self._recent_obstruction()
        if g is None:
            return "the jaws' sweep is clear"
        o = g.obstructions[0]
        x, y, z = (round(1000.0 * v) for v in o.center_platform_m)
        more = f" (and {len(g.obstructions) - 1} more)" if len(g.obstructions) > 1 else ""
        self.decide(
            obstruction=o.kind,
            obstruction_platform_m=[round(v, 4) for v in o.center_platform_m],
            obstructions=len(g.obstructions),
        )
        return (
            f"cannot close: {'a net strand' if o.kind == 'strand' else 'debris'} in the jaws' "
            f"sweep at x {x} mm, y {y} mm, {z} mm above the deck{more}"
        )

    @action
    def await_departure(self) -> None:
        """After a release: the gear still seen in the touchdown zone is the one leaving."""
        self.awaiting_departure = True
        self._zone_seen_t = self.mono()

    @guard
    def zone_left_since_release(self) -> bool:
        """No release waits for its gear to leave: the released gear was seen out of the zone,
        a fresh contact came, or the zone has shown no gear for ``vision_confirm_age_s``."""
        if not self.awaiting_departure:
            return True
        t = self._zone_seen_t
        if t is not None and self.mono() - t <= self.settings.charts.vision_confirm_age_s:
            self.decide(awaiting_departure=True)
            return False
        self.awaiting_departure = False
        return True

    @guard
    def why_not_empty(self) -> str:
        """Why the platform does not count as empty ('' when it does): a clamp test needs the
        tactile pipeline to read an empty platform now, and no gear seen in the touchdown zone."""
        t = self.tactile
        if t is None or not self.stream_fresh("tactile"):
            return "clamp test refused: no fresh tactile result says the platform is empty"
        if t.state != "empty" or self.contact_t is not None:
            return f"clamp test refused: the platform is not empty (tactile {t.state})"
        if self._gear_fresh() and self.gear is not None and self.gear.in_touchdown_zone:
            return "clamp test refused: a gear is in the touchdown zone"
        return ""

    @guard
    def platform_empty(self) -> bool:
        why = self.why_not_empty()
        self.decide(platform_empty=not why)
        return not why

    @guard
    def clamp_closed(self) -> bool:
        """Guard (starting): the jaws are not at their open limit, so a vehicle may be held."""
        st = self.clamp_status
        closed = st is not None and not self._is_open(st)
        self.decide(
            gap_m=None if st is None else round(st.gap_m, 4), load_n=st.load_n if st else None
        )
        return closed

    @guard
    def in_fast_phase(self) -> bool:
        return self.phase == "fast"

    @guard
    def detached_seen(self) -> bool:
        return self.detached_flag

    # -- actions ---------------------------------------------------------------------------------
    def _send(self, action: str, source: str = "service", reason: str = "", **kw: Any) -> None:
        if action in ("close", "move") and not self._closing_allowed():
            # defence in depth: the chart's guards already demand both confirmations
            self.closed_without_confirmation += 1
            self.publish_event("refusal", "clamp_close", "close blocked: not confirmed")
            return
        self.cmd_gap = kw.get("target_gap_m")
        self._seen_moving = False
        self._reached_sent = action not in ("close", "move")
        self._load_sent = False
        self.out.clamp(
            ClampCmd(stamp=self.now(), action=action, source=source, reason=reason, **kw)
        )

    def _closing_allowed(self) -> bool:
        # entry actions run before sismic adds the state, so check the parent: only docking
        # closes on a vehicle, and the clamp test on an empty platform (checked on entering it)
        return (self.active("docking") and self.confirmed) or self.active("clamp_test")

    @action
    def refuse_infeasible(self) -> None:
        vals = self._feasibility()[1]
        self.decide(**vals)
        self.outcome = self.outcome or "refused"
        why = vals.get("why") or "clamp infeasible (eqs 1-3)"
        if "phi" in vals:
            why = f"clamp infeasible: Phi = {vals['phi']:.4f} > 0 (eqs 1-3)"
        self.refuse(why)

    @action
    def ensure_open(self) -> None:
        st = self.clamp_status
        if st is not None and self._is_open(st) and not st.moving:
            return
        if self.phase in ("opening", "open"):
            return
        self.phase = "opening"
        self._send("open", reason="clamp to the open limit, ready for a landing")

    @action
    def plan_closure(self) -> None:
        self.confirmed = False
        g = self.gear
        if g is None:
            return
        if g.target_gap_m is not None:
            target = g.target_gap_m
        elif g.spacing_m is not None:
            target = closure_target_m(
                g.spacing_m, self.settings.charts.skid_diameter_m, self.settings.clamp
            )
        else:
            target = self.settings.clamp.gap_min_m
        c = self.settings.clamp
        self.target_gap_m = min(c.gap_open_m, max(c.gap_min_m, target))
        self.decide(target_gap_m=round(self.target_gap_m, 4), spacing_m=g.spacing_m)

    @action
    def close_fast(self) -> None:
        """Fast to target + margin (still clear of the skids), then :meth:`close_gradually`."""
        if "contact" not in self.trial_marks:
            self.trial_marks["contact"] = (
                self.contact_t if self.contact_t is not None else self.mono()
            )
        if self.target_gap_m is None:
            self.plan_closure()
        target = (
            self.target_gap_m if self.target_gap_m is not None else self.settings.clamp.gap_min_m
        )
        pre = target + self.settings.charts.preclose_margin_m
        st = self.clamp_status
        if st is not None and st.gap_m - pre <= _REACH_TOL_M:
            self.close_gradually()
            return
        self.phase = "fast"
        c = self.settings.clamp
        self._send(
            "close",
            reason="vision and tactile confirm: closing to the constriction",
            target_gap_m=pre,
            speed_mps=c.speed_max_mps,
            max_load_n=c.hold_load_n,
        )

    @action
    def close_gradually(self) -> None:
        c = self.settings.clamp
        target = self.target_gap_m if self.target_gap_m is not None else c.gap_min_m
        self.phase = "slow"
        self._send(
            "close",
            reason="closing gradually to the computed constriction",
            target_gap_m=target,
            speed_mps=c.close_speed_mps,
            max_load_n=c.hold_load_n,
        )

    @action
    def stop_clamp(self, reason: str) -> None:
        if not self.active("clamping"):
            self.confirmed = False
        self.phase = "holding"
        self.reason = reason
        self._send("stop", reason=reason)

    @action
    def take_baseline(self) -> None:
        """Locked: the baseline B of eq 11 is the tactile detector's, else the load now."""
        self.phase = "holding"
        self.mark("locked")
        t = self.tactile
        self.baseline_n = t.baseline_n if t and t.baseline_n else (t.total_n if t else None)
        self.outcome = "locked"
        self.decide(baseline_n=self.baseline_n, target_gap_m=self.target_gap_m)

    @action
    def hold_vision(self) -> None:
        """Locked, T_v without a detected gear but not of processed frames: hold, say why, and
        look again when the frames arriving now would make T_v."""
        now = self.mono()
        t_v = self.settings.charts.vision_lost_s
        since = self.no_gear_since
        age = self.freshness.age("gear", now)
        if since is None:
            heard = "no gear results" if age is None else f"no gear result for {age:.1f} s"
            why = f"vision: {heard} (a silence is not a negative result)"
        else:
            why = (
                f"vision: gear results without the gear for only {now - since:.1f} s"
                f" ({self.negatives} of them)"
            )
        self.hold_vehicle("vision", why)
        due = since + t_v if since is not None and since + t_v > now else now + t_v
        self.timers.start("vision_timeout", due)

    @action
    def resume_hold(self) -> None:
        """Starting with the jaws closed (the service restarted while a vehicle was held, or
        while the jaws were closing): hold as locked does, in a trial of its own, and say so.
        The vehicle is released as from any hold: its release intent (the tactile detector kept
        its baseline if only the service restarted), an operator, or T_v without the gear."""
        self.begin_trial(resumed=True)
        self.reason = "the service started with the clamp closed: holding, not opening"
        self.hold_vehicle(
            "restart", "the service (re)started with the clamp closed: a vehicle may be held"
        )

    @action
    def hold_fault(self) -> None:
        """Locked: the clamp reports a fault; the jaws stay as they are."""
        self.hold_vehicle("clamp_fault", f"clamp fault {self._fault or '?'}")

    @action
    def hold_closing(self) -> None:
        """Clamping, its timeout passed with the clamp status stale: the last close command
        stands (the driver runs it to its target or load limit); the jaws are not opened on
        a status nobody hears. Looked at again after another clamp timeout."""
        self.hold_vehicle("clamp", "clamp status stale while closing: the last command stands")
        self.start_timer("clamp_timeout", "clamp_timeout_s")

    @action
    def close_for_test(self) -> None:
        """Clamp test: close to the closed limit at full speed, stopping at the holding load
        (anything between the jaws stops them, and the chart opens them again)."""
        c = self.settings.clamp
        self.phase = "slow"
        self.reason = "clamp test: closing to the closed limit"
        self._send(
            "close",
            source="operator",
            reason="clamp test: closing to the closed limit",
            target_gap_m=c.gap_min_m,
            speed_mps=c.speed_max_mps,
            max_load_n=c.hold_load_n,
        )

    @action
    def open_after_test(self) -> None:
        self.phase = "opening"
        self._send(
            "open",
            source="operator",
            reason="clamp test: opening to the open limit",
            speed_mps=self.settings.clamp.speed_max_mps,
        )

    @action
    def note_release_intent(self) -> None:
        self.mark("intent")
        self.outcome = "released"
        self.reason = "release intent (sustained downward thrust)"

    @action
    def open_fast(self) -> None:
        self.confirmed = False
        self.end_holds("released, the clamp opens")
        self.phase = "opening"
        src = "operator" if self.by_operator else "service"
        self._send(
            "open",
            source=src,
            reason="release: opening fast",
            speed_mps=self.settings.clamp.speed_max_mps,
        )

    @action
    def note_detached(self) -> None:
        self.detached_flag = True
        self.trial_marks.setdefault("detached", self.mono())

    def actuate_safe(self, why: str) -> None:
        self.confirmed = False
        self.phase = "opening"
        self._send(
            "open", source="emergency", reason=why, speed_mps=self.settings.clamp.speed_max_mps
        )

    @action
    def begin_trial(self, **values: object) -> None:
        if self.trial_id is None:
            self.detached_flag = False
            self.target_gap_m = None
            self.baseline_n = None
        super().begin_trial(**values)

    def trial_values(self) -> dict[str, Any]:
        return {
            "clamp_time_s": self.span("contact", "locked"),
            "release_time_s": self.span("intent", "detached"),
            "docking_time_s": self.span("contact", "locked"),
            "baseline_n": self.baseline_n,
            "target_gap_m": self.target_gap_m,
        }

    def operator_command(self, cmd: OperatorCommand) -> None:
        """A ``close`` may carry the operator's closure target: taken, never below the computed
        constriction (no over-squeeze)."""
        if cmd.command != "close" or cmd.target_gap_m is None:
            return
        floor = (
            self.target_gap_m if self.target_gap_m is not None else self.settings.clamp.gap_min_m
        )
        self.target_gap_m = min(self.settings.clamp.gap_open_m, max(floor, cmd.target_gap_m))


#: the clamp platform: gear and tactile results confirm, the clamp closes and opens. The pressure
#: samples count by their arrival only (the tactile results are what the chart decides on).
UAAV: Profile[UaavLogic] = Profile(
    name="uaav",
    logic=UaavLogic,
    streams={
        "pressure": PressureSample,
        "tactile": TactileResult,
        "clamp": ClampStatus,
        "gear": GearResult,
    },
    inputs={
        GearResult: UaavLogic.on_gear,
        TactileResult: UaavLogic.on_tactile,
        ClampStatus: UaavLogic.on_clamp_status,
    },
    watched=lambda s: s.charts.watched_uaav,
    devices=("stereo", "pressure", "clamp"),
    perception=("tactile", "gear"),
    scenario="uaav-nominal",
    vision="gear",
    camera_mount="up",
)
