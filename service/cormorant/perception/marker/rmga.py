"""Real-time Multi-step GA (seed 001 §3.2, seed 002 §2.2): evolve marker poses frame after frame.

A population of assumed models (poses: position + unit quaternion) is seeded in the search volume
in front of the camera. Every stereo frame the population that survived the previous frame is
re-scored on the new images (the marker moved little in 33 ms, so it starts near the answer) and
evolved for the frame's budget: elitism, tournament selection, blend crossover (positions
arithmetic, orientations by normalised lerp), Gaussian mutation at several scales, and a few
immigrants drawn fresh from the volume each generation so a second peak is never out of reach. The
budget is either a time box on a clock (the bus node: wall clock, 33 ms frame period minus the
image preparation) or a fixed number of generations (tests and benchmarks: deterministic). The best
individual is then polished by :mod:`cormorant.perception.marker.refine`. The marker is recognised
when the fitness is >= the threshold (0.3); after ``lost_frames`` frames below it the population is
re-seeded from the whole volume.

Seeding draws a pixel uniformly over the left image and a range uniformly in the volume's depth,
and back-projects: every seeded model is at least partly in view, which uniform sampling of a box
does not give. Immigrants are drawn for the frame in one batch and each used once.

While the marker is held (recognised in the last frame), :meth:`RMGA.prepare` makes the next
frame's hue masks only in a window around it (:meth:`RMGA.roi`); the colour conversion is most of
a frame's preparation and the tracked marker needs a fifth of the image. The tracker also keeps
how much of the mounting face's cut the images show (:class:`~.marker_refine.FaceShare`), a
property of the marker as built that the finish uses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cormorant.camera.marker_model import MarkerModel
from cormorant.clock import Clock
from cormorant.config import MarkerConfig
from cormorant.perception.marker.fitness import (
    Fitness,
    HueGates,
    MarkerFrame,
    Roi,
    StereoGeometry,
    prepare_frame,
    project_model,
)
from cormorant.perception.marker.pose import (
    nlerp,
    normalize_quat,
    perturb_quat,
    quat_to_rot,
    random_quat_near_identity,
)
from cormorant.perception.marker.refine import FaceShare, refine_pose

#: the window of :meth:`RMGA.roi`: ball image radii around each ball, and pixels for the motion
ROI_RADII = 2.5
ROI_MARGIN_PX = 24.0
#: immigrants drawn at a time (about 10 generations' worth while tracking)
_POOL = 64


class _PerfClock:
    """Monotonic seconds for time boxes when no clock is given."""

    def now(self) -> float:
        return time.perf_counter()

    def monotonic(self) -> float:
        return time.perf_counter()

    def sleep(self, seconds: float) -> None:  # pragma: no cover - protocol completeness
        time.sleep(max(0.0, seconds))


@dataclass
class MarkerEstimate:
    """What one frame gave: the best model and how it was reached."""

    detected: bool
    fitness: float
    position_m: np.ndarray
    quaternion_xyzw: np.ndarray
    generations: int
    ms: float
    prepare_ms: float = 0.0
    refined: bool = False
    reseeded: bool = False
    projected_px: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)

    def as_json(self) -> dict:
        """The offline tool's output (``docs/formats.md``): pose only when recognised."""
        return {
            "detected": self.detected,
            "fitness": round(float(self.fitness), 4),
            "position_m": [round(float(v), 5) for v in self.position_m] if self.detected else None,
            "quaternion_xyzw": [round(float(v), 6) for v in self.quaternion_xyzw]
            if self.detected
            else None,
            "generations": self.generations,
            "ms": round(self.ms, 2),
        }


