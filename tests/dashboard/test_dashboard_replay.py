"""A replayed moment over the door's API (a real uvicorn server): its docking envelope is that of
the result the trial's profile perceives by (the profile's declared ``vision``)."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings, SimConfig
from cormorant.dashboard import DashboardNode
from cormorant.record.index import TrialIndex

from tests.conftest import TRIAL_SPAN_S, free_port, listen_config, write_trial

T0 = 1000.0


@pytest.mark.parametrize("station", ["uaav", "auv"])
def test_a_replayed_moment_shows_the_envelope_of_the_result_its_profile_perceives_by(
    tmp_path: Path, zport: int, station: str
) -> None:
    """The recorded trial is a uaav one (its log says so; gear results, no marker result): its
    moment shows the gear's envelope, whichever profile the replaying station runs."""
    trials = tmp_path / "trials"
    trials.mkdir()
    write_trial(trials / "t-1.mcap", dock="test", t0=T0, trial_id="t-1")
    index = TrialIndex(trials / "index.sqlite")
    index.begin("t-1", T0, "t-1.mcap", scenario="test-replay")
    size = (trials / "t-1.mcap").stat().st_size
    index.finish("t-1", T0 + TRIAL_SPAN_S, "released", {}, size, {})
    settings = Settings(
        dock="test",
        sim=SimConfig(profile=station),  # type: ignore[arg-type]
        dashboard=DashboardConfig(port=free_port(), viser_enabled=False),
        record=RecordConfig(directory=trials),
    )
    bus = Bus(listen_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    try:
        with httpx.Client(base_url=node.url, timeout=20.0) as client:
            got = client.get("/api/trials/t-1/at", params={"t": T0 + 12.0})
            assert got.status_code == 200, got.text
            moment = got.json()
            assert moment["gear"] is not None  # the gear over the platform at that moment
            shown = moment["envelope"]
            assert shown is not None and shown["profile"] == "uaav", shown
    finally:
        node.close()
        bus.close()
