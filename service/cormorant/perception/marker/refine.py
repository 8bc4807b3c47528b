"""The sub-pixel finish after the GA: fit each ball's silhouette where the model predicts it.

The GA's fitness (eq 1) samples 60 points per ball on a binary hue mask, so it is flat over a
pixel or two: good for the global search, not for millimetres at 0.6 m (one pixel of disparity is
about 10 mm there). So, starting from the GA's best pose, each ball's edge is searched along rays
from its predicted centre in its own hue mask (bilinear, sub-pixel crossing of 0.5), a circle is
fitted to the edge points with outlier rejection (an occluder's straight edge or a bubble is
rejected, the visible arc is kept), and the pose is corrected by Gauss-Newton on the pixel
residuals of the ball centres in both images. Two rounds, the first with a loose gate on
the edge points (the GA's pose can be a few pixels off), the second tight. The radius of the
fitted circles is not used, so halos of turbid water or the renderer's anti-aliasing do not
bias the range: depth comes from the disparity of the centres, as stereo should. A ball the GA
put a radius off is first re-centred on the best disc of its hue nearby; a weak prior on the GA's
pose holds the degrees of freedom no measured ball pins (a ball hidden, or cut by the image edge
at short range). The caller keeps the result when its pixel residual is small and eq 1 still
recognises it.

Two things about the outline the circle fit must respect, both from the geometry of the pose:

* a ball sunk into the marker's face (``MarkerModel.face_z_m``: seed 001's red and green balls
  sit on the box face to their centres) shows only its part in front of the face. Wherever its
  limb falls behind the face, the image edge is the cut, a few tenths of a pixel inside the limb
  (the face is seen at an angle), and always on the side towards the box; fitting a circle to
  the whole outline pulled the two cameras' centres by different amounts, a 0.1-0.14 px error of
  disparity (1-1.6 mm of range at 0.8 m). The rays whose limb point lies behind the face (or
  within a twentieth of the radius of it) are left out; the visible limb arc is fitted.
* the silhouette is an ellipse stretched along the radial direction from the principal point
  (:func:`~cormorant.perception.marker.fitness.silhouette_axes`); once part of the outline is left
  out a circle fit is no longer symmetric, so edge points are squashed along that direction to the
  circle of the tangential half-axis before the fit and the centre is stretched back after.

Everything is batched over the balls of a camera (one bilinear lookup, one batched 3x3 solve per
fit), which keeps the finish a few milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cormorant.camera.marker_model import MarkerModel
from cormorant.perception.marker.fitness import (
    CAMERAS,
    GLARE,
    HUE,
    PAD,
    MarkerFrame,
    StereoGeometry,
    inner_pattern,
    outer_pattern,
    project_model,
    silhouette_axes,
)
from cormorant.perception.marker.pose import (
    normalize_quat,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rot,
)

RAYS = 48
STEPS = 40
MIN_EDGE_POINTS = 12
#: the prior's sigmas (position at 0.6 m, scaled with range; rotation), weighed like one pixel
PRIOR_POS_M = 0.05
PRIOR_ROT_RAD = np.radians(15.0)


@dataclass
class BallMeasurement:
    """Fitted silhouette circles: ``centres[cam]`` (B, 2) px, ``ok[cam]`` (B,) bool."""

    centres: dict[str, np.ndarray]
    radius: dict[str, np.ndarray]
    ok: dict[str, np.ndarray]


@dataclass
class BallViews:
    """How each ball should look in each camera at one pose (all per camera, B balls).

    ``centres`` (B, 2) silhouette centres and ``radius`` (B,) mean half-axes, px; ``radial``
    (B, 2) unit radial direction and ``squash`` (B,) tangential over radial half-axis of the
    silhouette ellipse; ``lift`` (B, RAYS) px to add to an edge found on each ray to bring it
    out to the ball's limb (non-zero where the mounting face hides the limb and the edge is the
    face's cut), and ``use`` (B, RAYS) the rays that can be trusted.
    """

    centres: dict[str, np.ndarray]
    radius: dict[str, np.ndarray]
    radial: dict[str, np.ndarray]
    squash: dict[str, np.ndarray]
    lift: dict[str, np.ndarray]
    use: dict[str, np.ndarray]


class FaceShare:
    """How much of the mounting face's predicted cut the images show, learned over frames.

    The cut is a property of the marker as built (and of how a renderer draws it), not of a
    frame, so a tracker keeps one of these: each frame's least-squares estimate is averaged with
    its information weight into an exponentially fading mean (``memory`` frames), which keeps
    one frame's noise out of the pose. Starts from the model's word (1: the face hides what the
    model says), worth ``prior_frames`` frames of evidence.
    """

    def __init__(self, memory: float = 20.0, prior_frames: float = 2.0) -> None:
        self.decay = 1.0 - 1.0 / memory
        self.prior_frames = prior_frames
        self.value = 1.0
        self.weight = 0.0

    def update(self, share: float, info: float) -> float:
        """Fold in one frame's ``share`` of weight ``info``; the share to use, in [0, 1]."""
        if info > 0:
            if self.weight == 0.0:
                self.weight = self.prior_frames * info
            self.weight *= self.decay
            self.value = (self.value * self.weight + share * info) / (self.weight + info)
            self.weight += info
        return float(np.clip(self.value, 0.0, 1.0))


