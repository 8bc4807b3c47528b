"""``cormorant export``: a recorded trial read back by rosbags and by ``perceive tactile``."""

from __future__ import annotations

import csv
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from cormorant.bus.session import Bus
from cormorant.cli import app
from cormorant.clock import WallClock
from cormorant.record.index import TrialIndex
from cormorant.record.reader import iter_messages
from cormorant.record.recorder import RecorderNode
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from tests.conftest import connect_config, free_port, listen_config, until_routed
from tests.record.test_record import wait_for
from tests.record.test_record_foxglove import _publish_uaav_trial, _settings


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Counter[str]]:
    """One recorded uaav trial (images, calibration, nav, clamp, cloud, pressure, events)."""
    folder = tmp_path_factory.mktemp("trials")
    port = free_port()
    a = Bus(listen_config(port), dock="test")
    b = Bus(connect_config(port), dock="test")
    rec = RecorderNode(b, _settings(folder), WallClock())
    rec.start()
    try:
        until_routed(a, "event")
        sent = _publish_uaav_trial(a, time.time())
        idx = TrialIndex(folder)
        assert wait_for(lambda: getattr(idx.get("fx-1"), "outcome", None) == "locked")
    finally:
        rec.close()
        b.close()
        a.close()
    path = TrialIndex(folder).path_of("fx-1")
    assert path is not None
    return path, sent


def test_ros2_export_is_read_by_rosbags(trial: tuple[Path, Counter[str]], tmp_path: Path) -> None:
    path, sent = trial
    out = tmp_path / "bag"
    r = CliRunner().invoke(app, ["export", str(path), "--format", "ros2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert (out / "metadata.yaml").is_file() and list(out.glob("*.mcap"))
    logged = Counter(m.topic.split("/", 2)[2] for m in iter_messages(path))

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, str] = {}
    counts: Counter[str] = Counter()
    seen: dict[str, object] = {}
    with AnyReader([out], default_typestore=store) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, ns, raw in reader.messages():
            counts[conn.topic] += 1
            msg = reader.deserialize(raw, conn.msgtype)
            seen.setdefault(conn.topic, msg)
            assert ns > 0
    base = "/cormorant/test"
    for side in ("left", "right"):
        assert types[f"{base}/sensor/stereo/{side}/compressed"] == "sensor_msgs/msg/CompressedImage"
        assert types[f"{base}/sensor/stereo/{side}/camera_info"] == "sensor_msgs/msg/CameraInfo"
        n = logged[f"sensor/stereo/{side}"]
        assert counts[f"{base}/sensor/stereo/{side}/compressed"] == n > 0
        assert counts[f"{base}/sensor/stereo/{side}/camera_info"] == n
    assert types[f"{base}/perception/gear/cloud"] == "sensor_msgs/msg/PointCloud2"
    assert counts[f"{base}/perception/gear/cloud"] == sent["gear"]
    assert types[f"{base}/sensor/nav/odom"] == "nav_msgs/msg/Odometry"
    assert types[f"{base}/actuator/clamp/status/joint_state"] == "sensor_msgs/msg/JointState"
    assert types["/tf_static"] == types["/tf"] == "tf2_msgs/msg/TFMessage"
    assert types["/rosout"] == "rcl_interfaces/msg/Log" and counts["/rosout"] == 3
    assert types[f"{base}/sensor/pressure"] == "std_msgs/msg/String"
    assert counts[f"{base}/sensor/pressure"] == sent["pressure"]
    assert summary["messages"] == sum(counts.values())

    img = seen[f"{base}/sensor/stereo/left/compressed"]
    import cv2

    pixels = cv2.imdecode(np.asarray(img.data, np.uint8), 1)  # type: ignore[attr-defined]
    assert pixels.shape == (48, 64, 3) and img.format == "jpeg"  # type: ignore[attr-defined]
    info = seen[f"{base}/sensor/stereo/right/camera_info"]
    assert len(info.k) == 9 and len(info.p) == 12 and info.p[3] < 0  # type: ignore[attr-defined]
    cloud = seen[f"{base}/perception/gear/cloud"]
    pts = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 3)  # type: ignore[attr-defined]
    assert pts.shape == (40, 3) and cloud.header.frame_id == "camera_left_rect"  # type: ignore[attr-defined]
    assert {t.child_frame_id for t in seen["/tf_static"].transforms} >= {"camera_left"}  # type: ignore[attr-defined]


def test_csv_export_round_trips_through_perceive_tactile(
    trial: tuple[Path, Counter[str]], tmp_path: Path
) -> None:
    path, sent = trial
    out = tmp_path / "csv"
    r = CliRunner().invoke(app, ["export", str(path), "--format", "csv", "--out", str(out)])
    assert r.exit_code == 0, r.output
    pressure = out / "sensor__pressure.csv"
    with open(pressure, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "p1", "p2", "p3", "p4"] and len(rows) - 1 == sent["pressure"]

    # the same samples written straight from the log
    direct = tmp_path / "direct.csv"
    samples = [
        json.loads(m.data) for m in iter_messages(path) if m.topic.endswith("/sensor/pressure")
    ]
    with open(direct, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "p1", "p2", "p3", "p4"])
        for s in samples:
            w.writerow([s["stamp"], *s["forces_n"]])
    runner = CliRunner()
    via_export = runner.invoke(app, ["perceive", "tactile", "--csv", str(pressure)])
    via_log = runner.invoke(app, ["perceive", "tactile", "--csv", str(direct)])
    assert via_export.exit_code == 0 and via_log.exit_code == 0, via_export.output
    got, want = json.loads(via_export.stdout), json.loads(via_log.stdout)
    assert got["events"] == want["events"] and got["events"], got
    assert "contact" in {e["type"] for e in got["events"]}

    # other topics: flat columns, the type's fields
    with open(out / "sensor__nav.csv", newline="") as fh:
        nav = list(csv.DictReader(fh))
    assert len(nav) == sent["nav"]
    assert {"log_time_s", "stamp", "position_m.0", "position_m.2", "yaw_rad"} <= set(nav[0])
    assert float(nav[0]["yaw_rad"]) == pytest.approx(0.1)
    with open(out / "perception__gear.csv", newline="") as fh:
        gear = list(csv.DictReader(fh))
    assert gear[0]["detected"] == "true" and float(gear[0]["center_platform_m.2"]) > 0
    assert not list(out.glob("*stereo*")) and not list(out.glob("foxglove*"))
