"""The chart tests' shared fixture: a uaav service on a virtual clock whose inputs keep arriving."""

from __future__ import annotations

import pytest
from cormorant.charts.outputs import ListOutputs
from cormorant.charts.service import ChartService
from cormorant.config import Settings
from cormorant.msgs.types import PressureSample

from tests.charts.helpers import clamp, tactile
from tests.conftest import Feed, SteppedClock


@pytest.fixture
def uaav() -> tuple[ChartService, Feed, ListOutputs]:
    """A uaav service whose inputs keep arriving: pressure, an empty platform, the clamp open.
    Its clock's wall time can be stepped (``svc.clock.wall_offset``) while its monotonic time
    runs on."""
    clk = SteppedClock(1000.0)
    out = ListOutputs()
    svc = ChartService(Settings(), clk, out, "uaav")
    feed = Feed(svc, clk)
    feed.send(PressureSample(stamp=0.0, forces_n=(0.0, 0.0, 0.0, 0.0)))
    feed.send(tactile(state="empty", total=0.0))
    feed.send(clamp(0.36, limit_open=True))
    feed.run(0.1)
    return svc, feed, out
