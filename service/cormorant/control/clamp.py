"""Clamp decisions of seed 000: feasibility (eqs 1-3), the closure target from the gear, and the
volume the jaws sweep on their way there.

The gear pipeline normally reports ``feasible``/``phi_m``/``target_gap_m`` itself; these functions
are what the service falls back to when a result lacks them, and what the tests pin down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cormorant.config import ClampConfig, GearConfig


@dataclass(frozen=True)
class Feasibility:
    feasible: bool
    phi_m: float
    delta_m: float
    theta_max_rad: float


def feasibility(x_m: float, y_m: float, theta_rad: float, cfg: ClampConfig) -> Feasibility:
    """Eqs 1-3 for a gear centre (x, y) in the platform frame and landing angle theta."""
    tb = math.tan(math.radians(cfg.beta_deg))
    delta = (cfg.l_m - abs(x_m)) * tb + cfg.w_m * abs(math.sin(theta_rad)) - abs(y_m)  # eq 1
    theta_max = max(0.0, math.atan((cfg.d_eff_m - abs(y_m) + (cfg.l_m - abs(x_m)) * tb) / cfg.l_m))
    phi = max(delta - cfg.d_eff_m, abs(theta_rad) - theta_max)  # eq 3 (in metres or radians)
    return Feasibility(feasible=phi <= 0.0, phi_m=phi, delta_m=delta, theta_max_rad=theta_max)


def closure_target_m(spacing_m: float, skid_diameter_m: float, cfg: ClampConfig) -> float:
    """Jaw gap that holds the skids: their outer width less the squeeze, within the jaw travel.

    Never below the outer width minus ``squeeze_m`` (no over-compression), never past the limits.
    """
    target = spacing_m + skid_diameter_m - cfg.squeeze_m
    return min(cfg.gap_open_m, max(cfg.gap_min_m, target))


def in_touchdown_zone(center_platform_m: tuple[float, float, float], cfg: GearConfig) -> bool:
    """The gear's centre (platform frame, metres) lies in the touchdown zone: within
    ``touchdown_radius_m`` of the clamp's axis on the deck and at most ``touchdown_height_m``
    above it."""
    x, y, z = center_platform_m
    return math.hypot(x, y) <= cfg.touchdown_radius_m and z <= cfg.touchdown_height_m


@dataclass(frozen=True)
class JawSweep:
    """The volume the jaws pass through between their gap now and the gap that holds the gear.

    Platform frame (x along the jaw travel, y along the jaws, z up). Each jaw's inner face moves
    along x from ``|x| = outer_m`` (half the gap now) to ``|x| = inner_m`` (half the closure
    target), over the jaw's length ``|y| <= half_length_m`` and its height ``0 <= z <=
    height_m``. Whatever else lies there when the jaws close is pushed by a jaw against a skid
    and trapped (a net strand across the closing path, a shell between a jaw and a skid); what
    lies between the skids (``|x| < inner_m``), beyond the jaws' ends or outside the jaws is
    never touched.
    """

    inner_m: float
    outer_m: float
    half_length_m: float
    height_m: float

    @classmethod
    def of(cls, gap_now_m: float, target_gap_m: float, cfg: ClampConfig) -> JawSweep:
        return cls(0.5 * target_gap_m, 0.5 * gap_now_m, cfg.l_m, cfg.jaw_height_m)

    def contains(self, p_platform: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Which platform-frame points (N, 3) lie in the swept volume (``margin_m`` around it)."""
        p = np.asarray(p_platform, float).reshape(-1, 3)
        ax = np.abs(p[:, 0])
        inside: np.ndarray = (
            (ax >= self.inner_m - margin_m)
            & (ax <= self.outer_m + margin_m)
            & (np.abs(p[:, 1]) <= self.half_length_m + margin_m)
            & (p[:, 2] <= self.height_m + margin_m)
        )
        return inside
