"""Freshness deadlines and the monitor that applies them, on a virtual clock."""

from __future__ import annotations

import pytest
from cormorant.config import ConfigError, Settings
from cormorant.freshness import FreshnessMonitor, deadlines

#: the longest silence of the pressure stream seen with two CPU-bound competitors (issue 14)
BUSY_SILENCE_S = 0.2


def test_every_input_of_the_charts_has_a_deadline_from_its_rate() -> None:
    table = deadlines(Settings())
    assert {"pressure", "tactile", "clamp", "nav", "gear", "marker"} <= set(table)
    s = Settings(freshness={"floor_s": 0.1, "periods": 5})
    slow = deadlines(s.model_copy(update={"gear": s.gear.model_copy(update={"result_rate_hz": 2})}))
    assert slow["gear"].deadline_s == pytest.approx(2.5)  # five periods of a 2 Hz stream
    assert slow["pressure"].deadline_s == pytest.approx(0.1)  # the floor


def test_the_defaults_sit_between_busy_silences_and_the_link_lease() -> None:
    s = Settings()
    lease_s = s.bus.liveliness_timeout_s * 0.8  # the link lease the bus configures
    for name, d in deadlines(s).items():
        assert d.deadline_s >= 2 * BUSY_SILENCE_S, d  # no false alarm on a busy machine
        if name in ("pressure", "clamp", "nav", "stereo"):  # a driver's: its token has a lease
            assert d.deadline_s < lease_s, d  # stale well before the liveliness token goes
    # the gear results: at the rate the gear node still gives on a busy machine (it drops
    # frames there by design), five of their periods
    assert deadlines(s)["gear"].deadline_s == pytest.approx(5 / s.gear.result_rate_hz)
    # a stopped pressure driver: reported after the deadline and at most one tick
    assert deadlines(s)["pressure"].deadline_s + s.charts.tick_period_s <= 1.5


def test_a_stream_can_be_given_its_own_deadline_and_unknown_names_are_refused() -> None:
    table = deadlines(Settings(freshness={"deadline_s": {"gear": 1.2}}))
    assert table["gear"].deadline_s == 1.2 and table["gear"].overridden
    with pytest.raises(ConfigError, match="unknown streams gears"):
        deadlines(Settings(freshness={"deadline_s": {"gears": 1.0}}))


def run(mon: FreshnessMonitor, t0: float, t1: float, dt: float = 0.01, **arrive: float) -> list:  # type: ignore[type-arg]
    """Check every ``dt`` from t0 to t1; streams in ``arrive`` arrive at that period."""
    changes = []
    n = round((t1 - t0) / dt)
    nxt = dict.fromkeys(arrive, t0)
    for i in range(1, n + 1):
        t = t0 + i * dt
        for s, period in arrive.items():
            if t >= nxt[s] - 1e-9:
                nxt[s] = t + period
                if (c := mon.note(s, t)) is not None:
                    changes.append((t, c))
        changes += [(t, c) for c in mon.check(t)]
    return changes


def test_silent_past_the_deadline_is_stale_once_and_back_is_fresh_once() -> None:
    mon = FreshnessMonitor({"pressure": 0.5, "gear": 0.5}, now=0.0)
    assert run(mon, 0.0, 2.0, pressure=0.005, gear=0.1) == []
    # the pressure stops at 2.0 s
    ch = run(mon, 2.0, 3.0, gear=0.1)
    assert len(ch) == 1
    t, c = ch[0]
    assert c.stream == "pressure" and c.stale and c.name == "sensor_stale"
    assert 2.5 < t <= 2.52 and c.age_s == pytest.approx(t - 2.0, abs=0.011)
    assert "pressure stale" in c.reason and "deadline 0.50 s" in c.reason
    assert mon.stale("pressure") and not mon.fresh("pressure", 3.0) and mon.fresh("gear", 3.0)
    back = run(mon, 3.0, 3.5, pressure=0.005, gear=0.1)
    assert [(c.stream, c.stale) for _, c in back] == [("pressure", False)]
    assert back[0][1].name == "sensor_fresh" and back[0][1].age_s == pytest.approx(1.0, abs=0.02)
    assert not mon.stale("pressure") and mon.fresh("pressure", 3.5)


def test_busy_silences_under_the_deadline_are_not_stale() -> None:
    mon = FreshnessMonitor({"pressure": 0.5}, now=0.0)
    t, changes = 0.0, []
    for _ in range(20):  # bursts of samples separated by 0.2 s silences
        changes += run(mon, t, t + 0.1, pressure=0.005)
        changes += run(mon, t + 0.1, t + 0.3)
        t += 0.3
    assert changes == []


def test_never_heard_is_stale_only_after_the_start_up_grace() -> None:
    mon = FreshnessMonitor({"nav": 0.5, "marker": 0.5}, now=100.0, grace_s=10.0)
    early = run(mon, 100.0, 109.9, marker=0.033)
    assert early == [] and not mon.fresh("nav", 109.9)  # not stale, but not fresh either
    late = run(mon, 109.9, 110.2, marker=0.033)
    assert [(c.stream, c.stale, c.age_s) for _, c in late] == [("nav", True, None)]
    assert "never heard" in late[0][1].reason


def test_a_stalled_service_counts_silence_only_while_it_runs() -> None:
    """Its own process stopped for 2 s: the messages queued meanwhile are still to come, so no
    stream is blamed at the first check after; one that stays silent is, a deadline later."""
    mon = FreshnessMonitor({"pressure": 0.5, "clamp": 0.5}, now=0.0, stall_s=0.25)
    assert run(mon, 0.0, 1.0, pressure=0.005, clamp=0.02) == []
    assert mon.check(3.0) == []  # the first check after the stall
    assert mon.note("clamp", 3.001) is None  # the queued clamp status arrives
    ch = run(mon, 3.0, 3.6, clamp=0.02)
    assert [(c.stream, c.stale) for _, c in ch] == [("pressure", True)]
    assert 3.5 < ch[0][0] <= 3.52 and ch[0][1].age_s == pytest.approx(ch[0][0] - 1.0, abs=0.01)


def test_a_stream_not_watched_is_ignored() -> None:
    mon = FreshnessMonitor({"gear": 0.5}, now=0.0)
    assert mon.note("stereo", 0.1) is None and not mon.fresh("stereo", 0.1)
    assert set(mon.snapshot(0.2)) == {"gear"}
