"""A uaav trial's file as Foxglove reads it: well-known messages, attachments and metadata."""

from __future__ import annotations

import dataclasses
import json
import time
from collections import Counter
from pathlib import Path

from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.link import CalibrationServer
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.msgs.types import (
    ClampStatus,
    Event,
    GearResult,
    NavPose,
    OperatorCommand,
    PointCloud,
    PressureSample,
    StateMsg,
)
from cormorant.record import context
from cormorant.record.index import TrialIndex
from cormorant.record.recorder import RecorderNode
from cormorant.sim.scenarios import load_scenario
from cormorant.sim.uaav import camera_calibration
from mcap.reader import make_reader
from pydantic import SecretStr

from tests.conftest import until_routed, validate_foxglove, wait_for
from tests.record.test_record import _pair

ROOT = Path(__file__).resolve().parents[2]
WELL_KNOWN = {
    "foxglove.CompressedImage",
    "foxglove.CameraCalibration",
    "foxglove.FrameTransforms",
    "foxglove.PointCloud",
    "foxglove.SceneUpdate",
    "foxglove.ImageAnnotations",
    "foxglove.Log",
}


def _settings(tmp: Path) -> Settings:
    return Settings(
        dock="test",
        record=RecordConfig(directory=tmp, preroll_s=0.0, image_rate_hz=5.0),
        dashboard=DashboardConfig(operator_token=SecretStr("very-secret-op-token")),
    )


def _gear(t: float, i: int) -> GearResult:
    return GearResult(
        stamp=t,
        detected=True,
        center_m=(0.01 + i * 1e-3, 0.02, 0.45 - i * 2e-3),
        direction=(0.0, 1.0, 0.0),
        spacing_m=0.12,
        points=800 + i,
        fit_rmse_m=0.002,
        center_platform_m=(0.01, 0.0, 0.04 - i * 1e-3),
        yaw_platform_rad=0.05,
        feasible=True,
        phi_m=-0.02,
        theta_max_rad=0.3,
        in_touchdown_zone=i > 10,
    )


