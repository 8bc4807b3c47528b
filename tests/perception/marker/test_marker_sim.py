"""RM-GA on the simulator's rendered frames: convergence from a perturbed start, then tracking."""

from __future__ import annotations

import numpy as np
from cormorant.camera.marker_model import load_marker_model
from cormorant.config import MarkerConfig
from cormorant.perception.marker.fitness import HueGates, StereoGeometry, prepare_frame
from cormorant.perception.marker.pose import perturb_quat, quat_angle_rad
from cormorant.perception.marker.rmga import RMGA
from cormorant.sim import make_world


def test_converges_from_a_perturbed_start_on_rendered_frames() -> None:
    """Start 6 cm and ~15 deg off the truth: recognised within 3 frames, within 3 mm / 0.5 deg
    after 5, and it stays there while the vehicle drifts."""
    world = make_world("auv-iterative", seed=3)
    model = load_marker_model("seed001")
    geom = StereoGeometry(world.calibration)
    cfg = MarkerConfig(generations_per_frame=12, seed=7)
    ga = RMGA(model, geom, cfg)
    truth = world.truth()
    p0 = np.array(truth.marker_position_m)
    q0 = np.array(truth.marker_quaternion_xyzw)
    rng = np.random.default_rng(0)
    start_q = perturb_quat(q0, np.radians(9.0), rng)
    ga.start_near(p0 + np.array([0.04, -0.03, 0.03]), start_q, sigma_m=0.01)
    assert np.degrees(quat_angle_rad(start_q, q0)) > 5.0
    detected_at = None
    for k in range(10):
        for _ in range(7):
            world.step(1.0 / 210.0)
        left, right = world.render_stereo()
        est = ga.track(prepare_frame(left, right, geom, model, HueGates.of(cfg)))
        t = world.truth()
        p, q = np.array(t.marker_position_m), np.array(t.marker_quaternion_xyzw)
        pos_mm = np.linalg.norm(est.position_m - p) * 1000
        rot_deg = np.degrees(quat_angle_rad(est.quaternion_xyzw, q))
        if est.detected and detected_at is None:
            detected_at = k
        if k >= 5:
            assert est.detected and pos_mm < 3.0 and rot_deg < 0.5, (k, pos_mm, rot_deg)
    assert detected_at is not None and detected_at <= 2
