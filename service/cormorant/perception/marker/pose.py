"""Poses of the marker: position + unit quaternion (seed 002), batched with numpy.

A pose is the marker frame expressed in the camera (left optical) frame: ``X_cam = R(q) X_marker +
p``. Quaternions are ``(x, y, z, w)`` like ROS and SciPy. ``q`` and ``-q`` are the same rotation;
:func:`normalize_quat` picks ``w >= 0`` so that averaging, crossover and comparison behave.
Everything takes arrays of shape ``(..., 4)`` so the GA can move a whole population at once.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def normalize_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternions with ``w >= 0``; a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=np.float64)
    n = np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
    small = n <= _EPS
    # one division carries the sign too: w >= 0 afterwards
    out = q / (np.where(small, 1.0, n) * np.where(q[..., 3:4] < 0, -1.0, 1.0))
    if small.any():  # a zero quaternion: the identity
        out = np.where(small, _IDENTITY, out)
    return out


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (normalised first)."""
    q = normalize_quat(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (yy + zz)
    r[..., 0, 1] = 2 * (xy - wz)
    r[..., 0, 2] = 2 * (xz + wy)
    r[..., 1, 0] = 2 * (xy + wz)
    r[..., 1, 1] = 1 - 2 * (xx + zz)
    r[..., 1, 2] = 2 * (yz - wx)
    r[..., 2, 0] = 2 * (xz - wy)
    r[..., 2, 1] = 2 * (yz + wx)
    r[..., 2, 2] = 1 - 2 * (xx + yy)
    return r


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Quaternion ``(4,)`` of a 3x3 rotation matrix (Shepperd's method, numerically safe)."""
    m = np.asarray(r, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    return normalize_quat(np.array(q))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``), broadcasting."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Quaternions of rotation vectors ``(..., 3)`` (axis times angle, radians)."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its limit 1/2 at 0
    k = np.where(angle > 1e-9, np.sin(half) / np.maximum(angle, 1e-9), 0.5)
    return normalize_quat(np.concatenate([v * k, np.cos(half)], axis=-1))


def quat_angle_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of the rotation between two orientations, radians in [0, pi]."""
    a, b = normalize_quat(a), normalize_quat(b)
    d = np.abs(np.sum(a * b, axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def perturb_quat(
    q: np.ndarray, sigma_rad: float | np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Rotate each quaternion by a random small rotation (normal rotation vector, sigma radians)."""
    q = np.asarray(q, dtype=np.float64)
    v = rng.normal(size=q.shape[:-1] + (3,)) * np.asarray(sigma_rad)[..., None]
    return normalize_quat(quat_multiply(q, quat_from_rotvec(v)))


def random_quat_near_identity(n: int, max_angle_rad: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` orientations with a rotation angle uniform in [0, max_angle] about random axes."""
    axis = rng.normal(size=(n, 3))
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), _EPS)
    angle = rng.uniform(0.0, max_angle_rad, size=(n, 1))
    return quat_from_rotvec(axis * angle)


def nlerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised linear interpolation between orientations (shortest way), ``t`` in [0, 1]."""
    a, b = normalize_quat(a), normalize_quat(b)
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    t = np.asarray(t, dtype=np.float64)[..., None]
    return normalize_quat((1 - t) * a + t * sign * b)


def transform_points(
    positions_m: np.ndarray, quats: np.ndarray, points_m: np.ndarray
) -> np.ndarray:
    """Marker-frame points ``(B, 3)`` in the camera frame for poses ``(N, 3)``, ``(N, 4)``.

    Returns ``(N, B, 3)``.
    """
    r = quat_to_rot(quats)  # (N, 3, 3)
    return np.einsum("nij,bj->nbi", r, points_m) + positions_m[:, None, :]