def _publish_uaav_trial(a: Bus, t0: float) -> Counter[str]:
    """Two seconds of a landing: 30 Hz stereo, 20 Hz nav, 10 Hz gear and cloud, 50 Hz clamp."""
    sent: Counter[str] = Counter()
    values = {"profile": "uaav", "scenario": "uaav-nominal"}
    st = StateMsg(
        stamp=t0,
        profile="uaav",
        active=["root", "approach"],
        leaf="approach",
        since=t0,
        lease_holder="alice",
    )
    a.publish("state", st)
    time.sleep(0.1)
    a.publish("event", Event(stamp=t0, kind="trial", name="start", trial_id="fx-1", values=values))
    time.sleep(0.05)
    for i in range(60):  # 2 s at 30 Hz
        t = t0 + i / 30
        a.publish_stereo(dataclasses.replace(_pair(i), stamp=t))
        if i % 3 == 0:
            a.publish("perception/gear", _gear(t, i // 3))
            pts = [(0.01 * k, 0.02, 0.45) for k in range(40)]
            a.publish("perception/gear/cloud", PointCloud(stamp=t, points_m=pts))
            sent["gear"] += 1
        if i % 2 == 0:
            a.publish(
                "sensor/nav", NavPose(stamp=t, position_m=(0.0, 0.0, 1.0 - i / 100), yaw_rad=0.1)
            )
            sent["nav"] += 1
        for k in range(7):  # pressure at 210 Hz: empty deck, then the vehicle's weight at 1 s
            n = i * 7 + k
            tp = t0 + n / 210
            load = (1.5 if tp - t0 > 1.0 else 0.0) + 0.01 * ((n * 7919) % 13) / 13
            forces = (0.2 + load, 0.21 + load, 0.19 + load, 0.2 + load)
            a.publish("sensor/pressure", PressureSample(stamp=tp, forces_n=forces, seq=n))
            sent["pressure"] += 1
        gap = 0.36 - max(0, i - 30) * 0.005
        a.publish("actuator/clamp/status", ClampStatus(stamp=t, gap_m=gap, moving=i > 30))
        if i == 31:
            a.publish(
                "event",
                Event(
                    stamp=t,
                    kind="transition",
                    name="confirmed",
                    source="touchdown",
                    target="clamping",
                    reason="vision and tactile agree",
                    trial_id="fx-1",
                ),
            )
            a.publish("operator/cmd", OperatorCommand(stamp=t, command="close", operator="bob"))
        time.sleep(1 / 30)
    end = Event(
        stamp=t0 + 2.1,
        kind="trial",
        name="end",
        trial_id="fx-1",
        values={"outcome": "locked", "clamp_time_s": 5.8},
    )
    a.publish("event", end)
    return sent


def test_uaav_trial_validates_against_foxglove_schemas_with_context(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    a, b = bus_pair
    settings = _settings(tmp_path)
    rec = RecorderNode(b, settings, WallClock())
    # the camera's driver, which tells its calibration (the simulated camera of the scenario)
    used = camera_calibration(load_scenario("uaav-nominal"))
    camera = CalibrationServer(a, WallClock())
    handle = camera.start()
    camera.hold(used)
    rec.start()
    try:
        assert wait_for(lambda: rec.rig.heard)
        until_routed(a, "event")
        sent = _publish_uaav_trial(a, time.time())
        idx = TrialIndex(tmp_path)
        assert wait_for(lambda: getattr(idx.get("fx-1"), "outcome", None) == "locked")
    finally:
        rec.close()
        handle.undeclare()
    path = idx.path_of("fx-1")
    assert path is not None

    kinds: Counter[str] = Counter()
    by_topic: Counter[str] = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        times: list[int] = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic.split("/", 2)[2]] += 1
            times.append(message.log_time)
            if channel.message_encoding == "protobuf":
                validate_foxglove(schema, message.data)
                kinds[schema.name] += 1  # type: ignore[union-attr]
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}

    assert set(kinds) >= WELL_KNOWN and len(kinds) >= 6, kinds
    # rates: calibration once a trial, transforms at the nav rate (plus the trial's start), the
    # scene, overlay and cloud at most at the logged image rate (5 Hz over ~2 s), events as sent
    assert by_topic["foxglove/camera_left/calibration"] == 1
    assert by_topic["foxglove/camera_right/calibration"] == 1
    assert by_topic["foxglove/tf"] == sent["nav"] + 1
    most = 5 * (max(times) - min(times)) * 1e-9 + 2  # 5 Hz over the trial as received
    for topic in ("foxglove/gear/cloud", "foxglove/scene", "foxglove/camera_left/annotations"):
        assert 5 <= by_topic[topic] <= most, (topic, by_topic[topic], most)
    assert by_topic["sensor/stereo/left"] == by_topic["sensor/stereo/right"] <= most
    assert by_topic["foxglove/log"] == by_topic["event"] == 3  # start, transition, end

    # attachments: the calibration the pipeline used, the profile's chart, the redacted config
    cal_file = tmp_path / "cal.yaml"
    cal_file.write_bytes(attachments[context.CALIBRATION].data)
    cal = StereoCalibration.load(cal_file)
    source = used.source
    assert cal.size == used.size and abs(cal.K_l - used.K_l).max() < 1e-9
    assert abs(cal.platform_T_camera - used.platform_T_camera).max() < 1e-9
    chart = attachments["statecharts/uaav.yaml"]
    assert chart.data == (ROOT / "service/cormorant/data/statecharts/uaav.yaml").read_bytes()
    config = attachments[context.CONFIG]
    assert config.media_type == "application/json"
    resolved = json.loads(config.data)
    assert resolved["dock"] == "test" and resolved["record"]["image_rate_hz"] == 5.0
    assert b"very-secret-op-token" not in config.data
    assert resolved["dashboard"]["operator_token"] == "**********"

    # metadata: software, dock, profile, scenario, seed, operators
    head = metadata["cormorant"]
    assert head["software_version"] == context.software_version() != "unknown"
    assert head["git_commit"] == context.git_commit() and head["git_commit"] != ""
    assert (head["dock"], head["profile"], head["scenario"]) == ("test", "uaav", "uaav-nominal")
    assert head["seed"] == str(settings.sim.seed) and head["trial_id"] == "fx-1"
    assert head["operators"] == "alice"  # the lease holder at the start
    assert head["calibration_source"] == source
    end = metadata["cormorant.end"]
    assert end["outcome"] == "locked" and end["operators"] == "bob"


def test_the_foxglove_layout_names_channels_a_trial_has(
    bus_pair: tuple[Bus, Bus], tmp_path: Path
) -> None:
    """docs/foxglove-layout.json opens a trial with its panels on topics the file holds."""
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    named: set[str] = set()
    for panel in layout["configById"].values():
        named |= set(panel.get("topics", {}))
        mode = panel.get("imageMode", {})
        named |= {mode[k] for k in ("imageTopic", "calibrationTopic") if mode.get(k)}
        named |= set(mode.get("annotations", {}))
        if panel.get("topicToRender"):
            named.add(panel["topicToRender"])
        named |= {p["value"].split(".", 1)[0] for p in panel.get("paths", [])}
    a, b = bus_pair
    rec = RecorderNode(b, _settings(tmp_path), WallClock())
    rec.start()
    try:
        until_routed(a, "event")
        _publish_uaav_trial(a, time.time())
        idx = TrialIndex(tmp_path)
        assert wait_for(lambda: getattr(idx.get("fx-1"), "outcome", None) == "locked")
    finally:
        rec.close()
    path = idx.path_of("fx-1")
    assert path is not None
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {
        c.topic.replace("cormorant/test/", "cormorant/dock1/") for c in summary.channels.values()
    }
    # tactile and marker come from nodes this trial does not run (auv, tactile node)
    optional = {"cormorant/dock1/perception/tactile", "cormorant/dock1/perception/marker"}
    assert named - optional <= topics, sorted(named - optional - topics)
