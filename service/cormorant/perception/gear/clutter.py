"""What else lies in the jaws' sweep: measuring the gear is not being allowed to clamp it.

Once the gear is measured, the closure target is known, and with the jaw gap now, the volume the
jaws will pass through (:class:`cormorant.control.clamp.JawSweep`, platform frame). Anything in it
but the skids would be pushed by a jaw against a skid and trapped: a net strand across the
closing path, a shell between a jaw and a skid. This module finds such things from the depth
alone (what stands on the deck is geometry; colour tells nothing about where it is):

1. every pixel standing ``height_min_m`` or more above the deck plane, its depth-only outline
   drawn in by the block matcher's fattening (:func:`masks.depth.drawn_in`), back-projected
   (eq 8) into the platform frame;
2. those inside the sweep, up to ``ABOVE_JAWS_M`` above the jaws' tops (a net lying on the
   jaws and hanging into their path is dragged in with them), keeping ``SKID_CLEAR_M`` off the
   fitted skids' surfaces (their own depth noise) and ``JAW_CLEAR_M`` off the jaws' faces
   (their fattened rims);
3. connected regions of them in the image, each judged by its extent on the deck: long and thin
   (``STRAND_ELONGATION`` times longer than wide, at least ``STRAND_MIN_M`` long) is a strand;
   compact, at least ``DEBRIS_MIN_M`` across and lying on the deck (its lowest points within
   ``2 height_min_m`` of it) is debris. Smaller or floating blobs (marine snow, a bubble rising
   through the sweep) block nothing.

Pebbles between the skids or beyond the jaws' ends are outside the sweep and block nothing. A
single thread lying exactly along the stereo baseline has no disparity of its own and is not
seen (nor is anything flatter than ``height_min_m`` on the deck).
"""

from __future__ import annotations

import cv2
import numpy as np

from cormorant.control.clamp import JawSweep
from cormorant.msgs.types import Obstruction
from cormorant.perception.masks.depth import drawn_in
from cormorant.perception.stereo import DepthFrame

ABOVE_JAWS_M = 0.015  # a net lying on the jaws and hanging into their path is dragged in
SKID_CLEAR_M = 0.005  # points this close to a fitted skid's surface are the skid's
JAW_CLEAR_M = 0.012  # points this close to a jaw's inner face are the jaw's
STRAND_MIN_M = 0.025
STRAND_ELONGATION = 3.0
DEBRIS_MIN_M = 0.009  # larger than a bubble (at most 8 mm across)
MIN_POINTS = 12


def find_obstructions(
    height_m: np.ndarray,
    depth: DepthFrame,
    skids: list[tuple[np.ndarray, np.ndarray, float]],
    sweep: JawSweep,
    platform_T_rect: np.ndarray,
    cam_R_rect: np.ndarray,
    height_min_m: float,
    fattening_px: int,
) -> list[Obstruction]:
    """Obstructions in ``sweep`` (see the module doc), largest first.

    ``height_m`` is the frame's height above the deck plane (NaN where no depth), ``skids`` the
    fitted skids as (axis start, axis end, radius) in the rectified camera frame,
    ``platform_T_rect`` maps that frame to the platform frame and ``cam_R_rect`` to the camera
    frame of the bus.
    """
    with np.errstate(invalid="ignore"):
        up = (height_m >= height_min_m) & (height_m <= sweep.height_m + ABOVE_JAWS_M)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    up = cv2.morphologyEx(up.astype(np.uint8), cv2.MORPH_OPEN, k3) > 0
    up = drawn_in(up, fattening_px) & np.isfinite(depth.depth_m)
    v, u = np.nonzero(up)
    if v.size == 0:
        return []
    z = depth.depth_m[v, u].astype(np.float64)
    K = depth.K
    P = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1)
    Pp = P @ platform_T_rect[:3, :3].T + platform_T_rect[:3, 3]
    inside = sweep.contains(Pp, ABOVE_JAWS_M) & (np.abs(Pp[:, 0]) >= sweep.inner_m)
    inside &= np.abs(Pp[:, 0]) <= sweep.outer_m - JAW_CLEAR_M
    inside &= np.abs(Pp[:, 1]) <= sweep.half_length_m
    for a, b, r in skids:
        inside &= _segment_distance(P, a, b) > r + SKID_CLEAR_M
    if inside.sum() < MIN_POINTS:
        return []
    hit = np.zeros(up.shape, np.uint8)
    hit[v[inside], u[inside]] = 1
    # a strand is seen in pieces between what hides it: join pieces a pixel or two apart
    hit = cv2.dilate(hit, k3)
    n, labels = cv2.connectedComponents(hit, connectivity=8)
    lab = labels[v[inside], u[inside]]
    Pi, Ppi = P[inside], Pp[inside]
    out: list[Obstruction] = []
    for k in range(1, n):
        sel = lab == k
        if sel.sum() < MIN_POINTS:
            continue
        ob = _judge(Pi[sel], Ppi[sel], cam_R_rect, 2.0 * height_min_m)
        if ob is not None:
            out.append(ob)
    out.sort(key=lambda o: -o.points)
    return out


def _judge(
    P: np.ndarray, Pp: np.ndarray, cam_R_rect: np.ndarray, on_deck_m: float
) -> Obstruction | None:
    """One region's extent on the deck, and what that makes it (None: too small to block)."""
    xy = Pp[:, :2]
    c = xy.mean(axis=0)
    w, V = np.linalg.eigh(np.cov((xy - c).T) + np.eye(2) * 1e-12)
    along = (xy - c) @ V[:, 1]
    across = (xy - c) @ V[:, 0]
    length = float(np.ptp(np.quantile(along, (0.02, 0.98))))
    width = float(np.ptp(np.quantile(across, (0.02, 0.98))))
    if length >= STRAND_MIN_M and length >= STRAND_ELONGATION * max(width, 1e-4):
        kind = "strand"
    elif max(length, width) >= DEBRIS_MIN_M and float(np.quantile(Pp[:, 2], 0.02)) <= on_deck_m:
        kind = "debris"
    else:
        return None
    mid = np.median(P, axis=0)
    return Obstruction(
        kind=kind,
        center_m=tuple(float(t) for t in cam_R_rect @ mid),
        center_platform_m=tuple(float(t) for t in np.median(Pp, axis=0)),
        length_m=length,
        width_m=width,
        height_m=float(np.quantile(Pp[:, 2], 0.95)),
        points=int(P.shape[0]),
    )


def _segment_distance(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points (N, 3) to the segment a-b."""
    ab = b - a
    t = np.clip(((P - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    d = P - a - t[:, None] * ab
    return np.sqrt(np.einsum("ij,ij->i", d, d))
