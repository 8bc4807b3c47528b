"""The clocks: stamps on wall time, intervals on monotonic time, one scaled epoch per station."""

from __future__ import annotations

import time

import pytest
from cormorant.clock import EPOCH_ENV, ScaledClock, VirtualClock, WallClock, clock_for


def test_scaled_clocks_of_one_epoch_agree() -> None:
    """Two processes given the supervisor's epoch read the same time (here: two objects)."""
    a = ScaledClock(4.0)
    b = clock_for(epoch=a.epoch)
    assert isinstance(b, ScaledClock) and b.speed == 4.0
    assert abs(a.now() - b.now()) < 0.05
    assert abs(a.monotonic() - b.monotonic()) < 0.05


def test_scaled_clock_runs_at_its_speed_on_both_times() -> None:
    c = ScaledClock(10.0)
    t0, m0 = c.now(), c.monotonic()
    time.sleep(0.05)
    assert c.now() - t0 == pytest.approx(c.monotonic() - m0, abs=0.02)
    assert c.monotonic() - m0 >= 0.45


def test_clock_for_reads_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(EPOCH_ENV, ScaledClock(2.0, start=1000.0).epoch)
    c = clock_for()
    assert isinstance(c, ScaledClock) and c.speed == 2.0
    assert c.now() == pytest.approx(1000.0, abs=0.5)
    monkeypatch.setenv(EPOCH_ENV, "1.0,5,6")
    assert isinstance(clock_for(), WallClock)
    monkeypatch.setenv(EPOCH_ENV, "fast")
    with pytest.raises(ValueError, match=EPOCH_ENV):
        clock_for()


def test_clock_for_without_epoch() -> None:
    assert isinstance(clock_for(1.0, epoch=""), WallClock)
    assert isinstance(clock_for(3.0, epoch=""), ScaledClock)


def test_virtual_clock_monotonic_is_its_time() -> None:
    c = VirtualClock(5.0)
    c.advance(1.5)
    assert c.monotonic() == c.now() == 6.5
