"""One whole trial in-process on a virtual clock: world, driver twins, perception, chart.

``run_trial(profile, scenario)`` steps the simulated world at ``drivers.station_dt_s``, samples
each sensor at its driver rate through the same simulated twins the station uses, runs the real
perception functions (tactile detector in batches, gear pipeline or RM-GA on rendered pairs at the
runner's vision rate), feeds :class:`ChartService` exactly as the bus would, and sends its
actuator commands back into the world. Nothing waits on the wall clock, so a run is deterministic
for a seed and as fast as the perception allows.

Vision is decimated (``vision_rate_hz``, default 5 Hz for the gear, 10 Hz for the marker, a fixed
RM-GA generation budget per frame): the chart just gets fewer results, nothing is interpolated.
``vision="truth"`` replaces the image pipeline by the simulator's ground truth (gear pose with the
same feasibility and closure computations, marker pose): a chart-only run, labelled as such in the
summary, for when the question is the decision logic rather than perception.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cormorant.charts.outputs import ListOutputs
from cormorant.charts.service import ChartService
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.types import (
    ClampCmd,
    Event,
    GearResult,
    MarkerResult,
    NavReset,
    Obstruction,
    StateMsg,
    TactileResult,
    ThrusterCmd,
)


@dataclass
class TrialSummary:
    profile: str
    scenario: str
    seed: int
    vision: str
    outcome: str = "unfinished"
    trials: list[dict[str, Any]] = field(default_factory=list)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    refusals: list[dict[str, Any]] = field(default_factory=list)
    emergencies: list[dict[str, Any]] = field(default_factory=list)
    #: stale / fresh streams (kind fault) and the vehicle held for them (kind alarm)
    alarms: list[dict[str, Any]] = field(default_factory=list)
    clamp_time_s: float | None = None
    release_time_s: float | None = None
    docking_time_s: float | None = None
    docking_times_s: list[float] = field(default_factory=list)
    dockings: int = 0
    ins_error_before_m: float | None = None
    ins_error_after_m: float | None = None
    ins_errors: list[dict[str, Any]] = field(default_factory=list)
    closes_without_confirmation: int = 0
    clamp_commands: list[dict[str, Any]] = field(default_factory=list)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    vision_frames: int = 0
    errors: list[str] = field(default_factory=list)
    faults: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class _WorldOutputs(ListOutputs):
    """Chart outputs: kept, and the actuator ones sent into the simulated devices."""

    def __init__(self, runner: TrialRunner) -> None:
        super().__init__(keep_thrusters=False)
        self.runner = runner

    def clamp(self, cmd: ClampCmd) -> None:
        super().clamp(cmd)
        self.runner.clamp_dev.command(cmd)

    def thrusters(self, cmd: ThrusterCmd) -> None:
        super().thrusters(cmd)
        self.runner.world.thruster_command(cmd)

    def nav_reset(self, msg: NavReset) -> None:
        super().nav_reset(msg)
        self.runner.ins_reset(msg)

    def event(self, ev: Event) -> None:
        super().event(ev)
        self.runner.on_event(ev)

    def state(self, st: StateMsg) -> None:  # only the changes matter here
        if not self.states or self.states[-1].leaf != st.leaf:
            super().state(st)


class TrialRunner:
    def __init__(
        self,
        profile: str,
        scenario: str,
        seed: int = 1,
        settings: Settings | None = None,
        vision: str = "pipeline",
        vision_rate_hz: float | None = None,
        dockings: int | None = None,
        duration_s: float | None = None,
        world_overrides: dict[str, Any] | None = None,
    ) -> None:
        from cormorant.drivers.clamp import SimClamp
        from cormorant.drivers.pressure import SimPressureArray
        from cormorant.sim import make_world
        from cormorant.sim.scenarios import load_scenario

        self.settings = s = settings or Settings()
        if vision not in ("pipeline", "truth"):
            raise ValueError("vision must be 'pipeline' or 'truth'")
        self.profile, self.scenario, self.seed, self.vision = profile, scenario, seed, vision
        self.spec = load_scenario(scenario, [s.sim.scenarios_dir], **(world_overrides or {}))
        if self.spec.profile != profile:
            raise ValueError(
                f"scenario {scenario!r} is a {self.spec.profile} scenario, not {profile}"
            )
        self.world = make_world(self.spec, seed, s)
        self.clock = VirtualClock(0.0)
        self.dt = s.drivers.station_dt_s
        self.duration_s = duration_s if duration_s is not None else self.spec.duration_s
        self.dockings_wanted = dockings
        self.clamp_dev = SimClamp(self.world, s.clamp, self.clock)
        self.pressure_dev = SimPressureArray(self.world, s.drivers.pressure_rate_hz, self.clock)
        self.out = _WorldOutputs(self)
        self.faults = sorted(
            ({"t_s": f.t_s, "device": f.device, "kind": f.kind} for f in self.spec.faults),
            key=lambda f: f["t_s"],
        )
        self.dead: set[str] = set()
        self._lost_pending: list[tuple[float, str]] = []
        self.summary = TrialSummary(
            profile, scenario, seed, vision
        )  # before the chart's first step
        self.svc = ChartService(s, self.clock, self.out, profile, scenario=scenario)
        for d in self.svc.logic.watched:
            self.svc.driver_alive(d, True)
        self.gear: Any = None  # the gear pipeline (uaav with vision "pipeline"), closed at the end
        if profile == "uaav":
            default_rate = 5.0
            self._setup_uaav()
        else:
            default_rate = 10.0
            self._setup_auv()
        self.vision_rate_hz = vision_rate_hz or default_rate
        self._trials_ended = 0
        self.ins_errors: list[dict[str, Any]] = []
        self._ins_after_at: float | None = None

    # -- perception set-up ------------------------------------------------------------------------
    def _setup_uaav(self) -> None:
        from cormorant.perception.tactile import TactileDetector

        s = self.settings
        self.tactile = TactileDetector(s.tactile)
        self._locked_told: bool | None = None
        if self.vision == "pipeline":
            from cormorant.perception.gear.pipeline import GearPipeline

            self.gear = GearPipeline(self.world.calibration, s.gear, s.clamp)

    def _setup_auv(self) -> None:
        self.marker_tracker = None
        if self.vision == "pipeline":
            from cormorant.camera.marker_model import load_marker_model
            from cormorant.perception.marker.fitness import HueGates, StereoGeometry
            from cormorant.perception.marker.rmga import RMGA

            s = self.settings
            cfg = s.marker
            if cfg.generations_per_frame is None:
                cfg = cfg.model_copy(update={"generations_per_frame": 12})
            self.marker_model = load_marker_model(getattr(self.spec.auv, "marker", cfg.model))
            self.marker_geom = StereoGeometry(self.world.calibration)
            self.marker_gates = HueGates(cfg.min_saturation, cfg.min_value)
            self.marker_tracker = RMGA(self.marker_model, self.marker_geom, cfg, clock=self.clock)

    # -- the INS reset, measured against the simulator's truth ------------------------------------
    def ins_reset(self, msg: NavReset) -> None:
        before = self.world.truth().ins_error_m
        self.world.nav_reset(msg)
        self.ins_errors.append(
            {"t": round(self.clock.now(), 3), "before_m": before, "after_m": None}
        )
        # right after the reset (one nav period): what the reset left, not the drift since
        self._ins_after_at = self.clock.now() + 1.0 / self.settings.drivers.nav_rate_hz

    def _measure_ins_after(self, now: float) -> None:
        if self._ins_after_at is not None and now >= self._ins_after_at:
            self._ins_after_at = None
            self.ins_errors[-1]["after_m"] = self.world.truth().ins_error_m

    # -- events from the chart --------------------------------------------------------------------
    def on_event(self, ev: Event) -> None:
        t = round(self.clock.now(), 3)
        if ev.kind == "transition":
            self.summary.transitions.append(
                {
                    "t": t,
                    "event": ev.name,
                    "source": ev.source,
                    "target": ev.target,
                    "reason": ev.reason,
                }
            )
        elif ev.kind == "refusal":
            self.summary.refusals.append({"t": t, "reason": ev.reason, "values": ev.values})
        elif ev.kind == "emergency":
            self.summary.emergencies.append({"t": t, "reason": ev.reason})
        elif ev.kind in ("fault", "alarm"):
            self.summary.alarms.append(
                {"t": t, "kind": ev.kind, "name": ev.name, "reason": ev.reason, "values": ev.values}
            )
        elif ev.kind == "info" and ev.name == "chart_error":
            self.summary.errors.append(ev.reason)
        elif ev.kind == "trial" and ev.name == "end":
            self._trials_ended += 1

    # -- the loop ----------------------------------------------------------------------------------
    def done(self) -> bool:
        lg = self.svc.logic
        if self.profile == "uaav":
            return self._trials_ended >= 1 and self.svc.leaf in ("approach", "emergency")
        if self.svc.leaf == "emergency" and self._trials_ended >= 1:
            return True
        wanted = self.dockings_wanted or getattr(self.spec.auv, "dockings", 1) or 1
        return lg.dockings >= wanted and self.svc.leaf not in ("locked",)

    def run(self, on_time: Callable[[float], None] | None = None) -> TrialSummary:
        """The whole trial; ``on_time(t)`` hears the world's time (seconds) after each step
        (a progress bar's)."""
        wall0 = time.perf_counter()
        s = self.settings
        press_period = 1.0 / s.tactile.publish_rate_hz
        clamp_period = 1.0 / s.drivers.clamp_status_rate_hz
        nav_period = 1.0 / s.drivers.nav_rate_hz
        vision_period = 1.0 / self.vision_rate_hz
        next_press = press_period
        next_clamp = 0.0
        next_nav = 0.0
        next_vision = 0.0
        try:
            while self.world.t < self.duration_s:
                self.world.step(self.dt)
                self.clock.advance(self.dt)
                now = self.clock.now()
                self._apply_faults(now)
                if now >= next_clamp:
                    next_clamp += clamp_period
                    if "clamp" not in self.dead:
                        self.svc.handle(self.clamp_dev.status())
                if self.profile == "uaav":
                    if now >= next_press:
                        next_press += press_period
                        self._pressure(now)
                    self._tell_lock()
                else:
                    self._measure_ins_after(now)
                    if now >= next_nav:
                        next_nav += nav_period
                        if "nav" not in self.dead:
                            self.svc.handle(self.world.nav_pose())
                if now >= next_vision:
                    next_vision += vision_period
                    if "stereo" not in self.dead:
                        self._vision(now)
                self.svc.tick()
                if on_time is not None:
                    on_time(self.world.t)
                if self.done():
                    break
        except Exception as exc:  # the summary reports it; a CLI never shows a traceback
            self.summary.errors.append(f"{type(exc).__name__}: {exc}")
        finally:
            if self.gear is not None:
                self.gear.close()
        self.summary.wall_time_s = round(time.perf_counter() - wall0, 3)
        self.summary.sim_time_s = round(self.world.t, 3)
        return self._summarise()

    def _apply_faults(self, now: float) -> None:
        while self.faults and self.faults[0]["t_s"] <= self.world.t + 1e-9:
            f = self.faults.pop(0)
            self.summary.faults.append({"t": round(now, 3), **f})
            dev, kind = f["device"], f["kind"]
            if kind == "stop":
                self.dead.add(dev)
                # the token goes with the process: the watcher reports it after the lease
                self._lost_pending.append((now + self.settings.bus.liveliness_timeout_s, dev))
            elif kind == "stall" and dev == "clamp":
                self.clamp_dev.guard.fault = "stall"
                self.world.clamp_command(
                    ClampCmd(stamp=now, action="stop", source="driver", reason="stall")
                )
        for due, dev in list(self._lost_pending):
            if now >= due:
                self._lost_pending.remove((due, dev))
                self.svc.driver_alive(dev, False)

    def _pressure(self, now: float) -> None:
        samples = self.pressure_dev.read()
        if "pressure" in self.dead or not samples:
            return
        self.svc.handle(samples[-1])  # the service notes the stream's arrival (freshness)
        t = np.array([p.stamp for p in samples])
        f = np.array([p.forces_n for p in samples])
        events = self.tactile.feed(t, f)
        snap = self.tactile.snapshot
        msg = TactileResult(
            stamp=now,
            state=snap.state,
            total_n=float(snap.total_n),
            eta=float(snap.eta),
            baseline_n=snap.baseline_n,
            threshold=self.settings.tactile.theta,
            mu_ref_n=float(snap.mu_ref_n),
            mu_det_n=float(snap.mu_det_n),
            channels_ok=snap.channels_ok,
            events=events,
        )
        self.svc.handle(msg)

    def _tell_lock(self) -> None:
        locked = self.svc.leaf == "locked"
        if locked != self._locked_told:
            self._locked_told = locked
            self.tactile.set_locked(locked)

    def _vision(self, now: float) -> None:
        self.summary.vision_frames += 1
        if self.profile == "uaav":
            self.svc.handle(self._gear_result(now))
        else:
            self.svc.handle(self._marker_result(now))

    def _gear_result(self, now: float) -> GearResult:
        if self.gear is not None:
            left, right = self.world.render_stereo()
            self.gear.set_jaw_gap(self.world.clamp_status().gap_m)  # as the node hears it
            res = self.gear.process(left, right, now).result
            res.stamp = now
            return res
        cal = self.world.calibration
        return gear_from_truth(self.world.truth(), self.settings, now, cal.platform_T_camera)

    def _marker_result(self, now: float) -> MarkerResult:
        if self.marker_tracker is not None:
            from cormorant.perception.marker.fitness import prepare_frame
            from cormorant.perception.marker.node import estimate_to_result

            left, right = self.world.render_stereo()
            frame = prepare_frame(
                left, right, self.marker_geom, self.marker_model, self.marker_gates, now
            )
            est = self.marker_tracker.track(frame)
            return estimate_to_result(est, now, now)
        tr = self.world.truth()
        if tr.marker_position_m is None or tr.marker_quaternion_xyzw is None:
            return MarkerResult(stamp=now, detected=False, fitness=0.0)
        return MarkerResult(
            stamp=now,
            detected=True,
            fitness=0.8,
            position_m=tr.marker_position_m,
            quaternion_xyzw=tr.marker_quaternion_xyzw,
            frame_stamp=now,
        )

    def _summarise(self) -> TrialSummary:
        sm, lg = self.summary, self.svc.logic
        if lg.trial_id is not None and (lg.trial_marks or not lg.trials_done or lg.outcome):
            lg.end_trial(lg.outcome or "unfinished")  # ended mid-trial: close it with what we know
        sm.trials = [dict(t) for t in lg.trials_done]
        sm.closes_without_confirmation = getattr(lg, "closed_without_confirmation", 0)
        sm.clamp_commands = [
            {
                "t": round(c.stamp, 3),
                "action": c.action,
                "target_gap_m": c.target_gap_m,
                "source": c.source,
                "reason": c.reason,
            }
            for c in self.out.clamps
        ]
        first = sm.trials[0] if sm.trials else {}
        sm.outcome = first.get("outcome", "unfinished")
        sm.clamp_time_s = first.get("clamp_time_s")
        sm.release_time_s = first.get("release_time_s")
        if self.profile == "auv":
            docked = [t for t in sm.trials if t.get("outcome") == "docked"]
            sm.dockings = getattr(lg, "dockings", 0)
            sm.docking_times_s = [t["docking_time_s"] for t in docked if t.get("docking_time_s")]
            sm.docking_time_s = (
                round(sum(sm.docking_times_s) / len(sm.docking_times_s), 3)
                if sm.docking_times_s
                else None
            )
            sm.ins_errors = self.ins_errors  # the simulator's truth, not the chart's belief
            if self.ins_errors:
                sm.ins_error_before_m = self.ins_errors[-1]["before_m"]
                sm.ins_error_after_m = self.ins_errors[-1]["after_m"]
            if sm.emergencies:
                sm.outcome = "emergency"
            elif docked:
                sm.outcome = "docked"
        else:
            sm.docking_time_s = first.get("docking_time_s")
            if sm.emergencies:
                sm.outcome = "emergency"
            elif sm.outcome in ("unfinished", "done", None):
                closed = any(c["action"] == "close" for c in sm.clamp_commands)
                if sm.refusals and not closed:
                    sm.outcome = "refused"
                elif not closed:
                    sm.outcome = "no_clamp"
        return sm


def gear_from_truth(
    truth: Any, settings: Settings, now: float, platform_T_camera: np.ndarray | None = None
) -> GearResult:
    """A gear result from the simulator's ground truth, with the pipeline's own decisions
    (feasibility eqs 1-3, touchdown zone, closure target, what lies in the jaws' sweep)
    computed on it."""
    from cormorant.control.clamp import JawSweep, closure_target_m, feasibility, in_touchdown_zone
    from cormorant.sim.clutter import items_in_sweep

    c = truth.gear_center_platform_m
    yaw = truth.gear_yaw_platform_rad
    if c is None or yaw is None or truth.gear_spacing_m is None:
        return GearResult(stamp=now, detected=False, rejected="not in view (truth)")
    f = feasibility(c[0], c[1], yaw, settings.clamp)
    zone = in_touchdown_zone(c, settings.gear)
    target = closure_target_m(truth.gear_spacing_m, settings.charts.skid_diameter_m, settings.clamp)
    # the deck clutter the simulator put in the jaws' sweep (its nets are not in the truth)
    sweep = JawSweep.of(truth.clamp_gap_m or settings.clamp.gap_open_m, target, settings.clamp)
    cTp = np.linalg.inv(platform_T_camera) if platform_T_camera is not None else np.eye(4)
    obstructions = [
        Obstruction(
            kind="debris",
            center_m=tuple(float(v) for v in cTp[:3, :3] @ item["center_platform_m"] + cTp[:3, 3]),
            center_platform_m=tuple(item["center_platform_m"]),
            length_m=2.0 * item["footprint_m"],
            width_m=2.0 * item["footprint_m"],
            height_m=item["height_m"],
            points=0,
        )
        for item in items_in_sweep(truth.extras.get("clutter", []), sweep)
    ]
    return GearResult(
        stamp=now,
        detected=True,
        center_m=truth.gear_center_m,
        direction=truth.gear_direction,
        spacing_m=truth.gear_spacing_m,
        center_platform_m=c,
        yaw_platform_rad=yaw,
        feasible=f.feasible,
        phi_m=f.phi_m,
        theta_max_rad=f.theta_max_rad,
        target_gap_m=target,
        in_touchdown_zone=bool(zone),
        sweep_checked=True,
        obstructions=obstructions,
        frame_stamp=now,
    )


def run_trial(profile: str, scenario: str, seed: int = 1, **kw: Any) -> TrialSummary:
    """Run one scenario to its end (see :class:`TrialRunner`)."""
    return TrialRunner(profile, scenario, seed, **kw).run()
