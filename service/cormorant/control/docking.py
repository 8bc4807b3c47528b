"""Docking conditions of seed 001 (eq 6), the 165 ms hold, and the advance x_d = d_s - 30 t.

Plain functions and two small stateful helpers, so the statechart's guards are one-liners that
name the paper's conditions and the arithmetic is unit-tested on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cormorant.config import ControlConfig
from cormorant.control.servo import RelPose


def condition_range(x_m: float, d_s_m: float, d_f_m: float, r_s_m: float, r_f_m: float) -> float:
    """Eq 6: the range r_i shrinking linearly from r_s at d_s to r_f at d_f (clamped outside)."""
    x = min(max(x_m, min(d_s_m, d_f_m)), max(d_s_m, d_f_m))
    return (r_s_m - r_f_m) / (d_s_m - d_f_m) * x - (r_s_m * d_f_m - r_f_m * d_s_m) / (d_s_m - d_f_m)


@dataclass(frozen=True)
class ConditionCheck:
    """One evaluation of the docking conditions, with the values that decided it."""

    ok: bool
    dy_m: float
    dz_m: float
    dyaw_deg: float
    r_m: float
    x_m: float

    def values(self) -> dict[str, float]:
        return {
            "dy_m": round(self.dy_m, 4),
            "dz_m": round(self.dz_m, 4),
            "dyaw_deg": round(self.dyaw_deg, 2),
            "r_m": round(self.r_m, 4),
            "x_m": round(self.x_m, 4),
        }

    def why(self) -> str:
        if self.ok:
            return "within the docking conditions"
        parts = []
        if abs(self.dy_m) >= self.r_m:
            parts.append(f"|dy| {abs(self.dy_m) * 1000:.0f} mm >= r_y {self.r_m * 1000:.0f} mm")
        if abs(self.dz_m) >= self.r_m:
            parts.append(f"|dz| {abs(self.dz_m) * 1000:.0f} mm >= r_z {self.r_m * 1000:.0f} mm")
        if not parts:
            parts.append(f"|dyaw| {abs(self.dyaw_deg):.1f} deg >= tolerance")
        return "; ".join(parts)


def check_conditions(est: RelPose, cfg: ControlConfig) -> ConditionCheck:
    """|y_d - y| < r_y, |z_d - z| < r_z (eq 6 at the current distance x) and |yaw error| < 5 deg."""
    r = condition_range(est.x, cfg.d_s_m, cfg.d_f_m, cfg.r_s_m, cfg.r_f_m)
    dy = cfg.y_d_m - est.y
    dz = cfg.z_d_m - est.z
    dyaw = cfg.yaw_d_deg - math.degrees(est.yaw)
    ok = abs(dy) < r and abs(dz) < r and abs(dyaw) < cfg.yaw_tol_deg
    return ConditionCheck(ok=ok, dy_m=dy, dz_m=dz, dyaw_deg=dyaw, r_m=r, x_m=est.x)


@dataclass
class HoldTimer:
    """True once a condition has held without a break for ``hold_s`` (165 ms in seed 001)."""

    hold_s: float
    since: float | None = None

    def update(self, ok: bool, now: float) -> bool:
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = now
        return now - self.since >= self.hold_s

    def reset(self) -> None:
        self.since = None


@dataclass
class SurgeSetpoint:
    """The desired surge distance x_d: ``x_d = x_0 - v t`` while advancing, frozen otherwise.

    ``x_0`` is d_s for the first advance and the frozen value after a broken condition, so a
    fall-back to servo resumes where it stopped. Launching ramps it back out to d_s.
    """

    d_s_m: float
    d_f_m: float
    speed_mps: float
    x_d_m: float = field(init=False)
    _mode: str = field(init=False, default="hold")  # hold | advance | launch
    _t0: float = field(init=False, default=0.0)
    _x0: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.x_d_m = self.d_s_m

    def advance(self, now: float) -> None:
        self._mode, self._t0, self._x0 = "advance", now, self.x_d_m

    def launch(self, now: float) -> None:
        self._mode, self._t0, self._x0 = "launch", now, self.x_d_m

    def freeze(self, now: float) -> None:
        self.update(now)
        self._mode = "hold"

    def restart(self) -> None:
        """Back to d_s for the next docking."""
        self._mode, self.x_d_m = "hold", self.d_s_m

    def update(self, now: float) -> float:
        dt = max(0.0, now - self._t0)
        if self._mode == "advance":
            self.x_d_m = max(self.d_f_m, self._x0 - self.speed_mps * dt)
        elif self._mode == "launch":
            self.x_d_m = min(self.d_s_m, self._x0 + self.speed_mps * dt)
        return self.x_d_m

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def at_d_f(self) -> bool:
        return self.x_d_m <= self.d_f_m + 1e-9

    @property
    def at_d_s(self) -> bool:
        return self.x_d_m >= self.d_s_m - 1e-9


def make_setpoint(cfg: ControlConfig) -> SurgeSetpoint:
    return SurgeSetpoint(d_s_m=cfg.d_s_m, d_f_m=cfg.d_f_m, speed_mps=cfg.advance_mps)
