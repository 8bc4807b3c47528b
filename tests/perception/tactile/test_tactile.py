"""Tactile interaction-state recognition on synthetic Fig. 6 traces with truth (seed 000 II.D-E)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from cormorant.config import TactileConfig
from cormorant.perception.tactile import TactileDetector
from cormorant.sim import traces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

CYCLE = ["contact", "settled", "release_intent", "detached"]


def run(tr: traces.Trace, cfg: TactileConfig | None = None) -> tuple[list, TactileDetector]:
    det = TactileDetector(cfg)
    return det.feed(tr.t, tr.forces), det


def types(events: list) -> list[str]:
    return [e.type for e in events]


@functools.cache
def fig6(seed: int = 0) -> traces.Trace:
    return traces.fig6(seed)


# -- the Fig. 6 cycle -----------------------------------------------------------------------------
def test_fig6_cycle_events_times_and_baseline() -> None:
    tr = fig6(0)
    events, det = run(tr)
    assert types(events) == CYCLE
    ev = {e.type: e for e in events}
    contact = ev["contact"].t - 1.1
    assert 0.0 < contact <= 0.1, contact  # goal: contact <= 100 ms after onset
    intent = ev["release_intent"].t - tr.truth_time("release_intent")
    assert 0.0 < intent <= 0.3, intent  # goal: <= 300 ms after the sustained rise begins
    assert ev["release_intent"].detail["onset_t"] >= tr.truth_time("release_intent")
    assert 0.0 <= ev["detached"].t - 13.2 <= 0.3  # back at the baseline by 5.2 s (+ 8 s)
    # B near 9 N (load above the empty tare), eq 11
    assert det.baseline_n == pytest.approx(tr.info["load_n"], rel=0.05)
    # settled once the load stays in its band (the generator's truth), B first over the settle
    # window, then over the whole stable segment
    assert 0.0 < ev["settled"].t - tr.truth_time("settled") <= 0.5
    assert ev["settled"].detail["baseline_n"] == pytest.approx(tr.info["load_n"], rel=0.05)
    assert ev["contact"].detail["channels"] == [True] * 4
    assert det.phase == "empty" and det.snapshot.state == "empty"


@pytest.mark.parametrize("seed", range(12))
def test_seeded_cycles_with_different_masses(seed: int) -> None:
    tr = traces.landing_takeoff(seed)
    events, det = run(tr)
    assert types(events) == CYCLE, (tr.info, [(e.t, e.type) for e in events])
    ev = {e.type: e for e in events}
    assert 0.0 < ev["contact"].t - tr.truth_time("contact") <= 0.1
    assert 0.0 < ev["release_intent"].t - tr.truth_time("release_intent") <= 0.3
    assert ev["detached"].t >= tr.truth_time("detached") - 0.2
    assert det.baseline_n == pytest.approx(tr.info["load_n"], rel=0.08)
    assert 0.0 < ev["settled"].t - tr.truth_time("settled") <= 0.5


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_other_sample_rates(rate_hz: float) -> None:
    tr = traces.landing_takeoff(3, rate_hz=rate_hz)
    events, _ = run(tr)
    assert types(events) == CYCLE
    assert events[0].t - tr.truth_time("contact") <= 0.1


def test_irregular_stamps_and_dropout() -> None:
    tr = traces.landing_takeoff(4)
    rng = np.random.default_rng(1)
    t = tr.t + rng.uniform(-0.002, 0.002, tr.t.size)
    t = np.maximum.accumulate(t)
    keep = np.ones(t.size, bool)
    hold = (tr.t > tr.truth_time("contact") + 3.0) & (tr.t < tr.truth_time("contact") + 3.3)
    keep[hold] = False  # a 0.3 s gap while locked
    events, _ = run(traces.Trace(t[keep], tr.forces[keep], tr.truth))
    assert types(events) == CYCLE


def test_tare_offsets_do_not_matter() -> None:
    tr = traces.landing_takeoff(6)
    base, _ = run(tr)
    shifted = traces.Trace(tr.t, tr.forces + np.array([40.0, -3.0, 12.0, 0.7]), tr.truth)
    ev, det = run(shifted)
    assert types(ev) == types(base) == CYCLE
    for a, b in zip(ev, base, strict=True):
        assert abs(a.t - b.t) <= 0.011
    assert ev[0].detail["tare_n"] == pytest.approx(base[0].detail["tare_n"] + 49.7, abs=0.2)


# -- batches ------------------------------------------------------------------------------------
def _feed(tr: traces.Trace, sizes: list[int]) -> tuple[list, TactileDetector, list]:
    det = TactileDetector()
    out: list = []
    states: list = []
    i = 0
    for n in sizes:
        out += det.feed(tr.t[i : i + n], tr.forces[i : i + n], trace=True)
        assert det.trace is not None
        states.append(det.trace.state.copy())
        i += n
    assert i == tr.t.size
    return out, det, states


def test_batch_equals_one_at_a_time_exactly() -> None:
    tr = traces.with_dead_channel(traces.landing_takeoff(5), 2, 4.0)
    n = tr.t.size
    whole, d1, s1 = _feed(tr, [n])
    single, d2, s2 = _feed(tr, [1] * n)
    rng = np.random.default_rng(0)
    sizes: list[int] = []
    while sum(sizes) < n:
        sizes.append(int(min(rng.integers(1, 700), n - sum(sizes))))
    chunks, d3, s3 = _feed(tr, sizes)
    dump = [(e.t, e.type, e.detail) for e in whole]
    assert types(whole) == CYCLE
    assert dump == [(e.t, e.type, e.detail) for e in single]
    assert dump == [(e.t, e.type, e.detail) for e in chunks]
    assert np.array_equal(np.concatenate(s1), np.concatenate(s2))
    assert np.array_equal(np.concatenate(s1), np.concatenate(s3))
    assert d1.snapshot == d2.snapshot == d3.snapshot
    assert d1.channels_ok == (True, True, False, True)


def test_rebase_boundary_is_batch_independent() -> None:
    # longer than the re-basing period of the running sums (65536 samples)
    tr = traces.locked_noise(2, 400.0)
    a, da, _ = _feed(tr, [tr.t.size])
    sizes = [70001, 1, 9999, tr.t.size - 80001]
    b, db, _ = _feed(tr, sizes)
    assert [(e.t, e.type) for e in a] == [(e.t, e.type) for e in b]
    assert types(a) == ["contact", "settled"]
    assert da.snapshot == db.snapshot


def test_bad_input_is_refused() -> None:
    det = TactileDetector()
    det.feed([0.0, 0.01], np.zeros((2, 4)))
    with pytest.raises(ValueError, match="backwards"):
        det.feed([0.005], np.zeros((1, 4)))
    with pytest.raises(ValueError, match="shape"):
        det.feed([1.0], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="finite"):
        det.feed([1.0], [[0.0, np.nan, 0.0, 0.0]])
    assert det.feed([], np.zeros((0, 4))) == []


# -- channels -------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["stuck", "zero", "zero_noisy"])
def test_dead_channel_while_locked_is_reported_and_tolerated(mode: str) -> None:
    base = traces.landing_takeoff(8)
    tr = traces.with_dead_channel(base, 1, base.truth_time("contact") + 2.5, mode)
    events, det = run(tr)
    assert types(events) == CYCLE
    assert det.channels_ok == (True, False, True, True)
    # B carried over to three channels: the release intent still comes on time
    ev = {e.type: e for e in events}
    assert ev["release_intent"].t - tr.truth_time("release_intent") <= 0.3


def test_dead_channel_before_contact_three_sensor_contact() -> None:
    base = traces.landing_takeoff(9)
    tr = traces.with_dead_channel(base, 3, 0.2, "stuck")
    events, det = run(tr)
    assert types(events) == CYCLE
    assert events[0].detail["channels"] == [True, True, True, False]
    assert det.channels_ok == (True, True, True, False)
    assert det.baseline_n == pytest.approx(base.info["load_n"], rel=0.35)  # rescaled by 4/3


def test_two_dead_channels_cannot_validate_a_contact() -> None:
    base = traces.landing_takeoff(10)
    tr = traces.with_dead_channel(traces.with_dead_channel(base, 0, 0.2), 2, 0.2, "zero")
    events, det = run(tr)
    assert events == []
    assert det.channels_ok == (False, True, False, True)
    assert not det.snapshot.valid


def test_channels_not_together_are_not_a_contact() -> None:
    tr = traces.landing_takeoff(11, t_contact=2.0)
    f = tr.forces.copy()
    lag = int(0.5 * 200)  # two channels land 0.5 s after the others
    f[lag:, 2:] = f[:-lag, 2:]
    events, det = run(traces.Trace(tr.t, f, tr.truth))
    assert "contact" not in types(events)
    assert "release_intent" not in types(events)


# -- what lies on the platform ---------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_debris_is_a_static_load(seed: int) -> None:
    tr = traces.debris(seed)
    events, det = run(tr)
    assert "static_load" in types(events)
    assert "release_intent" not in types(events)
    ev = {e.type: e for e in events}
    assert ev["static_load"].detail["fluctuation"] < TactileConfig().live_fluctuation
    assert ev["static_load"].detail["load_n"] == pytest.approx(tr.info["load_n"], rel=0.1)
    assert det.phase == "static"


def test_touch_and_go_is_contact_then_detached() -> None:
    tr = traces.landing_takeoff(12)
    tc = tr.truth_time("contact")
    keep = tr.t < tc + 0.4
    f = tr.forces.copy()
    gone = ~keep
    f[gone] = traces.empty_noise(3, tr.t[-1] + 1).forces[: gone.sum()] + (
        tr.forces[0] - traces.empty_noise(3, 1).forces[0]
    )
    events, _ = run(traces.Trace(tr.t, f, []))
    assert types(events) == ["contact", "detached"]


# -- the chart's lock -----------------------------------------------------------------------------
def test_settled_waits_for_the_chart_lock() -> None:
    tr = traces.landing_takeoff(13)
    tc = tr.truth_time("contact")
    det = TactileDetector()
    det.set_locked(False)
    i_lock = int(np.searchsorted(tr.t, tc + 3.0))
    first = det.feed(tr.t[:i_lock], tr.forces[:i_lock])
    assert types(first) == ["contact"]
    det.set_locked(True)
    rest = det.feed(tr.t[i_lock:], tr.forces[i_lock:])
    assert types(rest) == ["settled", "release_intent", "detached"]
    cfg = det.cfg
    assert rest[0].t >= tr.t[i_lock] + cfg.settle_s  # stable for settle_s since the lock


def test_no_release_intent_unless_locked() -> None:
    tr = traces.landing_takeoff(14)
    det = TactileDetector()
    det.set_locked(True)
    i_open = int(np.searchsorted(tr.t, tr.truth_time("release_intent") - 0.5))
    first = det.feed(tr.t[:i_open], tr.forces[:i_open])
    assert types(first) == ["contact", "settled"]
    det.set_locked(False)  # the chart opened the clamp: only detachment remains
    rest = det.feed(tr.t[i_open:], tr.forces[i_open:])
    assert types(rest) == ["detached"]


# -- properties -----------------------------------------------------------------------------------
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.floats(min_value=0.5, max_value=20.0))
def test_scaling_every_channel_leaves_events_unchanged(k: float) -> None:
    tr = fig6(1)
    base, _ = run(tr)
    scaled, det = run(traces.Trace(tr.t, tr.forces * k, tr.truth))
    assert types(scaled) == types(base) == CYCLE
    for a, b in zip(scaled, base, strict=True):
        assert abs(a.t - b.t) <= 0.0101  # at most two samples apart (rounding at a threshold)
    assert det.baseline_n == pytest.approx(k * run(tr)[1].baseline_n, rel=1e-3)


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    flow=st.floats(0.0, 0.05),
    sensor=st.floats(0.001, 0.1),
    tare=st.floats(-5.0, 50.0),
)
def test_pure_noise_yields_no_events(seed: int, flow: float, sensor: float, tare: float) -> None:
    tr = traces.empty_noise(
        seed, 30.0, flow_rms=flow, sensor_min=sensor, sensor_max=sensor, tare_min=tare,
        tare_max=tare + 1.0,
    )  # fmt: skip
    events, _ = run(tr)
    assert events == []


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), mean=st.floats(-10, 100), sd=st.floats(1e-4, 5.0))
def test_white_noise_yields_no_events(seed: int, mean: float, sd: float) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(6000) / 200.0
    f = rng.normal(mean, sd, (t.size, 4))
    assert run(traces.Trace(t, f))[0] == []


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    count=st.integers(1, 30),
    height=st.floats(0.05, 500.0),
    channels=st.sampled_from(["all", "one"]),
)
def test_single_sample_spikes_yield_no_events(
    seed: int, count: int, height: float, channels: str
) -> None:
    base = traces.empty_noise(seed, 30.0)
    rng = np.random.default_rng(seed)
    f = base.forces.copy()
    slots = rng.choice(np.arange(10, base.t.size // 40), count, replace=False) * 40  # isolated
    for i in slots:
        sign = rng.choice([-1.0, 1.0])
        if channels == "all":
            f[i] += sign * height
        else:
            f[i, rng.integers(0, 4)] += sign * height
    assert run(traces.Trace(base.t, f))[0] == []


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), count=st.integers(1, 10), height=st.floats(0.5, 200.0))
def test_spikes_while_locked_add_no_events(seed: int, count: int, height: float) -> None:
    tr = traces.locked_noise(seed % 50, 20.0)
    rng = np.random.default_rng(seed)
    f = tr.forces.copy()
    start = int(6.0 * 200)
    slots = rng.choice(np.arange(start // 40, tr.t.size // 40), count, replace=False) * 40
    for i in slots:
        f[i] += rng.choice([-1.0, 1.0]) * height
    events, _ = run(traces.Trace(tr.t, f))
    assert types(events) == ["contact", "settled"]


# -- eqs 9-13 against a direct computation -------------------------------------------------------
def test_windows_eta_and_state_match_the_equations() -> None:
    rate = 210.0  # windows fall between samples: no boundary ties
    tr = traces.landing_takeoff(15, rate_hz=rate)
    det = TactileDetector()
    events = det.feed(tr.t, tr.forces, trace=True)
    assert types(events) == CYCLE
    tra = det.trace
    assert tra is not None
    cfg = det.cfg
    agg = tr.forces.sum(axis=1)
    t_set = next(e.t for e in events if e.type == "settled")
    t_int = next(e.t for e in events if e.type == "release_intent")
    checked = 0
    t_b = t_set - cfg.settle_s + cfg.w_ref_s  # B is the stable segment's mean over W_r from here
    for i in range(0, tr.t.size, 23):
        ti = tr.t[i]
        if not t_b + cfg.w_det_s < ti < t_int:
            continue
        d = (tr.t > ti - cfg.w_det_s) & (tr.t <= ti)  # eq 10
        r = (tr.t > ti - cfg.w_det_s - cfg.w_ref_s) & (tr.t <= ti - cfg.w_det_s)  # eq 9
        mu_d, mu_r = agg[d].mean(), agg[r].mean()
        b = tra.baseline_n[i]
        assert tra.mu_det_n[i] + tra.tare_n[i] == pytest.approx(mu_d, abs=1e-9)
        assert tra.mu_ref_n[i] + tra.tare_n[i] == pytest.approx(mu_r, abs=1e-9)
        eta = abs(mu_d - mu_r) / b  # eq 12
        assert tra.eta[i] == pytest.approx(eta, abs=1e-9)
        assert tra.state[i] == (3 if eta >= cfg.theta else 2)  # eq 13: interaction / stable
        checked += 1
    assert checked > 20
    # B (eq 11): the mean load above the tare over the stable segment, W_r from its start (the
    # settle window before the settled event), and at the event over the settle window alone
    i_set = int(np.searchsorted(tr.t, t_set))
    tare = tra.tare_n[i_set]
    seg = (tr.t > t_set - cfg.settle_s) & (tr.t <= t_b)
    assert det.baseline_n == pytest.approx(agg[seg].mean() - tare, abs=1e-9)
    first = (tr.t > t_set - cfg.settle_s) & (tr.t <= t_set)
    settled = next(e for e in events if e.type == "settled")
    assert settled.detail["baseline_n"] == pytest.approx(agg[first].mean() - tare, abs=1e-5)


def test_pebbles_on_the_deck_before_the_landing_are_part_of_the_tare() -> None:
    """Pebbles and shells lie on the platform from the start: the empty platform's tare holds
    their weight, the landing is a contact on top of it, and nothing is a static load."""
    from cormorant.sim import make_world

    big = {"clutter__count": (12, 12), "pebble_radius_m": (0.01, 0.014), "shell_share": 0.0}
    w = make_world("uaav-gear-debris", seed=4, hold_s=5.0, **big)
    assert len(w.truth().extras["clutter"]) >= 8
    t, f = [], []
    while w.t < 12.0:
        w.step(0.005)
        t.append(w.t)
        f.append(w.pressure_forces_n())
    events = TactileDetector().feed(np.array(t), np.array(f))
    assert types(events) == CYCLE, [(e.t, e.type) for e in events]
    pebbles = sum(w.clutter.weights_n())
    assert pebbles > 0.5
    # the tare the contact was measured from: the empty platform's offsets and the pebbles
    assert events[0].detail["tare_n"] == pytest.approx(float(np.sum(w.tare)), abs=0.05)
    assert events[0].detail["tare_n"] > pebbles - 0.15


@pytest.mark.parametrize("seed", range(4))
def test_pebbles_settling_as_the_detector_starts_are_part_of_the_tare(seed: int) -> None:
    """The detector starts while pebbles are still coming to rest on the deck (their step lies
    in its first reference window): that load is the empty platform's too. Its step is no noise
    of the empty platform, so the later landing is still a live contact and no static load."""
    tr = traces.landing_takeoff(seed, t_contact=6.0)
    rng = np.random.default_rng(100 + seed)
    pebbles = rng.uniform(0.3, 2.0) * rng.dirichlet(np.ones(4))
    on = traces.smoothstep((tr.t - 0.1) / 0.03)[:, None]
    f = tr.forces + pebbles * on
    events = TactileDetector().feed(tr.t, f)
    assert types(events) == CYCLE, [(e.t, e.type) for e in events]
    contact = events[0]
    assert 0.0 < contact.t - tr.truth_time("contact") <= 0.1
    assert contact.detail["tare_n"] == pytest.approx(
        float(tr.forces[:200].sum(1).mean() + pebbles.sum()), abs=0.1
    )
    det = TactileDetector()
    one_by_one = [
        e for k in range(0, tr.t.size, 10) for e in det.feed(tr.t[k : k + 10], f[k : k + 10])
    ]
    assert [(e.type, e.t) for e in one_by_one] == [(e.type, e.t) for e in events]
