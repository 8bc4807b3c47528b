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

from tests.conftest import connect_config, free_port, listen_config, validate_foxglove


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
        time.sleep(1.0)
        values = {"profile": "uaav", "scenario": settings.sim.scenario}
        a.publish(
            "event",
            Event(stamp=time.time(), kind="trial", name="start", trial_id="sim", values=values),
        )
        time.sleep(2.5)
        end = Event(stamp=time.time(), kind="trial", name="end", trial_id="sim")
        a.publish("event", end.model_copy(update={"values": {"outcome": "test"}}))
        idx = TrialIndex(tmp_path)
        end_by = time.monotonic() + 20
        while time.monotonic() < end_by and getattr(idx.get("sim"), "outcome", None) != "test":
            time.sleep(0.05)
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
    for key in ("sensor/pressure", "sensor/stereo/left", "actuator/clamp/status", "sim/truth"):
        assert by_topic[f"cormorant/test/{key}"] > 0, key
    left, right = (
        by_topic["cormorant/test/sensor/stereo/left"],
        by_topic["cormorant/test/sensor/stereo/right"],
    )
    assert left == right and left <= 2.5 * settings.record.image_rate_hz + 2  # decimated
    assert len(sizes) == 1
    # the station's own traffic: images, both calibrations, the rig's frames, the jaws' scene
    assert {
        "foxglove.CompressedImage",
        "foxglove.CameraCalibration",
        "foxglove.FrameTransforms",
        "foxglove.SceneUpdate",
    } <= kinds, kinds
    assert idx.get("sim").counts == dict(by_topic)  # type: ignore[union-attr]
