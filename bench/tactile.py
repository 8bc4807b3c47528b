"""Tactile recognition benchmark: detection delays, false events per hour, samples per second.

``python -m bench tactile [--quick]`` prints, all measured in the same run:

1. detection delay of each event type over many seeded traces (``cormorant.sim.traces``: full
   landing / hold / press / lift-off cycles with vehicle loads 3-20 N, fluctuation 1.5-3.5 % of
   the load at 1-5 Hz, per-channel tare and noise, plus the Fig. 6 figures; debris for
   ``static_load``), against the truth onset: contact after the first channel starts rising
   (goal <= 100 ms), release intent after the sustained rise begins (goal <= 300 ms), detached
   after the load is back at the empty baseline, settled after the load comes to stay within 10 %
   of its settled value (the generator's own truth, ``traces.settled_at``; goal <= 0.5 s),
   static_load after the debris landed (needs W_r + W_d + static_s).
   Misses and extra events are counted.
2. false events per hour of simulated hydrodynamic noise at 200 Hz: an empty platform under flow
   noise, and a locked vehicle under hydrodynamic fluctuation (where contact and settled are
   true and anything after them is false). Goal: 0 in 6 h each.
3. samples per second of ``TactileDetector.feed`` on the hour of data in one batch, and in
   10-sample batches (what the bus node sees at 200 Hz), against a plain numpy pass over the
   same data (cumulative sums of the four channels and the two window means by index
   differences: the least any windowed detector must do). Goal: >= 1 M samples/s.
4. robustness outside the generator's default family (same detector defaults): stronger
   fluctuation, weaker presses, 100 Hz and 1 kHz; the fraction of traces giving exactly the
   cycle contact, settled, release_intent, detached.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict

import numpy as np
from cormorant.config import TactileConfig
from cormorant.perception.tactile import TactileDetector
from cormorant.sim import traces

CYCLE = ("contact", "settled", "release_intent", "detached")


def delays(n_cycles: int, n_fig6: int, n_debris: int, cfg: TactileConfig | None = None) -> dict:
    """Per event type: list of delays (s); plus counts of misses and extra events."""
    out: dict[str, list[float]] = defaultdict(list)
    miss: dict[str, int] = defaultdict(int)
    extra = 0
    sets = [traces.landing_takeoff(s) for s in range(n_cycles)]
    sets += [traces.fig6(s) for s in range(n_fig6)]
    for tr in sets:
        events = TactileDetector(cfg).feed(tr.t, tr.forces)
        seen = {}
        for e in events:
            if e.type in seen or e.type not in CYCLE:
                extra += 1
                continue
            seen[e.type] = e.t
        for kind in CYCLE:
            if kind in seen:
                out[kind].append(seen[kind] - tr.truth_time(kind))
            else:
                miss[kind] += 1
    for s in range(n_debris):
        tr = traces.debris(s)
        events = TactileDetector(cfg).feed(tr.t, tr.forces)
        st = [e.t for e in events if e.type == "static_load"]
        if st:
            out["static_load"].append(st[0] - tr.truth_time("contact"))
        else:
            miss["static_load"] += 1
        extra += sum(e.type in ("release_intent",) for e in events)
    return {"delays": dict(out), "miss": dict(miss), "extra": extra, "traces": len(sets)}


def false_per_hour(hours: float, seed: int = 1, cfg: TactileConfig | None = None) -> dict:
    """False events in ``hours`` of empty-platform noise and of a locked vehicle at 200 Hz."""
    dur = hours * 3600.0
    empty = traces.empty_noise(seed, dur)
    t0 = time.perf_counter()
    ev_empty = TactileDetector(cfg).feed(empty.t, empty.forces)
    wall = time.perf_counter() - t0
    locked = traces.locked_noise(seed + 1, dur)
    ev_locked = TactileDetector(cfg).feed(locked.t, locked.forces)
    false_locked = [e for e in ev_locked if e.type not in ("contact", "settled")]
    true_locked = [e.type for e in ev_locked if e.type in ("contact", "settled")]
    return {
        "hours": hours,
        "empty": len(ev_empty),
        "locked": len(false_locked),
        "locked_true": true_locked,
        "samples": empty.t.size,
        "wall_s": wall,
        "data": (empty, locked),
    }


def plain_numpy(
    t: np.ndarray, f: np.ndarray, w_ref: int, w_det: int
) -> tuple[np.ndarray, np.ndarray]:
    """The baseline pass: four cumulative sums and the two window means by index differences."""
    c = np.cumsum(np.vstack([np.zeros((1, 4)), f]), axis=0)
    n = f.shape[0]
    i = np.arange(n) + 1
    d0 = np.maximum(i - w_det, 0)
    r0 = np.maximum(i - w_det - w_ref, 0)
    mu_d = (c[i] - c[d0]) / np.maximum(i - d0, 1)[:, None]
    mu_r = (c[d0] - c[r0]) / np.maximum(d0 - r0, 1)[:, None]
    return mu_d, mu_r


def throughput(tr: traces.Trace, batch: int | None = None, repeat: int = 3) -> float:
    """Best samples/s of feed() over ``tr`` (whole, or in batches of ``batch``)."""
    best = 0.0
    n = tr.t.size
    for _ in range(repeat):
        det = TactileDetector()
        t0 = time.perf_counter()
        if batch is None:
            det.feed(tr.t, tr.forces)
        else:
            for i in range(0, n, batch):
                det.feed(tr.t[i : i + batch], tr.forces[i : i + batch])
        best = max(best, n / (time.perf_counter() - t0))
    return best


def baseline_rate(tr: traces.Trace, repeat: int = 3) -> float:
    cfg = TactileConfig()
    rate = 1.0 / float(np.median(np.diff(tr.t)))
    wr, wd = int(round(cfg.w_ref_s * rate)), int(round(cfg.w_det_s * rate))
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        plain_numpy(tr.t, tr.forces, wr, wd)
        best = max(best, tr.t.size / (time.perf_counter() - t0))
    return best


VARIANTS = {
    "default family": {},
    "fluctuation 5 %": {"fluctuation": 0.05},
    "fluctuation 8 %": {"fluctuation": 0.08},
    "press 20 % of load": {"push": 0.2},
    "press 15 % of load": {"push": 0.15},
    "100 Hz": {"rate_hz": 100.0},
    "1 kHz": {"rate_hz": 1000.0},
}


def robustness(n: int) -> dict[str, float]:
    """Fraction of ``n`` seeded traces per variant that give exactly the cycle."""
    out = {}
    for name, kw in VARIANTS.items():
        ok = 0
        for s in range(n):
            tr = traces.landing_takeoff(1000 + s, **kw)
            ok += tuple(e.type for e in TactileDetector().feed(tr.t, tr.forces)) == CYCLE
        out[name] = ok / n
    return out


def _stats(v: list[float]) -> str:
    a = np.asarray(v) * 1000.0
    return (
        f"n={a.size:4d}  median {np.median(a):7.1f}  p95 {np.percentile(a, 95):7.1f}  "
        f"max {a.max():7.1f} ms"
    )


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    n_cycles, n_fig6, n_debris, hours = (60, 10, 20, 0.25) if quick else (400, 50, 100, 1.0)
    seeds = 1 if quick else 6
    print(f"1. detection delay ({n_cycles} cycles + {n_fig6} Fig. 6 traces, {n_debris} debris)")
    d = delays(n_cycles, n_fig6, n_debris)
    goals = {"contact": 0.1, "release_intent": 0.3, "settled": 0.5}
    for kind in (*CYCLE, "static_load"):
        v = d["delays"].get(kind, [])
        line = _stats(v) if v else "none"
        goal = goals.get(kind)
        ok = ""
        if goal is not None and v:
            ok = f"  goal <= {goal * 1000:.0f} ms: {'met' if max(v) <= goal else 'NOT met'}"
        print(f"   {kind:15s} {line}  missed {d['miss'].get(kind, 0)}{ok}")
    print(f"   extra (false) events in these traces: {d['extra']}")

    total = hours * seeds
    print(f"2. false events in {seeds} x {hours:g} h of hydrodynamic noise at 200 Hz")
    runs = []
    for k in range(seeds):
        runs.append(false_per_hour(hours, seed=1 + 10 * k))
        if k:
            runs[-1].pop("data")  # only the first hour is kept for the throughput part
    fp = runs[0]
    n_empty = sum(r["empty"] for r in runs)
    n_locked = sum(r["locked"] for r in runs)
    true_ok = all(r["locked_true"] == ["contact", "settled"] for r in runs)
    print(f"   empty platform: {n_empty} false events in {total:g} h ({n_empty / total:g} / h)")
    print(
        f"   locked vehicle: {n_locked} false events in {total:g} h ({n_locked / total:g} / h); "
        f"contact and settled seen in every run: {true_ok}"
    )

    print(f"3. throughput on {fp['samples']} samples (x4 channels)")
    empty, locked = fp["data"]
    # interleaved, best of each: the shared machine's load moves between measurements
    base = whole = whole_locked = 0.0
    for _ in range(2 if quick else 4):
        base = max(base, baseline_rate(empty, repeat=1))
        whole = max(whole, throughput(empty, repeat=1))
        whole_locked = max(whole_locked, throughput(locked, repeat=1))
    short = traces.Trace(empty.t[: 200 * 120], empty.forces[: 200 * 120])
    small = throughput(short, batch=10, repeat=1)
    print(f"   plain numpy pass      {base / 1e6:7.2f} M samples/s (baseline)")
    print(f"   feed, one batch       {whole / 1e6:7.2f} M samples/s  ratio {whole / base:.3f}")
    print(
        f"   feed, locked vehicle  {whole_locked / 1e6:7.2f} M samples/s  "
        f"ratio {whole_locked / base:.3f}"
    )
    print(f"   feed, 10-sample calls {small / 1e3:7.1f} k samples/s  (200 Hz needs 0.2 k)")
    print(f"   goal >= 1 M samples/s: {'met' if min(whole, whole_locked) >= 1e6 else 'NOT met'}")

    n_rob = 10 if quick else 50
    print(f"4. robustness: traces ({n_rob} per variant) giving exactly the full cycle")
    for name, frac in robustness(n_rob).items():
        print(f"   {name:20s} {frac * 100:5.0f} %")


if __name__ == "__main__":
    main()
