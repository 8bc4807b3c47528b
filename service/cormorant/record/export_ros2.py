"""A trial file as a rosbag2 directory (``metadata.yaml`` + one MCAP file, CDR), for ROS 2 tools.

Written with the ``rosbags`` library (rosbag2 format version 8, the ROS 2 Jazzy message
definitions), so ``ros2 bag info`` / ``ros2 bag play`` read it without Cormorant. Topic names are
the bus keys with a leading ``/`` (``-`` becomes ``_``, which ROS names do not allow). Each
message is stamped with its own stamp (the log's publish time). What goes where
(``docs/recording.md``):

- ``.../sensor/stereo/left/compressed`` and ``.../right/compressed``: ``sensor_msgs/msg/
  CompressedImage``, with ``.../left/camera_info`` and ``.../right/camera_info``
  (``sensor_msgs/msg/CameraInfo``, one per image, same stamp, from the file's calibration);
- ``.../perception/gear/cloud``: ``sensor_msgs/msg/PointCloud2`` (float32 x, y, z);
- ``.../sensor/nav/odom``: ``nav_msgs/msg/Odometry`` (odom -> vehicle);
- ``.../actuator/clamp/status/joint_state``: ``sensor_msgs/msg/JointState`` (``jaw_gap``:
  position m, velocity m/s, effort = jaw load N);
- ``.../actuator/thrusters/cmd/twist``: ``geometry_msgs/msg/TwistStamped`` (body frame);
- ``/tf_static`` and ``/tf``: ``tf2_msgs/msg/TFMessage`` (the rig, then odom -> vehicle);
- ``/rosout``: ``rcl_interfaces/msg/Log``, one per event;
- every other JSON channel, and the JSON of the typed ones above except the images and the
  cloud, verbatim as ``std_msgs/msg/String`` on its own topic, so nothing is lost.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from cormorant.bus.codec import CodecError, parse_json
from cormorant.bus.keys import CLAMP_STATUS, EVENT, GEAR_CLOUD, NAV, STEREO, THRUSTERS_CMD
from cormorant.foxglove import view as fv
from cormorant.record.channels import split_key
from cormorant.record.images import parse_image_message
from cormorant.record.reader import LoggedMessage, ProtobufDecoder, ReadStatus, iter_messages

TYPESTORE = Stores.ROS2_JAZZY
_ROS_LEVEL = {"emergency": 40, "fault": 40, "alarm": 40, "refusal": 30}


def ros_topic(key: str) -> str:
    return "/" + key.replace("-", "_")


class _Bag:
    """The writer and its connections, one per topic."""

    def __init__(self, out: Path) -> None:
        self.ts = get_typestore(TYPESTORE)
        self.t = self.ts.types
        self.writer = Writer(out, version=8, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def write(self, topic: str, msgtype: str, msg: Any, stamp_ns: int) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._conns[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.ts
            )
        self.writer.write(conn, stamp_ns, self.ts.serialize_cdr(msg, msgtype))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        self.writer.close()

    # -- message parts ------------------------------------------------------------------------
    def time(self, ns: int) -> Any:
        return self.t["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        )

    def header(self, ns: int, frame_id: str) -> Any:
        return self.t["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame_id)

    def vec(self, v: Any) -> Any:
        return self.t["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(self, q: Any) -> Any:
        return self.t["geometry_msgs/msg/Quaternion"](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        )


def _ns(stamp_s: float) -> int:
    return max(0, int(round(stamp_s * 1e9)))


class Ros2Exporter:
    """Converts one file's messages as they come (file order)."""

    def __init__(self, out: Path) -> None:
        self.bag = _Bag(out)
        self.decode = ProtobufDecoder()
        self.calibration: dict[str, Any] = {}
        self._static_sent: set[tuple[str, str]] = set()

    def add(self, m: LoggedMessage) -> None:
        parsed = split_key(m.topic)
        if parsed is None:
            return
        dock, suffix = parsed
        base = ros_topic(f"cormorant/{dock}")
        if suffix in (f"{STEREO}/left", f"{STEREO}/right"):
            self._image(base, suffix.rsplit("/", 1)[1], m)
        elif suffix in (fv.CALIBRATION_LEFT, fv.CALIBRATION_RIGHT):
            side = "left" if suffix == fv.CALIBRATION_LEFT else "right"
            self.calibration[side] = self.decode(m)
        elif suffix == fv.TF:
            self._tf(self.decode(m))
        elif suffix.startswith(fv.PREFIX) or m.encoding != "json":
            return  # the rest of foxglove/* is drawn from what follows; binary payloads: no type
        else:
            self._json(base, suffix, m)

    def _image(self, base: str, side: str, m: LoggedMessage) -> None:
        b = self.bag
        stamp, frame_id, fmt, data = parse_image_message(
            m.data, m.encoding, self.decode.decoder_for(m)
        )
        ns = _ns(stamp)
        img = b.t["sensor_msgs/msg/CompressedImage"](
            header=b.header(ns, frame_id), format=fmt, data=np.frombuffer(data, np.uint8)
        )
        topic = f"{base}/sensor/stereo/{side}"
        b.write(f"{topic}/compressed", "sensor_msgs/msg/CompressedImage", img, ns)
        cal = self.calibration.get(side)
        if cal is not None:
            info = b.t["sensor_msgs/msg/CameraInfo"](
                header=b.header(ns, frame_id),
                height=int(cal.height),
                width=int(cal.width),
                distortion_model=cal.distortion_model,
                d=np.asarray(cal.D, dtype=np.float64),
                k=np.asarray(cal.K, dtype=np.float64),
                r=np.asarray(cal.R, dtype=np.float64),
                p=np.asarray(cal.P, dtype=np.float64),
                binning_x=0,
                binning_y=0,
                roi=b.t["sensor_msgs/msg/RegionOfInterest"](
                    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
                ),
            )
            b.write(f"{topic}/camera_info", "sensor_msgs/msg/CameraInfo", info, ns)

    def _tf(self, msg: Any) -> None:
        b = self.bag
        dynamic, static = [], []
        for t in msg.transforms:
            ns = t.timestamp.seconds * 1_000_000_000 + t.timestamp.nanos
            ts = b.t["geometry_msgs/msg/TransformStamped"](
                header=b.header(ns, t.parent_frame_id),
                child_frame_id=t.child_frame_id,
                transform=b.t["geometry_msgs/msg/Transform"](
                    translation=b.vec((t.translation.x, t.translation.y, t.translation.z)),
                    rotation=b.quat((t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)),
                ),
            )
            pair = (t.parent_frame_id, t.child_frame_id)
            if t.parent_frame_id == "odom":
                dynamic.append((ns, ts))
            elif pair not in self._static_sent:
                self._static_sent.add(pair)
                static.append((ns, ts))
        for topic, items in (("/tf_static", static), ("/tf", dynamic)):
            if items:
                ns = max(n for n, _ in items)
                tf = b.t["tf2_msgs/msg/TFMessage"](transforms=[x for _, x in items])
                b.write(topic, "tf2_msgs/msg/TFMessage", tf, ns)

    def _json(self, base: str, suffix: str, m: LoggedMessage) -> None:
        b = self.bag
        ns = m.publish_time_ns
        topic = f"{base}/{suffix.replace('-', '_')}"
        try:
            obj = parse_json(m.data)
        except CodecError:
            return
        if suffix == GEAR_CLOUD and isinstance(obj, dict):
            self._cloud(topic, obj, ns)
            return  # PointCloud2 carries all a cloud message holds
        text = b.t["std_msgs/msg/String"](data=m.data.decode("utf-8", "replace"))
        b.write(topic, "std_msgs/msg/String", text, ns)
        if not isinstance(obj, dict):
            return
        try:
            self._typed(topic, suffix, obj, ns)
        except (KeyError, TypeError, ValueError, IndexError):
            pass  # a message of an older layout: its JSON above is all it gets

    def _cloud(self, topic: str, obj: dict[str, Any], ns: int) -> None:
        b = self.bag
        pts = np.asarray(obj.get("points_m") or [], dtype="<f4").reshape(-1, 3)
        field = b.t["sensor_msgs/msg/PointField"]
        fields = [field(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
        cloud = b.t["sensor_msgs/msg/PointCloud2"](
            header=b.header(ns, "camera_left_rect"),
            height=1,
            width=int(pts.shape[0]),
            fields=fields,
            is_bigendian=False,
            point_step=12,
            row_step=12 * int(pts.shape[0]),
            data=np.frombuffer(pts.tobytes(), np.uint8),
            is_dense=True,
        )
        b.write(topic, "sensor_msgs/msg/PointCloud2", cloud, ns)

    def _typed(self, topic: str, suffix: str, obj: dict[str, Any], ns: int) -> None:
        b, t = self.bag, self.bag.t
        if suffix == NAV:
            from cormorant.frames import yaw_quaternion_xyzw

            cov = np.zeros(36)
            odom = t["nav_msgs/msg/Odometry"](
                header=b.header(ns, "odom"),
                child_frame_id="vehicle",
                pose=t["geometry_msgs/msg/PoseWithCovariance"](
                    pose=t["geometry_msgs/msg/Pose"](
                        position=t["geometry_msgs/msg/Point"](
                            x=float(obj["position_m"][0]),
                            y=float(obj["position_m"][1]),
                            z=float(obj["position_m"][2]),
                        ),
                        orientation=b.quat(yaw_quaternion_xyzw(float(obj["yaw_rad"]))),
                    ),
                    covariance=cov,
                ),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=t["geometry_msgs/msg/Twist"](
                        linear=b.vec(obj.get("velocity_mps") or (0, 0, 0)),
                        angular=b.vec((0.0, 0.0, float(obj.get("yaw_rate_radps") or 0.0))),
                    ),
                    covariance=cov,
                ),
            )
            b.write(f"{topic}/odom", "nav_msgs/msg/Odometry", odom, ns)
        elif suffix == CLAMP_STATUS:
            js = t["sensor_msgs/msg/JointState"](
                header=b.header(ns, "platform"),
                name=["jaw_gap"],
                position=np.array([float(obj["gap_m"])]),
                velocity=np.array([float(obj.get("speed_mps") or 0.0)]),
                effort=np.array([float(obj.get("load_n") or 0.0)]),
            )
            b.write(f"{topic}/joint_state", "sensor_msgs/msg/JointState", js, ns)
        elif suffix == THRUSTERS_CMD:
            tw = t["geometry_msgs/msg/TwistStamped"](
                header=b.header(ns, "vehicle"),
                twist=t["geometry_msgs/msg/Twist"](
                    linear=b.vec(
                        (
                            obj.get("surge_mps", 0.0),
                            obj.get("sway_mps", 0.0),
                            obj.get("heave_mps", 0.0),
                        )
                    ),
                    angular=b.vec((0.0, 0.0, obj.get("yaw_radps", 0.0))),
                ),
            )
            b.write(f"{topic}/twist", "geometry_msgs/msg/TwistStamped", tw, ns)
        elif suffix == EVENT:
            text = f"{obj.get('kind')} {obj.get('name')}"
            if obj.get("source") or obj.get("target"):
                text += f": {obj.get('source') or '?'} -> {obj.get('target') or '?'}"
            if obj.get("reason"):
                text += f": {obj['reason']}"
            entry = t["rcl_interfaces/msg/Log"](
                stamp=b.time(ns),
                level=_ROS_LEVEL.get(str(obj.get("kind")), 20),
                name=f"cormorant.{obj.get('kind')}",
                msg=text,
                file="",
                function="",
                line=0,
            )
            b.write("/rosout", "rcl_interfaces/msg/Log", entry, ns)

    def close(self) -> dict[str, int]:
        self.bag.close()
        return dict(self.bag.counts)


def export_ros2(
    src: Path, out: Path, on_bytes: Callable[[int], None] | None = None
) -> tuple[dict[str, int], ReadStatus]:
    """Write ``out`` (a new directory) from ``src``; returns messages per ROS topic."""
    exporter = Ros2Exporter(out)
    status = ReadStatus()
    try:
        for m in iter_messages(src, status, on_bytes):
            exporter.add(m)
    finally:
        counts = exporter.close()
    return counts, status
