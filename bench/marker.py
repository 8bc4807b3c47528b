"""Marker tracking benchmark: RM-GA against the colour-blob baseline, and RM-GA's frame budget.

``python -m bench marker [--quick]`` prints, all measured in the same run:

1. accuracy over the docking range 0.2-1.0 m in four water conditions, RM-GA and the baseline side
   by side, on frames from the simulator's stereo renderer (ray-cast glowing spheres on the
   marker box, water attenuation and backscatter, sensor noise):
   - ``clean``: clear water;
   - ``turbid``: the strong attenuation / backscatter / marine snow of the turbid scenarios;
   - ``bubbles``: a dense bubble column rising between the camera and the marker;
   - ``occlusion``: a dark cable (12 mm) hanging in front of the marker, covering part of a ball.
   Each cell is a sequence of frames in which the marker sways and turns slowly (as an AUV
   holding station does); RM-GA runs a fixed number of generations per frame (the number that
   fits the 33 ms frame period on this machine, measured in part 2) and carries its population
   from frame to frame; the first frames (convergence from a random population) are left out.
   Per cell: position error median / p95 (mm), rotation error median (deg), fraction of frames
   within 10 mm and 3 deg, fraction with fitness >= 0.3.
2. time per frame on one core: CPU time of image preparation (rectify, HSV, masks), of one
   generation and of the finish, against the 33 ms frame period (how many generations fit) and
   against the blob baseline on the same frames; and the bus node's wall-clock time box as it
   runs on this shared machine (generations per frame).
3. a simulated docking run: the simulator's ``auv-iterative`` world (its own renderer, water and
   vehicle dynamics) in closed loop on RM-GA's estimates with the P control of eqs 2-5 and the
   conditions of eq 6: fraction of frames with fitness >= 0.3 (goal >= 99 %), errors to the truth.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.marker_model import MarkerModel, load_marker_model
from cormorant.config import MarkerConfig
from cormorant.perception.marker.baseline import BlobBaseline
from cormorant.perception.marker.fitness import HueGates, StereoGeometry, prepare_frame
from cormorant.perception.marker.node import FINISH_RESERVE_S
from cormorant.perception.marker.pose import (
    quat_angle_rad,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rot,
)
from cormorant.perception.marker.rmga import RMGA
from cormorant.sim import geometry as sg
from cormorant.sim.render import Box, Capsule, Particles, Scene, Sphere, StereoRenderer, WaterOptics
from cormorant.sim.textures import detail_texture

FRAME_S = 1.0 / 30.0
EMISSION_BGR = {
    "red": (40.0, 40.0, 340.0),
    "green": (60.0, 320.0, 50.0),
    "blue": (330.0, 110.0, 20.0),
}
CONDITIONS = {
    "clean": WaterOptics((0.10, 0.08, 0.20), (40.0, 30.0, 10.0), 2.0),
    "turbid": WaterOptics((1.1, 0.9, 1.6), (110.0, 105.0, 70.0), 3.0),
    "bubbles": WaterOptics((0.10, 0.08, 0.20), (40.0, 30.0, 10.0), 2.0),
    "occlusion": WaterOptics((0.10, 0.08, 0.20), (40.0, 30.0, 10.0), 2.0),
}


class MarkerScene:
    """The station's marker in front of the camera (scene frame = left camera optical frame)."""

    def __init__(self, model: MarkerModel, condition: str, rng: np.random.Generator) -> None:
        self.model = model
        self.condition = condition
        self.rng = rng
        self.detail = detail_texture(rng, 64)
        self.snow = rng.uniform([-0.6, -0.45, 0.05], [0.6, 0.45, 1.2], (1200, 3))
        self.snow_r = rng.uniform(0.0003, 0.0012, len(self.snow))
        self.snow_b = rng.uniform(0.35, 1.0, len(self.snow))
        self.bub = np.zeros((0, 3))
        self.bub_r = np.zeros(0)

    def step_bubbles(self, dt: float, depth_m: float) -> None:
        n_new = self.rng.poisson(200 * dt)
        p = self.rng.uniform([-0.12, 0.35, 0.08], [0.12, 0.35, depth_m - 0.03], (n_new, 3))
        p[:, 0] *= p[:, 2]
        p[:, 1] *= p[:, 2]
        self.bub = np.vstack([self.bub, p])
        self.bub_r = np.concatenate([self.bub_r, self.rng.uniform(0.001, 0.004, n_new)])
        self.bub[:, 1] -= 0.25 * dt  # rising: camera y is down
        keep = self.bub[:, 1] > -0.45 * self.bub[:, 2] - 0.05
        self.bub, self.bub_r = self.bub[keep], self.bub_r[keep]

    def scene(self, p: np.ndarray, q: np.ndarray) -> Scene:
        r = quat_to_rot(q)
        solids: list = []
        box_T = sg.pose(r, p + r @ np.array([0.0, 0.0, 0.05]))
        solids.append(Box(box_T, (0.05, 0.05, 0.05), (55.0, 58.0, 60.0), self.detail))
        for s in self.model.spheres:
            c = p + r @ np.asarray(s.position_m)
            solids.append(Sphere(c, s.radius_m, EMISSION_BGR.get(s.color, (200.0, 200.0, 200.0))))
        if s_ := self.model.spheres:
            blue = p + r @ np.asarray(s_[2].position_m)
            # the blue ball's standoff post
            post = p + r @ np.array([0, -0.045, 0.0])
            solids.append(Capsule(blue, post, 0.006, (50, 50, 50), self.detail))
        particles = []
        if self.condition == "occlusion":
            # a dark cable hanging 8 cm in front of the red ball, cutting about a third of it
            red = p + r @ np.asarray(self.model.spheres[0].position_m)
            x = red[0] + 0.45 * 0.02 * (red[2] - 0.08) / red[2]
            a = np.array([x, -0.5, red[2] - 0.08])
            b = np.array([x, 0.5, red[2] - 0.08])
            solids.append(Capsule(a, b, 0.006, (25.0, 25.0, 25.0), self.detail))
        if self.condition == "turbid":
            particles.append(Particles(self.snow, self.snow_r, "snow", self.snow_b))
        if self.condition == "bubbles" and len(self.bub):
            particles.append(Particles(self.bub.copy(), self.bub_r.copy(), "bubble"))
        return Scene(planes=[], solids=solids, particles=particles)


