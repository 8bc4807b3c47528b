"""Guards and actions of the ``auv`` chart (seeds 001/002): servo, advance, dock, reset, launch.

Marker results are ``marker`` chart events (frame rate); the docking conditions and their 165 ms
hold are evaluated on each one with :mod:`cormorant.control.docking`. Navigation samples are state
only. Thruster commands are not chart actions: :meth:`AuvLogic.control_tick` runs the P control of
eqs 2-5 at the thruster rate in whatever mode the chart has set, and drives the vehicle only on
fresh inputs: the nav pose in mode 30, the marker and the nav pose in mode 32 (else zero thrust).
"""

from __future__ import annotations

import math
from typing import Any

from cormorant.charts.logic import ChartLogic, action, guard
from cormorant.charts.outputs import Outputs
from cormorant.charts.profile import Profile
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.control.docking import ConditionCheck, HoldTimer, check_conditions, make_setpoint
from cormorant.control.servo import RelPose, Velocity, marker_rel_pose, nav_control, p_control
from cormorant.msgs.types import MarkerResult, NavPose, NavReset, ThrusterCmd


class AuvLogic(ChartLogic):
    def __init__(
        self, settings: Settings, clock: Clock, outputs: Outputs, profile: Profile[AuvLogic]
    ) -> None:
        super().__init__(settings, clock, outputs, profile)
        self.cfg = settings.control
        self.mode = 30
        self.marker: MarkerResult | None = None
        self.marker_t: float | None = None  # arrival of the last marker result, monotonic s
        self.est: RelPose | None = None
        self.check: ConditionCheck | None = None
        self.hold = HoldTimer(self.cfg.hold_s)
        self.held = False
        self.setpoint = make_setpoint(self.cfg)
        self.nav: NavPose | None = None
        self.backoff_until: float | None = None  # emergency back-off, monotonic s
        self.retreat_until: float | None = None  # back-off on a stale input, monotonic s
        self.last_cmd: ThrusterCmd | None = None
        self.dockings = 0
        self.ins_error_before_m: float | None = None
        self.ins_error_after_m: float | None = None
        self._reset_at: float | None = None
        self.reset_position_m: tuple[float, float, float] = self.cfg.docked_position_m
        self.fallbacks = 0

    # -- inputs ------------------------------------------------------------------------------------
    def on_marker(self, msg: MarkerResult) -> list[str]:
        self.marker, self.marker_t = msg, self.mono()
        if msg.fitness >= self.cfg.fitness_threshold and msg.position_m and msg.quaternion_xyzw:
            self.est = marker_rel_pose(msg.position_m, msg.quaternion_xyzw)
            self.check = check_conditions(self.est, self.cfg)
            self.held = self.hold.update(self.check.ok, self.mono())
        return ["marker"]

    def on_nav(self, msg: NavPose) -> list[str]:
        self.nav = msg
        if self._reset_at is not None and self.mono() - self._reset_at >= 0.2:
            self.ins_error_after_m = self._ins_error()
            self._reset_at = None
        return []

    def _ins_error(self) -> float | None:
        """Distance between the INS position and where the vehicle is known to be (docked)."""
        if self.nav is None:
            return None
        return math.dist(self.nav.position_m, self.reset_position_m)

    # -- guards ------------------------------------------------------------------------------------
    @guard
    def marker_recognised(self) -> bool:
        m = self.marker
        fresh = self.marker_t is not None and self.mono() - self.marker_t <= self.cfg.marker_lost_s
        ok = bool(m and fresh and m.fitness >= self.cfg.fitness_threshold and self.est)
        self.decide(fitness=round(m.fitness, 3) if m else None)
        return ok

    @guard
    def docking_conditions(self) -> bool:
        c = self.check
        if c is None:
            return False
        self.decide(**c.values())
        return c.ok

    @guard
    def docking_conditions_held(self) -> bool:
        ok = self.docking_conditions() and self.held
        if ok:
            self.decide(held_s=self.cfg.hold_s)
        return ok

    @guard
    def setpoint_at_d_f(self) -> bool:
        self.setpoint.update(self.mono())
        self.decide(x_d_m=round(self.setpoint.x_d_m, 4))
        return self.setpoint.at_d_f

    @guard
    def seated(self) -> bool:
        ok = self.est is not None and self.est.x <= self.cfg.d_f_m + self.cfg.seated_tol_m
        self.decide(x_m=round(self.est.x, 4) if self.est else None, d_f_m=self.cfg.d_f_m)
        return ok

    @guard
    def setpoint_at_d_s(self) -> bool:
        self.setpoint.update(self.mono())
        return self.setpoint.at_d_s

    @guard
    def launched(self) -> bool:
        ok = self.est is not None and self.est.x >= self.cfg.d_s_m - self.cfg.launch_tol_m
        self.decide(x_m=round(self.est.x, 4) if self.est else None, d_s_m=self.cfg.d_s_m)
        return ok

    # -- actions -----------------------------------------------------------------------------------
    @action
    def set_mode(self, mode: int) -> None:
        self.mode = int(mode)

    @action
    def restart_hold(self) -> None:
        self.hold.reset()
        self.held = False

    @action
    def freeze_setpoint(self) -> None:
        self.setpoint.freeze(self.mono())

    @action
    def start_advance(self) -> None:
        self.trial_marks.setdefault("advance", self.mono())
        self.setpoint.advance(self.mono())
        self.reason = f"docking conditions held {self.cfg.hold_s * 1000:.0f} ms: advance"

    @action
    def note_conditions_broken(self) -> None:
        self.fallbacks += 1
        self.setpoint.freeze(self.mono())
        c = self.check
        self.reason = "docking condition broken: x_d frozen, back to servo" + (
            f" ({c.why()})" if c else ""
        )

    @action
    def docked(self) -> None:
        """Docked at d_f: the vehicle is at the known dock pose, so the INS error is reset."""
        self.dockings += 1
        self.mark("docked")
        self.outcome = "docked"
        self.ins_error_before_m = self._ins_error()
        # the known dock pose, moved back along the dock axis by what vision still measures
        back = (self.est.x - self.cfg.d_f_m) if self.est is not None else 0.0
        yaw = self.cfg.docked_yaw_rad
        px, py, pz = self.cfg.docked_position_m
        self.reset_position_m = (px - back * math.cos(yaw), py - back * math.sin(yaw), pz)
        self.out.nav_reset(
            NavReset(
                stamp=self.now(),
                position_m=self.reset_position_m,
                yaw_rad=yaw,
                reason=f"docked at d_f = {self.cfg.d_f_m * 1000:.0f} mm (docking {self.dockings})",
            )
        )
        self._reset_at = self.mono()
        self.decide(ins_error_before_m=self.ins_error_before_m, dockings=self.dockings)
        self.reason = "docked: INS error reset to the known dock pose"

    @action
    def start_launch(self) -> None:
        self.end_holds("launching")
        self.setpoint.launch(self.mono())

    @action
    def back_off(self, stream: str) -> None:
        """Docking, an input went stale: back straight off for ``backoff_s`` (then zero thrust
        until the inputs are fresh), x_d frozen, as when the docking conditions break."""
        self.fallbacks += 1
        self.retreat_until = self.mono() + self.cfg.backoff_s
        self.setpoint.freeze(self.mono())
        self.reason = f"{stream} stale during the docking: stop and back off"

    @action
    def operator_release(self) -> None:
        docked = self.outcome == "docked"
        super().operator_release()
        self.outcome = "docked" if docked else "aborted"

    def actuate_safe(self, why: str) -> None:
        self.mode = 0
        self.retreat_until = None
        self.backoff_until = self.mono() + self.cfg.backoff_s
        self._thrust(Velocity(surge_mps=-self.cfg.backoff_mps), 30)

    @action
    def begin_trial(self, **values: Any) -> None:
        if self.trial_id is None:
            self.setpoint.restart()
            self.ins_error_before_m = None
            self.ins_error_after_m = None
            self.fallbacks = 0
        super().begin_trial(**values)

    def trial_values(self) -> dict[str, Any]:
        return {
            "clamp_time_s": None,
            "release_time_s": None,
            "docking_time_s": (
                round(self.trial_marks["docked"] - self.trial_start, 3)
                if "docked" in self.trial_marks and self.trial_start is not None
                else None
            ),
            "ins_error_before_m": self.ins_error_before_m,
            "ins_error_after_m": self.ins_error_after_m,
            "fallbacks": self.fallbacks,
            "dockings": self.dockings,
        }

    # -- control loop ------------------------------------------------------------------------------
    def _thrust(self, v: Velocity, mode: int) -> None:
        cmd = ThrusterCmd(
            stamp=self.now(),
            surge_mps=v.surge_mps,
            sway_mps=v.sway_mps,
            heave_mps=v.heave_mps,
            yaw_radps=v.yaw_radps,
            mode=mode,
        )
        self.last_cmd = cmd
        self.out.thrusters(cmd)

    def control_tick(self, now: float) -> None:
        """One thruster command (30 Hz): mode 30 on the nav pose, 32 on the marker, 0 stopped."""
        mono = self.mono()
        if self._reset_at is not None and self.nav is not None and mono - self._reset_at >= 0.5:
            self.ins_error_after_m = self._ins_error()
        if self.active("emergency"):
            if self.backoff_until is not None and mono < self.backoff_until:
                # back straight off the dock, then stop (mode 0: thrusters off)
                self._thrust(Velocity(surge_mps=-self.cfg.backoff_mps), 30)
            else:
                self._thrust(Velocity(), 0)
            return
        if (
            self.retreat_until is not None
            and mono < self.retreat_until
            and self.active("visual_servo")
        ):
            self._thrust(Velocity(surge_mps=-self.cfg.backoff_mps), 30)  # as the emergency's
            return
        if self.mode == 30:
            if self.nav is None or not self.stream_fresh("nav"):
                self._thrust(Velocity(), 30)  # no position to steer on: stop
                return
            v = nav_control(
                self.nav.position_m,
                self.nav.yaw_rad,
                self.cfg.approach_point_m,
                self.cfg.approach_yaw_rad,
                self.cfg,
            )
            self._thrust(v, 30)
            return
        fresh = self.marker_t is not None and mono - self.marker_t <= self.cfg.marker_lost_s
        if self.est is None or not fresh or self.not_fresh():
            self._thrust(Velocity(), 32)  # stop servoing until every input is fresh
            return
        x_d = self.setpoint.update(mono)
        self._thrust(p_control(self.est, x_d, self.cfg), 32)


#: the underwater dock: marker results steer and decide, the nav pose steers in mode 30; the
#: thrusters are commanded at the thruster rate (the control tick), never by a chart action
AUV: Profile[AuvLogic] = Profile(
    name="auv",
    logic=AuvLogic,
    streams={"marker": MarkerResult, "nav": NavPose},
    inputs={MarkerResult: AuvLogic.on_marker, NavPose: AuvLogic.on_nav},
    watched=lambda s: s.charts.watched_auv,
    devices=("stereo", "nav", "thrusters"),
    perception=("marker",),
    scenario="auv-iterative",
    vision="marker",
    camera_mount="forward",
    control_period_s=lambda s: 1.0 / s.control.thruster_rate_hz,
)
