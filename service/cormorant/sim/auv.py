"""The AUV docking world of seeds 001/002: a 4-DOF vehicle, its thrusters, INS/DVL drift, the
station with its lighting 3D marker, and three docking poles that must enter three holes.

Frames (REP-103): the world (= the ``odom`` frame of ``NavPose``) has its origin at the marker
(the centre of the marker box's front face), x pointing from the vehicle side into the station,
z up. The marker frame (x right, y down, z into the station, see the marker YAML) is therefore
a fixed rotation of the world. The body frame Sigma_H (seed 001) has its origin midway between
the two cameras, x forward, y left, z up; the left camera optical frame is at body (0, b/2, 0)
looking along body x, so the marker pose is the identity rotation when the vehicle faces it.

Dynamics per axis (surge, sway, heave, yaw), in the body frame, relative to the water::

    M dnu/dt = tau - D_lin nu_r - D_quad |nu_r| nu_r + tau_ext,   nu_r = nu - current_body

with ``M`` including added mass; ``tau`` tracks the thruster command through a first-order lag
(``thruster_tau_s``), the command being the vehicle's own velocity loop on the commanded body
velocities of ``ThrusterCmd`` (gain ``velocity_gain_per_s``, damping feed-forward, force limits).

Docking: the poles' tips reach the station face when the camera-to-marker distance is
``d_f + 0.02 m``; if every tip is within ``tolerance_m`` of its hole and the heading within
``tolerance_yaw_deg`` they enter (the holes then guide them), else they hit the face and stop the
vehicle (``blocked``). Inserted down to ``d_f + 5 mm`` counts as ``docked``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from cormorant.camera.marker_model import load_marker_model
from cormorant.config import Settings
from cormorant.msgs.types import ClampCmd, ClampStatus, NavPose, NavReset, SimTruth, ThrusterCmd
from cormorant.sim import geometry as g
from cormorant.sim import textures
from cormorant.sim.clamp import ClampMechanism
from cormorant.sim.effects import Bubbles, MarineSnow
from cormorant.sim.render import (
    Box,
    Capsule,
    Plane,
    RenderSetup,
    Scene,
    Sphere,
    StereoRenderer,
    WaterOptics,
)
from cormorant.sim.scenarios import Scenario
from cormorant.sim.uaav import make_calibration, substep

#: marker frame axes in the world: x_m = -y_w, y_m = -z_w, z_m = +x_w
R_WORLD_MARKER = np.column_stack([(0.0, -1.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0)])
#: optical axes in the body frame: the same rotation (z_opt = x_body, x_opt = -y_body ...)
R_BODY_OPTICAL = R_WORLD_MARKER
FACE_X_M = 0.10  # the station face: the back of the 100 mm marker box
HOLE_DEPTH_M = 0.03
ENGAGE_M = 0.02  # pole tips at the face when the distance is d_f + ENGAGE_M
POLES_YZ_M = ((0.22, -0.10), (-0.22, -0.10), (0.0, -0.22))  # body y, z of the three poles
POLE_RADIUS_M = 0.012
HOLE_RADIUS_M = 0.03

EMISSION = {
    "red": (40.0, 40.0, 420.0),
    "green": (60.0, 420.0, 60.0),
    "blue": (420.0, 130.0, 30.0),
    "yellow": (40.0, 420.0, 420.0),
}


PANEL_TEXEL_M = 0.0008
PANEL_HALF_M = (0.45, 0.6)


@functools.lru_cache(maxsize=4)
def _auv_textures(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The station face (with its holes) and detail textures of a seed (read-only, shared)."""
    r_tex = np.random.default_rng(np.random.SeedSequence(seed).spawn(6)[3])
    texel = PANEL_TEXEL_M
    hx, hy = PANEL_HALF_M
    holes_px = [(int((-py + hx) / texel), int((-pz + hy) / texel)) for py, pz in POLES_YZ_M]
    face = textures.panel_texture(
        r_tex, int(2 * hy / texel), int(2 * hx / texel), texel, holes_px, HOLE_RADIUS_M
    )
    box, pole = textures.detail_texture(r_tex), textures.detail_texture(r_tex)
    for a in (face, box, pole):
        a.setflags(write=False)
    return face, box, pole


