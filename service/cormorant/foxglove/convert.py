"""Cormorant's bus messages as Foxglove well-known messages (``foxglove.*``, from foxglove-sdk).

Each function takes what travels on the bus (or the calibration) and returns one message of the
SDK (``foxglove.messages``), which encodes itself as protobuf with the schema Foxglove publishes
(``type(msg).get_schema()``). Nothing here keeps state or looks at time: when a message is due is
:class:`cormorant.foxglove.view.FoxgloveView`'s job. Frames are those of :mod:`cormorant.frames`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    CameraCalibration,
    CircleAnnotation,
    Color,
    CompressedImage,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    ImageAnnotations,
    KeyValuePair,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point2,
    PointCloud,
    PointsAnnotation,
    PointsAnnotationType,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextAnnotation,
    Timestamp,
    Vector3,
)

from cormorant import frames
from cormorant.camera.calibration import StereoCalibration
from cormorant.msgs.types import ClampStatus, Event, GearResult, MarkerResult, NavPose

GEAR_COLOR = Color(r=1.0, g=0.77, b=0.0, a=1.0)
INFEASIBLE_COLOR = Color(r=1.0, g=0.42, b=0.35, a=1.0)
JAW_COLOR = Color(r=0.47, g=0.47, b=0.51, a=1.0)
JAW_LOADED_COLOR = Color(r=0.86, g=0.24, b=0.16, a=1.0)
MARKER_OK_COLOR = Color(r=0.24, g=1.0, b=0.54, a=1.0)
GO_COLOR = Color(r=0.2, g=0.8, b=0.3, a=0.18)
NO_GO_COLOR = Color(r=0.9, g=0.3, b=0.2, a=0.18)
SPHERE_COLORS = {
    "red": Color(r=0.9, g=0.1, b=0.1, a=1.0),
    "green": Color(r=0.1, g=0.8, b=0.2, a=1.0),
    "blue": Color(r=0.1, g=0.3, b=0.95, a=1.0),
}
#: the jaw load above which the jaws are drawn as gripping, newtons
GRIP_LOAD_N = 0.5


def split_time(stamp: float) -> tuple[int, int]:
    """Seconds as (sec, nsec), nsec in [0, 1e9)."""
    sec = math.floor(stamp)
    nsec = int(round((stamp - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), nsec


def timestamp(stamp_s: float) -> Timestamp:
    """A stamp in seconds as a Foxglove timestamp (times before the epoch become 0)."""
    sec, nsec = split_time(max(0.0, stamp_s))
    return Timestamp(sec=sec, nsec=nsec)


def _vec(v: Sequence[float]) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q: Sequence[float]) -> Quaternion:
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _pose(position: Sequence[float], q_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Pose:
    return Pose(position=_vec(position), orientation=_quat(q_xyzw))


def _transform(stamp: float, parent: str, child: str, t: np.ndarray) -> FrameTransform:
    return FrameTransform(
        timestamp=timestamp(stamp),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=_vec(t[:3, 3]),
        rotation=_quat(frames.quaternion_xyzw(t[:3, :3])),
    )


# -- images and calibration ---------------------------------------------------------------------


def compressed_image(stamp: float, frame_id: str, fmt: str, data: bytes) -> CompressedImage:
    return CompressedImage(timestamp=timestamp(stamp), frame_id=frame_id, data=data, format=fmt)


def camera_calibrations(cal: StereoCalibration, stamp: float) -> dict[str, CameraCalibration]:
    """Both cameras as ROS ``camera_info`` does for a stereo pair: K and D of the raw image,
    R the rectifying rotation and P the rectified projection (``cv2.stereoRectify``), so that
    ``P`` of the right camera carries the baseline (``P[0, 3] = -f B``)."""
    rect = cal.rectification
    out = {}
    for side, frame_id, k, d, r, p in (
        ("left", frames.CAMERA_LEFT, cal.K_l, cal.D_l, rect.R1, rect.P1),
        ("right", frames.CAMERA_RIGHT, cal.K_r, cal.D_r, rect.R2, rect.P2),
    ):
        dist = [float(v) for v in np.asarray(d, dtype=float).ravel()]
        out[side] = CameraCalibration(
            timestamp=timestamp(stamp),
            frame_id=frame_id,
            width=int(cal.image_width),
            height=int(cal.image_height),
            distortion_model="rational_polynomial" if len(dist) >= 8 else "plumb_bob",
            D=dist,
            K=[float(v) for v in np.asarray(k, dtype=float).ravel()],
            R=[float(v) for v in np.asarray(r, dtype=float).ravel()],
            P=[float(v) for v in np.asarray(p, dtype=float).ravel()],
        )
    return out


Rig = list[tuple[str, str, np.ndarray]]


def camera_transforms(cal: StereoCalibration, platform_T_camera: np.ndarray) -> Rig:
    """(parent, child, 4x4) of the rig: platform <- left, left <- right, left <- rectified."""
    right_T_left = np.eye(4)
    right_T_left[:3, :3] = np.asarray(cal.R, dtype=float)
    right_T_left[:3, 3] = np.asarray(cal.T, dtype=float).ravel()
    left_T_right = frames.invert(right_T_left)
    left_T_rect = np.eye(4)
    left_T_rect[:3, :3] = np.asarray(cal.rectification.R1, dtype=float).T
    return [
        (frames.PLATFORM, frames.CAMERA_LEFT, np.asarray(platform_T_camera, dtype=float)),
        (frames.CAMERA_LEFT, frames.CAMERA_RIGHT, left_T_right),
        (frames.CAMERA_LEFT, frames.CAMERA_RECT, left_T_rect),
    ]


def frame_transforms(stamp: float, rig: Rig, nav: NavPose | None = None) -> FrameTransforms:
    """The rig's transforms and, with a nav pose, odom <- vehicle (position and yaw)."""
    out = [_transform(stamp, parent, child, t) for parent, child, t in rig]
    if nav is not None:
        out.append(
            FrameTransform(
                timestamp=timestamp(nav.stamp),
                parent_frame_id=frames.ODOM,
                child_frame_id=frames.VEHICLE,
                translation=_vec(nav.position_m),
                rotation=_quat(frames.yaw_quaternion_xyzw(nav.yaw_rad)),
            )
        )
    return FrameTransforms(transforms=out)


