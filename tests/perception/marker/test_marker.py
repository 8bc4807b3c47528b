"""Marker tracking: model files, quaternions, eq 1 fitness, RM-GA, the refine, the baseline."""

from __future__ import annotations

import numpy as np
import pytest
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.marker_model import (
    MarkerModelError,
    load_marker_model,
    parse_marker_model,
)
from cormorant.config import MarkerConfig
from cormorant.perception.marker.baseline import BlobBaseline, kabsch
from cormorant.perception.marker.fitness import (
    Fitness,
    StereoGeometry,
    hue_lut,
    inner_pattern,
    outer_pattern,
    prepare_frame,
    project_model,
)
from cormorant.perception.marker.pose import (
    nlerp,
    normalize_quat,
    perturb_quat,
    quat_angle_rad,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rot,
    rot_to_quat,
)
from cormorant.perception.marker.rmga import RMGA
from cormorant.perception.marker.synth import render_marker_pair

CAL = StereoCalibration.ideal()
MODEL = load_marker_model("seed001")
GEOM = StereoGeometry(CAL)
TRUE_P = np.array([0.02, -0.01, 0.6])
TRUE_Q = quat_from_rotvec(np.radians([5.0, -8.0, 3.0]))


def frame_at(p: np.ndarray, q: np.ndarray, noise: float = 3.0, calib=CAL, geom=GEOM, seed=0):
    left, right = render_marker_pair(calib, MODEL, p, q, noise_sigma=noise, seed=seed)
    return prepare_frame(left, right, geom, MODEL)


# -- model files ----
def test_shipped_models_load_with_per_camera_hues() -> None:
    for name in ("seed001", "seed002", "seed001-paper-table2"):
        m = load_marker_model(name)
        assert len(m.spheres) == 3 and np.allclose(m.radii_m, 0.02)
    t2 = load_marker_model("seed001-paper-table2")
    green = t2.spheres[1]
    assert green.hue_deg("left") == (250.0, 340.0) and green.hue_deg("right") == (260.0, 320.0)


def test_bad_models_are_refused_with_a_reason() -> None:
    with pytest.raises(MarkerModelError, match="does not exist"):
        load_marker_model("no-such-marker")
    with pytest.raises(MarkerModelError, match="at least 3"):
        parse_marker_model({"spheres": [MODEL_SPHERE, MODEL_SPHERE]})
    with pytest.raises(MarkerModelError, match="0-360"):
        parse_marker_model({"spheres": [dict(MODEL_SPHERE, hue_deg=[10, 400])] * 3})
    with pytest.raises(MarkerModelError, match="face_z_m"):
        parse_marker_model({"spheres": [MODEL_SPHERE] * 3, "face_z_m": "front"})
    with pytest.raises(MarkerModelError, match="face_half_m"):
        parse_marker_model({"spheres": [MODEL_SPHERE] * 3, "face_z_m": 0, "face_half_m": [0.05]})


def test_the_mounting_face_is_part_of_the_model() -> None:
    assert MODEL.face_z_m == 0.0 and MODEL.face_half_m == (0.05, 0.05)
    free = parse_marker_model({"spheres": [MODEL_SPHERE] * 3})
    assert free.face_z_m is None and free.face_half_m is None


MODEL_SPHERE = {"color": "red", "hue_deg": [340, 20], "radius_m": 0.02, "position_m": [0, 0, 0]}


def test_hue_lookup_wraps_through_zero() -> None:
    lut = hue_lut(340, 20)  # OpenCV hue units of 2 degrees
    assert lut[0] == 1 and lut[10] == 1 and lut[170] == 1 and lut[60] == 0 and lut[11] == 0


