"""The baseline the RM-GA is compared against: colour-blob centroids, triangulated, then Kabsch.

This is the feature-based 2D-to-3D route that seed 001 §3.1 argues against: in each rectified
image, the largest blob of each ball's hue (same masks and gates as the fitness, so the comparison
is only about the method) gives a centroid; the two centroids of a ball are triangulated with
``P1``/``P2``; the rigid transform taking the model's sphere centres to the triangulated points is
found by Kabsch (SVD). It is fast and exact on clean frames, and it fails the way blobs fail: a
bubble or a reflection of the same hue, a ball cut by an occluder (the centroid moves), or turbid
water that washes a ball out or merges it with its halo. The output uses the same
:class:`~cormorant.perception.marker.rmga.MarkerEstimate`, with the fitness of eq 1 at the found
pose so the two are judged on one scale.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from cormorant.camera.marker_model import MarkerModel
from cormorant.config import MarkerConfig
from cormorant.perception.marker.fitness import (
    HUE,
    Fitness,
    MarkerFrame,
    StereoGeometry,
    project_model,
)
from cormorant.perception.marker.pose import rot_to_quat
from cormorant.perception.marker.rmga import MarkerEstimate

MIN_AREA_PX = 6


def blob_centroids(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(B, 2)`` of the largest blob in each ball's mask, and whether one was found."""
    nb = masks.shape[0]
    cents, ok = np.zeros((nb, 2)), np.zeros(nb, bool)
    for b in range(nb):
        hue = (masks[b] == HUE).view(np.uint8)
        n, _, stats, cc = cv2.connectedComponentsWithStats(hue, connectivity=8)
        if n <= 1:
            continue
        areas = stats[1:, cv2.CC_STAT_AREA]
        k = int(np.argmax(areas))
        if areas[k] < MIN_AREA_PX:
            continue
        cents[b], ok[b] = cc[k + 1], True
    return cents, ok


def kabsch(model_pts: np.ndarray, scene_pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R, t`` minimising ``|R @ model + t - scene|`` over corresponding ``(M, 3)`` points."""
    mc, sc = model_pts.mean(axis=0), scene_pts.mean(axis=0)
    h = (model_pts - mc).T @ (scene_pts - sc)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, sc - r @ mc


class BlobBaseline:
    """Stateless per frame: blobs, triangulation, Kabsch."""

    def __init__(self, model: MarkerModel, geom: StereoGeometry, cfg: MarkerConfig | None = None):
        self.model = model
        self.geom = geom
        self.cfg = cfg or MarkerConfig()
        self.fitness = Fitness(
            model, geom, self.cfg.inner_points, self.cfg.outer_points, self.cfg.outer_radius_ratio
        )

    def track(self, frame: MarkerFrame) -> MarkerEstimate:
        t0 = time.perf_counter()
        cl, okl = blob_centroids(frame.masks["left"])
        cr, okr = blob_centroids(frame.masks["right"])
        ok = okl & okr & (cl[:, 0] - cr[:, 0] > 0.1)  # positive disparity
        pos = np.zeros(3)
        quat = np.array([0.0, 0.0, 0.0, 1.0])
        fit = -1.0
        if ok.sum() >= 3:
            hom = cv2.triangulatePoints(
                self.geom.P["left"], self.geom.P["right"], cl[ok].T, cr[ok].T
            )
            x_rect = (hom[:3] / hom[3]).T  # rectified left frame
            x_cam = x_rect @ self.geom.R1  # back to the left optical frame
            r, t = kabsch(self.model.positions_m[ok], x_cam)
            pos, quat = t, rot_to_quat(r)
            fit = float(self.fitness(frame, pos[None], quat[None])[0])
        detected = fit >= self.cfg.threshold
        projected = project_model(pos[None], quat[None], self.model, self.geom).pixels(0)
        ms = (time.perf_counter() - t0) * 1000.0 + frame.prepare_ms
        return MarkerEstimate(
            detected=detected,
            fitness=fit,
            position_m=pos,
            quaternion_xyzw=quat,
            generations=0,
            ms=ms,
            prepare_ms=frame.prepare_ms,
            projected_px=projected,
        )