# -- the gear cloud ---------------------------------------------------------------------------

_XYZ_FIELDS = [
    PackedElementField(name=n, offset=4 * i, type=PackedElementFieldNumericType.Float32)
    for i, n in enumerate("xyz")
]


#: the packed cloud's coordinates are rounded to 2^-13 m (0.12 mm, far below the stereo noise of
#: a millimetre or more): exact in float32 with the low mantissa bits zero, which the log's
#: chunk compression then takes away (a third of the cloud's bytes)
CLOUD_QUANTUM_M = 2.0**-13


def point_cloud(stamp: float, points_m: Sequence[Sequence[float]]) -> PointCloud:
    """The gear cloud packed as float32 x, y, z (12 bytes a point) in the rectified left frame."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    pts = (np.round(pts / CLOUD_QUANTUM_M) * CLOUD_QUANTUM_M).astype("<f4")
    return PointCloud(
        timestamp=timestamp(stamp),
        frame_id=frames.CAMERA_RECT,
        pose=_pose((0.0, 0.0, 0.0)),
        point_stride=12,
        fields=_XYZ_FIELDS,
        data=pts.tobytes(),
    )


# -- the 3D scene -----------------------------------------------------------------------------


def _entity(stamp: float, frame_id: str, entity_id: str, **prims: Any) -> SceneEntity:
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id=entity_id, **prims)


def _cylinder_between(a: np.ndarray, b: np.ndarray, diameter: float, color: Color) -> Any:
    """A cylinder from a to b (Foxglove's cylinders stand along their local z)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / (length or 1.0)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    q = frames.quaternion_xyzw(np.column_stack([x, y, z]))
    return CylinderPrimitive(
        pose=_pose((a + b) / 2, q),
        size=Vector3(x=diameter, y=diameter, z=length),
        bottom_scale=1.0,
        top_scale=1.0,
        color=color,
    )


def skids_entity(stamp: float, gear: GearResult, skid_diameter_m: float) -> SceneEntity | None:
    """The fitted skids as cylinders: on the platform when the pipeline placed them there, else
    in the rectified camera frame."""
    if not gear.detected or gear.center_m is None or gear.direction is None:
        return None
    color = INFEASIBLE_COLOR if gear.feasible is False else GEAR_COLOR
    if gear.center_platform_m is not None and gear.yaw_platform_rad is not None:
        frame_id = frames.PLATFORM
        center = np.asarray(gear.center_platform_m, dtype=float)
        direction = frames.skid_direction_on_platform(gear.yaw_platform_rad)
        up = np.array([0.0, 0.0, 1.0])
    else:
        frame_id = frames.CAMERA_RECT
        center = np.asarray(gear.center_m, dtype=float)
        direction = np.asarray(gear.direction, dtype=float)
        up = np.array([0.0, 0.0, 1.0])
    segs = frames.skid_segments(center, direction, gear.spacing_m or 0.0, up).astype(float)
    cylinders = [_cylinder_between(s[0], s[1], skid_diameter_m, color) for s in segs]
    meta = [KeyValuePair(key="points", value=str(gear.points))]
    if gear.fit_rmse_m is not None:
        meta.append(KeyValuePair(key="fit_rmse_m", value=f"{gear.fit_rmse_m:.5f}"))
    return SceneEntity(
        timestamp=timestamp(stamp),
        frame_id=frame_id,
        id="gear/skids",
        cylinders=cylinders,
        metadata=meta,
    )


def jaws_entity(stamp: float, clamp: ClampStatus, clamp_cfg: Any) -> SceneEntity:
    """The jaws at their measured gap, red while they carry load."""
    color = JAW_LOADED_COLOR if clamp.load_n > GRIP_LOAD_N else JAW_COLOR
    boxes = frames.jaw_boxes(
        clamp.gap_m, clamp_cfg.jaw_thickness_m, 2 * clamp_cfg.l_m, clamp_cfg.jaw_height_m
    )
    cubes = [CubePrimitive(pose=_pose(c), size=_vec(s), color=color) for c, s in boxes]
    meta = [
        KeyValuePair(key="gap_m", value=f"{clamp.gap_m:.4f}"),
        KeyValuePair(key="load_n", value=f"{clamp.load_n:.2f}"),
    ]
    return _entity(stamp, frames.PLATFORM, "clamp/jaws", cubes=cubes, metadata=meta)


def marker_entity(stamp: float, marker: MarkerResult, model: Any) -> SceneEntity | None:
    """The marker's spheres where RM-GA put them, and its frame as three arrows."""
    if not marker.detected or marker.position_m is None or marker.quaternion_xyzw is None:
        return None
    from cormorant.control.servo import quat_to_matrix

    rot = np.asarray(quat_to_matrix(marker.quaternion_xyzw), dtype=float)
    origin = np.asarray(marker.position_m, dtype=float)
    spheres = []
    for s in getattr(model, "spheres", ()):
        c = origin + rot @ np.asarray(s.position_m, dtype=float)
        d = 2.0 * s.radius_m
        color = SPHERE_COLORS.get(str(s.color).lower(), MARKER_OK_COLOR)
        spheres.append(SpherePrimitive(pose=_pose(c), size=Vector3(x=d, y=d, z=d), color=color))
    arrows = []
    # arrows point along their local x: marker x as is, y and z turned onto it
    for axis_rot, color in (
        (np.eye(3), Color(r=1, g=0, b=0, a=1)),
        (np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), Color(r=0, g=1, b=0, a=1)),
        (np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), Color(r=0, g=0, b=1, a=1)),
    ):
        q = frames.quaternion_xyzw(rot @ axis_rot)
        arrows.append(
            ArrowPrimitive(
                pose=_pose(origin, q),
                shaft_length=0.06,
                shaft_diameter=0.006,
                head_length=0.02,
                head_diameter=0.012,
                color=color,
            )
        )
    meta = [KeyValuePair(key="fitness", value=f"{marker.fitness:.3f}")]
    return _entity(
        stamp, frames.CAMERA_RECT, "marker", spheres=spheres, arrows=arrows, metadata=meta
    )


