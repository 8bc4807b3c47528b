"""The tactile benchmark's parts, on tiny sizes (the figures come from ``python -m bench``)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

from bench import tactile as bench_tactile  # noqa: E402


def test_delays_and_false_events_on_a_few_traces() -> None:
    d = bench_tactile.delays(3, 1, 2)
    assert d["traces"] == 4 and d["extra"] == 0 and d["miss"] == {}
    assert len(d["delays"]["contact"]) == 4 and len(d["delays"]["static_load"]) == 2
    assert all(0 < x <= 0.1 for x in d["delays"]["contact"])
    fp = bench_tactile.false_per_hour(0.02)
    assert fp["empty"] == 0 and fp["locked"] == 0
    assert fp["locked_true"] == ["contact", "settled"]


def test_plain_numpy_baseline_is_the_window_means() -> None:
    rng = np.random.default_rng(0)
    f = rng.normal(size=(500, 4))
    t = np.arange(500) / 200.0
    mu_d, mu_r = bench_tactile.plain_numpy(t, f, 20, 5)
    for i in (30, 300, 499):
        assert np.allclose(mu_d[i], f[i - 4 : i + 1].mean(axis=0))
        assert np.allclose(mu_r[i], f[i - 24 : i - 4].mean(axis=0))