class RMGA:
    """The tracker: one population carried from frame to frame (not thread-safe; one owner)."""

    def __init__(
        self,
        model: MarkerModel,
        geom: StereoGeometry,
        cfg: MarkerConfig | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.model = model
        self.geom = geom
        self.cfg = cfg or MarkerConfig()
        self.clock: Clock = clock or _PerfClock()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.fitness = Fitness(
            model,
            geom,
            self.cfg.inner_points,
            self.cfg.outer_points,
            self.cfg.outer_radius_ratio,
        )
        self.gates = HueGates.of(self.cfg)
        self.lo = np.array(self.cfg.search_min_m, dtype=np.float64)
        self.hi = np.array(self.cfg.search_max_m, dtype=np.float64)
        if np.any(self.hi <= self.lo):
            raise ValueError("marker search volume: search_max_m must exceed search_min_m")
        self.max_tilt = np.radians(self.cfg.search_max_tilt_deg)
        n = self.cfg.population
        self.pos, self.quat = self.seed(n)
        self.fit = np.full(n, -1.0)
        self.lost = self.cfg.lost_frames  # start as lost: the first frame searches everywhere
        self.frames = 0
        self._pool: tuple[np.ndarray, np.ndarray, MarkerFrame] | None = None
        self._held: tuple[np.ndarray, np.ndarray] | None = None  # last recognised pose
        #: how much of the mounting face's cut the images show (a property of the marker)
        self.face = FaceShare()

    # -- population ---------------------------------------------------------------------------
    def seed(self, n: int, frame: MarkerFrame | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``n`` poses in view, near-facing.

        Half are a random left-image pixel at a random range. Given a frame, the other half put a
        random ball on a random pixel of its hue in the left image, at the range of a random pixel
        of the same hue on the same row of the right image (rectified: the epipolar line): the
        initial population of seed 001 is random in the search space, this only draws it where
        the images say the balls may be, so acquisition takes frames, not seconds.
        """
        w, h = self.geom.size
        P = self.geom.P["left"]
        f, cx, cy = P[0, 0], P[0, 2], P[1, 2]
        u = self.rng.uniform(0, w, n)
        v = self.rng.uniform(0, h, n)
        z = self.rng.uniform(max(self.lo[2], 0.05), self.hi[2], n)
        quat = random_quat_near_identity(n, self.max_tilt, self.rng)
        ball = np.full(n, -1)
        if frame is not None:
            nb = len(self.model.spheres)
            fb = f * self.geom.baseline_m
            first = n // 2
            which = self.rng.integers(nb, size=n - first)
            pick = self.rng.random((n - first, 5))
            for b in range(nb):  # vectorised over the individuals drawn onto ball b
                sel = np.flatnonzero(which == b)
                pix = frame.hue_pixels("left", b)
                if len(sel) == 0 or len(pix) == 0:
                    continue
                r = pick[sel]
                k = pix[(r[:, 0] * len(pix)).astype(np.intp)]
                row, col = np.divmod(k, w)
                i = first + sel
                u[i], v[i] = col + r[:, 1], row + r[:, 2]
                ball[i] = b
                # a pixel of the same hue on the same row of the right image, left of it (the
                # epipolar line of a rectified pair): ``hue_pixels`` are sorted row-major
                right = frame.hue_pixels("right", b)
                lo = np.searchsorted(right, row * w)
                hi = np.searchsorted(right, row * w + col)
                has = hi > lo
                j = np.minimum(lo + (r[:, 3] * (hi - lo)).astype(np.intp), len(right) - 1)
                d = u[i] - (right[j] - row * w + r[:, 4]) if len(right) else np.zeros(len(i))
                z[i] = np.where(has, np.clip(fb / np.maximum(d, 0.5), self.lo[2], self.hi[2]), z[i])
        xr = np.stack([(u - cx) / f * z, (v - cy) / f * z, z], axis=1)
        centre = xr @ self.geom.R1  # rectified -> left optical frame
        # where the drawn point is a ball's centre, the marker origin sits back from it
        offs = np.zeros((n, 3))
        sel = ball >= 0
        if sel.any():
            r = quat_to_rot(quat[sel])
            offs[sel] = np.einsum("nij,nj->ni", r, self.model.positions_m[ball[sel]])
        return np.clip(centre - offs, self.lo, self.hi), quat

    def _immigrants(self, k: int, frame: MarkerFrame) -> tuple[np.ndarray, np.ndarray]:
        """``k`` fresh individuals for this frame: :meth:`seed` draws them in batches per frame
        (one call instead of one a generation; each is still used once)."""
        pool = self._pool
        if pool is None or pool[2] is not frame or len(pool[0]) < k:
            pos, quat = self.seed(max(k, _POOL), frame)
            pool = (pos, quat, frame)
        self._pool = (pool[0][k:], pool[1][k:], frame)
        return pool[0][:k], pool[1][:k]

    def _clip(self, pos: np.ndarray) -> np.ndarray:
        return np.clip(pos, self.lo, self.hi)

    def _generation(self, frame: MarkerFrame) -> None:
        cfg, rng = self.cfg, self.rng
        n = len(self.fit)
        order = np.argsort(-self.fit)
        self.pos, self.quat, self.fit = self.pos[order], self.quat[order], self.fit[order]
        n_elite = min(cfg.elite, n)
        # while nothing is recognised, explore harder: a third of each generation is fresh
        frac = cfg.immigrants if self.fit[0] >= cfg.threshold else max(cfg.immigrants, 0.3)
        n_imm = int(round(frac * n))
        n_child = n - n_elite - n_imm
        # tournament selection (size 3) on the sorted population: lower index = fitter
        a = rng.integers(0, n, (n_child, 3)).min(axis=1)
        b = rng.integers(0, n, (n_child, 3)).min(axis=1)
        pa, pb = self.pos[a], self.pos[b]
        qa, qb = self.quat[a], self.quat[b]
        cross = rng.random(n_child) < cfg.crossover_rate
        alpha = rng.uniform(-0.25, 1.25, n_child)  # BLX-0.25
        alpha = np.where(cross, alpha, 1.0)
        c_pos = alpha[:, None] * pa + (1 - alpha[:, None]) * pb
        c_quat = nlerp(qb, qa, np.clip(alpha, 0, 1))
        # mutation at one of several scales, proportional to range (pixel-sized steps)
        mut = rng.random(n_child) < cfg.mutation_rate
        mut |= ~cross  # a plain copy of a parent is always mutated
        scale = rng.choice([0.05, 0.2, 1.0, 3.0], n_child) * mut
        depth = np.clip(c_pos[:, 2], 0.1, None) / 0.6
        sig_p = cfg.mutation_position_m * scale * depth
        c_pos = c_pos + rng.normal(size=(n_child, 3)) * sig_p[:, None] * np.array([1, 1, 2.5])
        c_quat = perturb_quat(c_quat, np.radians(cfg.mutation_rotation_deg) * scale, rng)
        i_pos, i_quat = self._immigrants(n_imm, frame)
        new_pos = np.vstack([self._clip(c_pos), i_pos])
        new_quat = np.vstack([c_quat, i_quat])
        new_fit = self.fitness(frame, new_pos, new_quat)
        self.pos = np.vstack([self.pos[:n_elite], new_pos])
        self.quat = np.vstack([self.quat[:n_elite], new_quat])
        self.fit = np.concatenate([self.fit[:n_elite], new_fit])

    # -- one frame ----------------------------------------------------------------------------
    def track(self, frame: MarkerFrame, budget_s: float | None = None) -> MarkerEstimate:
        """Evolve on one prepared frame and return the best model.

        ``budget_s`` overrides the configured time box (the node subtracts the preparation time).
        """
        cfg = self.cfg
        t0 = self.clock.monotonic()
        wall0 = time.perf_counter()
        reseeded = False
        if self.lost >= cfg.lost_frames:
            # lost: the old population sits on a false peak or on nothing; start over
            self.pos, self.quat = self.seed(cfg.population, frame)
            reseeded = True
            self.lost = 0
        self.fit = self.fitness(frame, self.pos, self.quat)
        box = cfg.time_box_s if budget_s is None else budget_s
        gens = 0
        while True:
            if cfg.generations_per_frame is not None:
                if gens >= cfg.generations_per_frame:
                    break
            elif gens >= 1 and self.clock.monotonic() - t0 >= box:
                break
            if gens >= cfg.max_generations:
                break
            self._generation(frame)
            gens += 1
        best = int(np.argmax(self.fit))
        pos, quat, fit = self.pos[best].copy(), self.quat[best].copy(), float(self.fit[best])
        refined = False
        if cfg.refine and fit >= 0.5 * cfg.threshold:
            r = refine_pose(frame, pos, quat, self.model, self.geom, face=self.face)
            if r is not None:
                rp, rq, rms_px = r
                rf = float(self.fitness(frame, rp[None], rq[None])[0])
                # eq 1 is coarse (a ghost a few px off can score as well as the truth), so the
                # finish is judged by how well it explains the measured silhouettes, provided
                # eq 1 still recognises it
                r_px = float(np.mean(project_model(rp[None], rq[None], self.model, self.geom)
                                     .radius["left"]))  # fmt: skip
                good = rms_px <= max(1.0, 0.05 * r_px) and rf >= max(cfg.threshold, fit - 0.35)
                if good and np.all(rp >= self.lo) and np.all(rp <= self.hi):
                    pos, quat, fit, refined = rp, rq, rf, True
                    worst = int(np.argmin(self.fit))
                    self.pos[worst], self.quat[worst], self.fit[worst] = rp, rq, rf
        detected = fit >= cfg.threshold
        self.lost = 0 if detected else self.lost + 1
        self._held = (pos.copy(), quat.copy()) if detected else None
        self.frames += 1
        projected = project_model(pos[None], quat[None], self.model, self.geom).pixels(0)
        ms = (time.perf_counter() - wall0) * 1000.0 + frame.prepare_ms
        return MarkerEstimate(
            detected=detected,
            fitness=fit,
            position_m=pos,
            quaternion_xyzw=normalize_quat(quat),
            generations=gens,
            ms=ms,
            prepare_ms=frame.prepare_ms,
            refined=refined,
            reseeded=reseeded,
            projected_px=projected,
        )

    def roi(self, margin_px: float = ROI_MARGIN_PX) -> Roi | None:
        """Where the next frame's masks are needed: around the marker while it is held.

        Each camera's window covers every ball of the last recognised pose out to
        :data:`ROI_RADII` of its image radius (the envelope ring and the finish's rays reach 1.8)
        plus ``margin_px`` for the motion of a frame. None (the whole image) while nothing is
        held: at the start, once lost, after :meth:`reset` or :meth:`start_near`.
        """
        if self._held is None or self.lost > 0:
            return None
        proj = project_model(self._held[0][None], self._held[1][None], self.model, self.geom)
        out: Roi = {}
        for cam in ("left", "right"):
            c, r = proj.centres[cam][0], proj.radius[cam][0]
            reach = ROI_RADII * r[:, None] + margin_px
            lo, hi = np.min(c - reach, axis=0), np.max(c + reach, axis=0)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                return None
            out[cam] = (int(np.floor(lo[0])), int(np.floor(lo[1])),
                        int(np.ceil(hi[0])) + 1, int(np.ceil(hi[1])) + 1)  # fmt: skip
        return out

    def prepare(
        self,
        left: np.ndarray,
        right: np.ndarray,
        gates: HueGates | None = None,
        stamp: float = 0.0,
    ) -> MarkerFrame:
        """:func:`prepare_frame` for this tracker: only around the marker while it is held."""
        return prepare_frame(
            left, right, self.geom, self.model, gates or self.gates, stamp, roi=self.roi()
        )

    def start_near(
        self,
        position_m: np.ndarray,
        quat_xyzw: np.ndarray,
        sigma_m: float = 0.03,
        sigma_rad: float = np.radians(8.0),
    ) -> None:
        """Seed the population around a pose known roughly (from navigation, or a last fix)."""
        n = self.cfg.population
        pos = np.asarray(position_m, float)[None] + self.rng.normal(0, sigma_m, (n, 3))
        quat = perturb_quat(np.tile(normalize_quat(np.asarray(quat_xyzw, float)), (n, 1)),
                            sigma_rad, self.rng)  # fmt: skip
        self.pos, self.quat = self._clip(pos), quat
        self.fit = np.full(n, -1.0)
        self.lost = 0
        self._held = None

    def reset(self) -> None:
        """Forget the population (a new trial, a new vehicle)."""
        self.pos, self.quat = self.seed(self.cfg.population)
        self.fit = np.full(self.cfg.population, -1.0)
        self.lost = self.cfg.lost_frames
        self._held = None