def envelope_entity(
    stamp: float, envelope: dict[str, Any], gear_cfg: Any, control_cfg: Any
) -> SceneEntity:
    """The docking envelope, green when the conditions hold: for ``uaav`` the touchdown zone
    (a disc on the deck), for ``auv`` the sway/heave window at the current distance (a box in
    the rectified camera frame around the desired marker position)."""
    color = GO_COLOR if envelope.get("go") else NO_GO_COLOR
    meta = [
        KeyValuePair(key="go", value=str(bool(envelope.get("go"))).lower()),
        KeyValuePair(key="why", value=str(envelope.get("why", ""))),
    ]
    if envelope.get("profile") == "auv":
        r = 2.0 * float(control_cfg.r_s_m)
        x = float(envelope.get("x_m") or control_cfg.d_s_m)
        # camera optical frame: z forward (distance), x right (sway), y down (heave)
        centre = (float(control_cfg.y_d_m), -float(control_cfg.z_d_m), x)
        cube = CubePrimitive(pose=_pose(centre), size=Vector3(x=r, y=r, z=0.01), color=color)
        return _entity(stamp, frames.CAMERA_RECT, "envelope", cubes=[cube], metadata=meta)
    d = 2.0 * float(gear_cfg.touchdown_radius_m)
    h = float(gear_cfg.touchdown_height_m)
    disc = CylinderPrimitive(
        pose=_pose((0.0, 0.0, h / 2)),
        size=Vector3(x=d, y=d, z=h),
        bottom_scale=1.0,
        top_scale=1.0,
        color=color,
    )
    return _entity(stamp, frames.PLATFORM, "envelope", cylinders=[disc], metadata=meta)


def scene_update(entities: Sequence[SceneEntity | None], deleted: Sequence[str] = ()) -> Any:
    from foxglove.messages import SceneEntityDeletion, SceneEntityDeletionType

    return SceneUpdate(
        entities=[e for e in entities if e is not None],
        deletions=[
            SceneEntityDeletion(type=SceneEntityDeletionType.MatchingId, id=i) for i in deleted
        ],
    )


