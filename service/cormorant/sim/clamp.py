"""The clamp mechanism: a bidirectional ball screw moving two jaws symmetrically.

What the ESP32 firmware and the mechanics do, as the simulated clamp driver sees it: the jaw gap
moves toward its target at a capped rate, limit switches sit at ``gap_open_m`` and ``gap_min_m``,
the jaw load rises once the jaws squeeze an object (a compliant contact of stiffness ``k``), the
firmware stops closing when the load reaches the command's ``max_load_n``, and the stepper stalls
(fault ``stall``, motion stops until an ``open``) if the load ever reaches ``stall_load_n``.
"""

from __future__ import annotations

from cormorant.config import ClampConfig
from cormorant.msgs.types import ClampCmd, ClampStatus

LIMIT_EPS_M = 0.0005


class ClampMechanism:
    def __init__(self, cfg: ClampConfig, stiffness_n_per_m: float = 10_000.0) -> None:
        self.cfg = cfg
        self.k = stiffness_n_per_m
        self.gap_m = cfg.gap_open_m
        self.target_m: float | None = None
        self.rate_mps = 0.0  # commanded |gap rate|
        self.speed_mps = 0.0  # signed actual rate
        self.max_load_n = cfg.max_load_n
        self.load_n = 0.0
        self.fault: str | None = None
        self.last_cmd: ClampCmd | None = None

    def command(self, cmd: ClampCmd) -> None:
        cfg = self.cfg
        self.last_cmd = cmd
        if cmd.action == "stop":
            self.target_m = None
            return
        if cmd.action == "open":
            self.fault = None  # opening clears a stall
            self.target_m = cfg.gap_open_m
            self.rate_mps = min(cmd.speed_mps or cfg.speed_max_mps, cfg.speed_max_mps)
            return
        if cmd.action == "move" and cmd.target_gap_m is None:
            return  # nothing to move to; the driver reports the refusal
        if self.fault == "stall" and (cmd.target_gap_m or 0.0) < self.gap_m:
            return  # a stalled screw only opens
        target = cmd.target_gap_m if cmd.target_gap_m is not None else cfg.gap_min_m
        self.target_m = min(max(target, cfg.gap_min_m), cfg.gap_open_m)
        default = cfg.close_speed_mps if cmd.action == "close" else cfg.speed_max_mps
        self.rate_mps = min(cmd.speed_mps or default, cfg.speed_max_mps)
        self.max_load_n = min(cmd.max_load_n or cfg.max_load_n, 1e6)

    def step(self, dt: float, object_width_m: float | None) -> None:
        """Advance by dt; ``object_width_m`` is the width of what lies between the jaws (None:
        nothing), which the jaws compress with stiffness k."""
        cfg = self.cfg
        before = self.gap_m
        may_move = self.target_m is not None and (
            self.fault is None or self.target_m > self.gap_m  # a stalled screw only opens
        )
        if may_move:
            assert self.target_m is not None
            err = self.target_m - self.gap_m
            stepm = min(abs(err), self.rate_mps * dt)
            closing = err < 0
            if closing and self.load_n >= self.max_load_n:
                stepm = 0.0
                self.target_m = None  # the firmware stops at the load limit
            new = self.gap_m + (stepm if err > 0 else -stepm)
            if closing and object_width_m is not None:
                # do not compress beyond the load limit within one step
                limit_gap = object_width_m - self.max_load_n / self.k
                if new < limit_gap <= self.gap_m:
                    new = limit_gap
                    self.target_m = None
            self.gap_m = min(max(new, cfg.gap_min_m), cfg.gap_open_m)
            if self.target_m is not None and abs(self.target_m - self.gap_m) < 1e-7:
                self.target_m = None
        self.load_n = self.k * max(0.0, object_width_m - self.gap_m) if object_width_m else 0.0
        if self.load_n >= cfg.stall_load_n and self.fault is None:
            self.fault = "stall"
            self.target_m = None
        self.speed_mps = (self.gap_m - before) / dt if dt > 0 else 0.0

    @property
    def limit_open(self) -> bool:
        return self.gap_m >= self.cfg.gap_open_m - LIMIT_EPS_M

    @property
    def limit_closed(self) -> bool:
        return self.gap_m <= self.cfg.gap_min_m + LIMIT_EPS_M

    def status(self, stamp: float) -> ClampStatus:
        return ClampStatus(
            stamp=stamp,
            gap_m=self.gap_m,
            target_gap_m=self.target_m,
            speed_mps=self.speed_mps,
            load_n=self.load_n,
            moving=abs(self.speed_mps) > 1e-6,
            limit_open=self.limit_open,
            limit_closed=self.limit_closed,
            fault=self.fault,
        )
