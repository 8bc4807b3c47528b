"""Bus and recorder benchmark: what our codecs cost over raw Zenoh, and the recorder's headroom.

Printed, all measured in the same run (the machine is shared, so only ratios mean much):

1. latency publisher -> subscriber, p50/p99, one message in flight at a time, two Zenoh peers in
   one process on loopback TCP:
   - a ``PressureSample`` through ``Bus.publish`` (pydantic -> JSON) and ``Bus.subscribe``
     (JSON -> validated model), beside a raw ``put`` of the same bytes to a raw subscriber;
   - a 640x480 ``bgr8`` stereo pair through ``encode_stereo``/``publish_bytes`` and
     ``subscribe_stereo`` (decoded to two numpy images), beside a raw ``put`` of as many bytes.
   Goal: our codecs add <= 50 % (ratio <= 1.5).
2. the recorder's sustained rate against the demo's data rate, one "demo second" being
   30 stereo pairs (640x480 bgr8), 200 pressure, 20 nav, 50 clamp status, 30 sim truth,
   30 gear results, 50 tactile results, 30 thruster commands and 1 state message:
   - writer alone (decimation to ``image_rate_hz``, JPEG, JSON channels, MCAP zstd chunks) fed
     in memory as fast as it goes;
   - end to end: a publisher peer sends demo seconds back to back over Zenoh to a
     :class:`RecorderNode` in a trial; demo seconds recorded per wall second, and drops.
   Goal: >= 5x headroom.

Run: ``python -m bench bus`` (``--quick`` for a short run).
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import zenoh
from cormorant.bus.codec import encode
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import BusConfig, RecordConfig, Settings
from cormorant.msgs.stereo import StereoPair, encode_stereo
from cormorant.msgs.types import (
    ClampStatus,
    Event,
    GearResult,
    NavPose,
    PressureSample,
    SimTruth,
    StateMsg,
    TactileResult,
    ThrusterCmd,
)
from cormorant.record.images import Decimator
from cormorant.record.index import TrialIndex
from cormorant.record.mcap_writer import McapLog
from cormorant.record.recorder import RecorderNode

try:
    from bench._util import free_port, pct
except ImportError:  # run as a script: python bench/<name>.py
    from _util import free_port, pct


def _scene(seed: int) -> np.ndarray:
    """A 640x480 image with the texture of a sim frame (gradient, shapes, sensor noise)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:480, 0:640]
    img = np.stack([(x * 0.3 + 40), (y * 0.3 + 60), (x + y) * 0.15 + 80], axis=-1)
    img = img.astype(np.float32)
    for _ in range(6):
        c = (int(rng.integers(50, 590)), int(rng.integers(50, 430)))
        cv2.circle(img, c, int(rng.integers(10, 60)), rng.integers(0, 255, 3).tolist(), -1)
    # seabed-like texture (blurred noise, a few pixels across) and sensor noise, so the JPEG
    # sizes are those of a camera frame rather than of a flat test card
    tex = cv2.GaussianBlur(rng.normal(0, 40, (480, 640)).astype(np.float32), (0, 0), 2.0)
    img += tex[..., None] + rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


# -- 1. latency ---------------------------------------------------------------------------------


class _Ping:
    """Send one message, wait for its arrival, repeat; arrival times come from the callback."""

    def __init__(self) -> None:
        self.ev = threading.Event()
        self.t1 = 0.0

    def hit(self, *_: object) -> None:
        self.t1 = time.perf_counter()
        self.ev.set()

    def once(self, send) -> float | None:  # type: ignore[no-untyped-def]
        self.ev.clear()
        t0 = time.perf_counter()
        send()
        if not self.ev.wait(2.0):
            return None
        return self.t1 - t0


def _interleaved(n: int, sides, res: dict[str, list[float]]) -> int:  # type: ignore[no-untyped-def]
    """``n`` round trips of each (name, ping, send) side, alternating which goes first; the
    round-trip times go to ``res[name]``. Returns how many were lost."""
    lost = 0
    for i in range(n):
        for name, ping, send in sides[:: 1 if i % 2 else -1]:
            dt = ping.once(send)
            if dt is None:
                lost += 1
            else:
                res[name].append(dt)
    return lost


