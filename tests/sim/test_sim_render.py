"""The stereo renderer: geometry agrees with the calibration, and real SGBM finds true depth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from cormorant.sim import geometry as g
from cormorant.sim import make_world

DT = 0.005


def landed(scenario: str = "uaav-nominal", seed: int = 1, **kw):
    w = make_world(scenario, seed, hold_s=100.0, **kw)
    for _ in range(int(4.0 / DT)):
        w.step(DT)
    assert w.truth().phase == "landed"
    return w


def project(K: np.ndarray, p: np.ndarray) -> np.ndarray:
    return (K @ (p / p[2]))[:2]


def test_images_are_bgr_640x480_and_differ_between_cameras() -> None:
    w = landed()
    left, right = w.render_stereo()
    assert left.shape == right.shape == (480, 640, 3) and left.dtype == np.uint8
    assert not np.array_equal(left, right)
    assert left.std() > 20  # a textured scene, not a flat fill


def test_skid_projects_where_the_calibration_says() -> None:
    w = landed(water__noise_dn=0.0, water__snow_per_m3=0.0)
    tr = w.truth()
    K = w.calibration.K_l
    c = np.array(tr.gear_center_m)
    d = np.array(tr.gear_direction)
    # the top of the near skid's axis: offset by half the spacing across the skids
    across = np.cross(d, g.inv(w.platform_T_camera)[:3, 2])
    across /= np.linalg.norm(across)
    rng_img = w.renderer.range_image(w.platform_T_camera, w.scene())
    for side in (-1.0, 1.0):
        axis_pt = c + side * across * tr.gear_spacing_m / 2
        u, v = np.round(project(K, axis_pt)).astype(int)
        rr = rng_img[v, u]
        # the ray through the projected axis point enters the skid r / sin(alpha) before the
        # axis, alpha being the angle between the ray and the skid
        ray = axis_pt / np.linalg.norm(axis_pt)
        sin_a = np.linalg.norm(np.cross(ray, d))
        expect = np.linalg.norm(axis_pt) - w.u.gear.radius_m / sin_a
        assert rr == pytest.approx(expect, abs=0.0015)
    # and the pixels either side well beyond the skid see the platform, farther away
    u, v = np.round(project(K, c)).astype(int)
    assert rng_img[v, u] > np.linalg.norm(c) + 0.004


def test_led_sphere_projects_where_the_calibration_says() -> None:
    w = make_world("auv-iterative", 1, water__noise_dn=0.0, water__snow_per_m3=0.0)
    left, right = w.render_stereo()
    tr = w.truth()
    cTm = g.pose(_quat_to_R(tr.marker_quaternion_xyzw), tr.marker_position_m)
    cal = w.calibration
    right_T_left = g.pose(cal.R, cal.T.ravel())
    for img, K, T in ((left, cal.K_l, cTm), (right, cal.K_r, right_T_left @ cTm)):
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV_FULL)
        hue = hsv[..., 0].astype(float) * 360 / 256
        sat = hsv[..., 1]
        for s in w.marker.spheres:
            lo, hi = s.hue_left_deg
            m = ((hue >= lo) | (hue <= hi)) if lo > hi else ((hue >= lo) & (hue <= hi))
            m &= sat > 120
            ys, xs = np.nonzero(m)
            assert len(xs) > 50, s.color
            centre = g.apply(T, np.array(s.position_m))
            u, v = project(K, centre)
            # the visible disc's centroid sits at the projected centre (a sphere on the image
            # plane projects to a near-circle whose centre is within a pixel of the projection)
            assert abs(xs.mean() - u) < 1.5 and abs(ys.mean() - v) < 1.5, s.color
            r_px = K[0, 0] * s.radius_m / centre[2]
            assert len(xs) == pytest.approx(np.pi * r_px**2, rel=0.25)


def _quat_to_R(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _sgbm_depth(w) -> tuple[np.ndarray, np.ndarray]:
    left, right = w.render_stereo()
    rect = w.calibration.rectification
    lr, rr = rect.rectify(left, right)
    sg = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=160,
        blockSize=5,
        P1=8 * 25,  # 8 cn blockSize^2, one (grey) channel
        P2=32 * 25,
        uniquenessRatio=5,
        speckleWindowSize=50,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    gl = cv2.cvtColor(lr, cv2.COLOR_BGR2GRAY)
    gr = cv2.cvtColor(rr, cv2.COLOR_BGR2GRAY)
    disp = sg.compute(gl, gr).astype(np.float32) / 16.0
    with np.errstate(divide="ignore"):
        Z = np.where(disp > 0, rect.focal_px * rect.baseline_m / disp, np.nan)
    return Z, disp


@pytest.mark.parametrize("scenario", ["uaav-nominal", "uaav-turbid"])
def test_sgbm_on_a_rendered_pair_finds_the_platform_depth(scenario: str) -> None:
    w = landed(scenario)
    Z, _ = _sgbm_depth(w)
    # true depth of the deck: plane z = 0 of the platform, seen from the camera
    cam = w.renderer.cams[0]
    T = w.platform_T_camera
    R, t = T[:3, :3], T[:3, 3]
    n_cam = R.T @ np.array([0.0, 0.0, 1.0])
    d0 = float(n_cam @ (-(R.T @ t)))  # the deck is n.X = d0 in camera coordinates
    ray = np.stack([cam.rx, cam.ry, cam.rz], axis=-1)
    rng_plane = d0 / (ray @ n_cam)
    Z_true = rng_plane * cam.rz
    rng_img = w.renderer.range_image(T, w.scene())
    on_deck = np.abs(rng_img - rng_plane) < 1e-4
    on_deck[:, :170] = False  # the left band has no match in the right image
    err = np.abs(Z - Z_true)[on_deck]
    valid = np.isfinite(err)
    assert valid.mean() > 0.6
    assert np.median(err[valid]) < 0.003
    assert np.percentile(err[valid], 75) < 0.006


def test_sgbm_sees_the_skids_above_the_deck() -> None:
    w = landed(water__snow_per_m3=0.0)
    Z, _ = _sgbm_depth(w)
    tr = w.truth()
    u, v = np.round(project(w.calibration.K_l, np.array(tr.gear_center_m))).astype(int)
    # along the gear's image row, the skids are nearer than the deck between them
    row = Z[v, u - 100 : u + 100]  # +-75 mm: both skids, not the jaws
    assert np.nanmin(row) < tr.gear_center_m[2] - 0.002
    assert np.nanmax(row) > tr.gear_center_m[2] + 0.002


def test_distortion_is_rendered_consistently_with_the_calibration() -> None:
    w = landed(camera__distortion=(-0.08, 0.02, 0.0, 0.0, 0.0))
    assert w.calibration.D_l[0] == pytest.approx(-0.08)
    Z, _ = _sgbm_depth(w)  # rectification undoes the distortion: depth still right
    cam = w.renderer.cams[0]
    T = w.platform_T_camera
    R, t = T[:3, :3], T[:3, 3]
    n_cam = R.T @ np.array([0.0, 0.0, 1.0])
    d0 = float(n_cam @ (-(R.T @ t)))
    rect = w.calibration.rectification
    # rectified pixel rays (P1 == K with R1 == I for this rig)
    Kr = rect.K_rect
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    ray = np.stack([(u - Kr[0, 2]) / Kr[0, 0], (v - Kr[1, 2]) / Kr[1, 1], np.ones_like(u)], -1)
    ray = ray @ rect.R1  # rectified -> camera
    Z_true = d0 / (ray @ n_cam)
    sel = np.zeros_like(Z, bool)
    sel[300:470, 200:600] = True  # near deck in front of the jaws, clear of the gear
    err = np.abs(Z - Z_true)[sel]
    err = err[np.isfinite(err)]
    assert len(err) > 20000 and np.median(err) < 0.004
    assert cam.dist_map is not None


def test_net_threads_are_drawn_where_their_knots_project_in_both_cameras() -> None:
    w = make_world("uaav-net", 1, water__noise_dn=0.0, water__snow_per_m3=0.0)
    for _ in range(200):
        w.step(DT)
    left, right = w.render_stereo()
    knots = w.net.knots().reshape(-1, 3)
    cal = w.calibration
    cTp = w.camera_T_platform
    rTl = g.pose(cal.R, cal.T.ravel())
    for img, K, T in ((left, cal.K_l, cTp), (right, cal.K_r, rTl @ cTp)):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
        pc = g.apply(T, knots)
        uv = np.round((pc[:, :2] / pc[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]).astype(int)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
        uv = uv[inside]
        assert len(uv) > 50
        at_knots = gray[uv[:, 1], uv[:, 0]]
        assert np.median(at_knots) < np.median(gray) - 25  # dark thread over the bright deck


def test_turbidity_lowers_contrast_toward_the_veiling_light() -> None:
    clear = landed("uaav-nominal")
    turbid = landed("uaav-turbid")
    lc, lt = clear.render_stereo()[0], turbid.render_stereo()[0]
    assert lt.std() < 0.7 * lc.std()
    A = np.array(turbid.spec.water.backscatter_bgr)
    far_c = np.abs(lc.reshape(-1, 3).mean(0) - A).sum()
    far_t = np.abs(lt.reshape(-1, 3).mean(0) - A).sum()
    assert far_t < far_c


def test_bubbles_are_bright_rings_at_their_projected_place() -> None:
    w = landed("uaav-bubbles", water__noise_dn=0.0, water__snow_per_m3=0.0)
    quiet = make_world("uaav-bubbles", 1, hold_s=100.0, water__noise_dn=0.0, water__snow_per_m3=0.0)
    for _ in range(int(4.0 / DT)):
        quiet.step(DT)
    quiet.bubbles.pos = quiet.bubbles.pos[:0]
    quiet.bubbles.radii = quiet.bubbles.radii[:0]
    with_b = cv2.cvtColor(w.render_stereo()[0], cv2.COLOR_BGR2GRAY).astype(int)
    without = cv2.cvtColor(quiet.render_stereo()[0], cv2.COLOR_BGR2GRAY).astype(int)
    brighter = (with_b - without) > 40
    assert brighter.sum() > 30
    pc = g.apply(w.camera_T_platform, w.bubbles.pos)
    pc = pc[pc[:, 2] > 0.05]
    K = w.calibration.K_l
    uv = (pc[:, :2] / pc[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]
    ys, xs = np.nonzero(brighter)
    # every brightened pixel lies near some bubble's projection
    d = np.min(np.hypot(xs[:, None] - uv[None, :, 0], ys[:, None] - uv[None, :, 1]), axis=1)
    assert np.percentile(d, 95) < 15


def test_a_real_rig_is_rendered_as_its_calibration_says() -> None:
    """A right camera turned by a degree, with a 1 % longer focal: rectification with the
    calibration must still give the true depth."""
    w = landed(camera__right_rotation_deg=(0.4, -1.0, 0.6), right_focal_scale=1.01)
    cal = w.calibration
    assert not np.allclose(cal.R, np.eye(3))
    assert cal.baseline_m == pytest.approx(0.06)
    Z, _ = _sgbm_depth(w)
    rect = cal.rectification
    T = w.platform_T_camera
    R, t = T[:3, :3], T[:3, 3]
    n_cam = R.T @ np.array([0.0, 0.0, 1.0])
    d0 = float(n_cam @ (-(R.T @ t)))
    Kr = rect.K_rect
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    ray = np.stack([(u - Kr[0, 2]) / Kr[0, 0], (v - Kr[1, 2]) / Kr[1, 1], np.ones_like(u)], -1)
    ray_cam = ray @ rect.R1  # rectified -> left camera
    Z_true = (d0 / (ray_cam @ n_cam)) * 1.0  # depth along the rectified optical axis
    sel = np.zeros_like(Z, bool)
    sel[300:470, 200:600] = True
    err = np.abs(Z - Z_true)[sel]
    err = err[np.isfinite(err)]
    assert len(err) > 20000 and np.median(err) < 0.004


def test_sgbm_measures_the_skids_in_the_rendered_pair() -> None:
    """The skids are rendered consistently in both cameras: SGBM's disparity on them is within
    a pixel of the true one (so the gear pipeline gets a real 3D gear, not a smoothed bump)."""
    from cormorant.sim.render import Scene

    w = landed(water__snow_per_m3=0.0)
    _, d = _sgbm_depth(w)
    sc = w.scene()
    T = w.platform_T_camera
    rng_skids = w.renderer.range_image(T, Scene(planes=sc.planes, solids=sc.solids))
    rng_deck = w.renderer.range_image(T, Scene(planes=sc.planes))
    cam = w.renderer.cams[0]
    skid = rng_skids < rng_deck - 0.002
    assert skid.sum() > 3000
    truth = 600.0 * 0.06 / (rng_skids * cam.rz)
    err = np.abs(d - truth)[skid & (d > 0)]
    assert np.median(err) < 1.0 and np.percentile(err, 75) < 1.5


@pytest.mark.parametrize("scenario", ["uaav-nominal", "uaav-net", "auv-iterative"])
def test_the_right_image_drawn_beside_the_left_is_the_sequential_pair(scenario: str) -> None:
    """The right camera is drawn in a worker thread while the caller draws the left; the pair
    is the same, bit for bit, as drawn one camera after the other (noise included), frame after
    frame while the world moves, and the compiled kernel lets go of the GIL (``nogil``), so the
    two really run side by side."""
    import threading

    from cormorant.sim import render_kernels

    assert render_kernels.capsule_draw.targetoptions.get("nogil") is True
    w = make_world(scenario, 3)
    par, seq = w.render_setup.make(), w.render_setup.make()
    seq.parallel = False
    drawn_by: dict[int, set[str]] = {0: set(), 1: set()}
    inner = par._render_one

    def spy(idx, *args):  # type: ignore[no-untyped-def]
        drawn_by[idx].add(threading.current_thread().name)
        return inner(idx, *args)

    par._render_one = spy  # type: ignore[method-assign]
    try:
        for _ in range(6):
            for _ in range(int(0.4 / DT)):
                w.step(DT)
            pose, scene = w.scene_T_camera(), w.scene()
            a, b = par.render(pose, scene), seq.render(pose, scene)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
            assert not np.array_equal(a[0], a[1])
    finally:
        par.close()
    me = threading.current_thread().name
    assert drawn_by[0] == {me}
    assert len(drawn_by[1]) == 1 and me not in drawn_by[1]


def test_a_capsule_cast_in_its_rectangles_draws_what_one_whole_image_cast_draws() -> None:
    """The skids are cast in a few rectangles along their length (their ``_rois``, computed in
    one pass), which must cover every pixel the capsule hits: the image and the range buffer are
    the same, bit for bit, as a cast of each capsule over the whole image."""
    w = landed(water__noise_dn=0.0, water__snow_per_m3=0.0)
    scene = w.scene()
    r = w.renderer
    cam = r.cams[0]
    cTs = g.inv(w.platform_T_camera)
    up_c = cTs[:3, 2].copy()
    caps = [s for s in scene.solids if type(s).__name__ == "Capsule"]
    assert len(caps) >= 2  # the two skids
    parts = (np.zeros((cam.h, cam.w, 3), np.uint8), np.full((cam.h, cam.w), np.inf, np.float32))
    whole = (parts[0].copy(), parts[1].copy())
    for s in caps:
        r._solid(cam, cTs, s, parts[0], parts[1], attenuate=True)
        a, b = g.apply(cTs, s.a), g.apply(cTs, s.b)
        assert min(a[2], b[2]) > 0.05  # in front of the camera: cast in six rectangles
        frame = r._capsule_frame(a, b, s, up_c)
        r._capsule(cam, (0, 0, cam.w, cam.h), a, b, s, frame, whole[0], whole[1], True)
    assert np.isfinite(whole[1]).sum() > 1000  # the skids are in view
    assert np.array_equal(parts[0], whole[0]) and np.array_equal(parts[1], whole[1])


def test_the_rectangles_of_a_group_of_points_are_those_of_each_group_alone() -> None:
    """``_rois`` (all groups in one pass) gives each group the rectangle it gives that group
    alone: in view, partly behind the camera (the whole image), wholly behind (empty); and a
    group in view gets the bounds of its projected points, padded."""
    w = landed()
    r = w.renderer
    cam = r.cams[0]
    rng = np.random.default_rng(5)
    groups = rng.uniform([-0.3, -0.3, 0.1], [0.3, 0.3, 0.8], (6, 16, 3))
    groups[1, 3, 2] = -0.2  # one corner behind the camera
    groups[2, :, 2] = -0.5  # all behind
    groups[3] *= 40.0  # far outside the image on some sides
    got = r._rois(cam, groups)
    assert got == [r._roi(cam, p) for p in groups]
    assert got[1] == (0, 0, cam.w, cam.h) and got[2] == (0, 0, 0, 0)
    uv = np.array([project(cam.K, p) for p in groups[0]])
    u0, v0, u1, v1 = got[0]
    assert (u0, v0) == (
        max(0, int(np.floor(uv[:, 0].min())) - 3),
        max(0, int(np.floor(uv[:, 1].min())) - 3),
    )
    assert (u1, v1) == (
        min(cam.w, int(np.ceil(uv[:, 0].max())) + 4),
        min(cam.h, int(np.ceil(uv[:, 1].max())) + 4),
    )
