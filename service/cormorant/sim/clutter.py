"""Pebbles and shells lying on the deck around where the gear lands (static clutter).

They are placed once, from the world's seed, before anything happens: the landing, the jaws and
the tactile tare all find them there. Each lies in one of three zones of the platform frame,
chosen so that what the truth says about them is unambiguous:

- between the skids, both where the gear lands and where the jaws align it (``theta`` = 0,
  centred): outside the jaws' sweep (:class:`cormorant.control.clamp.JawSweep`);
- beyond the skids' ends, clear of the sweep (past the jaws' ends, or between the skids' lines);
- between a jaw and a skid: inside the sweep, where a closing jaw would trap it.

Every item keeps a few millimetres from the skids in both poses, from the open jaws and from the
other items (the simulator has no contact between them). A pebble is a short capsule resting on
the deck, a shell a flat box; their submerged weight is spread over the four sensors like any
load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cormorant.config import ClampConfig
from cormorant.control.clamp import JawSweep, closure_target_m
from cormorant.sim import geometry as g
from cormorant.sim.render import Box, Capsule
from cormorant.sim.scenarios import ClutterConfig, GearConfig

WATER_KG_M3 = 1025.0
GRAVITY = 9.81
CLEARANCE_M = 0.006  # from the skids (either pose) and the open jaws
APART_M = 0.003  # between two items
SWEEP_CLEAR_M = 0.01  # an item outside the sweep keeps this far from it
DECK_HALF_M = (0.33, 0.38)  # where the deck is, |x| and |y|


@dataclass(frozen=True)
class Item:
    """One pebble (a capsule of ``radius_m`` and axis ``length_m``) or shell (a box)."""

    kind: str  # "pebble" | "shell"
    zone: str  # "between" | "ends" | "sweep"
    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float  # pebble: axis length between the caps' centres; shell: box length
    width_m: float  # pebble: 2 radius; shell: box width
    height_m: float  # how high it stands on the deck
    color_bgr: tuple[float, float, float]

    @property
    def footprint_m(self) -> float:
        """Radius of a circle around its footprint on the deck."""
        if self.kind == "pebble":
            return 0.5 * self.length_m + 0.5 * self.width_m
        return 0.5 * math.hypot(self.length_m, self.width_m)

    def volume_m3(self) -> float:
        if self.kind == "pebble":
            r = 0.5 * self.width_m
            return 4.0 / 3.0 * math.pi * r**3 + math.pi * r * r * self.length_m
        return 0.3 * self.length_m * self.width_m * self.height_m  # a curved, hollow shell

    def top_m(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of its upper surface over deck points (x, y); 0 where it is not."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = x - self.x_m, y - self.y_m
        a = c * dx + s * dy  # along its length
        b = -s * dx + c * dy
        if self.kind == "pebble":
            r = 0.5 * self.width_m
            a = np.maximum(np.abs(a) - 0.5 * self.length_m, 0.0)
            d2 = a * a + b * b
            return np.where(d2 < r * r, r + np.sqrt(np.maximum(r * r - d2, 0.0)), 0.0)
        inside = (np.abs(a) <= 0.5 * self.length_m) & (np.abs(b) <= 0.5 * self.width_m)
        return np.where(inside, self.height_m, 0.0)


def _skid_distance(p: np.ndarray, x: float, y: float, theta: float, gear: GearConfig) -> float:
    """Distance on the deck from point p (2,) to the nearer skid's surface (negative: inside)."""
    c, s = math.cos(theta), math.sin(theta)
    u = np.array([-s, c])  # along the skids
    v = np.array([c, s])  # across
    half = 0.5 * gear.length_m - gear.radius_m  # the caps' centres
    best = math.inf
    for side in (-1.0, 1.0):
        a = np.array([x, y]) + side * 0.5 * gear.spacing_m * v
        t = float(np.clip((p - a) @ u, -half, half))
        best = min(best, float(np.linalg.norm(p - a - t * u)) - gear.radius_m)
    return best


def _between(p: np.ndarray, x: float, y: float, theta: float, gear: GearConfig, m: float) -> bool:
    """Whether p lies between the skids of a gear at (x, y, theta), ``m`` inside them."""
    c, s = math.cos(theta), math.sin(theta)
    d = p - np.array([x, y])
    along, across = -s * d[0] + c * d[1], c * d[0] + s * d[1]
    inner = 0.5 * gear.spacing_m - gear.radius_m - m
    return abs(across) <= inner and abs(along) <= 0.5 * gear.length_m - m