_ANG = 2 * np.pi * np.arange(RAYS) / RAYS
_DIRS = np.stack([np.cos(_ANG), np.sin(_ANG)], axis=1)  # (R, 2)
#: samples along a ray, in predicted radii: wide while the prediction is the GA's, then narrow
_S_WIDE = np.linspace(0.3, 1.8, STEPS)
_S_NARROW = np.linspace(0.65, 1.35, STEPS // 2)
_GRID = np.stack(np.meshgrid(np.linspace(-1, 1, 13), np.linspace(-1, 1, 13)), -1).reshape(-1, 2)
_DISC = 0.8 * inner_pattern(24)
_PATTERN = np.concatenate([_DISC, outer_pattern(16, 1.3)])
_NEAR = np.arange(-1, 3)
_DIRS3 = np.concatenate([_DIRS, np.zeros((RAYS, 1))], axis=1)  # ray directions, homogeneous
_DIRS_PERP = np.stack([-_DIRS[:, 1], _DIRS[:, 0]], axis=1)  # for the sine against a direction
_UNIT_CIRCLE = np.diag([1.0, 1.0, -1.0])


def predict_views(
    position_m: np.ndarray,
    quat: np.ndarray,
    model: MarkerModel,
    geom: StereoGeometry,
    with_face: bool = True,
) -> BallViews:
    """The balls' silhouettes at one pose, and where the mounting face cuts them.

    A limb point of a sphere of radius ``r`` at ``C`` (camera frame, distance ``d``) is
    ``C + r n`` with ``n . C = -r``; the one seen along image direction ``u`` has its tangential
    part along ``(J E)^-1 u`` (``J`` the projection's Jacobian at ``C``, ``E`` a basis across the
    line of sight), exact to first order in ``r / d``. Where that point lies behind the face the
    outline is the face's circle of the sphere (centre ``C - h N``, radius ``sqrt(r^2 - h^2)``,
    ``h`` the centre's height behind the face along its normal ``N``), whose image is the conic
    ``H^-T diag(1, 1, -1) H^-1`` (``H = K [a u1, a u2, O]`` maps the unit circle onto it); a ray
    from the silhouette centre meets it where a quadratic says. The ray's ``lift`` is the limb's
    distance (the silhouette ellipse) minus that outline's distance. Both cameras at once.
    ``with_face=False`` leaves the face out (a rough first look).
    """
    q = normalize_quat(quat)
    rq = quat_to_rot(q)
    rel = model.positions_m @ rq.T  # (B, 3) ball centres from the marker origin, camera axes
    xl = geom.to_rect(rel + position_m)
    radii = model.radii_m
    nb = len(radii)
    f = geom.focal_px
    P = [geom.P[cam] for cam in CAMERAS]
    # each camera's frame: rectified frames share orientation, the right one sits at +B x
    shift = np.array([p[0, 3] / p[0, 0] for p in P])
    pp = np.array([[p[0, 2], p[1, 2]] for p in P])
    xc = np.stack([xl, xl])
    xc[..., 0] += shift[:, None]
    off, radial, tangential = silhouette_axes(xc, radii, f)  # (2, B, 2), (2, B), (2, B)
    centre = off + pp[:, None, :]
    lat = np.linalg.norm(off, axis=-1, keepdims=True)
    e_r = np.where(lat > 1e-6, off / np.maximum(lat, 1e-6), np.array([1.0, 0.0]))
    rho = 0.5 * (radial + tangential)
    lift = np.zeros((2, nb, RAYS))
    use = np.ones((2, nb, RAYS), dtype=bool)
    face = model.face_z_m if with_face else None
    if face is not None:
        normal = geom.to_rect(rq[:, 2])  # the face's normal, pointing into the marker body
        height = (xl - geom.to_rect(position_m + face * rq[:, 2])) @ normal  # (B,) behind it
        # which rays' limb points lie behind the face
        d = np.linalg.norm(xc, axis=-1, keepdims=True)
        ch = xc / d
        s = np.clip(radii / d[..., 0], 0.0, 0.999)  # (2, B)
        e1 = np.cross(ch, np.array([0.0, 1.0, 0.0]))
        e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
        basis = np.stack([e1, np.cross(ch, e1)], axis=-1)  # (2, B, 3, 2)
        z = np.maximum(xc[..., 2], 1e-3)  # a ball behind the camera is never measured anyway
        jac = np.zeros((2, nb, 2, 3))
        jac[..., 0, 0] = jac[..., 1, 1] = f / z
        jac[..., 0, 2] = -f * xc[..., 0] / z**2
        jac[..., 1, 2] = -f * xc[..., 1] / z**2
        jb = jac @ basis
        sane = np.abs(np.linalg.det(jb)) > 1e-12  # (2, B): a limb that images as a curve
        jb[~sane] = np.eye(2)
        w = np.linalg.solve(jb, np.broadcast_to(_DIRS.T, (2, nb, 2, RAYS)))
        w /= np.linalg.norm(w, axis=-2, keepdims=True)  # (2, B, 2, R)
        n = -s[..., None, None] * ch[..., None] + np.sqrt(1 - s * s)[..., None, None] * (
            basis @ w
        )  # (2, B, 3, R) limb normals
        hidden = height[None, :, None] + radii[None, :, None] * np.einsum("cbkr,k->cbr", n, normal)
        hidden = hidden > 0
        if model.face_half_m is not None:  # past the face's edge nothing hides the limb
            n_cam = np.einsum("ik,cbkr->cbir", geom.R1.T, n)  # back to the left optical axes
            limb_rel = rel[None, :, :, None] + radii[None, :, None, None] * n_cam
            mx, my = np.einsum("ki,cbkr->icbr", rq[:, :2], limb_rel)
            hx, hy = model.face_half_m
            hidden &= (np.abs(mx) <= hx) & (np.abs(my) <= hy)
        # the face's circle of each sphere, imaged as a conic in each camera
        cut_r = np.sqrt(np.maximum(radii**2 - height**2, 0.0))
        u1 = np.cross(normal, [0.0, 1.0, 0.0] if abs(normal[1]) < 0.9 else [1.0, 0.0, 0.0])
        u1 /= np.linalg.norm(u1)
        u2 = np.cross(normal, u1)
        origin = np.stack([xl - height[:, None] * normal] * 2)  # (2, B, 3)
        origin[..., 0] += shift[:, None]
        a = np.maximum(cut_r, 1e-6)[None, :, None]
        cols = np.stack(np.broadcast_arrays(a * u1, a * u2, origin), axis=-1)  # (2, B, 3, 3)
        kmat = np.zeros((2, 1, 3, 3))
        kmat[:, 0, 0, 0] = kmat[:, 0, 1, 1] = f
        kmat[:, 0, :2, 2] = pp
        kmat[:, 0, 2, 2] = 1.0
        hmat = kmat @ cols
        seen = np.abs(np.linalg.det(hmat)) > 1e-12  # (2, B): the face not seen edge-on
        hmat[~seen] = np.eye(3)
        hinv = np.linalg.inv(hmat)
        conic = np.swapaxes(hinv, -1, -2) @ (_UNIT_CIRCLE @ hinv)  # (2, B, 3, 3)
        ct = np.concatenate([centre, np.ones((2, nb, 1))], axis=-1)  # (2, B, 3)
        qa = np.einsum("ri,cbij,rj->cbr", _DIRS3, conic, _DIRS3)
        qb = np.einsum("ri,cbij,cbj->cbr", _DIRS3, conic, ct)
        qd = np.einsum("cbi,cbij,cbj->cb", ct, conic, ct)[..., None]
        disc = qb * qb - qa * qd
        # the silhouette centre inside the cut's image (qd < 0): one crossing ahead on each ray
        ok = (qd < 0) & (qa > 0) & (disc >= 0) & (cut_r > 0)[None, :, None]
        ok &= (seen & sane)[..., None]
        rho_cut = (-qb + np.sqrt(np.maximum(disc, 0.0))) / np.where(qa > 0, qa, 1.0)
        cb = np.einsum("rk,cbk->cbr", _DIRS, e_r)
        sb = np.einsum("rk,cbk->cbr", _DIRS_PERP, e_r)
        rho_limb = 1.0 / np.sqrt((cb / radial[..., None]) ** 2 + (sb / tangential[..., None]) ** 2)
        lift = np.where(hidden & ok, rho_limb - rho_cut, 0.0)
        use &= ~hidden | ok
        # a lift beyond a fifth of the radius is no small cut: do not trust the ray
        use &= np.abs(lift) <= 0.2 * rho[..., None]
        lift = np.where(use, lift, 0.0)
    squash = tangential / np.maximum(radial, 1e-9)
    per_cam = [
        dict(zip(CAMERAS, arr, strict=True)) for arr in (centre, rho, e_r, squash, lift, use)
    ]
    return BallViews(*per_cam)


def _bilinear(
    flat: np.ndarray, shape: tuple[int, int, int], b: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear hue and glare fractions of mask ``b`` at image points ``x``, ``y``.

    ``flat`` is one camera's masks with their :data:`PAD` border of :data:`OUT` (a slice of
    ``MarkerFrame.stack``, flattened), ``shape`` the image masks' ``(B, H, W)``. Points are
    clipped into the border, so outside the image both fractions are 0 with no bounds test.
    """
    _, h, w = shape
    hp, wp = h + 2 * PAD, w + 2 * PAD
    x = np.clip(x + PAD, 0.0, wp - 2.0)
    y = np.clip(y + PAD, 0.0, hp - 2.0)
    x0 = x.astype(np.intp)  # non-negative: truncation is floor
    y0 = y.astype(np.intp)
    fx, fy = x - x0, y - y0
    i00 = (b * hp + y0) * wp + x0
    hue = np.zeros(x.shape, dtype=np.float64)
    glare = np.zeros(x.shape, dtype=np.float64)
    for off, wgt in ((0, (1 - fx) * (1 - fy)), (1, fx * (1 - fy)),
                     (wp, (1 - fx) * fy), (wp + 1, fx * fy)):  # fmt: skip
        v = flat[i00 + off]
        hue += wgt * (v == HUE)
        glare += wgt * (v == GLARE)
    return hue, glare


def _fit_circles(d: np.ndarray, use: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Algebraic (Kasa) least-squares circles through the used points of each row of ``d``.

    ``d`` (M, R, 2) points (centred near the circle for conditioning), ``use`` (M, R) bool.
    Returns centres (M, 2), radii (M,) and whether each fit exists.
    """
    wgt = use.astype(np.float64)
    x, y = d[..., 0], d[..., 1]
    a = np.stack([2 * x, 2 * y, np.ones_like(x)], axis=-1)  # (M, R, 3)
    rhs = x * x + y * y
    ata = np.einsum("mr,mri,mrj->mij", wgt, a, a)
    atb = np.einsum("mr,mri,mr->mi", wgt, a, rhs)
    good = np.abs(np.linalg.det(ata)) > 1e-9
    ata[~good] = np.eye(3)
    sol = np.linalg.solve(ata, atb[..., None])[..., 0]
    r2 = sol[:, 2] + sol[:, 0] ** 2 + sol[:, 1] ** 2
    good &= r2 > 0
    return sol[:, :2], np.sqrt(np.maximum(r2, 0.0)), good


def _ray_fits(
    flat: np.ndarray,
    shape: tuple[int, int, int],
    balls: np.ndarray,
    c: np.ndarray,
    rho: np.ndarray,
    lift: np.ndarray,
    use: np.ndarray,
    radial: np.ndarray,
    squash: np.ndarray,
    gate: float,
    wide: bool,
    face: FaceShare | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Circles fitted to the edges of balls ``balls`` (M,) along rays from centres ``c`` (M, 2).

    ``rho`` (M,) predicted radii, ``lift`` and ``use`` (M, RAYS) the :class:`BallViews`
    rays, ``radial`` (M, 2) and ``squash`` (M,) the predicted ellipse. Returns centres (M, 2),
    radii (M,), ok (M,). ``face`` carries the share of the predicted cut the edges have shown
    over the frames (:class:`FaceShare`); without it each call judges on its own edges.
    """
    s = _S_WIDE if wide else _S_NARROW
    t = s[None, :] * rho[:, None]  # (M, T)
    px = c[:, 0, None, None] + _DIRS[None, :, 0, None] * t[:, None, :]  # (M, R, T)
    py = c[:, 1, None, None] + _DIRS[None, :, 1, None] * t[:, None, :]
    m, g = _bilinear(flat, shape, balls[:, None, None], px, py)
    above = m >= 0.5
    # first inside -> outside transition on each ray that starts inside the ball
    trans = above[..., :-1] & ~above[..., 1:]
    has = above[..., 0] & trans.any(axis=-1) & use  # (M, R)
    k = np.argmax(trans, axis=-1)
    m0 = np.take_along_axis(m, k[..., None], -1)[..., 0]
    m1 = np.take_along_axis(m, k[..., None] + 1, -1)[..., 0]
    frac = np.clip((m0 - 0.5) / np.maximum(m0 - m1, 1e-9), 0, 1)
    te = (s[k] + frac * (s[1] - s[0])) * rho[:, None]  # (M, R) distance from c
    # glare (a bubble, a speck) at the crossing: the edge may be the bubble's
    kk = np.clip(k[..., None] + _NEAR, 0, len(s) - 1)
    has &= np.take_along_axis(g, kk, -1).max(axis=-1) < 0.25
    d = _DIRS[None] * te[..., None]  # (M, R, 2) edge points relative to c
    # an edge on the image border is the border, not the ball
    h, w = shape[1], shape[2]
    ex, ey = c[:, 0, None] + d[..., 0], c[:, 1, None] + d[..., 1]
    has &= (ex > 1.5) & (ex < w - 2.5) & (ey > 1.5) & (ey < h - 2.5)
    # first inliers: near the predicted circle (an occluder's edge lies well inside it)
    has &= np.abs(te - rho[:, None]) <= np.maximum(2.0, gate * rho)[:, None]
    # squash the predicted ellipse to a circle (its tangential half-axis) for the fit

    def squashed(v: np.ndarray) -> np.ndarray:
        return v + (squash[:, None, None] - 1.0) * (v @ radial[..., None]) * radial[:, None, :]

    d_edge = squashed(d)
    # where the face cuts the ball, the edge is the cut: lift it out to where the limb is (all
    # of the predicted lift while rejecting outliers; then as much as the edges show, below)
    d_lift = squashed(_DIRS[None] * lift[..., None])
    d = d_edge + d_lift
    ok = has.sum(axis=1) >= MIN_EDGE_POINTS
    centre, radius, good = _fit_circles(d, has)
    ok &= good
    for _ in range(2):  # reject points off the circle (occluder edges, bubbles)
        dist = np.abs(np.linalg.norm(d - centre[:, None, :], axis=-1) - radius[:, None])
        keep = has & (dist <= np.maximum(0.75, 0.06 * radius)[:, None])
        ok &= keep.sum(axis=1) >= MIN_EDGE_POINTS
        if np.array_equal(keep, has):
            break
        has = keep
        centre, radius, good = _fit_circles(d, has)
        ok &= good
    cut = has & (lift > 0)
    if cut.any():
        k, info = _face_share(d_edge, np.linalg.norm(d_lift, axis=-1), has & ok[:, None])
        share = face.update(k, info) if face is not None else float(np.clip(k, 0.0, 1.0))
        d = d_edge + share * d_lift
        centre, radius, good = _fit_circles(d, has)
        ok &= good
    along_c = np.sum(centre * radial, axis=1, keepdims=True)
    centre = centre + (1.0 / squash[:, None] - 1.0) * along_c * radial
    return c + centre, radius, ok


def _face_share(d: np.ndarray, lift: np.ndarray, use: np.ndarray) -> tuple[float, float]:
    """How much of the predicted cut the edges show, 0-1, pooled over every ball image.

    Along each ray the edge's distance ``r`` from the predicted centre (the outline squashed to a
    circle) is ``R + a cos t + b sin t - k lift`` to first order in the centre's offset
    ``(a, b)``: ``k`` is 1 where the face hides the limb as the model says, 0 where the balls
    stand free of it (a marker built or drawn that way). ``R, a, b`` are projected out ball by
    ball and ``k`` is the least-squares slope of what is left, clipped to [0, 1]: the model's
    face is trusted only as far as the images bear it out. Returns ``k`` (not clipped beyond
    [-0.5, 1.5], so that averaging frames is unbiased) and its information (the weight of a
    least-squares slope: the sum of squared projected lifts, px^2).
    """
    w = use.astype(np.float64)
    r = np.linalg.norm(d, axis=-1)
    t = np.arctan2(d[..., 1], d[..., 0])
    a = np.stack([np.ones_like(r), np.cos(t), np.sin(t)], axis=-1)  # (M, R, 3)
    ata = np.einsum("mr,mri,mrj->mij", w, a, a) + 1e-9 * np.eye(3)
    coef = np.linalg.solve(ata, np.stack([np.einsum("mr,mri,mr->mi", w, a, v)
                                          for v in (r, lift)], axis=-1))  # fmt: skip
    res_r = r - np.einsum("mri,mi->mr", a, coef[..., 0])
    res_l = lift - np.einsum("mri,mi->mr", a, coef[..., 1])
    den = float(np.sum(w * res_l * res_l))
    if den <= 1e-12:
        return 1.0, 0.0  # the cut does not change the fit's shape: nothing to tell or at stake
    return float(np.clip(-np.sum(w * res_r * res_l) / den, -0.5, 1.5)), den


def _recentre(
    flat: np.ndarray, shape: tuple[int, int, int], b: int, c: np.ndarray, rho: float
) -> np.ndarray | None:
    """Best disc of ball ``b``'s hue within two predicted radii of ``c`` (a start inside it).

    Each candidate centre on a grid is scored like one ball of eq 1 in one image: hue on a
    disc of 0.8 radii, none on a ring at 1.3 radii.
    """
    cand = c[None, :] + 2.0 * rho * _GRID  # (G, 2)
    pts = cand[:, None, :] + rho * _PATTERN[None, :, :]  # (G, P, 2)
    _, h, w = shape
    hp, wp = h + 2 * PAD, w + 2 * PAD
    x = np.clip(pts[..., 0], -PAD, w - 1 + PAD) + (PAD + 0.5)
    y = np.clip(pts[..., 1], -PAD, h - 1 + PAD) + (PAD + 0.5)
    v = flat[(b * hp + y.astype(np.intp)) * wp + x.astype(np.intp)]
    hue = v == HUE  # the border reads OUT: no hue
    n_in = len(_DISC)
    score = hue[:, :n_in].mean(axis=1) - hue[:, n_in:].mean(axis=1)
    best = int(np.argmax(score))
    if score[best] < 0.3:
        return None
    return cand[best]


def measure_balls(
    frame: MarkerFrame,
    centres: dict[str, np.ndarray],
    radius: dict[str, np.ndarray],
    gate: float = 0.35,
    views: BallViews | None = None,
    face: FaceShare | None = None,
) -> BallMeasurement:
    """Fit each ball's silhouette near its predicted centre ``(B, 2)`` and radius ``(B,)``.

    Edge points farther than ``gate`` predicted radii (at least 2 px) from the predicted circle
    are left out before the first fit: loose while the prediction is the GA's, tight after. When
    most rays from the predicted centre start outside the ball (the GA is a radius off), the
    search starts again from the centroid of the ball's hue around the prediction. ``views``
    (from :func:`predict_views`) adds the mounting face's cut and the ellipse's shape; without
    it every ray is used and the outline is taken for a circle. ``face``: see
    :func:`_ray_fits`.
    """
    # both cameras in one batch: row k = camera k // B, ball k % B (as in ``frame.stack``)
    shape = frame.masks["left"].shape
    nb = shape[0]
    flat = frame.stack_flat

    def both(d: dict[str, np.ndarray], tail: tuple[int, ...]) -> np.ndarray:
        return np.concatenate([np.asarray(d[cam], dtype=np.float64).reshape((nb,) + tail)
                               for cam in CAMERAS])  # fmt: skip

    c, rho = both(centres, (2,)), both(radius, ())
    if views is None:
        lift, use = np.zeros((2 * nb, RAYS)), np.ones((2 * nb, RAYS), dtype=bool)
        radial, squash = np.tile([1.0, 0.0], (2 * nb, 1)), np.ones(2 * nb)
    else:
        lift, radial, squash = (
            both(views.lift, (RAYS,)),
            both(views.radial, (2,)),
            both(views.squash, ()),
        )
        use = np.concatenate([views.use[cam] for cam in CAMERAS])
    cs, rs, oks = np.zeros((2 * nb, 2)), np.zeros(2 * nb), np.zeros(2 * nb, bool)
    valid = np.all(np.isfinite(c), axis=1) & np.isfinite(rho) & (rho >= 1.5)
    idx = np.flatnonzero(valid)
    if len(idx):
        fc, fr, ok = _ray_fits(flat, shape, idx, c[idx], rho[idx], lift[idx], use[idx],
                               radial[idx], squash[idx], gate, gate > 0.2, face)  # fmt: skip
        reach = np.full(len(idx), 0.5)
        for j in np.flatnonzero(~ok):
            # the prediction is off the ball: start again from its hue centroid
            b = int(idx[j])
            start = _recentre(flat, shape, b, c[b], float(rho[b]))
            if start is None:
                continue
            one = np.array([b])
            g = _ray_fits(flat, shape, one, start[None], rho[one], lift[one], use[one],
                          radial[one], squash[one], 0.35, True, face)  # fmt: skip
            fc[j], fr[j], ok[j] = g[0][0], g[1][0], g[2][0]
            reach[j] = 1.5
        far = np.linalg.norm(fc - c[idx], axis=1) > reach * rho[idx] + 3
        ok &= ~far & (0.6 * rho[idx] <= fr) & (fr <= 1.6 * rho[idx])
        cs[idx[ok]], rs[idx[ok]], oks[idx[ok]] = fc[ok], fr[ok], True
    split = {cam: slice(i * nb, (i + 1) * nb) for i, cam in enumerate(CAMERAS)}
    return BallMeasurement(
        {cam: cs[k] for cam, k in split.items()},
        {cam: rs[k] for cam, k in split.items()},
        {cam: oks[k] for cam, k in split.items()},
    )


#: numerical Jacobian of the GN: the pose and six small steps (m, rad)
_EPS = 1e-4
_DELTAS = np.vstack([np.zeros(6), np.eye(6) * _EPS])  # (7, 6)
_DELTA_Q = quat_from_rotvec(_DELTAS[:, 3:])


def _centres(
    pos: np.ndarray, quat: np.ndarray, model: MarkerModel, geom: StereoGeometry
) -> np.ndarray:
    """``(N, 2 cams, B, 2)`` projected ball centres."""
    proj = project_model(pos, quat, model, geom)
    return np.stack([proj.centres[c] for c in CAMERAS], axis=1)


def _rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, radians) of a unit quaternion."""
    q = normalize_quat(q)
    n = float(np.linalg.norm(q[:3]))
    if n < 1e-12:
        return np.zeros(3)
    return q[:3] / n * 2.0 * np.arctan2(n, q[3])


def refine_pose(
    frame: MarkerFrame,
    position_m: np.ndarray,
    quat: np.ndarray,
    model: MarkerModel,
    geom: StereoGeometry,
    rounds: int = 2,
    gn_iterations: int = 2,
    face: FaceShare | None = None,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """A refined pose and the RMS pixel residual of the measured ball centres after it.

    None when fewer than three ball images (one ball in both) were measured. A tracker passes
    its :class:`FaceShare` so the face's cut is judged over frames, not one at a time.
    """
    pos = np.asarray(position_m, dtype=np.float64).copy()
    q = normalize_quat(quat).copy()
    pos0, q0_conj = pos.copy(), q * np.array([-1.0, -1.0, -1.0, 1.0])
    # a weak prior on the GA's pose, in pixel units: it only holds the degrees of freedom the
    # measured balls leave free (a ball cut by the image edge at short range, one hidden)
    sigma = np.array([PRIOR_POS_M] * 3 + [PRIOR_ROT_RAD] * 3) * max(pos0[2], 0.1) / 0.6
    sigma[3:] = PRIOR_ROT_RAD
    for i in range(rounds):
        # the first round only has to bring the GA's pose within the tight gate: the face's cut
        # (tenths of a pixel) matters from the second
        views = predict_views(pos, q, model, geom, with_face=i == rounds - 1)
        meas = measure_balls(
            frame, views.centres, views.radius, 0.35 if i == 0 else 0.12, views, face
        )
        ok = np.stack([meas.ok[c] for c in CAMERAS])  # (2, B)
        both = ok.all(axis=0)
        if both.sum() < 1 or ok.sum() < 3:
            return None
        target = np.stack([meas.centres[c] for c in CAMERAS])  # (2, B, 2)
        for _ in range(gn_iterations):
            cand_p = pos[None] + _DELTAS[:, :3]
            cand_q = quat_multiply(_DELTA_Q, q[None])  # unit times unit: still unit
            pred = _centres(cand_p, cand_q, model, geom)  # (7, 2, B, 2)
            r_meas = (pred[0] - target)[ok].ravel()  # (M,)
            j_meas = ((pred[1:] - pred[0][None])[:, ok].reshape(6, -1) / _EPS).T
            r_prior = np.concatenate([pos - pos0, _rotvec(quat_multiply(q, q0_conj))]) / sigma
            r0 = np.concatenate([r_meas, r_prior])
            jac = np.vstack([j_meas, np.diag(1.0 / sigma)])
            lam = 1e-6 * np.trace(jac.T @ jac)
            step = np.linalg.solve(jac.T @ jac + lam * np.eye(6), -jac.T @ r0)
            # no jump larger than a few centimetres / degrees from one round of measurements
            step[:3] = np.clip(step[:3], -0.03, 0.03)
            step[3:] = np.clip(step[3:], -0.1, 0.1)
            pos = pos + step[:3]
            q = normalize_quat(quat_multiply(quat_from_rotvec(step[3:]), q))
            # converged: steps of 5 um and 10 urad change no figure this finish is judged by
            if np.abs(step[:3]).max() < 5e-6 and np.abs(step[3:]).max() < 1e-5:
                break
    pred = _centres(pos[None], q[None], model, geom)[0]
    rms = float(np.sqrt(np.mean(np.sum((pred - target)[ok] ** 2, axis=-1))))
    return pos, q, rms