class AuvWorld:
    profile = "auv"

    def __init__(self, scenario: Scenario, seed: int = 1, settings: Settings | None = None):
        self.spec = scenario
        self.scenario = scenario.name
        self.seed = seed
        settings = settings or Settings()
        a = scenario.auv
        self.a = a
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
        r_phys, r_nav, _r_render, _r_tex, r_fx, r_press = streams
        self.rng_nav = r_nav
        self.rng_press = r_press
        self.marker = load_marker_model(a.marker)
        cam = scenario.camera
        self.b = cam.baseline_m
        self.body_T_camera = g.pose(R_BODY_OPTICAL, (0.0, self.b / 2, 0.0))
        self.world_T_marker = g.pose(R_WORLD_MARKER, (0.0, 0.0, 0.0))
        self.calibration = make_calibration(
            cam, None, f"simulated camera of scenario {scenario.name}"
        )
        self.clamp = ClampMechanism(settings.clamp)
        self._t = 0.0
        self.stamp_offset = 0.0

        # vehicle state: world position of the body origin, yaw; body velocities; thrust
        self.pos = np.array([-a.start_distance_m, a.start_lateral_m, a.start_vertical_m])
        self.yaw = math.radians(a.start_yaw_deg)
        self.nu = np.zeros(4)
        self.tau = np.zeros(4)
        self.cmd = ThrusterCmd(stamp=0.0, mode=0)
        m = a.mass_kg
        fr = a.added_mass_frac
        self.M = np.array(
            [m * (1 + fr[0]), m * (1 + fr[1]), m * (1 + fr[2]), a.inertia_z_kgm2 * (1 + fr[3])]
        )
        self.current_w = np.asarray(scenario.water.current_mps, np.float64)
        self.dist_noise = r_phys

        # navigation error (INS/DVL dead reckoning)
        self.ins_err = np.zeros(3)
        self.ins_err_yaw = 0.0
        self.ins_bias = np.asarray(a.ins_bias_mps, np.float64).copy()
        self.resets = 0

        # docking
        self.phase = "free"
        self.inserted = False
        self.blocked = False
        self.docked = False
        self.dockings = 0
        self.docked_t: float | None = None

        # clutter and scene
        w = scenario.water
        self.snow = MarineSnow(r_fx, w.snow_per_m3, (0.6, 0.6, 0.45), w.current_mps)
        self.bubbles = Bubbles(r_fx, w.bubbles_per_s, (-1.0, -0.5, -0.6), (-0.1, 0.5, 0.6))
        texel = PANEL_TEXEL_M
        self.panel_half = PANEL_HALF_M  # local x (right), y (down) half extents
        face, self.box_detail, self.pole_detail = _auv_textures(seed)
        self.face_plane = Plane(
            g.pose(R_WORLD_MARKER, (FACE_X_M, 0.0, 0.0)),
            face,
            texel,
            -self.panel_half[0],
            -self.panel_half[1],
            key="face",
        )
        optics = WaterOptics(w.attenuation_per_m, w.backscatter_bgr, w.noise_dn, w.blur_px)
        # the render stream (_r_render), by name (spawn 2 of the seed), for renderers elsewhere
        self.render_setup = RenderSetup(self.calibration, optics, seed, (2,))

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
        return self._t >= self.spec.duration_s or (
            self.dockings >= self.a.dockings
            and self.docked_t is not None
            and self._t - self.docked_t > 5.0
        )

    def world_T_body(self) -> np.ndarray:
        return g.pose(g.rot_z(self.yaw), self.pos)

    def world_T_camera(self) -> np.ndarray:
        return self.world_T_body() @ self.body_T_camera

    def distance_m(self) -> float:
        """Camera-to-marker distance along the docking axis (seed 001's surge distance x)."""
        return float(-self.pos[0])

    def step(self, dt: float) -> None:
        """Advance by dt seconds; a dt above 5 ms is split into equal sub-steps <= 5 ms."""
        substep(dt, self._step)

    def _step(self, dt: float) -> None:
        self._t += dt
        self._dynamics(dt)
        self._contacts(dt)
        self._nav(dt)
        self.clamp.step(dt, None)
        self.snow.step(dt)
        self.bubbles.step(dt)

    def scene_T_camera(self) -> np.ndarray:
        """The left camera's pose in the scene (world) frame."""
        return self.world_T_camera()

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        return self.renderer.render(self.world_T_camera(), self.scene())

    def render_frame(self, timeout_s: float = 0.0) -> tuple[None, np.ndarray, np.ndarray]:
        """The pair now, for a twin holding this world directly (one thread)."""
        return None, *self.render_stereo()

    def pressure_forces_n(self) -> tuple[float, float, float, float]:
        """No platform on the AUV station: the sensors read noise around zero."""
        # the ignore below: a tuple from a generator has no length for mypy; four channels drawn
        return tuple(float(v) for v in self.rng_press.normal(0.0, 0.02, 4))  # type: ignore[return-value]

    def clamp_command(self, cmd: ClampCmd) -> None:
        self.clamp.command(cmd)

    def clamp_status(self) -> ClampStatus:
        return self.clamp.status(self._t + self.stamp_offset)

    def thruster_command(self, cmd: ThrusterCmd) -> None:
        self.cmd = cmd

    def nav_pose(self) -> NavPose:
        est = self.pos + self.ins_err
        nu_meas = self.nu[:3] + self.ins_bias + self.rng_nav.normal(0, self.a.dvl_noise_mps, 3)
        return NavPose(
            stamp=self._t + self.stamp_offset,
            position_m=tuple(float(v) for v in est),
            yaw_rad=g.wrap_angle(self.yaw + self.ins_err_yaw),
            velocity_mps=tuple(float(v) for v in nu_meas),
            yaw_rate_radps=float(self.nu[3]),
            mode=self.cmd.mode,
            resets=self.resets,
        )

    def nav_reset(self, reset: NavReset) -> None:
        """The vehicle is at a known pose: the estimate becomes ``reset``'s pose."""
        self.ins_err = np.asarray(reset.position_m, np.float64) - self.pos
        self.ins_err_yaw = g.wrap_angle(reset.yaw_rad - self.yaw)
        self.resets += 1

    # -- physics ---------------------------------------------------------------------------
    def _push(self) -> tuple[np.ndarray, float]:
        p = self.a.push
        if p is None or not (p.t_s <= self._t < p.t_s + p.duration_s):
            return np.zeros(3), 0.0
        return np.asarray(p.force_n, np.float64), p.torque_nm

    def _dynamics(self, dt: float) -> None:
        a = self.a
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> body
        cur_b = Rt @ self.current_w
        nu_r = self.nu - np.array([cur_b[0], cur_b[1], cur_b[2], 0.0])
        cmd = self.cmd
        want = np.array([cmd.surge_mps, cmd.sway_mps, cmd.heave_mps, cmd.yaw_radps])
        dl, dq = np.asarray(a.damping_lin), np.asarray(a.damping_quad)
        fmax = np.asarray(a.force_max)
        if cmd.mode == 0:  # stop: thrusters off
            tau_cmd = np.zeros(4)
        else:  # the vehicle's velocity loop with damping feed-forward
            tau_cmd = self.M * a.velocity_gain_per_s * (want - self.nu)
            tau_cmd += dl * want + dq * np.abs(want) * want
            tau_cmd = np.clip(tau_cmd, -fmax, fmax)
        self.tau += (tau_cmd - self.tau) * min(1.0, dt / a.thruster_tau_s)
        f_ext_w, tq = self._push()
        f_ext_b = Rt @ f_ext_w
        # the sway thrusters also turn the vehicle a little (seed 001 sec. 4.2)
        ext = np.array(
            [f_ext_b[0], f_ext_b[1], f_ext_b[2], tq + a.sway_yaw_coupling_m * self.tau[1]]
        )
        acc = (self.tau - dl * nu_r - dq * np.abs(nu_r) * nu_r + ext) / self.M
        self.nu += acc * dt
        R = Rt.T
        self.pos += (R @ self.nu[:3]) * dt
        self.yaw = g.wrap_angle(self.yaw + self.nu[3] * dt)

    def _tips_world(self) -> np.ndarray:
        T = self.world_T_body()
        L = FACE_X_M + self.a.d_f_m + ENGAGE_M
        pts = np.array([[L, y, z] for y, z in POLES_YZ_M])
        return g.apply(T, pts)

    def _contacts(self, dt: float) -> None:
        a = self.a
        tips = self._tips_world()
        holes = np.array([[FACE_X_M, y, z] for y, z in POLES_YZ_M])
        reach = float(np.max(tips[:, 0]))
        if not self.inserted:
            if reach >= FACE_X_M:
                lat = np.abs(tips[:, 1:] - holes[:, 1:])
                ok = (
                    bool(np.all(lat <= a.tolerance_m))
                    and abs(math.degrees(self.yaw)) <= a.tolerance_yaw_deg
                )
                if ok:
                    self.inserted = True
                else:
                    # the poles hit the face: the vehicle stops against the station
                    self.blocked = True
                    self.pos[0] -= reach - FACE_X_M
                    if self.nu[0] > 0:
                        self.nu[0] = 0.0
            else:
                self.blocked = False
        if self.inserted:
            # the holes guide the poles: lateral and heading errors decay, motion is along x
            k = min(1.0, dt / 0.15)
            self.pos[1] -= self.pos[1] * k
            self.pos[2] -= self.pos[2] * k
            self.yaw -= self.yaw * k
            self.nu[1:] *= 1.0 - k
            bottom = FACE_X_M + HOLE_DEPTH_M
            if reach > bottom:
                self.pos[0] -= reach - bottom
                self.nu[0] = min(self.nu[0], 0.0)
            if reach < FACE_X_M:
                self.inserted = False
        was = self.docked
        self.docked = self.inserted and self.distance_m() <= a.d_f_m + 0.005
        if self.docked and not was:
            self.dockings += 1
            self.docked_t = self._t
        if self.docked:
            self.phase = "docked"
        elif self.inserted:
            self.phase = "inserting"
        elif self.blocked:
            self.phase = "blocked"
        elif self._push()[1] != 0.0 or np.any(self._push()[0]):
            self.phase = "pushed"
        else:
            self.phase = "free"

    def _nav(self, dt: float) -> None:
        a = self.a
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.ins_err += (R @ self.ins_bias) * dt
        self.ins_err_yaw += a.ins_yaw_drift_radps * dt
        if a.ins_bias_walk > 0:
            self.ins_bias += self.rng_nav.normal(0, a.ins_bias_walk * math.sqrt(dt), 3)

    # -- picture and truth ------------------------------------------------------------------
    def scene(self) -> Scene:
        sc = Scene(planes=[self.face_plane])
        wTm = self.world_T_marker
        sc.solids.append(
            Box(
                wTm @ g.pose(t=(0.0, 0.0, 0.05)),
                (0.05, 0.05, 0.05),
                (55.0, 55.0, 60.0),
                self.box_detail,
                contrast=0.5,
            )
        )
        for s in self.marker.spheres:
            p = np.asarray(s.position_m)
            if p[2] < -s.radius_m:  # a sphere on a standoff: draw the rod
                base = np.array([p[0], p[1], 0.0])
                sc.solids.append(
                    Capsule(
                        g.apply(wTm, base),
                        g.apply(wTm, p),
                        0.005,
                        (90.0, 90.0, 95.0),
                        self.box_detail,
                    )
                )
            sc.solids.append(
                Sphere(g.apply(wTm, p), s.radius_m, EMISSION.get(s.color, (300.0, 300.0, 300.0)))
            )
        T = self.world_T_body()
        L = FACE_X_M + self.a.d_f_m + ENGAGE_M
        for y, z in POLES_YZ_M:
            sc.solids.append(
                Capsule(
                    g.apply(T, np.array([0.10, y, z])),
                    g.apply(T, np.array([L - POLE_RADIUS_M, y, z])),
                    POLE_RADIUS_M,
                    (170.0, 175.0, 175.0),
                    self.pole_detail,
                )
            )
        cam = g.apply(self.world_T_camera(), np.array([0.0, 0.0, 0.5]))
        sc.particles.append(self.snow.particles(cam))
        if len(self.bubbles.pos):
            sc.particles.append(self.bubbles.particles())
        return sc

    def truth(self) -> SimTruth:
        cTw = g.inv(self.world_T_camera())
        cTm = cTw @ self.world_T_marker
        extras = {
            "distance_m": self.distance_m(),
            "lateral_m": float(self.pos[1]),
            "vertical_m": float(self.pos[2]),
            "dockings": self.dockings,
            "inserted": self.inserted,
            "blocked": self.blocked,
            "velocity_body": [float(v) for v in self.nu],
            "thrust_body": [float(v) for v in self.tau],
            "ins_error_yaw_rad": float(self.ins_err_yaw),
            "ins_resets": self.resets,
            "nav_mode": self.cmd.mode,
            "body_T_camera": self.body_T_camera.tolist(),
        }
        return SimTruth(
            stamp=self._t + self.stamp_offset,
            scenario=self.scenario,
            profile="auv",
            marker_position_m=tuple(float(v) for v in cTm[:3, 3]),
            marker_quaternion_xyzw=g.quat_xyzw(cTm[:3, :3]),
            vehicle_position_m=tuple(float(v) for v in self.pos),
            vehicle_yaw_rad=float(self.yaw),
            ins_error_m=float(np.linalg.norm(self.ins_err)),
            clamp_gap_m=self.clamp.gap_m,
            held=self.docked,
            phase=self.phase,
            extras=extras,
        )