class DeckClutter:
    """The items of one world (see the module doc); ``items`` empty when none are configured."""

    def __init__(
        self,
        rng: np.random.Generator,
        cfg: ClutterConfig,
        landing: tuple[float, float, float],
        gear: GearConfig,
        clamp: ClampConfig,
    ) -> None:
        self.cfg = cfg
        self.items: list[Item] = []
        lo, hi = cfg.count
        n = int(rng.integers(lo, hi + 1)) if hi > 0 else 0
        if n == 0:
            return
        n_sweep = min(n, int(rng.integers(cfg.in_sweep[0], cfg.in_sweep[1] + 1)))
        target = closure_target_m(gear.spacing_m, 2.0 * gear.radius_m, clamp)
        self.sweep = JawSweep.of(clamp.gap_open_m, target, clamp)
        zones = ["sweep"] * n_sweep + [
            "between" if rng.random() < 0.5 else "ends" for _ in range(n - n_sweep)
        ]
        for zone in zones:
            item = self._place(rng, zone, landing, gear, clamp)
            if item is not None:
                self.items.append(item)

    def _shape(self, rng: np.random.Generator) -> tuple[str, float, float, float, tuple]:
        cfg = self.cfg
        if rng.random() < cfg.shell_share:
            length = float(rng.uniform(*cfg.shell_length_m))
            width = length * float(rng.uniform(0.6, 0.85))
            height = float(rng.uniform(*cfg.shell_height_m))
            tone = float(rng.uniform(175.0, 225.0))
            color = (tone * 0.92, tone * 0.97, tone)
            return "shell", length, width, height, color
        r = float(rng.uniform(*cfg.pebble_radius_m))
        length = r * float(rng.uniform(0.0, 0.8))
        tone = float(rng.uniform(70.0, 150.0))
        warm = float(rng.uniform(0.85, 1.1))
        return "pebble", length, 2.0 * r, 2.0 * r, (tone / warm, tone, tone * warm)

    def _place(
        self,
        rng: np.random.Generator,
        zone: str,
        landing: tuple[float, float, float],
        gear: GearConfig,
        clamp: ClampConfig,
    ) -> Item | None:
        kind, length, width, height, color = self._shape(rng)
        x0, y0, th = landing
        c, s = math.cos(th), math.sin(th)
        sw = self.sweep
        for _ in range(400):
            yaw = float(rng.uniform(0.0, math.pi))
            item = Item(kind, zone, 0.0, 0.0, yaw, length, width, height, color)
            rho = item.footprint_m
            if zone == "sweep":
                x = float(rng.choice([-1.0, 1.0])) * float(
                    rng.uniform(sw.inner_m + rho + 0.004, sw.outer_m - rho - CLEARANCE_M)
                )
                y = float(rng.uniform(-sw.half_length_m + rho, sw.half_length_m - rho))
            else:
                if zone == "between":
                    a = float(rng.uniform(-1.0, 1.0)) * (0.5 * gear.spacing_m - gear.radius_m)
                    b = float(rng.uniform(-0.5, 0.5)) * gear.length_m
                else:
                    a = float(rng.uniform(-0.5, 0.5)) * (gear.spacing_m + 2.0 * self.cfg.near_m)
                    b = float(rng.choice([-1.0, 1.0])) * (
                        0.5 * gear.length_m + float(rng.uniform(0.0, self.cfg.near_m))
                    )
                x, y = x0 + c * a - s * b, y0 + s * a + c * b
            p = np.array([x, y])
            if abs(x) > DECK_HALF_M[0] - rho or abs(y) > DECK_HALF_M[1] - rho:
                continue
            if abs(x) > 0.5 * clamp.gap_open_m - rho - CLEARANCE_M:
                continue  # in or against a jaw
            near = min(_skid_distance(p, x0, y0, th, gear), _skid_distance(p, 0.0, y0, 0.0, gear))
            if near < rho + CLEARANCE_M:
                continue
            if zone == "between" and not (
                _between(p, x0, y0, th, gear, rho + CLEARANCE_M)
                and _between(p, 0.0, y0, 0.0, gear, rho + CLEARANCE_M)
            ):
                continue
            ring = np.array([[x + rho * math.cos(a), y + rho * math.sin(a), 0.0] for a in _RING])
            in_sweep = bool(sw.contains(ring, SWEEP_CLEAR_M).any())
            if (zone == "sweep") != in_sweep or (zone == "sweep" and not sw.contains(ring).all()):
                continue
            if any(
                math.hypot(x - o.x_m, y - o.y_m) < rho + o.footprint_m + APART_M for o in self.items
            ):
                continue
            return Item(kind, zone, x, y, yaw, length, width, height, color)
        return None

    # -- what the world does with them ------------------------------------------------------
    def weights_n(self) -> list[float]:
        """Each item's weight in water, newtons."""
        rho = self.cfg.density_kg_m3
        return [(rho - WATER_KG_M3) * GRAVITY * it.volume_m3() for it in self.items]

    def top_m(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the highest item over deck points (x, y), 0 where there is none."""
        z = np.zeros(np.shape(x))
        for it in self.items:
            z = np.maximum(z, it.top_m(x, y))
        return z

    def primitives(self, detail: np.ndarray) -> list[Capsule | Box]:
        out: list[Capsule | Box] = []
        for it in self.items:
            if it.kind == "pebble":
                r = 0.5 * it.width_m
                d = 0.5 * it.length_m * np.array([math.cos(it.yaw_rad), math.sin(it.yaw_rad), 0.0])
                c = np.array([it.x_m, it.y_m, r])
                out.append(Capsule(c - d, c + d, r, it.color_bgr, detail, 0.0006, 0.7))
            else:
                half = (0.5 * it.length_m, 0.5 * it.width_m, 0.5 * it.height_m)
                T = g.pose(g.rot_z(it.yaw_rad), (it.x_m, it.y_m, 0.5 * it.height_m))
                out.append(Box(T, half, it.color_bgr, detail, 0.0006, 0.5))
        return out

    def truth(self) -> list[dict]:
        return [
            {
                "kind": it.kind,
                "zone": it.zone,
                "center_platform_m": [it.x_m, it.y_m, 0.5 * it.height_m],
                "height_m": it.height_m,
                "footprint_m": it.footprint_m,
            }
            for it in self.items
        ]


_RING = np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)


def items_in_sweep(clutter: list[dict], sweep: JawSweep, margin_m: float = 0.0) -> list[dict]:
    """The items of a truth's ``extras["clutter"]`` (see :meth:`DeckClutter.truth`) that reach
    into ``sweep`` (``margin_m`` inside its bounds)."""
    out = []
    for c in clutter:
        x, y, z = c["center_platform_m"]
        rho = c["footprint_m"]
        ring = np.array([[x + rho * math.cos(a), y + rho * math.sin(a), z] for a in _RING])
        ring = np.vstack([ring, [x, y, z]])
        if sweep.contains(ring, -margin_m).any():
            out.append(c)
    return out