def sway(t: float, base_p: np.ndarray, base_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A slow station-keeping motion: +-8 mm sway/heave, +-10 mm surge, +-3 deg yaw."""
    wobble = [0.008 * np.sin(1.3 * t), 0.006 * np.sin(0.9 * t + 1), 0.01 * np.sin(0.7 * t)]
    turn = np.radians([0.0, 3.0 * np.sin(0.8 * t), 1.0 * np.sin(t)])
    p = base_p + np.array(wobble)
    q = quat_multiply(quat_from_rotvec(turn), base_q)
    return p, q


def errors(est, p, q) -> tuple[float, float]:
    return (
        float(np.linalg.norm(est.position_m - p)) * 1000.0,
        float(np.degrees(quat_angle_rad(est.quaternion_xyzw, q))),
    )


def run_cell(model, cal, geom, condition, dist, frames, warm, gens, seed):
    rng = np.random.default_rng(seed)
    ms = MarkerScene(model, condition, rng)
    renderer = StereoRenderer(cal, CONDITIONS[condition], np.random.default_rng(seed + 1))
    # off-centre by up to 10 % of the range; at the end of a docking (< 0.3 m) the vehicle is
    # servoed onto the marker (+-5 mm), which then fills the view (the blue ball is cut at the top)
    off = 0.005 if dist < 0.3 else 0.1 * dist
    base_p = np.array([rng.uniform(-off, off), rng.uniform(-0.8 * off, 0.8 * off), dist])
    base_q = quat_from_rotvec(np.radians(rng.uniform(-8, 8, 3)))
    cfg = MarkerConfig(generations_per_frame=gens, seed=seed)
    ga = RMGA(model, geom, cfg)
    blob = BlobBaseline(model, geom, cfg)
    gates = HueGates.of(cfg)
    res = {"ga": [], "bl": []}
    for k in range(frames):
        t = k * FRAME_S * 3  # every third camera frame: more motion per sample
        p, q = sway(t, base_p, base_q)
        ms.step_bubbles(FRAME_S * 3, dist)
        left, right = renderer.render(np.eye(4), ms.scene(p, q))
        # RM-GA prepares only around the marker it holds; the baseline needs the whole image
        eg = ga.track(ga.prepare(left, right, gates, stamp=t))
        eb = blob.track(prepare_frame(left, right, geom, model, gates, stamp=t))
        if k < warm:
            continue
        for key, e in (("ga", eg), ("bl", eb)):
            pe, re = errors(e, p, q) if e.detected else (np.inf, np.inf)
            res[key].append((pe, re, e.fitness))
    return res


def summarise(rows):
    a = np.array(rows)
    pe, re, fit = a[:, 0], a[:, 1], a[:, 2]
    ok = (pe <= 10.0) & (re <= 3.0)
    with np.errstate(invalid="ignore"):  # misses are inf
        return (
            float(np.percentile(pe, 50, method="higher")),
            float(np.percentile(pe, 95, method="higher")),
            float(np.percentile(re, 50, method="higher")),
            float(ok.mean()),
            float((fit >= 0.3).mean()),
        )


def fmt(v: float, d: int = 1) -> str:
    return "miss" if not np.isfinite(v) else f"{v:.{d}f}"


def timing(model, cal, geom, n=60):
    """CPU time per frame on one core (thread time, so other load on the machine does not count),
    split into image preparation, one generation and the finish, beside the blob baseline on the
    same frames; then the bus node's wall-clock time box as it runs here."""
    from cormorant.perception.marker.refine import refine_pose

    renderer = StereoRenderer(cal, CONDITIONS["clean"], np.random.default_rng(5))
    ms = MarkerScene(model, "clean", np.random.default_rng(5))
    base_p, base_q = np.array([0.01, 0.0, 0.6]), quat_from_rotvec(np.radians([2, 4, 0]))
    pairs = []
    for k in range(n):
        p, q = sway(k * FRAME_S, base_p, base_q)
        pairs.append(renderer.render(np.eye(4), ms.scene(p, q)))
    cfg = MarkerConfig(generations_per_frame=12)
    gates = HueGates.of(cfg)
    ga = RMGA(model, geom, cfg)
    blob = BlobBaseline(model, geom, cfg)
    prep, full, gen, fin, base = [], [], [], [], []
    for left, right in pairs:
        c0 = time.thread_time()
        frame = ga.prepare(left, right, gates)  # around the held marker (whole image at first)
        c1 = time.thread_time()
        ga.fit = ga.fitness(frame, ga.pos, ga.quat)
        for _ in range(12):
            ga._generation(frame)
        c2 = time.thread_time()
        best = int(np.argmax(ga.fit))
        r = refine_pose(frame, ga.pos[best], ga.quat[best], model, geom)
        c3 = time.thread_time()
        whole = prepare_frame(left, right, geom, model, gates)
        c4 = time.thread_time()
        blob.track(whole)
        c5 = time.thread_time()
        # hold the pose as track() would, so the next frame is prepared around it
        held = (r[0], r[1]) if r is not None else (ga.pos[best], ga.quat[best])
        ga._held, ga.lost = held, 0
        prep.append(c1 - c0)
        gen.append((c2 - c1) / 12)
        fin.append(c3 - c2)
        full.append(c4 - c3)
        base.append(c5 - c3)
    # the node's way: wall-clock time box, on this (shared) machine
    node_cfg = MarkerConfig()
    node_ga = RMGA(model, geom, node_cfg)
    gens, wall = [], []
    for left, right in pairs:
        t0 = time.perf_counter()
        frame = node_ga.prepare(left, right, gates)
        budget = max(0.002, FRAME_S - (time.perf_counter() - t0) - FINISH_RESERVE_S)
        e = node_ga.track(frame, budget_s=min(budget, node_cfg.time_box_s))
        wall.append(time.perf_counter() - t0)
        gens.append(e.generations)
    ms_ = {
        k: 1000 * np.median(v[1:])  # the first frame prepares the whole image: left out
        for k, v in (("prep", prep), ("full", full), ("gen", gen), ("fin", fin))
    }
    return ms_, 1000 * np.median(base), np.array(gens), 1000 * np.array(wall)


def docking_run(model, gens: int, seconds: float, seed: int = 1):
    """The simulator's ``auv-iterative`` world in closed loop on RM-GA's estimates (eqs 2-6).

    Servo to d_s = 0.6 m, hold the conditions 165 ms, advance at 30 mm/s to d_f = 0.22 m, hold,
    launch back to d_s, repeat: every camera frame (30 Hz) is rendered, tracked (fixed budget)
    and fed to the P control. Returns per-frame fitness, position / rotation errors against the
    truth, the camera-to-marker distance, and the number of completed dockings.
    """
    from cormorant.config import Settings
    from cormorant.control.docking import HoldTimer, check_conditions, make_setpoint
    from cormorant.control.servo import marker_rel_pose, p_control
    from cormorant.msgs.types import ThrusterCmd
    from cormorant.sim import make_world

    world = make_world("auv-iterative", seed=seed)
    geom = StereoGeometry(world.calibration)
    cfg = MarkerConfig(generations_per_frame=gens, seed=seed)
    ga = RMGA(model, geom, cfg)
    gates = HueGates.of(cfg)
    ctrl = Settings().control
    sp = make_setpoint(ctrl)
    hold = HoldTimer(ctrl.hold_s)
    docked_since = None
    rows = []
    steps = int(round(FRAME_S / 0.005))
    for _ in range(int(seconds / FRAME_S)):
        for _ in range(steps):
            world.step(FRAME_S / steps)
        now = world.t
        left, right = world.render_stereo()
        est = ga.track(ga.prepare(left, right, gates, stamp=now))
        tr = world.truth()
        p, q = np.array(tr.marker_position_m), np.array(tr.marker_quaternion_xyzw)
        pe, re = errors(est, p, q)
        rows.append((est.fitness, pe, re, float(tr.extras["distance_m"])))
        if not est.detected:
            world.thruster_command(ThrusterCmd(stamp=now, mode=0))
            continue
        rel = marker_rel_pose(tuple(est.position_m), tuple(est.quaternion_xyzw))
        x_d = sp.update(now)
        if sp.mode == "hold" and sp.at_d_s and hold.update(check_conditions(rel, ctrl).ok, now):
            sp.advance(now)
        if sp.at_d_f and sp.mode == "advance":
            docked_since = docked_since or now
            if now - docked_since >= 1.0:
                sp.launch(now)
                docked_since = None
        if sp.mode == "launch" and sp.at_d_s:
            sp.restart()
            hold.reset()
        v = p_control(rel, x_d, ctrl)
        world.thruster_command(
            ThrusterCmd(
                stamp=now,
                surge_mps=v.surge_mps,
                sway_mps=v.sway_mps,
                heave_mps=v.heave_mps,
                yaw_radps=v.yaw_radps,
                mode=32,
            )
        )
    return np.array(rows), int(world.truth().extras["dockings"])


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    model = load_marker_model("seed001")
    cal = StereoCalibration.ideal()
    geom = StereoGeometry(cal)
    print(f"camera 640x480 f={geom.focal_px:.0f} px, baseline {geom.baseline_m * 1000:.0f} mm")

    cpu, base_ms, gens_rt, wall = timing(model, cal, geom, n=20 if quick else 60)
    gens = 12  # fixed budget of the tables (deterministic)
    frame_ms = cpu["prep"] + gens * cpu["gen"] + cpu["fin"]
    fit_gens = int((33.3 - cpu["prep"] - cpu["fin"]) / cpu["gen"])
    print("\n## time per frame on one core (CPU time of the tracking thread, medians)")
    print(
        f"image preparation (rectify, HSV, masks) around the held marker {cpu['prep']:.1f} ms, "
        f"whole image {cpu['full']:.1f} ms"
    )
    print(f"one generation (population {MarkerConfig().population})          {cpu['gen']:.2f} ms")
    print(f"sub-pixel finish                         {cpu['fin']:.1f} ms")
    print(
        f"RM-GA frame with {gens} generations: {frame_ms:.1f} ms = {frame_ms / 33.3:.2f} of the "
        f"33.3 ms period; {fit_gens} generations fit the period"
    )
    print(f"blob baseline frame {base_ms:.1f} ms; RM-GA / baseline = {frame_ms / base_ms:.1f}x")
    print(
        f"bus node time box on the wall clock here (shared machine): {np.median(gens_rt):.0f} "
        f"generations/frame (min {gens_rt.min()}), {np.median(wall):.1f} ms/frame "
        f"(p95 {np.percentile(wall, 95):.1f})"
    )
    print(f"\ntables use a fixed {gens} generations per frame (deterministic)")

    dists = [0.2, 0.6, 1.0] if quick else [0.2, 0.4, 0.6, 0.8, 1.0]
    frames, warm = (16, 6) if quick else (36, 8)
    print("\n## accuracy (after the first frames of convergence)")
    print(
        "| condition | range m | RM-GA pos med/p95 mm | rot med deg | within 10mm+3deg | fit>=0.3 "
        "| blob pos med/p95 mm | rot med deg | within | fit>=0.3 |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    seed = 100
    for cond in CONDITIONS:
        for d in dists:
            seed += 1
            res = run_cell(model, cal, geom, cond, d, frames, warm, gens, seed)
            g, b = summarise(res["ga"]), summarise(res["bl"])
            print(
                f"| {cond} | {d:.1f} | {fmt(g[0])} / {fmt(g[1])} | {fmt(g[2], 2)} | {g[3]:.0%} "
                f"| {g[4]:.0%} | {fmt(b[0])} / {fmt(b[1])} | {fmt(b[2], 2)} | {b[3]:.0%} "
                f"| {b[4]:.0%} |",
                flush=True,
            )

    seconds = 20.0 if quick else 45.0
    rows, _ = docking_run(model, gens, seconds)
    fit, pe, re, dist = rows.T
    print(f"\n## simulated docking run (auv-iterative, closed loop on RM-GA, {seconds:.0f} s)")
    print(
        f"frames {len(fit)}, range {dist.min():.2f}-{dist.max():.2f} m, "
        f"fitness >= 0.3 on {np.mean(fit >= 0.3):.1%} (after the first second "
        f"{np.mean(fit[30:] >= 0.3):.1%}), min fitness {fit[30:].min():.2f}"
    )
    print(
        f"position error median {np.median(pe[30:]):.1f} mm p95 {np.percentile(pe[30:], 95):.1f}"
        f" mm, rotation median {np.median(re[30:]):.2f} deg p95 {np.percentile(re[30:], 95):.2f}"
    )


if __name__ == "__main__":
    main()
