"""The sub-pixel finish after the GA: fit each ball's silhouette where the model predicts it.

The GA's fitness (eq 1) samples 60 points per ball on a binary hue mask, so it is flat over a
pixel or two: good for the global search, not for millimetres at 0.6 m (one pixel of disparity is
about 10 mm there). So, starting from the GA's best pose, each ball's edge is searched along rays
from its predicted centre in its own hue mask (bilinear, sub-pixel crossing of 0.5), a circle is
fitted to the edge points with outlier rejection (an occluder's straight edge or a bubble is
rejected, the visible arc is kept), and the pose is corrected by Gauss-Newton on the pixel
residuals of the ball centres in both images. Two rounds. The radius of the fitted circles is not
used, so halos of turbid water or the renderer's anti-aliasing do not bias the range: depth comes
from the disparity of the centres, as stereo should. The caller keeps the result only when the
fitness of eq 1 does not drop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cormorant.perception.marker_fitness import CAMERAS, MarkerFrame, StereoGeometry, project_model
from cormorant.perception.marker_model import MarkerModel
from cormorant.perception.marker_pose import normalize_quat, quat_from_rotvec, quat_multiply

RAYS = 48
STEPS = 48


@dataclass
class BallMeasurement:
    """Fitted silhouette circles: ``centres[cam]`` (B, 2) px, ``ok[cam]`` (B,) bool."""

    centres: dict[str, np.ndarray]
    radius: dict[str, np.ndarray]
    ok: dict[str, np.ndarray]


def _bilinear(flat: np.ndarray, shape: tuple[int, int, int], b: np.ndarray, x: np.ndarray,
              y: np.ndarray) -> np.ndarray:  # fmt: skip
    """Bilinear samples of mask ``b`` of a flattened (B, H, W) 0/1 stack; 0 outside the image."""
    _, h, w = shape
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    out = np.zeros(x.shape, dtype=np.float64)
    base = b * (h * w)
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                        (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):  # fmt: skip
        xi, yi = x0 + dx, y0 + dy
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        idx = base + np.clip(yi, 0, h - 1) * w + np.clip(xi, 0, w - 1)
        out += wgt * flat[idx] * inside
    return out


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


def measure_balls(
    frame: MarkerFrame, centres: dict[str, np.ndarray], radius: dict[str, np.ndarray]
) -> BallMeasurement:
    """Fit each ball's silhouette near its predicted centre ``(B, 2)`` and radius ``(B,)``."""
    ang = 2 * np.pi * np.arange(RAYS) / RAYS
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (K, 2)
    s = np.linspace(0.3, 1.8, STEPS)  # along the ray, in predicted radii
    out_c, out_r, out_ok = {}, {}, {}
    rows = np.arange(RAYS)
    for cam in CAMERAS:
        shape = frame.masks[cam].shape
        nb = shape[0]
        c_all = np.asarray(centres[cam], dtype=np.float64)
        rho_all = np.asarray(radius[cam], dtype=np.float64)
        good = np.all(np.isfinite(c_all), axis=1) & np.isfinite(rho_all) & (rho_all >= 1.5)
        c_all = np.where(good[:, None], c_all, 0.0)
        rho_all = np.where(good, rho_all, 1.5)
        t = s[None, :] * rho_all[:, None]  # (B, T)
        px = c_all[:, 0, None, None] + dirs[None, :, 0:1] * t[:, None, :]  # (B, K, T)
        py = c_all[:, 1, None, None] + dirs[None, :, 1:2] * t[:, None, :]
        bidx = np.broadcast_to(np.arange(nb)[:, None, None], px.shape)
        m_all = _bilinear(frame.flat(cam), shape, bidx, px, py)
        cs, rs, oks = np.zeros((nb, 2)), np.zeros(nb), np.zeros(nb, bool)
        for b in range(nb):
            if not good[b]:
                continue
            c, rho, m = c_all[b], float(rho_all[b]), m_all[b]
            above = m >= 0.5
            # first inside -> outside transition on each ray that starts inside the ball
            trans = above[:, :-1] & ~above[:, 1:]
            has = above[:, 0] & trans.any(axis=1)
            if has.sum() < 12:
                continue
            k = np.argmax(trans, axis=1)
            m0, m1 = m[rows, k], m[rows, k + 1]
            frac = np.clip((m0 - 0.5) / np.maximum(m0 - m1, 1e-9), 0, 1)
            te = t[b, k] + frac * (t[b, 1] - t[b, 0])
            pts = (c[None, :] + dirs * te[:, None])[has]
            fit = _fit_circle(pts)
            for _ in range(2):  # reject points off the circle (occluder edges, bubbles)
                if fit is None:
                    break
                d = np.abs(np.linalg.norm(pts - fit[0], axis=1) - fit[1])
                keep = d <= max(0.75, 0.06 * fit[1])
                if keep.sum() < 12:
                    fit = None
                    break
                if keep.all():
                    break
                pts = pts[keep]
                fit = _fit_circle(pts)
            if fit is None:
                continue
            fc, fr = fit
            if np.linalg.norm(fc - c) > 0.5 * rho + 3 or not (0.6 * rho <= fr <= 1.6 * rho):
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


def refine_pose(
    frame: MarkerFrame,
    position_m: np.ndarray,
    quat: np.ndarray,
    model: MarkerModel,
    geom: StereoGeometry,
    rounds: int = 2,
    gn_iterations: int = 4,
) -> tuple[np.ndarray, np.ndarray] | None:
    """A refined pose, or None when too few balls were measured to pin six degrees of freedom."""
    pos = np.asarray(position_m, dtype=np.float64).copy()
    q = normalize_quat(quat).copy()
    for _ in range(rounds):
        proj = project_model(pos[None], q[None], model, geom)
        meas = measure_balls(
            frame,
            {c: proj.centres[c][0] for c in CAMERAS},
            {c: proj.radius[c][0] for c in CAMERAS},
        )
        ok = np.stack([meas.ok[c] for c in CAMERAS])  # (2, B)
        both = ok.all(axis=0)
        if both.sum() < 2 or ok.sum() < 5:
            return None
        target = np.stack([meas.centres[c] for c in CAMERAS])  # (2, B, 2)
        for _ in range(gn_iterations):
            eps = np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4])
            deltas = np.vstack([np.zeros(6), np.diag(eps)])  # (7, 6)
            cand_p = pos[None] + deltas[:, :3]
            cand_q = normalize_quat(quat_multiply(quat_from_rotvec(deltas[:, 3:]), q[None]))
            pred = _centres(cand_p, cand_q, model, geom)  # (7, 2, B, 2)
            r0 = (pred[0] - target)[ok].ravel()  # (M,)
            jac = ((pred[1:] - pred[0][None])[:, ok].reshape(6, -1) / eps[:, None]).T
            lam = 1e-6 * np.trace(jac.T @ jac)
            step = np.linalg.solve(jac.T @ jac + lam * np.eye(6), -jac.T @ r0)
            # no jump larger than a few centimetres / degrees from one round of measurements
            step[:3] = np.clip(step[:3], -0.03, 0.03)
            step[3:] = np.clip(step[3:], -0.1, 0.1)
            pos = pos + step[:3]
            q = normalize_quat(quat_multiply(quat_from_rotvec(step[3:]), q))
            if np.abs(step[:3]).max() < 1e-6 and np.abs(step[3:]).max() < 1e-5:
                break
    return pos, q
