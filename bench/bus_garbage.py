"""The streams' rates while garbage comes on every key the station subscribes to.

``python -m bench bus_garbage [--quick]`` starts ``cormorant demo`` (one process per node), then
measures at an outside client the pressure stream's rate and its longest silence, first for a
window with nothing else on the bus (the baseline), then for a window of the same length during
which malformed, oversized and wrong-schema payloads (drawn by the strategies of
``tests/garbage.py``, each one the key's codec rejects) are published back to back on every key
some node's bus report says it subscribes to. The goal (issue: the bus under garbage): pressure
at least 190 Hz, no silence over 0.2 s, beside the baseline measured in the same run.
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

PREFIX = "cormorant/dock1/"


def window(arrivals: list[float], lock: threading.Lock, t0: float, t1: float) -> dict[str, float]:
    with lock:
        ts = [t for t in arrivals if t0 <= t <= t1]
    gaps = [b - a for a, b in zip([t0, *ts], [*ts, t1], strict=True)]
    return {"hz": len(ts) / (t1 - t0), "silence_s": max(gaps), "n": len(ts)}


def main(argv: list[str] | None = None) -> None:
    import zenoh
    from cormorant.bus.report import BusReports
    from cormorant.bus.session import Bus
    from cormorant.config import BusConfig
    from cormorant.msgs.types import PressureSample

    from bench._station import demo_station
    from tests.garbage import QUERY_KEYS, draw

    argv = sys.argv[1:] if argv is None else argv
    span = 8.0 if "--quick" in argv else 30.0
    with tempfile.TemporaryDirectory(prefix="cormorant-garbage-") as tmp:
        with demo_station(Path(tmp)) as st:
            bus = Bus(BusConfig(connect=[st.endpoint]), dock="dock1")
            reports = BusReports(bus)
            lock = threading.Lock()
            arrivals: list[float] = []

            def on_pressure(_m: PressureSample) -> None:
                with lock:
                    arrivals.append(time.monotonic())

            bus.subscribe("sensor/pressure", PressureSample, on_pressure)
            try:
                end = time.monotonic() + 60
                while len(reports.subscriptions()) < 7 and time.monotonic() < end:
                    time.sleep(0.5)
                keys = sorted(
                    {
                        k
                        for subs in reports.subscriptions().values()
                        for k in subs
                        if "*" not in k and k.startswith(PREFIX)
                    }
                )
                garbage = draw(keys, 400, PREFIX)
                time.sleep(5.0)  # the streams settled since the client joined
                t0 = time.monotonic()
                time.sleep(span)
                base = window(arrivals, lock, t0, time.monotonic())
                pubs = {
                    k: bus.session.declare_publisher(
                        k, congestion_control=zenoh.CongestionControl.BLOCK
                    )
                    for k in keys
                    if k[len(PREFIX) :] not in QUERY_KEYS
                }
                sent = 0
                t1 = time.monotonic()
                while time.monotonic() - t1 < span:
                    key, payload = garbage[sent % len(garbage)]
                    if key[len(PREFIX) :] in QUERY_KEYS:
                        list(bus.session.get(key, payload=payload, timeout=2.0))
                    else:
                        pubs[key].put(payload)
                    sent += 1
                    time.sleep(0.002)
                t2 = time.monotonic()
                under = window(arrivals, lock, t1, t2)
                for p in pubs.values():
                    p.undeclare()
                time.sleep(3.0)
                counted = sum(r["count"] for r in reports.by_key().values())
            finally:
                reports.close()
                bus.close()
    print(
        f"garbage on {len(keys)} keys: {sent} payloads in {t2 - t1:.0f} s "
        f"({sent / (t2 - t1):.0f}/s); rejections counted over the station: {counted}"
    )
    print(f"{'window':<16} {'pressure Hz':>12} {'longest silence s':>18} {'n':>7}")
    for name, w in (("baseline", base), ("under garbage", under)):
        print(f"{name:<16} {w['hz']:>12.1f} {w['silence_s']:>18.3f} {w['n']:>7}")
    print(
        f"{'ratio':<16} {under['hz'] / base['hz']:>12.2f} "
        f"{under['silence_s'] / base['silence_s']:>18.2f}   (goal: >= 190 Hz, <= 0.2 s)"
    )


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
