"""Water clutter that moves: marine snow, rising bubbles, a drifting fishing net.

Each effect keeps its own state, advances with ``step(dt)`` from its own random stream, and hands
the renderer primitives in the scene frame (z up).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cormorant.sim.render import Lines, Particles
from cormorant.sim.scenarios import NetConfig


class MarineSnow:
    """Specks drifting with the current in a box that follows ``centre`` (wrapping around)."""

    def __init__(
        self,
        rng: np.random.Generator,
        density_per_m3: float,
        half_m: tuple[float, float, float],
        current_mps: tuple[float, float, float],
    ) -> None:
        self.rng = rng
        self.half = np.asarray(half_m, np.float64)
        n = int(round(density_per_m3 * float(np.prod(2 * self.half))))
        self.pos = rng.uniform(-self.half, self.half, (n, 3))
        self.vel = np.asarray(current_mps) + rng.normal(0, 0.004, (n, 3))
        self.vel[:, 2] -= rng.uniform(0.0, 0.006, n)  # slow sinking
        self.mean_vel = self.vel.copy()
        self._acc = 0.0
        self.radii = rng.uniform(0.0003, 0.0012, n)
        self.bright = rng.uniform(0.35, 1.0, n)
        self.centre = np.zeros(3)

    def step(self, dt: float) -> None:
        if not len(self.pos):
            return
        self.pos += self.vel * dt
        self._acc += dt
        if self._acc >= 0.1:  # turbulence: nudge the velocities ten times a second
            self.vel += self.rng.normal(0, 0.002, self.vel.shape)
            self.vel += (self.mean_vel - self.vel) * 0.1
            self._acc = 0.0

    def particles(self, centre: np.ndarray | None = None) -> Particles:
        c = self.centre if centre is None else np.asarray(centre)
        rel = (self.pos - c + self.half) % (2 * self.half) - self.half
        return Particles(rel + c, self.radii, "snow", self.bright)


class Bubbles:
    """Bubbles born at the bottom of a volume at ``rate_per_s``, rising and wobbling."""

    def __init__(
        self,
        rng: np.random.Generator,
        rate_per_s: float,
        lo_m: tuple[float, float, float],
        hi_m: tuple[float, float, float],
    ) -> None:
        self.rng = rng
        self.rate = rate_per_s
        self.lo = np.asarray(lo_m, np.float64)
        self.hi = np.asarray(hi_m, np.float64)
        self.pos = np.zeros((0, 3))
        self.radii = np.zeros(0)
        self.rise = np.zeros(0)
        self.phase = np.zeros(0)
        self.t = 0.0

    def step(self, dt: float) -> None:
        self.t += dt
        n_new = self.rng.poisson(self.rate * dt) if self.rate > 0 else 0
        if n_new:
            p = self.rng.uniform(self.lo, self.hi, (n_new, 3))
            p[:, 2] = self.lo[2]
            self.pos = np.concatenate([self.pos, p])
            self.radii = np.concatenate([self.radii, self.rng.uniform(0.001, 0.004, n_new)])
            self.rise = np.concatenate([self.rise, self.rng.uniform(0.18, 0.32, n_new)])
            self.phase = np.concatenate([self.phase, self.rng.uniform(0, 2 * np.pi, n_new)])
        if len(self.pos):
            self.pos[:, 2] += self.rise * dt
            wob = 0.03 * np.cos(6.0 * self.t + self.phase) * dt
            self.pos[:, 0] += wob
            self.pos[:, 1] += 0.5 * wob
            keep = self.pos[:, 2] < self.hi[2]
            self.pos, self.radii = self.pos[keep], self.radii[keep]
            self.rise, self.phase = self.rise[keep], self.phase[keep]

    def particles(self) -> Particles:
        return Particles(self.pos.copy(), self.radii.copy(), "bubble")


class DriftingNet:
    """A square-mesh net drifting and undulating at some height over the platform."""

    def __init__(self, rng: np.random.Generator, cfg: NetConfig) -> None:
        self.cfg = cfg
        self.t = 0.0
        self.phase = rng.uniform(0, 2 * np.pi, 3)
        self.tilt = rng.uniform(-0.15, 0.15)
        self.jitter = rng.normal(0, 0.12 * cfg.mesh_m, (64, 64, 2))

    def step(self, dt: float) -> None:
        self.t += dt

    def centre_m(self) -> np.ndarray:
        c = self.cfg
        return np.array(
            [c.start_m[0] + c.drift_mps[0] * self.t, c.start_m[1] + c.drift_mps[1] * self.t]
        )

    def knots(self) -> np.ndarray:
        """(rows, cols, 3) knot positions in the platform frame."""
        c = self.cfg
        nu = min(63, max(2, int(c.size_m[0] / c.mesh_m) + 1))
        nv = min(63, max(2, int(c.size_m[1] / c.mesh_m) + 1))
        u = np.linspace(-c.size_m[0] / 2, c.size_m[0] / 2, nu)
        v = np.linspace(-c.size_m[1] / 2, c.size_m[1] / 2, nv)
        U, V = np.meshgrid(u, v)
        U = U + self.jitter[:nv, :nu, 0]
        V = V + self.jitter[:nv, :nu, 1]
        ang = self.tilt + 0.1 * np.sin(0.2 * self.t + self.phase[0])
        ca, sa = np.cos(ang), np.sin(ang)
        ctr = self.centre_m()
        X = ctr[0] + ca * U - sa * V
        Y = ctr[1] + sa * U + ca * V
        w = self.t
        Z = c.height_m + c.wave_m * (
            np.sin(9.0 * U + 1.3 * w + self.phase[1]) * np.cos(7.0 * V + 0.9 * w + self.phase[2])
        )
        return np.stack([X, Y, Z], axis=-1)

    def lines(self, support: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> Lines:
        """The threads as polylines through the knots. With ``support`` (the height of what is
        beneath, over deck points x, y) the net is draped: each thread is sampled every
        ``DRAPE_STEP_M`` and lies on whatever its free surface would pass through."""
        k = self.knots()
        polys = [k[i] for i in range(k.shape[0])] + [k[:, j] for j in range(k.shape[1])]
        r = self.cfg.strand_radius_m
        if support is not None:
            polys = [_draped(p, support, r) for p in polys]
        return Lines(polys, r, (45.0, 60.0, 55.0))


DRAPE_STEP_M = 0.003  # a draped thread follows what it lies on at this spacing


def _draped(
    poly: np.ndarray, support: Callable[[np.ndarray, np.ndarray], np.ndarray], r: float
) -> np.ndarray:
    """``poly`` resampled every ``DRAPE_STEP_M`` and lifted to lie on ``support`` (+ r)."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / DRAPE_STEP_M)) + 1)
    si = np.linspace(0.0, s[-1], n)
    p = np.stack([np.interp(si, s, poly[:, k]) for k in range(3)], axis=1)
    p[:, 2] = np.maximum(p[:, 2], support(p[:, 0], p[:, 1]) + r)
    return p