# -- quaternions ----
def test_quaternion_normalisation() -> None:
    q = normalize_quat(np.array([[0.0, 0.0, 0.0, -2.0], [1.0, 2.0, 3.0, 4.0], [0, 0, 0, 0]]))
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.all(q[:, 3] >= 0)
    assert np.allclose(q[0], [0, 0, 0, 1]) and np.allclose(q[2], [0, 0, 0, 1])
    rng = np.random.default_rng(3)
    for _ in range(20):
        qq = normalize_quat(rng.normal(size=4))
        r = quat_to_rot(qq)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1)
        assert quat_angle_rad(rot_to_quat(r), qq) < 1e-6
        assert np.allclose(quat_to_rot(quat_multiply(qq, qq)), r @ r)


def test_rotvec_perturb_and_nlerp() -> None:
    q = quat_from_rotvec(np.array([0.0, 0.0, np.pi / 2]))
    assert np.allclose(quat_to_rot(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert np.isclose(quat_angle_rad(q, np.array([0, 0, 0, 1.0])), np.pi / 2)
    rng = np.random.default_rng(0)
    many = perturb_quat(np.tile(q, (500, 1)), np.radians(2.0), rng)
    ang = np.degrees(quat_angle_rad(many, q))
    assert 1.0 < np.median(ang) < 5.0 and np.allclose(np.linalg.norm(many, axis=1), 1)
    mid = nlerp(np.array([0, 0, 0, 1.0]), q, np.array(0.5))
    assert np.isclose(np.degrees(quat_angle_rad(mid, q)), 45.0)


def test_kabsch_recovers_a_rigid_motion() -> None:
    r = quat_to_rot(TRUE_Q)
    scene = MODEL.positions_m @ r.T + TRUE_P
    rr, t = kabsch(MODEL.positions_m, scene)
    assert np.allclose(rr, r) and np.allclose(t, TRUE_P)


# -- fitness (eq 1) ----
def test_sample_pattern_is_36_inner_and_24_outer() -> None:
    inner, outer = inner_pattern(36), outer_pattern(24, 1.4)
    assert len(inner) == 36 and len(outer) == 24
    assert np.linalg.norm(inner, axis=1).max() < 1.0 and np.allclose(
        np.linalg.norm(outer, axis=1), 1.4
    )


def test_fitness_is_one_on_perfect_overlap_and_near_minus_one_on_a_miss() -> None:
    frame = frame_at(TRUE_P, TRUE_Q, noise=0.0)
    fit = Fitness(MODEL, GEOM)
    poses = np.array([TRUE_P, TRUE_P + [0.25, 0.15, 0.0], TRUE_P + [0.004, 0, 0], [0, 0, -0.5]])
    f = fit(frame, poses, np.tile(TRUE_Q, (4, 1)))
    assert f[0] == pytest.approx(1.0)
    assert f[1] <= -0.95  # empty water
    assert 0.0 < f[2] < f[0]  # 4 mm sideways: partial overlap, in between
    assert f[3] == -1.0  # behind the camera
    assert fit.evaluations == 4


def test_fitness_of_a_wrong_colour_order_is_low() -> None:
    """The model with red and green swapped lands every ball on the wrong hue."""
    frame = frame_at(TRUE_P, TRUE_Q, noise=0.0)
    flipped = quat_multiply(TRUE_Q, quat_from_rotvec(np.array([0.0, np.pi, 0.0])))
    f = Fitness(MODEL, GEOM)(frame, (TRUE_P + [0, 0, -0.05])[None], flipped[None])
    assert f[0] < 0.0


def test_fitness_counts_per_camera_hue_ranges() -> None:
    """A ball whose hue only the left camera's range accepts scores only in the left image."""
    data = {
        "spheres": [
            {
                "color": s.color,
                "hue_deg": {"left": list(s.hue_left_deg), "right": [300, 310]},
                "radius_m": s.radius_m,
                "position_m": list(s.position_m),
            }
            for s in MODEL.spheres
        ]
    }
    right_blind = parse_marker_model(data, "test")
    left, right = render_marker_pair(CAL, MODEL, TRUE_P, TRUE_Q)
    frame = prepare_frame(left, right, GEOM, right_blind)
    f = Fitness(right_blind, GEOM)(frame, TRUE_P[None], TRUE_Q[None])
    assert f[0] == pytest.approx(0.0, abs=0.02)  # (1 + (-1)) / 2


# -- RM-GA ----
def errors(est, p, q) -> tuple[float, float]:
    return (
        float(np.linalg.norm(est.position_m - p)) * 1000,
        float(np.degrees(quat_angle_rad(est.quaternion_xyzw, q))),
    )


def test_rmga_is_deterministic_with_a_seed() -> None:
    frame = frame_at(TRUE_P, TRUE_Q)
    cfg = MarkerConfig(generations_per_frame=6, seed=5, refine=False)
    a = [RMGA(MODEL, GEOM, cfg).track(frame).position_m for _ in range(2)]
    assert np.array_equal(a[0], a[1])
    other = RMGA(MODEL, GEOM, cfg.model_copy(update={"seed": 6})).track(frame).position_m
    assert not np.array_equal(a[0], other)


def test_rmga_converges_from_scratch_and_tracks_a_moving_marker() -> None:
    """From a random population: recognised within 4 frames, then sub-millimetre while moving."""
    cfg = MarkerConfig(generations_per_frame=12, seed=2)
    ga = RMGA(MODEL, GEOM, cfg)
    first_detected = None
    pos_err, rot_err = [], []
    for k in range(14):
        p = TRUE_P + np.array([0.003 * k, -0.001 * k, -0.01 * k])  # 10 mm/frame closer
        q = quat_multiply(quat_from_rotvec(np.radians([0, 0.4 * k, 0])), TRUE_Q)
        est = ga.track(frame_at(p, q, seed=k))
        if est.detected and first_detected is None:
            first_detected = k
        if k >= 6:
            e = errors(est, p, q)
            pos_err.append(e[0])
            rot_err.append(e[1])
            assert est.detected and est.fitness > 0.8
    assert first_detected is not None and first_detected <= 3
    assert max(pos_err) < 2.0 and max(rot_err) < 0.5
    assert est.generations == 12


def test_tracker_prepares_only_around_the_marker_it_holds() -> None:
    """While the marker is held, the next frame's masks are made only in a window around it
    (the same masks as the whole-image preparation there, none elsewhere) and tracking is as
    good; nothing held (the start, a reset) means the whole image."""
    from cormorant.perception.marker.fitness import NONE

    ga = RMGA(MODEL, GEOM, MarkerConfig(generations_per_frame=12, seed=3))
    assert ga.roi() is None
    left, right = render_marker_pair(CAL, MODEL, TRUE_P, TRUE_Q, noise_sigma=2, seed=1)
    for _ in range(5):
        est = ga.track(ga.prepare(left, right))
    assert est.detected
    roi = ga.roi()
    assert roi is not None
    whole = prepare_frame(left, right, GEOM, MODEL)
    frame = ga.prepare(left, right)
    truth = project_model(TRUE_P[None], TRUE_Q[None], MODEL, GEOM)
    for cam in ("left", "right"):
        x0, y0, x1, y1 = roi[cam]
        assert (x1 - x0) * (y1 - y0) < 0.3 * 640 * 480
        for (u, v), r in zip(truth.centres[cam][0], truth.radius[cam][0], strict=True):
            assert x0 < u - 2 * r and u + 2 * r < x1 and y0 < v - 2 * r and v + 2 * r < y1
        inside = frame.masks[cam][:, y0:y1, x0:x1]
        assert np.array_equal(inside, whole.masks[cam][:, y0:y1, x0:x1])
        outside = frame.masks[cam].copy()
        outside[:, y0:y1, x0:x1] = NONE
        assert not outside.any()
    est = ga.track(frame)
    assert est.detected and errors(est, TRUE_P, TRUE_Q)[0] < 2.0
    ga.reset()
    assert ga.roi() is None


def test_rmga_recovers_after_the_marker_is_lost() -> None:
    cfg = MarkerConfig(generations_per_frame=12, seed=4, lost_frames=2)
    ga = RMGA(MODEL, GEOM, cfg)
    for k in range(4):
        ga.track(frame_at(TRUE_P, TRUE_Q, seed=k))
    empty = frame_at(np.array([0.0, 0.0, -1.0]), TRUE_Q)  # marker behind the camera: nothing
    lost = [ga.track(empty) for _ in range(3)]
    assert not any(e.detected for e in lost) and any(e.reseeded for e in lost)
    moved = TRUE_P + np.array([-0.15, 0.08, 0.25])
    got = [ga.track(frame_at(moved, TRUE_Q, seed=10 + k)) for k in range(6)]
    assert got[-1].detected and errors(got[-1], moved, TRUE_Q)[0] < 3.0


def test_time_box_on_a_given_clock() -> None:
    """The budget is the clock's: a clock that advances 5 ms a reading allows ~4 generations."""

    class Ticking:
        def __init__(self) -> None:
            self.t = 0.0

        def now(self) -> float:
            return 1e9 + self.t  # wall time: a stamp, never the budget

        def monotonic(self) -> float:
            self.t += 0.005
            return self.t

        def sleep(self, s: float) -> None:
            self.t += s

    ga = RMGA(MODEL, GEOM, MarkerConfig(time_box_s=0.02, refine=False), clock=Ticking())
    est = ga.track(frame_at(TRUE_P, TRUE_Q))
    assert 2 <= est.generations <= 5


def test_distorted_calibration_is_rectified_before_matching() -> None:
    cal = StereoCalibration.ideal()
    cal.D_l = np.array([-0.08, 0.01, 0, 0, 0])
    cal.D_r = np.array([-0.07, 0.01, 0, 0, 0])
    geom = StereoGeometry(cal)
    assert not geom.identity
    ga = RMGA(MODEL, geom, MarkerConfig(generations_per_frame=12, seed=3))
    for k in range(8):
        est = ga.track(frame_at(TRUE_P, TRUE_Q, calib=cal, geom=geom, seed=k))
    pos_e, rot_e = errors(est, TRUE_P, TRUE_Q)
    assert est.detected and pos_e < 3.0 and rot_e < 1.0


# -- baseline ----
def test_baseline_on_a_clean_frame_and_its_failure_on_a_same_hue_distractor() -> None:
    import cv2

    base = BlobBaseline(MODEL, GEOM)
    est = base.track(frame_at(TRUE_P, TRUE_Q))
    assert est.detected and errors(est, TRUE_P, TRUE_Q)[0] < 3.0
    # a large red reflection elsewhere: the largest red blob is no longer the ball
    left, right = render_marker_pair(CAL, MODEL, TRUE_P, TRUE_Q, noise_sigma=2)
    for img, du in ((left, 0), (right, -30)):
        cv2.circle(img, (120 + du, 400), 40, (20, 20, 230), -1)
    frame = prepare_frame(left, right, GEOM, MODEL)
    bad = base.track(frame)
    assert errors(bad, TRUE_P, TRUE_Q)[0] > 20.0
    ga = RMGA(MODEL, GEOM, MarkerConfig(generations_per_frame=12, seed=1))
    for _ in range(6):
        good = ga.track(frame)
    assert good.detected and errors(good, TRUE_P, TRUE_Q)[0] < 2.0


# -- the finish and the mounting face ----
def ray_cast_pair(p: np.ndarray, q: np.ndarray, with_box: bool = True, renderer=None):
    """The simulator's renderer (no noise): the marker box and its three glowing balls."""
    from cormorant.sim import geometry as sg
    from cormorant.sim.render import Box, Scene, Sphere, StereoRenderer, WaterOptics

    if renderer is None:
        optics = WaterOptics((0.1, 0.08, 0.2), (40.0, 30.0, 10.0), 0.0)
        renderer = StereoRenderer(CAL, optics, np.random.default_rng(0))
    emission = {"red": (40.0, 40.0, 340.0), "green": (60.0, 320.0, 50.0), "blue": (330, 110, 20)}
    r = quat_to_rot(q)
    solids = [
        Sphere(p + r @ np.asarray(s.position_m), s.radius_m, emission[s.color])
        for s in MODEL.spheres
    ]
    if with_box:
        solids.append(Box(sg.pose(r, p + r @ np.array([0.0, 0.0, 0.05])), (0.05, 0.05, 0.05),
                          (55.0, 58.0, 60.0), np.ones((8, 8), np.float32)))  # fmt: skip
    return renderer.render(np.eye(4), Scene(solids=solids))


def test_the_finish_fits_the_limb_of_balls_sunk_into_the_face() -> None:
    """Seed 001's red and green balls sit in the box face to their centres: seen at an angle,
    the face hides a sliver of their limb, and that side's edge is the face's cut, tenths of a
    pixel inside. Ray-cast frames (the simulator's renderer, no noise): with the face in the
    prediction the measured centres sit on the true silhouette centres; taken for whole balls,
    the cut ball's centre is pulled off by more than 0.1 px (1 mm of range at 0.8 m)."""
    from dataclasses import replace

    from cormorant.perception.marker.refine import measure_balls, predict_views

    q = quat_from_rotvec(np.radians([4.0, -9.0, 2.0]))
    free = replace(MODEL, face_z_m=None, face_half_m=None)
    err_face, err_free = [], []
    for k in range(12):  # sub-pixel phases: 0.28 px and 0.19 px a step
        p = np.array([0.04 + 0.00037 * k, -0.02 + 0.00025 * k, 0.8])
        frame = prepare_frame(*ray_cast_pair(p, q), GEOM, MODEL)
        views = predict_views(p, q, MODEL, GEOM)
        assert max(np.abs(views.lift[c]).max() for c in ("left", "right")) > 0.1  # a real cut
        plain = predict_views(p, q, free, GEOM)
        with_face = measure_balls(frame, views.centres, views.radius, 0.12, views)
        as_whole = measure_balls(frame, plain.centres, plain.radius, 0.12, plain)
        for m, out in ((with_face, err_face), (as_whole, err_free)):
            assert all(m.ok[c].all() for c in ("left", "right"))
            out.append(np.stack([m.centres[c] - views.centres[c] for c in ("left", "right")]))
    bias_face = np.abs(np.mean(err_face, axis=0)).max()  # worst ball/camera/axis, mean over phases
    bias_free = np.abs(np.mean(err_free, axis=0)).max()
    assert bias_face < 0.05 and bias_free > 0.1, (bias_face, bias_free)


@pytest.mark.parametrize("with_box", [True, False])
def test_the_tracker_learns_whether_the_face_hides_the_balls(with_box: bool) -> None:
    """The model says the balls are sunk into the face; a marker built (or drawn) with them
    standing free shows no cut. Over a tracked sequence the tracker's share of the cut goes
    to what the images show (near 1 with the box, near 0 without) and the range stays
    unbiased either way."""
    from cormorant.sim.render import StereoRenderer, WaterOptics

    optics = WaterOptics((0.1, 0.08, 0.2), (40.0, 30.0, 10.0), 0.0)
    renderer = StereoRenderer(CAL, optics, np.random.default_rng(0))
    ga = RMGA(MODEL, GEOM, MarkerConfig(generations_per_frame=12, seed=1))
    q = quat_from_rotvec(np.radians([4.0, -9.0, 2.0]))
    dz = []
    for k in range(16):
        p = np.array([0.04 + 0.0011 * k, -0.02 + 0.0007 * k, 0.8 - 0.002 * k])
        est = ga.track(ga.prepare(*ray_cast_pair(p, q, with_box, renderer)))
        if k >= 6:
            assert est.detected
            dz.append((est.position_m[2] - p[2]) * 1000)
    share = ga.face.value
    assert (share > 0.7) if with_box else (share < 0.3), share
    assert abs(np.median(dz)) < 0.6, dz  # a share held at 1 gives 1.1 mm without the box