# -- the left image's overlay -----------------------------------------------------------------


def _project(camera: dict[str, Any], p_rect: np.ndarray) -> tuple[float, float] | None:
    """A point of the rectified left frame on the raw left image (as the dashboard's page does:
    rotated back by R1^T, projected with K_l, distortion ignored)."""
    p = np.asarray(camera["raw_R_rect"], dtype=float) @ p_rect
    if p[2] <= 1e-6:
        return None
    return (
        float(camera["fx"] * p[0] / p[2] + camera["cx"]),
        float(camera["fy"] * p[1] / p[2] + camera["cy"]),
    )


def image_annotations(
    stamp: float,
    camera: dict[str, Any],
    marker: MarkerResult | None,
    gear: GearResult | None,
) -> ImageAnnotations:
    """The RM-GA model's circles and the gear fit over the left image, as the page draws them."""
    circles: list[CircleAnnotation] = []
    points: list[PointsAnnotation] = []
    texts: list[TextAnnotation] = []
    ts = timestamp(stamp)
    if marker is not None and marker.projected_left_px:
        color = MARKER_OK_COLOR if marker.detected else INFEASIBLE_COLOR
        for u, v, r in marker.projected_left_px:
            circles.append(
                CircleAnnotation(
                    timestamp=ts,
                    position=Point2(x=float(u), y=float(v)),
                    diameter=max(4.0, 2.0 * float(r)),
                    thickness=2.0,
                    outline_color=color,
                    fill_color=Color(r=0, g=0, b=0, a=0),
                )
            )
        texts.append(
            TextAnnotation(
                timestamp=ts,
                position=Point2(x=6.0, y=16.0),
                text=f"RM-GA {marker.fitness:.2f}",
                font_size=12.0,
                text_color=color,
                background_color=Color(r=0, g=0, b=0, a=0.5),
            )
        )
    if gear is not None and gear.detected and gear.center_m is not None and gear.direction:
        color = INFEASIBLE_COLOR if gear.feasible is False else GEAR_COLOR
        c = np.asarray(gear.center_m, dtype=float)
        d = np.asarray(gear.direction, dtype=float)
        d /= np.linalg.norm(d) or 1.0
        a = np.cross(d, c)
        a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-9 else np.array([1.0, 0.0, 0.0])
        half = (gear.spacing_m or 0.0) / 2
        for side in (-1.0, 1.0):
            mid = c + a * side * half
            p0 = _project(camera, mid - d * frames.SKID_LENGTH_M / 2)
            p1 = _project(camera, mid + d * frames.SKID_LENGTH_M / 2)
            if p0 is None or p1 is None:
                continue
            points.append(
                PointsAnnotation(
                    timestamp=ts,
                    type=PointsAnnotationType.LineList,
                    points=[Point2(x=p0[0], y=p0[1]), Point2(x=p1[0], y=p1[1])],
                    outline_color=color,
                    thickness=3.0,
                )
            )
        pc = _project(camera, c)
        if pc is not None:
            circles.append(
                CircleAnnotation(
                    timestamp=ts,
                    position=Point2(x=pc[0], y=pc[1]),
                    diameter=8.0,
                    thickness=4.0,
                    fill_color=color,
                    outline_color=color,
                )
            )
        rmse = "-" if gear.fit_rmse_m is None else f"{gear.fit_rmse_m * 1000:.1f} mm"
        texts.append(
            TextAnnotation(
                timestamp=ts,
                position=Point2(x=6.0, y=float(camera["height"]) - 8.0),
                text=f"gear {gear.points} pts, rmse {rmse}",
                font_size=12.0,
                text_color=color,
                background_color=Color(r=0, g=0, b=0, a=0.5),
            )
        )
    return ImageAnnotations(timestamp=ts, circles=circles, points=points, texts=texts)


# -- events -----------------------------------------------------------------------------------

_LEVELS = {
    "emergency": LogLevel.Error,
    "fault": LogLevel.Error,
    "alarm": LogLevel.Error,
    "refusal": LogLevel.Warning,
}


def event_log(event: Event) -> Log:
    """An event as a log line: ``kind name: source -> target: reason {values}``."""
    text = f"{event.kind} {event.name}"
    if event.source or event.target:
        text += f": {event.source or '?'} -> {event.target or '?'}"
    if event.reason:
        text += f": {event.reason}"
    if event.values:
        text += " " + ", ".join(f"{k}={v}" for k, v in sorted(event.values.items()))
    return Log(
        timestamp=timestamp(event.stamp),
        level=_LEVELS.get(event.kind, LogLevel.Info),
        message=text,
        name=f"cormorant.{event.kind}",
    )
