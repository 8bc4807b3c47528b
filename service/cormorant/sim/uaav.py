"""The UAAV landing world of seed 000: platform, clamp, four pressure sensors, a landing gear.

Frames: the platform frame (origin at the centre of the clamping region on the deck, x along
the jaw travel, y along the skids' nominal direction, z up); the station's stereo camera sits on
a mast behind the platform looking down obliquely at the clamping region
(``calibration.platform_T_camera``).

The vehicle's story is a small phase machine: ``approaching`` (hovering above, swaying)
-> ``descending`` -> ``landed`` (touchdown spike, then its weight with the hydrodynamic
fluctuation of a live vehicle) -> ``pressing`` (take-off intent: downward thrust adds a
sustained extra load) -> ``lifting`` once the jaws are open (else it presses until
``press_timeout_s``, rests and retries) -> ``gone``. Debris sinks and settles, static, and stays.

The mechanism's truth for the shovel chamfer is eqs 1-3 of seed 000: a landing with
``Phi <= 0`` is guided (while the jaws close, the gear slides to the clamp axis and its angle
goes to 0, then it is held); a landing with ``Phi > 0`` jams (the jaws meet the turned gear and
the load rises without a hold).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.config import ClampConfig, Settings
from cormorant.control.clamp import feasibility
from cormorant.msgs.types import ClampCmd, ClampStatus, NavPose, NavReset, SimTruth, ThrusterCmd
from cormorant.sim import geometry as g
from cormorant.sim import textures
from cormorant.sim.clamp import ClampMechanism
from cormorant.sim.clutter import DeckClutter
from cormorant.sim.effects import Bubbles, DriftingNet, MarineSnow
from cormorant.sim.render import (
    Box,
    Capsule,
    Plane,
    RenderSetup,
    Scene,
    StereoRenderer,
    WaterOptics,
)
from cormorant.sim.scenarios import CameraConfig, Scenario

GONE_HEIGHT_M = 0.5
MAX_DT_S = 0.005  # the physics step never exceeds 5 ms


def substep(dt: float, step: Callable[[float], None], max_dt: float = MAX_DT_S) -> None:
    """Run ``step`` over ``dt`` seconds in equal sub-steps of at most ``max_dt`` (none if dt <= 0).

    Both worlds use it, so a caller's frame period never changes the physics' resolution.
    """
    if dt <= 0:
        return
    n = max(1, math.ceil(dt / max_dt - 1e-9))
    for _ in range(n):
        step(dt / n)


def camera_calibration(scenario: Scenario) -> StereoCalibration:
    """The simulated camera of a uaav scenario, mounted where the scenario puts it (what the
    camera's twin publishes)."""
    cam = scenario.camera
    ptc = g.look_at(np.array(cam.position_m), np.array(cam.look_at_m))
    return make_calibration(cam, ptc, f"simulated camera of scenario {scenario.name}")


def make_calibration(
    cam: CameraConfig, platform_T_camera: np.ndarray | None, source: str = "simulated camera"
) -> StereoCalibration:
    """The simulated camera's calibration: what its twin publishes for perception to use."""
    calib = StereoCalibration.ideal(
        cam.width, cam.height, cam.focal_px, cam.baseline_m, platform_T_camera
    )
    calib.source = source
    calib.D_l = np.asarray(cam.distortion, np.float64)
    calib.D_r = np.asarray(cam.distortion, np.float64)
    rx, ry, rz = (math.radians(v) for v in cam.right_rotation_deg)
    if rx or ry or rz or cam.right_focal_scale != 1.0:
        # a real rig: the right camera slightly turned and with its own focal length; its
        # centre stays at baseline_m along the left camera's x (X_r = R X_l + T)
        R = g.rot_z(rz) @ g.rot_y(ry) @ g.rot_x(rx)
        calib.R = R
        calib.T = (-R @ np.array([cam.baseline_m, 0.0, 0.0])).reshape(3, 1)
        K = calib.K_r.copy()
        K[0, 0] *= cam.right_focal_scale
        K[1, 1] *= cam.right_focal_scale
        calib.K_r = K
    return calib


DECK_TEXEL_M = 0.0006
DECK_SIZE_M = (0.70, 0.80)


@functools.lru_cache(maxsize=4)
def _uaav_textures(seed: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """The surfaces of a seed's station (read-only, so worlds of one seed share them)."""
    r_tex = np.random.default_rng(np.random.SeedSequence(seed).spawn(6)[3])
    texel = DECK_TEXEL_M
    w, h = DECK_SIZE_M
    deck = textures.platform_texture(r_tex, int(h / texel), int(w / texel), texel)
    sand = textures.sand_texture(r_tex, 700, 700)
    details = tuple(textures.detail_texture(r_tex) for _ in range(3))
    for a in (deck, sand, *details):
        a.setflags(write=False)
    return deck, sand, details


class BandNoise:
    """A band-limited signal of unit rms: a sum of sinusoids with seeded frequencies/phases."""

    def __init__(self, rng: np.random.Generator, band_hz: tuple[float, float], n: int = 9):
        lo, hi = band_hz
        self.f = rng.uniform(lo, hi, n)
        self.ph = rng.uniform(0, 2 * np.pi, n)
        a = rng.uniform(0.5, 1.0, n)
        self.a = a / math.sqrt(float(np.sum(a**2)) / 2.0)

    def __call__(self, t: float) -> float:
        return float(np.sum(self.a * np.sin(2 * np.pi * self.f * t + self.ph)))


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


class UaavWorld:
    profile = "uaav"

    def __init__(self, scenario: Scenario, seed: int = 1, settings: Settings | None = None):
        self.spec = scenario
        self.scenario = scenario.name
        self.seed = seed
        self.cfg: ClampConfig = (settings or Settings()).clamp
        u = scenario.uaav
        self.u = u
        ss = np.random.SeedSequence(seed)
        streams = [np.random.default_rng(s) for s in ss.spawn(7)]
        r_phys, r_press, _r_render, _r_tex, r_fx, r_net, r_clutter = streams
        self.rng = r_phys
        self.rng_press = r_press
        self.calibration = camera_calibration(scenario)
        ptc = self.calibration.platform_T_camera
        assert ptc is not None  # a uaav scenario's camera is always mounted
        self.platform_T_camera: np.ndarray = ptc
        self.camera_T_platform = g.inv(self.platform_T_camera)
        self.clamp = ClampMechanism(self.cfg)
        self._t = 0.0
        self.stamp_offset = 0.0

        # the vehicle (or debris) and its story
        self.object = u.object
        self.phase = "approaching" if u.object != "none" else "empty"
        self.phase_t0 = 0.0
        self.theta_land = math.radians(u.angle_deg)
        self.landing = (u.offset_x_m, u.offset_y_m, self.theta_land)
        self.feas = feasibility(u.offset_x_m, u.offset_y_m, self.theta_land, self.cfg)
        radius = u.gear.radius_m if u.object == "gear" else u.debris_size_m[2] / 2
        self.z_rest = radius
        self.x, self.y = u.offset_x_m - 0.04, u.offset_y_m - 0.05
        self.z = u.start_height_m
        self.theta = self.theta_land + math.radians(8.0)
        self.wobble = BandNoise(r_phys, (0.3, 0.9), 4)
        self.wobble_y = BandNoise(r_phys, (0.3, 0.9), 4)
        self.fluct = BandNoise(r_press, u.fluct_band_hz)
        self.cop_x = BandNoise(r_press, u.fluct_band_hz)
        self.cop_y = BandNoise(r_press, u.fluct_band_hz)
        self.rock = [BandNoise(r_phys, u.fluct_band_hz, 5) for _ in range(3)]
        self.tare = r_press.normal(0, 0.02, 4)
        # pebbles and shells lie there from the start: their weight is part of the tare
        self.clutter = DeckClutter(r_clutter, scenario.clutter, self.landing, u.gear, self.cfg)
        for it, w_n in zip(self.clutter.items, self.clutter.weights_n(), strict=True):
            self.tare = self.tare + w_n * self._shares(it.x_m, it.y_m)
        self.touchdown_t: float | None = None
        self.press_attempts = 0
        self.jammed = False
        self.guided = False
        self.load_n = 0.0
        self.forces = (0.0, 0.0, 0.0, 0.0)

        # water clutter
        w = scenario.water
        self.snow = MarineSnow(r_fx, w.snow_per_m3, (0.45, 0.5, 0.3), w.current_mps)
        self.snow.centre = np.array([0.0, -0.05, 0.2])
        self.bubbles = Bubbles(r_fx, w.bubbles_per_s, (-0.3, -0.25, -0.05), (0.3, 0.3, 0.45))
        self.net = DriftingNet(r_net, scenario.net) if scenario.net.enabled else None

        # static scene and textures
        texel = DECK_TEXEL_M
        deck_w = DECK_SIZE_M[0]
        deck_tex, sand, details = _uaav_textures(seed)
        self.planes = [
            Plane(g.pose(), deck_tex, texel, -deck_w / 2, -0.40, key="deck"),
            Plane(g.pose(t=(0, 0, -0.30)), sand, 0.003, -1.05, -1.05, key="sand"),
        ]
        self.skid_detail, self.jaw_detail, self.debris_detail = details
        optics = WaterOptics(w.attenuation_per_m, w.backscatter_bgr, w.noise_dn, w.blur_px)
        # the render stream (_r_render), by name (spawn 2 of the seed), for renderers elsewhere;
        # the mast camera never moves
        self.render_setup = RenderSetup(self.calibration, optics, seed, (2,), static_camera=True)

    # -- SimWorld ---------------------------------------------------------------------------
    @functools.cached_property
    def renderer(self) -> StereoRenderer:
        """This world's own renderer, made when a frame is first drawn here: a world that only
        serves its twins (the simulator's process) never pays for the noise bank."""
        return self.render_setup.make()

    @property
    def t(self) -> float:
        return self._t

    def finished(self) -> bool:
        if self._t >= self.spec.duration_s:
            return True
        return self.phase == "gone" and self._t - self.phase_t0 > 1.0

    def step(self, dt: float) -> None:
        """Advance by dt seconds; a dt above 5 ms is split into equal sub-steps <= 5 ms."""
        substep(dt, self._step)

    def _step(self, dt: float) -> None:
        self._t += dt
        self._vehicle(dt)
        width = self._object_width() if self._between_jaws() else None
        self.clamp.step(dt, width)
        self._guide()
        self._pressure()
        self.snow.step(dt)
        self.bubbles.step(dt)
        if self.net is not None:
            self.net.step(dt)

    def scene_T_camera(self) -> np.ndarray:
        """The left camera's pose in the scene (platform) frame."""
        return self.platform_T_camera

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        return self.renderer.render(self.platform_T_camera, self.scene())

    def render_frame(self, timeout_s: float = 0.0) -> tuple[None, np.ndarray, np.ndarray]:
        """The pair now, for a twin holding this world directly (one thread)."""
        return None, *self.render_stereo()

    def pressure_forces_n(self) -> tuple[float, float, float, float]:
        return self.forces

    def clamp_command(self, cmd: ClampCmd) -> None:
        self.clamp.command(cmd)

    def clamp_status(self) -> ClampStatus:
        return self.clamp.status(self._t + self.stamp_offset)

    def nav_pose(self) -> NavPose:
        return NavPose(stamp=self._t + self.stamp_offset, position_m=(0.0, 0.0, 0.0), yaw_rad=0.0)

    def nav_reset(self, reset: NavReset) -> None:
        """The UAAV station has no navigation sensor; a reset is ignored."""

    def thruster_command(self, cmd: ThrusterCmd) -> None:
        """The UAAV station has no thrusters; a command is ignored."""

    # -- the vehicle ------------------------------------------------------------------------
    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        self.phase_t0 = self._t

    def _vehicle(self, dt: float) -> None:
        u = self.u
        tau = self._t - self.phase_t0
        if self.phase == "approaching":
            self._hover(1.0)
            if self._t >= u.start_delay_s:
                self._set_phase("descending")
        elif self.phase == "descending":
            self.z -= u.descent_speed_mps * dt
            total = max(u.start_height_m - self.z_rest, 1e-6)
            frac = 1.0 - max(self.z - self.z_rest, 0.0) / total
            self._hover(1.0 - frac)
            if self.z <= self.z_rest:
                self.z = self.z_rest
                self._touchdown()
        elif self.phase == "landed" and self.object == "gear":
            since = self._t - (self.touchdown_t or 0.0)
            if since >= u.hold_s and (self.press_attempts == 0 or tau >= u.retry_s):
                self.press_attempts += 1
                self._set_phase("pressing")
        elif self.phase == "pressing":
            if tau >= min(1.5, u.press_timeout_s) and not self._gripped():
                self._set_phase("lifting")
            elif tau >= u.press_timeout_s:
                self._set_phase("landed")  # gives up, rests, retries after retry_s
        elif self.phase == "lifting":
            if tau > 0.1:
                self.z += u.liftoff_speed_mps * dt
                self.y += 0.02 * dt * math.sin(3.0 * tau)
            if self.z >= GONE_HEIGHT_M:
                self._set_phase("gone")

    def _hover(self, amount: float) -> None:
        """Approach path: from behind and to the side toward the landing point, swaying."""
        u = self.u
        a = u.approach_wobble_m * amount
        lx, ly, lth = self.landing
        self.x = lx - 0.04 * amount + a * self.wobble(self._t)
        self.y = ly - 0.05 * amount + a * self.wobble_y(self._t)
        self.theta = lth + math.radians(8.0) * amount * math.cos(1.7 * self._t)

    def _touchdown(self) -> None:
        self.touchdown_t = self._t
        self.x, self.y, self.theta = self.landing
        self._set_phase("landed")
        # the chamfer on the jaws' tops slides a gear that lands on them inward
        hw = self._half_width(self.theta)
        room = self.clamp.gap_m / 2 - hw
        if room > 0 and abs(self.x) > room:
            self.x = math.copysign(room, self.x)

    # -- the jaws on the gear ----------------------------------------------------------------
    def _half_width(self, theta: float) -> float:
        """Half the gear's (or debris') extent along the clamp axis x."""
        if self.object == "debris":
            sx, sy, _ = self.u.debris_size_m
            return 0.5 * (sx * abs(math.cos(theta)) + sy * abs(math.sin(theta)))
        gr = self.u.gear
        return (
            0.5 * gr.spacing_m * abs(math.cos(theta))
            + 0.5 * gr.length_m * abs(math.sin(theta))
            + gr.radius_m
        )

    def _on_deck(self) -> bool:
        return self.phase in ("landed", "pressing") or (
            self.phase == "lifting" and self.z < self.z_rest + 0.01
        )

    def _between_jaws(self) -> bool:
        return self.object != "none" and self._on_deck()

    def _object_width(self) -> float:
        """Width the jaws squeeze: the full extent when they touch both sides, else none."""
        hw = self._half_width(self.theta)
        return 2 * hw

    def _guide(self) -> None:
        """Jaws closing on the object push it toward the clamp axis; a feasible gear turns to 0."""
        if not self._between_jaws():
            return
        half_gap = self.clamp.gap_m / 2
        hw = self._half_width(self.theta)
        if self.object == "gear" and hw > half_gap:
            if self.feas.feasible:
                self.guided = True
                self.theta = self._theta_for_half_width(half_gap)
            else:
                self.jammed = True
        hw = self._half_width(self.theta)
        room = max(0.0, half_gap - hw)
        if abs(self.x) > room:
            self.x = math.copysign(room, self.x)

    def _theta_for_half_width(self, half: float) -> float:
        """The largest |theta| (same sign as now, not larger than now) whose footprint fits."""
        th = abs(self.theta)
        if self._half_width(th) <= half:
            return self.theta
        lo, hi = 0.0, th
        if self._half_width(0.0) >= half:
            return 0.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if self._half_width(mid) > half:
                hi = mid
            else:
                lo = mid
        return math.copysign(lo, self.theta)

    def _gripped(self) -> bool:
        """The jaws touch the object on both sides (it cannot lift off)."""
        return self._between_jaws() and self.clamp.load_n > 0.5

    def held(self) -> bool:
        return (
            self._gripped() and not self.jammed and self.clamp.load_n >= 0.25 * self.cfg.hold_load_n
        )

    # -- the four sensors ------------------------------------------------------------------
    def _pressure(self) -> None:
        u = self.u
        t = self._t
        load = 0.0
        live = self.object == "gear"
        weight = u.weight_n if live else u.debris_weight_n
        if self.touchdown_t is not None and self.phase != "gone":
            tau = t - self.touchdown_t
            rise = 1.0 - math.exp(-tau / 0.02)
            if live:
                impact = u.impact_frac * math.exp(-tau / 0.15) * math.cos(2 * math.pi * 4.0 * tau)
            else:
                impact = 0.5 * u.impact_frac * math.exp(-tau / 0.05)
            load = weight * rise * (1.0 + impact)
            if self.phase == "pressing":
                ptau = t - self.phase_t0
                load += weight * u.press_frac * _smoothstep(ptau / u.press_rise_s)
            elif self.phase == "lifting":
                ptau = t - self.phase_t0
                load = weight * (1.0 + u.press_frac) * math.exp(-ptau / 0.12)
            if live:
                gain = 1.6 if self.phase == "pressing" else 1.0
                load *= 1.0 + gain * u.fluct_frac * self.fluct(t)
        self.load_n = max(load, 0.0)
        x, y = self.x, self.y
        if live:
            x += 0.006 * self.cop_x(t)
            y += 0.006 * self.cop_y(t)
        noise = self.rng_press.normal(0.0, u.sensor_noise_n, 4)
        f = self.load_n * self._shares(x, y) + self.tare + noise
        # the ignore below: a tuple from a generator has no length for mypy; f has the four channels
        self.forces = tuple(float(v) for v in f)  # type: ignore[assignment]

    def _shares(self, x: float, y: float) -> np.ndarray:
        """How a load at (x, y) on the deck spreads over the four corner sensors."""
        a, b = self.u.sensor_half_span_m
        x = min(max(x, -a), a)
        y = min(max(y, -b), b)
        wl, wr = (a - x) / (2 * a), (a + x) / (2 * a)
        wf, wb = (b + y) / (2 * b), (b - y) / (2 * b)
        return np.array([wl * wf, wr * wf, wl * wb, wr * wb])

    # -- the picture -----------------------------------------------------------------------
    def pose(self) -> tuple[float, float, float, float]:
        """Where the object is seen: (x, y, z, theta) in the platform frame. A live vehicle
        resting on the deck, not gripped by the jaws, rocks a little with the water."""
        x, y, z, th = self.x, self.y, self.z, self.theta
        if self.object == "gear" and self._on_deck() and not self._gripped():
            t, u = self._t, self.u
            x += u.rock_m * self.rock[0](t) / 1.41
            y += u.rock_m * self.rock[1](t) / 1.41
            th += math.radians(u.rock_deg) * self.rock[2](t) / 1.41
        return x, y, z, th

    def _skids(self) -> list[tuple[np.ndarray, np.ndarray]]:
        gr = self.u.gear
        x, y, z, th = self.pose()
        R = g.rot_z(th)
        c = np.array([x, y, z])
        out = []
        for side in (-1.0, 1.0):
            a = c + R @ np.array([side * gr.spacing_m / 2, -gr.length_m / 2 + gr.radius_m, 0.0])
            b = c + R @ np.array([side * gr.spacing_m / 2, gr.length_m / 2 - gr.radius_m, 0.0])
            out.append((a, b))
        return out

    def scene(self) -> Scene:
        sc = Scene(planes=self.planes)
        half_gap = self.clamp.gap_m / 2
        thick, height = self.cfg.jaw_thickness_m, self.cfg.jaw_height_m
        jaw_half = (thick / 2, self.cfg.l_m, height / 2)
        for side in (-1.0, 1.0):
            cx = side * (half_gap + thick / 2)
            sc.background.append(
                Box(
                    g.pose(t=(cx, 0.0, height / 2)),
                    jaw_half,
                    (40.0, 125.0, 225.0),
                    self.jaw_detail,
                    contrast=0.55,
                )
            )
        if self.object == "gear" and self.phase != "gone":
            for a, b in self._skids():
                sc.solids.append(
                    Capsule(a, b, self.u.gear.radius_m, (175.0, 180.0, 185.0), self.skid_detail)
                )
        elif self.object == "debris" and self.phase != "gone":
            half = tuple(0.5 * v for v in self.u.debris_size_m)
            sc.solids.append(
                Box(
                    g.pose(g.rot_z(self.theta), (self.x, self.y, self.z)),
                    # the ignore below: half is built from the three-element debris_size_m; mypy
                    # sees a tuple of any length
                    half,  # type: ignore[arg-type]
                    (70.0, 105.0, 120.0),
                    self.debris_detail,
                    contrast=0.7,
                )
            )
        sc.background.extend(self.clutter.primitives(self.debris_detail))
        if self.net is not None:
            sc.lines.append(self.net.lines(self._support_m if self.net.cfg.drape else None))
        sc.particles.append(self.snow.particles())
        if len(self.bubbles.pos):
            sc.particles.append(self.bubbles.particles())
        return sc

    def _support_m(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the highest surface over deck points (x, y): the deck, the jaws, the skids
        and the clutter (what a net sinking onto the platform comes to rest on)."""
        c = self.cfg
        z = self.clutter.top_m(x, y)
        half_gap = self.clamp.gap_m / 2
        ax = np.abs(x)
        jaw = (ax >= half_gap) & (ax <= half_gap + c.jaw_thickness_m) & (np.abs(y) <= c.l_m)
        z = np.where(jaw, np.maximum(z, c.jaw_height_m), z)
        if self.object == "gear" and self.phase != "gone":
            r = self.u.gear.radius_m
            for a, b in self._skids():
                ab = (b - a)[:2]
                t = np.clip(((x - a[0]) * ab[0] + (y - a[1]) * ab[1]) / float(ab @ ab), 0.0, 1.0)
                dx, dy = x - a[0] - t * ab[0], y - a[1] - t * ab[1]
                d2 = dx * dx + dy * dy
                top = a[2] + t * (b[2] - a[2]) + np.sqrt(np.maximum(r * r - d2, 0.0))
                z = np.where(d2 < r * r, np.maximum(z, top), z)
        return z

    # -- truth -----------------------------------------------------------------------------
    def truth(self) -> SimTruth:
        st = self._t + self.stamp_offset
        extras: dict = {
            "load_n": self.load_n,
            "object": self.object,
            "feasible": self.feas.feasible,
            "phi": self.feas.phi_m,
            "theta_max_rad": self.feas.theta_max_rad,
            "landing_platform": list(self.landing),
            "jammed": self.jammed,
            "guided": self.guided,
            "press_attempts": self.press_attempts,
            "clamp_load_n": self.clamp.load_n,
            "clamp_fault": self.clamp.fault,
            "touchdown_t": self.touchdown_t,
        }
        kw: dict = {}
        visible = self.phase not in ("gone", "empty")
        x, y, z, th = self.pose()
        if self.object == "gear" and visible:
            c_p = np.array([x, y, z])
            d_p = np.array([-math.sin(th), math.cos(th), 0.0])
            R = self.camera_T_platform[:3, :3]
            kw = {
                "gear_center_m": tuple(float(v) for v in g.apply(self.camera_T_platform, c_p)),
                "gear_direction": tuple(float(v) for v in R @ d_p),
                "gear_spacing_m": self.u.gear.spacing_m,
                "gear_center_platform_m": (x, y, z),
                "gear_yaw_platform_rad": th,
            }
            extras["skid_radius_m"] = self.u.gear.radius_m
            extras["skid_length_m"] = self.u.gear.length_m
        elif self.object == "debris" and visible:
            extras["debris_center_platform_m"] = [self.x, self.y, self.z]
            extras["debris_size_m"] = list(self.u.debris_size_m)
        if self.clutter.items:
            extras["clutter"] = self.clutter.truth()
        if self.net is not None:
            extras["net_center_platform_m"] = [*self.net.centre_m().tolist(), self.net.cfg.height_m]
        return SimTruth(
            stamp=st,
            scenario=self.scenario,
            profile="uaav",
            clamp_gap_m=self.clamp.gap_m,
            held=self.held(),
            phase=self.phase,
            extras=extras,
            **kw,
        )
