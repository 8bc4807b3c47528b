"""Visual-servo P control of seed 001 (eqs 2-5) and the relative pose it acts on.

The paper writes ``V_i = k_pi (desired - estimated)`` for the pose of the vehicle relative to the
marker. We estimate the marker *as seen from the vehicle* (what RM-GA gives), so the signs below are
the ones that drive that estimate to the desired pose; the gains are the paper's
``(k_p1, k_p2, k_p3, k_p4) = (0.4, 0.5, 0.4, 1.0)``, applied to SI errors (metres, radians) and
giving SI velocities (m/s, rad/s) in the body frame FLU (REP-103: x forward, y left, z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cormorant.config import ControlConfig


@dataclass(frozen=True)
class RelPose:
    """The marker seen from the vehicle.

    ``x``: forward distance to the marker, metres (camera z). ``y``: offset of the marker to the
    vehicle's left, metres (minus camera x). ``z``: height of the marker above the camera, metres
    (minus camera y). ``yaw``: heading of the vehicle away from facing the marker squarely,
    counter-clockwise positive, radians.
    """

    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class Velocity:
    """Body-frame FLU velocity command (the output of eqs 2-5)."""

    surge_mps: float = 0.0
    sway_mps: float = 0.0
    heave_mps: float = 0.0
    yaw_radps: float = 0.0


def quat_to_matrix(q_xyzw: tuple[float, float, float, float]) -> list[list[float]]:
    x, y, z, w = q_xyzw
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def marker_rel_pose(
    position_m: tuple[float, float, float], quaternion_xyzw: tuple[float, float, float, float]
) -> RelPose:
    """RelPose from a marker pose in the camera optical frame (x right, y down, z forward).

    The marker frame is the identity when the camera faces it squarely (the shipped models), so
    the marker's z axis seen in the camera, ``R[:, 2]``, leans right by the angle the vehicle has
    turned left: ``yaw = atan2(R[0][2], R[2][2])``.
    """
    r = quat_to_matrix(quaternion_xyzw)
    yaw = math.atan2(r[0][2], r[2][2])
    cx, cy, cz = position_m
    return RelPose(x=cz, y=-cx, z=-cy, yaw=yaw)


def _sat(v: float, limit: float) -> float:
    return max(-limit, min(limit, v))


def p_control(est: RelPose, x_d_m: float, cfg: ControlConfig) -> Velocity:
    """Eqs 2-5: one velocity per axis, proportional to its error, saturated.

    Eq 2 yaw ``V1 = k_p1 (eps_3d - eps_3)``; eq 3 surge ``V2 = k_p2 (x_d - x)``; eq 4 sway
    ``V3 = k_p3 (y_d - y)``; eq 5 heave ``V4 = k_p4 (z_d - z)``. For the marker seen from the
    vehicle
    a marker farther than desired means move forward, so the position errors enter as
    ``estimated - desired``; the yaw error as ``desired - estimated``.
    """
    yaw_d = math.radians(cfg.yaw_d_deg)
    return Velocity(
        surge_mps=_sat(cfg.kp_surge * (est.x - x_d_m), cfg.max_speed_mps),
        sway_mps=_sat(cfg.kp_sway * (est.y - cfg.y_d_m), cfg.max_speed_mps),
        heave_mps=_sat(cfg.kp_heave * (est.z - cfg.z_d_m), cfg.max_speed_mps),
        yaw_radps=_sat(cfg.kp_yaw * (yaw_d - est.yaw), cfg.max_yaw_rate_radps),
    )


def nav_control(
    position_m: tuple[float, float, float],
    yaw_rad: float,
    target_m: tuple[float, float, float],
    target_yaw_rad: float,
    cfg: ControlConfig,
) -> Velocity:
    """Mode 30: the same P law on the INS/DVL pose toward a waypoint in the odom frame.

    The odom error is rotated into the body frame so surge/sway are body-frame velocities.
    """
    ex = target_m[0] - position_m[0]
    ey = target_m[1] - position_m[1]
    ez = target_m[2] - position_m[2]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    bx, by = c * ex + s * ey, -s * ex + c * ey
    eyaw = math.atan2(math.sin(target_yaw_rad - yaw_rad), math.cos(target_yaw_rad - yaw_rad))
    return Velocity(
        surge_mps=_sat(cfg.kp_surge * bx, cfg.max_speed_mps),
        sway_mps=_sat(cfg.kp_sway * by, cfg.max_speed_mps),
        heave_mps=_sat(cfg.kp_heave * ez, cfg.max_speed_mps),
        yaw_radps=_sat(cfg.kp_yaw * eyaw, cfg.max_yaw_rate_radps),
    )
