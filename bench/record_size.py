"""Bytes per trial hour of a trial file, and how fast it exports (ROS 2 and CSV).

The traffic is the demo's (``bench/bus.py``'s "demo second": 30 Hz stereo 640x480, 200 Hz
pressure, 20 Hz nav, 50 Hz clamp status, 30 Hz gear results, ...) plus what a landing adds: the
gear cloud at 5 Hz (2 000 points, as ``gear.cloud_max_points``), gear results placed on the
platform, and an event a second. It is deterministic (seeded), so the sizes are exact figures;
the file is written by the recorder's writer (:class:`McapLog`) in memory of this process.

Printed: bytes per demo second and per hour with the ``foxglove.*`` channels off
(``record.foxglove: false``) and on, their ratio (goal <= 1.15), then the export of the file with
the channels on, as demo seconds exported per wall second and against reading the file alone
(the same run, so the ratio holds on a shared machine).

Run: ``python -m bench record_size`` (``--seconds N``, default 60; ``--quick``: 5). To compare
with another checkout, run it with ``PYTHONPATH=<checkout>/service``: a writer without the
Foxglove view is measured once, as "off".
"""

from __future__ import annotations

import inspect
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from cormorant.bus.codec import encode
from cormorant.config import RecordConfig, Settings
from cormorant.msgs.types import Event, GearResult, PointCloud
from cormorant.record.images import Decimator
from cormorant.record.mcap_writer import McapLog

try:
    from bench.bus import _pairs, demo_second
except ImportError:  # run as a script: python bench/<name>.py
    from bus import _pairs, demo_second  # type: ignore[no-redef]

DOCK = "bench"


def landing_second(k: int, t0: float, rng: np.random.Generator) -> list[tuple[str, bytes, float]]:
    """What a landing adds to a demo second: the cloud, placed gear results, an event."""
    items: list[tuple[str, bytes, float]] = []
    base = t0 + k
    for i in range(5):
        t = base + i / 5 + 0.01
        # two skids: points on two cylinders 0.12 m apart, 0.45 m in front of the camera
        n = 2000
        side = np.where(np.arange(n) % 2 == 0, -0.06, 0.06)
        ang = rng.uniform(0, 2 * math.pi, n)
        along = rng.uniform(-0.15, 0.15, n)
        pts = np.stack(
            [
                side + 0.006 * np.cos(ang),
                along,
                0.45 + 0.006 * np.sin(ang) + rng.normal(0, 1e-3, n),
            ],
            axis=1,
        )
        cloud = PointCloud(stamp=t, points_m=[tuple(map(float, p)) for p in pts])
        items.append(("perception/gear/cloud", encode(cloud), t))
    for i in range(10):
        t = base + i / 10 + 0.02
        g = GearResult(
            stamp=t,
            detected=True,
            center_m=(0.01 + 0.001 * i, 0.02, 0.45 - 0.001 * k),
            direction=(0.0, 1.0, 0.0),
            spacing_m=0.12,
            points=1800 + i,
            fit_rmse_m=0.002,
            center_platform_m=(0.01, 0.0, 0.04),
            yaw_platform_rad=0.05,
            feasible=True,
            phi_m=-0.02,
            theta_max_rad=0.3,
            in_touchdown_zone=True,
        )
        items.append(("perception/gear", encode(g), t))
    ev = Event(stamp=base + 0.5, kind="transition", name="tick", source="a", target="b")
    items.append(("event", encode(ev), base + 0.5))
    return items


def traffic(seconds: int) -> list[list[tuple[str, bytes, float]]]:
    pairs = _pairs(16)
    rng = np.random.default_rng(7)
    out = []
    for k in range(seconds):
        sec = demo_second(k, 1000.0, pairs) + landing_second(k, 1000.0, rng)
        sec.sort(key=lambda x: x[2])
        out.append(sec)
    return out


def write(path: Path, seconds_of: list[list[tuple[str, bytes, float]]], foxglove: bool) -> float:
    """Write the traffic as the recorder does; returns wall seconds."""
    cfg = RecordConfig()
    kwargs = {}
    if foxglove:
        from cormorant.foxglove.view import FoxgloveView
        from cormorant.sim.scenarios import load_scenario
        from cormorant.sim.uaav import camera_calibration

        settings = Settings(dock=DOCK)
        cal = camera_calibration(load_scenario("uaav-nominal"))  # the camera's twin's
        source = cal.source
        kwargs["view"] = FoxgloveView(settings, cal, "uaav", cfg.image_rate_hz, source)
    mlog = McapLog(
        path,
        jpeg_quality=cfg.jpeg_quality,
        compression=cfg.compression,
        chunk_size_bytes=cfg.chunk_size_bytes,
        **kwargs,
    )
    if foxglove:
        mlog.begin(DOCK, 1000.0)
    dec = Decimator(cfg.image_rate_hz)
    t0 = time.perf_counter()
    for sec in seconds_of:
        for suffix, payload, t in sec:
            if suffix == "sensor/stereo" and not dec.keep(t):
                continue
            mlog.write(f"cormorant/{DOCK}/{suffix}", payload, t)
        mlog.maybe_flush()
    mlog.close()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    seconds = 5 if "--quick" in argv else 60
    if "--seconds" in argv:
        seconds = int(argv[argv.index("--seconds") + 1])
    has_view = "view" in inspect.signature(McapLog.__init__).parameters
    data = traffic(seconds)
    with tempfile.TemporaryDirectory() as d:
        off = Path(d) / "off.mcap"
        write(off, data, foxglove=False)
        per_s_off = off.stat().st_size / seconds
        print(f"demo traffic + landing, {seconds} demo seconds, written by McapLog")
        print(
            f"foxglove channels off: {per_s_off / 1e6:.4f} MB/s = {per_s_off * 3600 / 1e9:.3f} GB/h"
        )
        if not has_view:
            print("(this checkout's writer has no foxglove view: 'off' is its layout)")
            return
        on = Path(d) / "on.mcap"
        write(on, data, foxglove=True)
        per_s_on = on.stat().st_size / seconds
        print(
            f"foxglove channels on:  {per_s_on / 1e6:.4f} MB/s = {per_s_on * 3600 / 1e9:.3f} GB/h"
        )
        print(f"ratio on / off: {per_s_on / per_s_off:.3f} (goal <= 1.15)")

        from cormorant.record.export_csv import export_csv
        from cormorant.record.export_ros2 import export_ros2
        from cormorant.record.reader import iter_messages

        t0 = time.perf_counter()
        n = sum(1 for _ in iter_messages(on))
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        export_ros2(on, Path(d) / "bag")
        ros_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        export_csv(on, Path(d) / "csv")
        csv_s = time.perf_counter() - t0
        print(f"read alone: {n} messages in {read_s:.2f} s ({seconds / read_s:.0f} demo s per s)")
        print(
            f"export ros2: {ros_s:.2f} s = {seconds / ros_s:.1f} demo s per s, "
            f"{ros_s / read_s:.1f}x the read; "
            f"one trial hour in {3600 * ros_s / seconds / 60:.1f} min"
        )
        print(
            f"export csv:  {csv_s:.2f} s = {seconds / csv_s:.1f} demo s per s, "
            f"{csv_s / read_s:.1f}x the read; "
            f"one trial hour in {3600 * csv_s / seconds / 60:.1f} min"
        )


if __name__ == "__main__":
    main()
