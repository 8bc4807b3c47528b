"""The recorder on the simulated station's real traffic: every logged message is valid."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import RecordConfig, Settings
from cormorant.msgs.types import MESSAGE_TYPES, Event
from cormorant.record.index import TrialIndex
from cormorant.record.reader import iter_messages
from cormorant.record.recorder import RecorderNode

from tests.conftest import (
    connect_config,
    free_port,
    listen_config,
    until_routed,
    validate_foxglove,
    wait_for,
)

#: what the station publishes and the test needs in the trial (the stereo pair is one bus key)
BUS_KEYS = ("sensor/pressure", "sensor/stereo", "actuator/clamp/status", "sim/truth")
NEEDED_KEYS = ("sensor/pressure", "sensor/stereo/left", "actuator/clamp/status", "sim/truth")
#: the log's topics of those keys, and the Foxglove channels it derives (calibrations, rig, jaws)
NEEDED_TOPICS = {f"cormorant/test/{k}" for k in NEEDED_KEYS} | {
    "cormorant/test/foxglove/camera_left/calibration",
    "cormorant/test/foxglove/tf",
    "cormorant/test/foxglove/scene",
}


def heard_keys(rec: RecorderNode) -> set[str]:
    """Bus keys (without the dock prefix) the recorder's tap has received."""
    heard = dict.copy(rec.tap.received_per_key)  # one step: the tap's thread adds keys
    return {k.split("/", 2)[2] for k in heard if k.startswith("cormorant/test/")}


def logged_topics(rec: RecorderNode) -> set[str]:
    """Topics with a message in the trial being recorded."""
    return set(rec.trial_counts() or ())


def test_station_traffic_is_logged_valid(tmp_path: Path) -> None:
    from cormorant.drivers.station import SimStation

    port = free_port()
    settings = Settings(dock="test", record=RecordConfig(directory=tmp_path, preroll_s=0.0))
    a = Bus(listen_config(port), dock="test")
    b = Bus(connect_config(port), dock="test")
    rec = RecorderNode(b, settings, WallClock())
    station = SimStation(a, settings, WallClock())
    try:
        rec.start()
        station.start()
        # the trial starts once the station's streams reach the recorder, and ends once the
        # trial's file holds what is asserted below (a busy machine delays both by seconds)
        until_routed(a, "sensor/pressure", "actuator/clamp/status")
        assert wait_for(lambda: {*BUS_KEYS} <= heard_keys(rec), timeout=60), heard_keys(rec)
        values = {"profile": "uaav", "scenario": settings.sim.scenario}
        a.publish(
            "event",
            Event(stamp=time.time(), kind="trial", name="start", trial_id="sim", values=values),
        )
        started = time.monotonic()
        assert wait_for(lambda: NEEDED_TOPICS <= logged_topics(rec), timeout=60), (
            NEEDED_TOPICS - logged_topics(rec)
        )
        recorded_s = time.monotonic() - started
        end = Event(stamp=time.time(), kind="trial", name="end", trial_id="sim")
        a.publish("event", end.model_copy(update={"values": {"outcome": "test"}}))
        idx = TrialIndex(tmp_path)
        assert wait_for(lambda: getattr(idx.get("sim"), "outcome", None) == "test", timeout=30)
    finally:
        station.close()
        rec.close()
        b.close()
        a.close()
    path = idx.path_of("sim")
    assert path is not None
    by_topic: Counter[str] = Counter()
    sizes = set()
    kinds: set[str] = set()
    for m in iter_messages(path):
        by_topic[m.topic] += 1
        suffix = m.topic.split("/", 2)[2]
        if m.encoding == "protobuf":
            fox = validate_foxglove(m.schema, m.data)
            kinds.add(m.schema_name)
        if suffix in MESSAGE_TYPES:
            MESSAGE_TYPES[suffix].model_validate_json(m.data)
        elif suffix.startswith("sensor/stereo/"):
            img = cv2.imdecode(np.frombuffer(fox.data, np.uint8), 1)
            sizes.add(img.shape)
    for key in NEEDED_KEYS:
        assert by_topic[f"cormorant/test/{key}"] > 0, key
    left, right = (
        by_topic["cormorant/test/sensor/stereo/left"],
        by_topic["cormorant/test/sensor/stereo/right"],
    )
    # decimated to the log's image rate (the camera gives 30 pairs a second); the trial's file
    # may also hold pairs that reached the recorder up to a second after the end was sent
    assert left == right and left <= (recorded_s + 1.0) * settings.record.image_rate_hz + 2
    assert len(sizes) == 1
    # the station's own traffic: images, both calibrations, the rig's frames, the jaws' scene
    assert {
        "foxglove.CompressedImage",
        "foxglove.CameraCalibration",
        "foxglove.FrameTransforms",
        "foxglove.SceneUpdate",
    } <= kinds, kinds
    assert idx.get("sim").counts == dict(by_topic)  # type: ignore[union-attr]
