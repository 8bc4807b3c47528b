"""The station's frames and the shapes drawn in them, for every view of a trial.

The dashboard's 3D scene, the Foxglove channels of a trial log and the ROS 2 export all draw the
same things: the left camera on the platform, the fitted skids, the clamp jaws at their measured
gap. What those shapes are lives here, once; each view only renders them.

Frames (REP-103 and OpenCV optical, as in ``docs/bus.md``):

- ``platform``: origin at the centre of the clamping region on the deck, x along the clamp axis,
  y along the skids' nominal direction, z up;
- ``camera_left``: the raw left camera's optical frame (x right, y down, z forward), at
  ``platform_T_camera`` in ``platform``; ``camera_right`` likewise, from the stereo extrinsics;
- ``camera_left_rect``: the rectified left frame the pipelines report in (``R1`` of
  ``cv2.stereoRectify`` away from ``camera_left``);
- ``odom`` and ``vehicle``: the vehicle's dead-reckoning pose (INS/DVL, x forward, z up).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

PLATFORM = "platform"
CAMERA_LEFT = "camera_left"
CAMERA_RIGHT = "camera_right"
CAMERA_RECT = "camera_left_rect"
ODOM = "odom"
VEHICLE = "vehicle"
#: length of a drawn skid, metres (the gear result gives its axis, not its visible length)
SKID_LENGTH_M = 0.3


#: how a station's stereo camera sits when no calibration gives its pose: ``up`` at the platform's
#: centre looking up (the clamp platform), ``forward`` looking along the dock's +x (the underwater
#: dock); each profile declares its own (``cormorant.charts.profile.Profile.camera_mount``)
CameraMount = Literal["up", "forward"]


def default_camera_pose(mount: CameraMount) -> np.ndarray:
    """platform_T_camera (4x4) of a camera mounted ``mount``, when no calibration gives it."""
    t = np.eye(4)
    if mount == "forward":
        # optical z forward = +x, optical x right = -y, optical y down = -z
        t[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    else:
        # at the platform centre, looking up: optical z = +z, x = +x, y = -y
        t[:3, :3] = np.diag([1.0, -1.0, 1.0])
        t[:3, 3] = (0.0, 0.0, 0.02)
    return t


def skid_segments(
    center: np.ndarray,
    direction: np.ndarray,
    spacing: float,
    up: np.ndarray,
    length: float = SKID_LENGTH_M,
) -> np.ndarray:
    """Two skid axes as line segments (2, 2, 3): centre +- spacing/2 across, +- length/2 along."""
    d = direction / (np.linalg.norm(direction) or 1.0)
    across = np.cross(d, up)
    n = np.linalg.norm(across)
    across = across / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
    segs = []
    for side in (-0.5, 0.5):
        c = center + across * spacing * side
        segs.append([c - d * length / 2, c + d * length / 2])
    return np.asarray(segs, dtype=np.float32)


def skid_direction_on_platform(yaw_platform_rad: float) -> np.ndarray:
    """Unit vector along the skids on the platform, from their angle against the y axis."""
    return np.array([-np.sin(yaw_platform_rad), np.cos(yaw_platform_rad), 0.0])


def jaw_boxes(
    gap_m: float, thickness_m: float, width_m: float, height_m: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The two jaws as (centre, size) boxes in the platform frame: each jaw's inner face at
    +-gap/2 on the clamp axis, ``width_m`` along y, standing ``height_m`` on the deck."""
    size = np.array([thickness_m, width_m, height_m])
    return [
        (np.array([side * (gap_m / 2 + thickness_m / 2), 0.0, height_m / 2]), size)
        for side in (-1.0, 1.0)
    ]


def quaternion_xyzw(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x = 0.25 * s, (m[2, 1] - m[1, 2]) / s
        y, z = (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x = (m[2, 1] - m[1, 2]) / s, 0.25 * s
        y, z = (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s
        y, z = 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s
        y, z = (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def yaw_quaternion_xyzw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Rotation about z by ``yaw_rad`` as (x, y, z, w)."""
    return 0.0, 0.0, float(np.sin(yaw_rad / 2)), float(np.cos(yaw_rad / 2))


def invert(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    r = t[:3, :3]
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out
