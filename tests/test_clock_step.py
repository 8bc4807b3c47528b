"""A wall clock stepped by an hour, either way, under the dashboard's timers: the control lease
and the signed-in sessions run on the monotonic clock, so the step neither ends nor stretches
them. (The charts' staleness and timers under a step: ``test_charts_freshness``; the tactile
detector's: ``test_tactile_node``.)"""

from __future__ import annotations

import pytest
from cormorant.dashboard.auth import Lease, Sessions

from tests.conftest import SteppedClock

STEPS = [3600.0, -3600.0]


@pytest.mark.parametrize("step_s", STEPS)
def test_the_control_lease_neither_ends_nor_stretches_on_a_step(step_s: float) -> None:
    clk = SteppedClock(1_800_000_000.0)
    lease = Lease(clk, lease_s=30.0)
    assert lease.acquire("alice") == (True, "")
    clk.advance(10.0)
    clk.wall_offset += step_s
    assert lease.holder()[0] == "alice"
    ok, reason = lease.acquire("bob")
    assert not ok and "alice for 20 s more" in reason
    clk.advance(20.0)  # thirty seconds since its last use, whatever the wall says
    assert lease.holder() == (None, None)
    assert lease.acquire("bob") == (True, "")


@pytest.mark.parametrize("step_s", STEPS)
def test_a_session_neither_ends_nor_stretches_on_a_step(step_s: float) -> None:
    clk = SteppedClock(1_800_000_000.0)
    sessions = Sessions(clk, max_age_s=600.0)
    sid = sessions.open("operator")
    clk.wall_offset += step_s
    clk.advance(599.0)
    assert sessions.role_of(sid) == "operator"
    clk.advance(1.0)
    assert sessions.role_of(sid) is None
