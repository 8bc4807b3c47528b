"""Clamp decisions of seed 000, in one place: feasibility (eqs 1-4, vectorised), the closure
target from the gear, the touchdown zone, the volume the jaws sweep on their way there, and when
the jaws count as at their open or closed limit.

The gear pipeline normally reports ``feasible``/``phi_m``/``target_gap_m`` itself; these functions
are what the service falls back to when a result lacks them, and what the tests pin down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cormorant.config import ClampConfig, GearConfig

if TYPE_CHECKING:
    from cormorant.msgs.types import ClampStatus

#: a gap this close to ``gap_open_m`` is open, metres (the switch may sit a little short of it)
OPEN_TOL_M = 0.005
#: and this close to ``gap_min_m`` is at the closed limit, metres
CLOSED_TOL_M = 0.003


def at_open_limit(st: ClampStatus, cfg: ClampConfig) -> bool:
    """The jaws are open: the open limit switch, or a gap within :data:`OPEN_TOL_M` of
    ``gap_open_m``."""
    return st.limit_open or st.gap_m >= cfg.gap_open_m - OPEN_TOL_M


def at_closed_limit(st: ClampStatus, cfg: ClampConfig) -> bool:
    """The jaws are at their closed limit: its switch, or a gap within :data:`CLOSED_TOL_M` of
    ``gap_min_m`` (what the clamp test must reach with nothing between them)."""
    return st.limit_closed or st.gap_m <= cfg.gap_min_m + CLOSED_TOL_M


@dataclass(frozen=True)
class ClampGeometry:
    """The four parameters of eqs 1-4, SI units (``beta_rad`` in radians).

    Platform frame: the gear's centre at ``(x, y)`` (x along the clamp axis = the jaws' travel, y
    along the skids' nominal direction, origin at the centre of the clamping region), its skids
    turned by ``theta`` against the platform's y axis. The shovel-chamfer clamper (chamfer angle
    ``beta``) guides the skids towards the symmetry plane before it clamps; ``beta = 0`` is the
    flat clamper of eq 4, which wins only when ``|x| > l`` (then the chamfer term of eq 2 turns
    negative). The functions below are plain numpy on floats or arrays, so the same code draws
    the feasibility map and decides a single landing, in perception, the charts, the dashboard
    and the simulator.
    """

    d_eff_m: float
    beta_rad: float
    l_m: float
    w_m: float

    @classmethod
    def from_config(cls, cfg: ClampConfig, flat: bool = False) -> ClampGeometry:
        """The configured shovel clamper, or the flat one (``beta = 0``) with the same size."""
        beta = 0.0 if flat else math.radians(cfg.beta_deg)
        return cls(cfg.d_eff_m, beta, cfg.l_m, cfg.w_m)

    @property
    def flat(self) -> ClampGeometry:
        return ClampGeometry(self.d_eff_m, 0.0, self.l_m, self.w_m)


def _geometry(g: ClampGeometry | ClampConfig) -> ClampGeometry:
    return g if isinstance(g, ClampGeometry) else ClampGeometry.from_config(g)


def lateral_occupation(g: ClampGeometry, x: Any, y: Any, theta: Any) -> Any:
    """Eq 1: delta = (l - |x|) tan(beta) + w |sin(theta)| - |y|, metres."""
    x, y, theta = np.asarray(x, float), np.asarray(y, float), np.asarray(theta, float)
    return (g.l_m - np.abs(x)) * np.tan(g.beta_rad) + g.w_m * np.abs(np.sin(theta)) - np.abs(y)


def theta_max(g: ClampGeometry, x: Any, y: Any) -> Any:
    """Eq 2 (eq 4 when beta = 0): the largest landing angle the clamper aligns, radians."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    arg = (g.d_eff_m - np.abs(y) + (g.l_m - np.abs(x)) * np.tan(g.beta_rad)) / g.l_m
    return np.maximum(0.0, np.arctan(arg))


def phi(g: ClampGeometry, x: Any, y: Any, theta: Any) -> Any:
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
    phi_m: float
    delta_m: float
    theta_max_rad: float


def feasibility(
    x_m: float, y_m: float, theta_rad: float, g: ClampGeometry | ClampConfig
) -> Feasibility:
    """Eqs 1-3 for one landing: gear centre (x, y) in the platform frame, metres, and landing
    angle theta, radians; ``g`` the clamper (or the configuration it is made from)."""
    geo = _geometry(g)
    p = float(phi(geo, x_m, y_m, theta_rad))
    return Feasibility(
        feasible=p <= 0.0,
        phi_m=p,
        delta_m=float(lateral_occupation(geo, x_m, y_m, theta_rad)),
        theta_max_rad=float(theta_max(geo, x_m, y_m)),
    )


def max_clampable_angle(g: ClampGeometry, x: Any, y: Any) -> Any:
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


def theta_max_map(
    g: ClampGeometry, half_range_m: float = 0.25, n: int = 201
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta_max over a square grid of offsets (Fig. 4): (xs, ys, theta_max[len(ys), len(xs)])."""
    xs = np.linspace(-half_range_m, half_range_m, n)
    ys = np.linspace(-half_range_m, half_range_m, n)
    X, Y = np.meshgrid(xs, ys)
    return xs, ys, theta_max(g, X, Y)


def closure_target_m(spacing_m: float, skid_diameter_m: float, cfg: ClampConfig) -> float:
    """Jaw gap that holds the skids: their outer width less the squeeze, within the jaw travel.

    Never below the outer width minus ``squeeze_m`` (no over-compression), never past the limits.
    """
    target = spacing_m + skid_diameter_m - cfg.squeeze_m
    return min(cfg.gap_open_m, max(cfg.gap_min_m, target))


def target_gap(spacing_m: float, skid_radius_m: float, cfg: ClampConfig) -> tuple[float, float]:
    """Closure target from the measured gear (seed 000 Sec. II.E): the jaws close on the outer
    faces of the two skids (outer width = spacing + 2 r), less the squeeze, within the travel.
    Returns ``(target_gap_m, outer_width_m)``."""
    outer = float(spacing_m + 2.0 * skid_radius_m)
    return closure_target_m(spacing_m, 2.0 * skid_radius_m, cfg), outer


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
