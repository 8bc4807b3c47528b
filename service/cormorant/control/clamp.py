"""Clamp decisions of seed 000: feasibility (eqs 1-3) and the closure target from the gear.

The gear pipeline normally reports ``feasible``/``phi_m``/``target_gap_m`` itself; these functions
are what the service falls back to when a result lacks them, and what the tests pin down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cormorant.config import ClampConfig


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
