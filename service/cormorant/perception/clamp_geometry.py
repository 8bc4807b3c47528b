"""Clamp feasibility of seed 000 (Sec. II.B, eqs 1-4) and the closure target from a measured gear.

The landing gear's centre sits at ``(x, y)`` in the platform frame (x along the clamp axis = jaw
travel, y along the skids' nominal direction, origin at the centre of the clamping region) with its
skids turned by ``theta`` against the platform's y axis. The shovel-chamfer clamper (chamfer angle
``beta``) guides the skids towards the symmetry plane before it clamps; ``beta = 0`` is the flat
clamper of eq 4, which the paper shows wins only when ``|x| > l`` (then ``l - |x| < 0`` and the
chamfer term of eq 2 turns negative).

Everything here is plain numpy on floats or arrays, so the same functions draw the Fig. 4 map and
decide a single landing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cormorant.config import ClampConfig
from cormorant.control.clamp import closure_target_m


@dataclass(frozen=True)
class ClampGeometry:
    """The four parameters of eqs 1-4, SI units (``beta_rad`` in radians)."""

    d_eff_m: float
    beta_rad: float
    l_m: float
    w_m: float

    @classmethod
    def from_config(cls, cfg: ClampConfig, flat: bool = False) -> ClampGeometry:
        """The configured shovel clamper, or the flat one (``beta = 0``) with the same size."""
        beta = 0.0 if flat else float(np.radians(cfg.beta_deg))
        return cls(cfg.d_eff_m, beta, cfg.l_m, cfg.w_m)

    @property
    def flat(self) -> ClampGeometry:
        return ClampGeometry(self.d_eff_m, 0.0, self.l_m, self.w_m)


def lateral_occupation(g: ClampGeometry, x: np.ndarray, y: np.ndarray, theta: np.ndarray):
    """Eq 1: delta = (l - |x|) tan(beta) + w |sin(theta)| - |y|, metres."""
    x, y, theta = np.asarray(x, float), np.asarray(y, float), np.asarray(theta, float)
    return (g.l_m - np.abs(x)) * np.tan(g.beta_rad) + g.w_m * np.abs(np.sin(theta)) - np.abs(y)


def theta_max(g: ClampGeometry, x: np.ndarray, y: np.ndarray):
    """Eq 2 (eq 4 when beta = 0): the largest landing angle the clamper aligns, radians."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    arg = (g.d_eff_m - np.abs(y) + (g.l_m - np.abs(x)) * np.tan(g.beta_rad)) / g.l_m
    return np.maximum(0.0, np.arctan(arg))


def phi(g: ClampGeometry, x: np.ndarray, y: np.ndarray, theta: np.ndarray):
    """Eq 3: Phi = max(delta - d_eff, |theta| - theta_max); feasible when Phi <= 0.

    The two terms have different units (metres and radians) exactly as in the paper; only the
    sign of Phi is meaningful, and ``GearResult.phi_m`` carries it as published.
    """
    d = lateral_occupation(g, x, y, theta) - g.d_eff_m
    a = np.abs(np.asarray(theta, float)) - theta_max(g, x, y)
    return np.maximum(d, a)


@dataclass(frozen=True)
class Feasibility:
    feasible: bool
    phi: float
    theta_max_rad: float
    delta_m: float


def feasibility(g: ClampGeometry, x: float, y: float, theta: float) -> Feasibility:
    """Eqs 1-3 for one landing at (x, y) metres, theta radians."""
    p = float(phi(g, x, y, theta))
    return Feasibility(
        feasible=p <= 0.0,
        phi=p,
        theta_max_rad=float(theta_max(g, x, y)),
        delta_m=float(lateral_occupation(g, x, y, theta)),
    )


def target_gap(spacing_m: float, skid_radius_m: float, cfg: ClampConfig) -> tuple[float, float]:
    """Closure displacement target from the measured gear (seed 000 Sec. II.E).

    The jaws close on the outer faces of the two skids: outer width = spacing + 2 r. The target gap
    is that width minus the configured squeeze, clipped to the mechanism's travel. Returns
    ``(target_gap_m, outer_width_m)``.
    """
    outer = float(spacing_m + 2.0 * skid_radius_m)
    return closure_target_m(spacing_m, 2.0 * skid_radius_m, cfg), outer


def theta_max_map(
    g: ClampGeometry, half_range_m: float = 0.25, n: int = 201
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta_max over a square grid of offsets (Fig. 4): (xs, ys, theta_max[len(ys), len(xs)])."""
    xs = np.linspace(-half_range_m, half_range_m, n)
    ys = np.linspace(-half_range_m, half_range_m, n)
    X, Y = np.meshgrid(xs, ys)
    return xs, ys, theta_max(g, X, Y)


def max_clampable_angle(g: ClampGeometry, x: np.ndarray, y: np.ndarray):
    """Largest |theta| with Phi <= 0 at (x, y), both terms of eq 3, radians (NaN: none at all).

    The angle term gives |theta| <= theta_max (eq 2). The occupation term, eq 1 against d_eff,
    gives w |sin theta| <= A with A = d_eff + |y| - (l - |x|) tan(beta): no angle when A < 0, no
    bound when A >= w, else |theta| <= asin(A / w). Both grow with |theta|, so the feasible
    angles are the interval [0, min of the two].
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    a = g.d_eff_m + np.abs(y) - (g.l_m - np.abs(x)) * np.tan(g.beta_rad)
    occ = np.where(a >= g.w_m, np.pi / 2, np.arcsin(np.clip(a / g.w_m, -1.0, 1.0)))
    best = np.minimum(theta_max(g, x, y), occ)
    return np.where(a < 0.0, np.nan, best)
