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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cormorant.perception.marker_fitness import (
    CAMERAS,
    GLARE,
    HUE,
    MarkerFrame,
    StereoGeometry,
    inner_pattern,
    outer_pattern,
    project_model,
)
from cormorant.perception.marker_model import MarkerModel
from cormorant.perception.marker_pose import normalize_quat, quat_from_rotvec, quat_multiply

RAYS = 48
STEPS = 40
#: the prior's sigmas (position at 0.6 m, scaled with range; rotation), weighed like one pixel
PRIOR_POS_M = 0.05
PRIOR_ROT_RAD = np.radians(15.0)


@dataclass
class BallMeasurement:
    """Fitted silhouette circles: ``centres[cam]`` (B, 2) px, ``ok[cam]`` (B,) bool."""

    centres: dict[str, np.ndarray]
    radius: dict[str, np.ndarray]
    ok: dict[str, np.ndarray]


def _bilinear(
    flat: np.ndarray, shape: tuple[int, int, int], b: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear hue and glare fractions of mask ``b`` of a flattened (B, H, W) stack.

    Outside the image both are 0.
    """
    _, h, w = shape
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    hue = np.zeros(x.shape, dtype=np.float64)
    glare = np.zeros(x.shape, dtype=np.float64)
    base = b * (h * w)
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                        (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):  # fmt: skip
        xi, yi = x0 + dx, y0 + dy
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        # off-image samples read some other pixel (clamped to the array), then count as 0
        v = np.take(flat, base + yi * w + xi, mode="clip")
        hue += wgt * ((v == HUE) & inside)
        glare += wgt * ((v == GLARE) & inside)
    return hue, glare


def _fit_circle(pts: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Algebraic (Kasa) least-squares circle through ``(M, 2)`` points (normal equations)."""
    if len(pts) < 3:
        return None
    mean = pts.mean(axis=0)
    d = pts - mean  # centred for conditioning
    a = np.column_stack([2 * d[:, 0], 2 * d[:, 1], np.ones(len(d))])
    rhs = (d**2).sum(axis=1)
    ata = a.T @ a
    if abs(np.linalg.det(ata)) < 1e-9:
        return None
    cx, cy, c = np.linalg.solve(ata, a.T @ rhs)
    r2 = c + cx * cx + cy * cy
    if r2 <= 0:
        return None
    return np.array([cx, cy]) + mean, float(np.sqrt(r2))


_ANG = 2 * np.pi * np.arange(RAYS) / RAYS
_DIRS = np.stack([np.cos(_ANG), np.sin(_ANG)], axis=1)  # (K, 2)
#: samples along a ray, in predicted radii: wide while the prediction is the GA's, then narrow
_S_WIDE = np.linspace(0.3, 1.8, STEPS)
_S_NARROW = np.linspace(0.65, 1.35, STEPS // 2)
_ROWS = np.arange(RAYS)
_GRID = np.stack(np.meshgrid(np.linspace(-1, 1, 13), np.linspace(-1, 1, 13)), -1).reshape(-1, 2)
_DISC = 0.8 * inner_pattern(24)
_PATTERN = np.concatenate([_DISC, outer_pattern(16, 1.3)])


def _ray_fit(
    flat: np.ndarray,
    shape: tuple[int, int, int],
    b: int,
    c: np.ndarray,
    rho: float,
    gate: float,
    wide: bool = True,
) -> tuple[np.ndarray, float] | None:
    """Circle (centre, radius) fitted to ball ``b``'s edge along rays from ``c``, or None."""
    t = (_S_WIDE if wide else _S_NARROW) * rho  # (T,)
    px = c[0] + _DIRS[:, 0:1] * t[None, :]
    py = c[1] + _DIRS[:, 1:2] * t[None, :]
    m, g = _bilinear(flat, shape, np.full(px.shape, b), px, py)
    above = m >= 0.5
    # first inside -> outside transition on each ray that starts inside the ball
    trans = above[:, :-1] & ~above[:, 1:]
    has = above[:, 0] & trans.any(axis=1)
    if has.sum() < 12:
        return None
    k = np.argmax(trans, axis=1)
    m0, m1 = m[_ROWS, k], m[_ROWS, k + 1]
    frac = np.clip((m0 - 0.5) / np.maximum(m0 - m1, 1e-9), 0, 1)
    te = t[k] + frac * (t[1] - t[0])
    # glare (a bubble, a speck) at the crossing: the edge may be the bubble's
    kk = np.clip(k[:, None] + np.arange(-1, 3)[None, :], 0, len(t) - 1)
    has &= g[_ROWS[:, None], kk].max(axis=1) < 0.25
    pts = c[None, :] + _DIRS * te[:, None]
    # an edge on the image border is the border, not the ball
    h, w = shape[1], shape[2]
    has &= (pts[:, 0] > 1.5) & (pts[:, 0] < w - 2.5) & (pts[:, 1] > 1.5) & (pts[:, 1] < h - 2.5)
    pts = pts[has]
    # first inliers: near the predicted circle (an occluder's edge lies well inside it)
    pts = pts[np.abs(np.linalg.norm(pts - c, axis=1) - rho) <= max(2.0, gate * rho)]
    if len(pts) < 12:
        return None
    fit = _fit_circle(pts)
    for _ in range(2):  # reject points off the circle (occluder edges, bubbles)
        if fit is None:
            return None
        d = np.abs(np.linalg.norm(pts - fit[0], axis=1) - fit[1])
        keep = d <= max(0.75, 0.06 * fit[1])
        if keep.sum() < 12:
            return None
        if keep.all():
            break
        pts = pts[keep]
        fit = _fit_circle(pts)
    if fit is None:
        return None
    return fit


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
    x = np.rint(pts[..., 0]).astype(np.int64)
    y = np.rint(pts[..., 1]).astype(np.int64)
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    v = flat[b * h * w + np.clip(y, 0, h - 1) * w + np.clip(x, 0, w - 1)]
    hue = (v == HUE) & inside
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
) -> BallMeasurement:
    """Fit each ball's silhouette near its predicted centre ``(B, 2)`` and radius ``(B,)``.

    Edge points farther than ``gate`` predicted radii (at least 2 px) from the predicted circle
    are left out before the first fit: loose while the prediction is the GA's, tight after. When
    most rays from the predicted centre start outside the ball (the GA is a radius off), the
    search starts again from the centroid of the ball's hue around the prediction.
    """
    out_c, out_r, out_ok = {}, {}, {}
    for cam in CAMERAS:
        shape = frame.masks[cam].shape
        flat = frame.flat(cam)
        nb = shape[0]
        cs, rs, oks = np.zeros((nb, 2)), np.zeros(nb), np.zeros(nb, bool)
        for b in range(nb):
            c = np.asarray(centres[cam][b], dtype=np.float64)
            rho = float(radius[cam][b])
            if not (np.all(np.isfinite(c)) and np.isfinite(rho) and rho >= 1.5):
                continue
            got = _ray_fit(flat, shape, b, c, rho, gate, wide=gate > 0.2)
            reach = 0.5
            if got is None:  # the prediction is off the ball: start again from its hue centroid
                start = _recentre(flat, shape, b, c, rho)
                got = None if start is None else _ray_fit(flat, shape, b, start, rho, 0.35)
                reach = 1.5
            if got is None:
                continue
            fc, fr = got
            far = np.linalg.norm(fc - c) > reach * rho + 3
            if far or not (0.6 * rho <= fr <= 1.6 * rho):
                continue
            cs[b], rs[b], oks[b] = fc, fr, True
        out_c[cam], out_r[cam], out_ok[cam] = cs, rs, oks
    return BallMeasurement(out_c, out_r, out_ok)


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
    gn_iterations: int = 3,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """A refined pose and the RMS pixel residual of the measured ball centres after it.

    None when fewer than three ball images (one ball in both) were measured.
    """
    pos = np.asarray(position_m, dtype=np.float64).copy()
    q = normalize_quat(quat).copy()
    pos0, q0_conj = pos.copy(), q * np.array([-1.0, -1.0, -1.0, 1.0])
    # a weak prior on the GA's pose, in pixel units: it only holds the degrees of freedom the
    # measured balls leave free (a ball cut by the image edge at short range, one hidden)
    sigma = np.array([PRIOR_POS_M] * 3 + [PRIOR_ROT_RAD] * 3) * max(pos0[2], 0.1) / 0.6
    sigma[3:] = PRIOR_ROT_RAD
    for i in range(rounds):
        proj = project_model(pos[None], q[None], model, geom)
        meas = measure_balls(
            frame,
            {c: proj.centres[c][0] for c in CAMERAS},
            {c: proj.radius[c][0] for c in CAMERAS},
            gate=0.35 if i == 0 else 0.12,
        )
        ok = np.stack([meas.ok[c] for c in CAMERAS])  # (2, B)
        both = ok.all(axis=0)
        if both.sum() < 1 or ok.sum() < 3:
            return None
        target = np.stack([meas.centres[c] for c in CAMERAS])  # (2, B, 2)
        for _ in range(gn_iterations):
            eps = np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4])
            deltas = np.vstack([np.zeros(6), np.diag(eps)])  # (7, 6)
            cand_p = pos[None] + deltas[:, :3]
            cand_q = normalize_quat(quat_multiply(quat_from_rotvec(deltas[:, 3:]), q[None]))
            pred = _centres(cand_p, cand_q, model, geom)  # (7, 2, B, 2)
            r_meas = (pred[0] - target)[ok].ravel()  # (M,)
            j_meas = ((pred[1:] - pred[0][None])[:, ok].reshape(6, -1) / eps[:, None]).T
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
            if np.abs(step[:3]).max() < 1e-6 and np.abs(step[3:]).max() < 1e-5:
                break
    pred = _centres(pos[None], q[None], model, geom)[0]
    rms = float(np.sqrt(np.mean(np.sum((pred - target)[ok] ** 2, axis=-1))))
    return pos, q, rms