def bench_latency(n_small: int, n_stereo: int) -> dict[str, dict[str, float]]:
    port = free_port()
    a = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    b = Bus(BusConfig(connect=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    try:
        ours_p, raw_p, ours_s, raw_s = _Ping(), _Ping(), _Ping(), _Ping()
        b.subscribe("sensor/pressure", PressureSample, ours_p.hit)
        b.subscribe_stereo(ours_s.hit)
        raw_key_p, raw_key_s = "raw/bench/pressure", "raw/bench/stereo"
        b.session.declare_subscriber(raw_key_p, lambda s: raw_p.hit(s.payload.to_bytes()))
        b.session.declare_subscriber(raw_key_s, lambda s: raw_s.hit(s.payload.to_bytes()))
        pub_p = a.session.declare_publisher(raw_key_p, encoding=zenoh.Encoding.APPLICATION_JSON)
        pub_s = a.session.declare_publisher(raw_key_s)
        time.sleep(0.5)

        msg = PressureSample(stamp=time.time(), forces_n=(1.25, 2.5, 3.75, 4.0), seq=123456)
        small = encode(msg)
        img_l, img_r = _scene(1), _scene(2)
        pair = StereoPair(stamp=time.time(), left=img_l, right=img_r, seq=7)
        big = encode_stereo(pair)

        def ours_pressure() -> None:
            a.publish("sensor/pressure", msg)

        def ours_stereo() -> None:
            a.publish_stereo(pair)

        res: dict[str, list[float]] = {"ours_p": [], "raw_p": [], "ours_s": [], "raw_s": []}
        lost = 0
        # warm-up, then interleave the two sides in small blocks so both see the same noise
        for _ in range(50):
            ours_p.once(ours_pressure), raw_p.once(lambda: pub_p.put(small))
        for _ in range(5):
            ours_s.once(ours_stereo), raw_s.once(lambda: pub_s.put(big))
        lost += _interleaved(
            n_small,
            (("ours_p", ours_p, ours_pressure), ("raw_p", raw_p, lambda: pub_p.put(small))),
            res,
        )
        lost += _interleaved(
            n_stereo,
            (("ours_s", ours_s, ours_stereo), ("raw_s", raw_s, lambda: pub_s.put(big))),
            res,
        )
        out = {}
        for k, v in res.items():
            out[k] = {"p50": pct(v, 0.5), "p99": pct(v, 0.99), "n": len(v)}
        out["meta"] = {"small_bytes": len(small), "stereo_bytes": len(big), "lost": lost}
        return out
    finally:
        b.close()
        a.close()


# -- 2. recorder --------------------------------------------------------------------------------


def demo_second(k: int, t0: float, pairs: list[bytes]) -> list[tuple[str, bytes, float]]:
    """One second of the demo's bus traffic as (suffix, payload, offset s), in time order."""
    items: list[tuple[str, bytes, float]] = []
    base = t0 + k

    def add(rate: int, suffix: str, make) -> None:  # type: ignore[no-untyped-def]
        for i in range(rate):
            t = base + i / rate
            items.append((suffix, make(t, i), t))

    # distinct images for the frames a 5 Hz log keeps, so zstd cannot fold repeated JPEGs
    add(30, "sensor/stereo", lambda t, i: pairs[(k * 5 + i // 6) % len(pairs)])
    add(
        200,
        "sensor/pressure",
        lambda t, i: encode(PressureSample(stamp=t, forces_n=(1.0, 1.1, 0.9, 1.2), seq=i)),
    )
    add(
        20,
        "sensor/nav",
        lambda t, i: encode(NavPose(stamp=t, position_m=(1.0, 2.0, -3.0), yaw_rad=0.1)),
    )
    add(
        50,
        "actuator/clamp/status",
        lambda t, i: encode(ClampStatus(stamp=t, gap_m=0.3, load_n=2.0, moving=True)),
    )
    add(
        30,
        "sim/truth",
        lambda t, i: encode(
            SimTruth(
                stamp=t,
                scenario="uaav-nominal",
                profile="uaav",
                gear_center_m=(0.01, 0.02, 0.5),
                gear_direction=(0.0, 1.0, 0.0),
                vehicle_position_m=(0.0, 0.0, 1.0),
            )
        ),
    )
    add(
        30,
        "perception/gear",
        lambda t, i: encode(
            GearResult(
                stamp=t,
                detected=True,
                center_m=(0.01, 0.02, 0.5),
                direction=(0.0, 1.0, 0.0),
                spacing_m=0.2,
                points=5000,
                fit_rmse_m=0.002,
                ms=40.0,
            )
        ),
    )
    add(
        50,
        "perception/tactile",
        lambda t, i: encode(TactileResult(stamp=t, state="stable", total_n=10.0, baseline_n=1.0)),
    )
    add(30, "actuator/thrusters/cmd", lambda t, i: encode(ThrusterCmd(stamp=t, surge_mps=0.1)))
    add(
        1,
        "state",
        lambda t, i: encode(
            StateMsg(stamp=t, profile="uaav", active=["root", "servo"], leaf="servo", since=t)
        ),
    )
    items.sort(key=lambda x: x[2])
    return items


def _pairs(n: int) -> list[bytes]:
    return [
        encode_stereo(StereoPair(stamp=0.0, left=_scene(10 + i), right=_scene(20 + i), seq=i))
        for i in range(n)
    ]


def bench_writer(seconds: int, pairs: list[bytes], cfg: RecordConfig) -> dict[str, float]:
    """The writer thread's work alone: demo seconds written per wall second."""
    traffic = [demo_second(k, 1000.0, pairs) for k in range(seconds)]
    bus_bytes = sum(len(p) for sec in traffic for _, p, _ in sec)
    n_in = sum(len(sec) for sec in traffic)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "w.mcap"
        mlog = McapLog(
            path,
            jpeg_quality=cfg.jpeg_quality,
            compression=cfg.compression,
            chunk_size_bytes=cfg.chunk_size_bytes,
        )
        dec = Decimator(cfg.image_rate_hz)
        t0 = time.perf_counter()
        for sec in traffic:
            for suffix, payload, t in sec:
                if suffix == "sensor/stereo" and not dec.keep(t):
                    continue
                mlog.write(f"cormorant/bench/{suffix}", payload, t)
            mlog.maybe_flush()
        mlog.close()
        dt = time.perf_counter() - t0
        written = sum(mlog.counts.values())
        size = path.stat().st_size
    return {
        "demo_s": seconds,
        "wall_s": dt,
        "headroom": seconds / dt,
        "in_msgs_per_s": n_in / dt,
        "in_MB_per_s": bus_bytes / dt / 1e6,
        "written_msgs_per_s": written / dt,
        "file_MB_per_s": size / dt / 1e6,
        "file_MB_per_demo_s": size / seconds / 1e6,
        "bus_MB_per_demo_s": bus_bytes / seconds / 1e6,
        "msgs_per_demo_s": n_in / seconds,
    }


def bench_end_to_end(
    seconds: int, pairs: list[bytes], cfg: RecordConfig, speed: float | None = None
) -> dict[str, float]:
    """Publisher peer -> Zenoh -> RecorderNode: ``seconds`` of demo traffic sent at ``speed``
    times the demo rate (None: back to back, as fast as the publisher goes)."""
    port = free_port()
    a = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    b = Bus(BusConfig(connect=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    traffic = [demo_second(k, 1000.0, pairs) for k in range(seconds)]
    n_sent = sum(len(s) for s in traffic)
    with tempfile.TemporaryDirectory() as d:
        settings = Settings(dock="bench", record=cfg.model_copy(update={"directory": Path(d)}))
        rec = RecorderNode(b, settings, WallClock())
        rec.start()
        time.sleep(0.5)
        start = Event(stamp=1000.0, kind="trial", name="start", trial_id="bench")
        a.publish("event", start)
        t0 = time.perf_counter()
        for sec in traffic:
            for suffix, payload, t in sec:
                if speed:
                    due = t0 + (t - 1000.0) / speed
                    while (now := time.perf_counter()) < due:
                        time.sleep(min(due - now, 0.002))
                a.publish_bytes(suffix, payload)
        t_sent = time.perf_counter() - t0
        a.publish(
            "event", Event(stamp=1000.0 + seconds, kind="trial", name="end", trial_id="bench")
        )
        idx = TrialIndex(Path(d))
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            info = idx.get("bench")
            if info is not None and info.outcome != "recording":
                break
            time.sleep(0.01)
        dt = time.perf_counter() - t0
        sent_keys = {a.keys.key(suffix) for sec in traffic for suffix, _, _ in sec}
        # what was sent: the start and end events and the recorder's own status are not
        received = sum(n for k, n in rec.tap.received_per_key.items() if k in sent_keys)
        dropped = rec.tap.dropped_total
        rec.close()
        info = idx.get("bench")
    b.close()
    a.close()
    return {
        "speed": speed or 0.0,
        "demo_s": seconds,
        "wall_s": dt,
        "send_s": t_sent,
        "lag_s": dt - t_sent,
        "headroom": seconds / dt,
        "sent": n_sent,
        "received": received,
        "dropped": dropped,
        "msgs_per_s": received / dt,
        "bus_MB_per_s": sum(len(p) for s in traffic for _, p, _ in s) / dt / 1e6,
        "file_MB": (info.bytes if info else 0) / 1e6,
    }


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    cfg = RecordConfig()
    lat = bench_latency(300 if quick else 2000, 40 if quick else 300)
    meta = lat.pop("meta")
    print(
        f"latency publisher -> subscriber, loopback TCP, two peers in one process "
        f"(pressure {meta['small_bytes']} B, stereo {meta['stereo_bytes'] / 1e6:.2f} MB, "
        f"lost {meta['lost']})"
    )
    print(f"{'message':<10} {'path':<14} {'p50 ms':>8} {'p99 ms':>8} {'n':>6}")
    for kind, label in (("p", "pressure"), ("s", "stereo")):
        for side in ("raw", "ours"):
            r = lat[f"{side}_{kind}"]
            path = "raw zenoh" if side == "raw" else "our codecs"
            print(
                f"{label:<10} {path:<14} {r['p50'] * 1e3:>8.3f} {r['p99'] * 1e3:>8.3f} "
                f"{int(r['n']):>6}"
            )
        o, w = lat[f"ours_{kind}"], lat[f"raw_{kind}"]
        print(
            f"{label:<10} {'ratio':<14} {o['p50'] / w['p50']:>8.2f} {o['p99'] / w['p99']:>8.2f}"
            f"   (goal <= 1.50)"
        )

    pairs = _pairs(16)
    w = bench_writer(5 if quick else 20, pairs, cfg)
    print()
    print(
        f"demo data rate: {w['msgs_per_demo_s']:.0f} msgs/s, {w['bus_MB_per_demo_s']:.1f} MB/s on "
        f"the bus; logged {w['file_MB_per_demo_s']:.2f} MB per demo second "
        f"({w['file_MB_per_demo_s'] * 3600 / 1e3:.1f} GB per hour; images {cfg.image_rate_hz:g} Hz "
        f"JPEG q{cfg.jpeg_quality})"
    )
    print(
        f"recorder writer alone: {w['in_msgs_per_s']:.0f} msgs/s in ({w['in_MB_per_s']:.0f} MB/s), "
        f"{w['written_msgs_per_s']:.0f} msgs/s and {w['file_MB_per_s']:.1f} MB/s written; "
        f"headroom {w['headroom']:.1f}x the demo rate (goal >= 5x)"
    )
    print("recorder end to end: publisher peer -> Zenoh -> RecorderNode in a trial")
    print(
        f"{'sent at':<12} {'demo s':>6} {'wall s':>7} {'lag s':>6} {'msgs/s':>7} {'MB/s':>6} "
        f"{'received':>13} {'dropped':>7}  result"
    )
    n = 2 if quick else 6

    def verdict(e: dict[str, float]) -> str:
        if not e["speed"]:
            return f"headroom {e['headroom']:.1f}x (goal >= 5x)"
        kept = e["received"] == e["sent"] and e["dropped"] == 0 and e["lag_s"] < 0.5
        return f"kept up: {'yes' if kept else 'NO'}"

    for speed in (5.0, 10.0, None):
        e = bench_end_to_end(n if speed else 2 * n, pairs, cfg, speed)
        label = f"{speed:g}x demo" if speed else "flat out"
        print(
            f"{label:<12} {e['demo_s']:>6} {e['wall_s']:>7.2f} {e['lag_s']:>6.2f} "
            f"{e['msgs_per_s']:>7.0f} {e['bus_MB_per_s']:>6.0f} "
            f"{e['received']:>6}/{e['sent']:<6} {e['dropped']:>7} {verdict(e)}"
        )
    print("(received < sent: Zenoh's publisher dropped under congestion; dropped: the recorder's)")


if __name__ == "__main__":
    main()
