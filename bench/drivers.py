"""Drivers benchmark: the serial line protocol, command round trips, liveliness loss, station.

Printed, all measured in the same run (the machine is shared, so ratios mean more than times):

1. parsing ``$P`` pressure sentences (frame + checksum + fields) against ``json.loads`` of the
   same sample as JSON: lines per second and the ratio. Goal: the parser is never the limit of a
   200 Hz stream (>= 100x headroom).
2. command round trip host -> ESP32 emulator -> host on a pty (``$S`` and its ``$A``), p50/p99,
   beside a raw write/read echo of the same bytes on a pty: what the protocol and the two
   threads add. Goal: p99 < 10 ms (a clamp stop reaches the firmware within one status period).
3. liveliness loss: a ``cormorant driver esp32`` process killed with SIGKILL, time until an
   ``AliveWatcher`` in this process reports both tokens gone. Goal: <= 1 s (the issue's bound).
4. the simulated station on a virtual clock: simulated seconds per wall second with every twin,
   and without the stereo twin (rendering is the cost). Goal: >= 1 (real time) without stereo.

Run: ``python -m bench drivers`` (``--quick`` for a short run).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.session import Bus
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import BusConfig, Settings
from cormorant.drivers.esp32 import Esp32Link, PressureLine, decode_device, encode_pressure
from cormorant.drivers.esp32_emulator import Esp32Emulator, open_pty
from cormorant.drivers.lineproto import LineParser

try:
    from bench._util import free_port
except ImportError:  # run as a script: python bench/<name>.py
    from _util import free_port


def bench_parse(n: int) -> dict[str, float]:
    lines = [
        encode_pressure(PressureLine(i, i * 5, (1.234 + i % 7, 2.5, 3.75, 0.001 * i)))
        for i in range(n)
    ]
    stream = b"".join(lines)
    jsons = [
        json.dumps({"stamp": i * 0.005, "forces_n": [1.234, 2.5, 3.75, 0.001 * i], "seq": i})
        for i in range(n)
    ]
    parser = LineParser()
    t0 = time.perf_counter()
    out = [decode_device(s) for s in parser.feed(stream)]
    t_ours = time.perf_counter() - t0
    assert len(out) == n and parser.rejected_total == 0
    t0 = time.perf_counter()
    for j in jsons:
        json.loads(j)
    t_json = time.perf_counter() - t0
    return {"ours_lps": n / t_ours, "json_lps": n / t_json}


def bench_round_trip(n: int) -> dict[str, list[float]]:
    emu, path = Esp32Emulator.on_pty()
    emu.start()
    link = Esp32Link(path, 921600, WallClock())
    ours = []
    try:
        time.sleep(0.2)
        for _ in range(n):
            t0 = time.perf_counter()
            ack = link.request("S", timeout_s=1.0)
            ours.append(time.perf_counter() - t0)
            assert ack.ok
    finally:
        link.close()
        emu.close()
    # raw: the same bytes echoed by a thread through a pty, no protocol
    master, slave, _ = open_pty()
    os.set_blocking(master, True)
    stop = threading.Event()

    def echo() -> None:
        while not stop.is_set():
            r, _, _ = select.select([master], [], [], 0.05)
            if r:
                os.write(master, os.read(master, 4096))

    th = threading.Thread(target=echo, daemon=True)
    th.start()
    raw = []
    msg = b"$S,1*3E\n"
    for _ in range(n):
        t0 = time.perf_counter()
        os.write(slave, msg)
        got = b""
        while not got.endswith(b"\n"):
            got += os.read(slave, 64)
        raw.append(time.perf_counter() - t0)
    stop.set()
    th.join()
    os.close(master)
    os.close(slave)
    return {"ours": ours, "raw": raw}


def bench_liveliness(repeats: int) -> list[float]:
    cli = str(Path(sys.executable).with_name("cormorant"))
    out = []
    for _ in range(repeats):
        port = free_port()
        emu, path = Esp32Emulator.on_pty()
        emu.start()
        bus = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), dock="bench")
        lost: dict[str, float] = {}

        def on_change(d: str, alive: bool, lost: dict[str, float] = lost) -> None:
            if not alive:
                lost.setdefault(d, time.monotonic())

        watcher = AliveWatcher(bus, on_change=on_change)
        proc = subprocess.Popen(
            [cli, "driver", "esp32", "--hardware", "--port", path, "--dock", "bench"]
            + ["-e", f"tcp/127.0.0.1:{port}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            end = time.monotonic() + 30
            while not (watcher.is_alive("pressure") and watcher.is_alive("clamp")):
                if time.monotonic() > end:
                    raise RuntimeError("driver did not come up")
                time.sleep(0.01)
            time.sleep(0.3)
            killed = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            end = time.monotonic() + 5
            while not ("pressure" in lost and "clamp" in lost) and time.monotonic() < end:
                time.sleep(0.002)
            out.append(max(lost.get("pressure", end), lost.get("clamp", end)) - killed)
        finally:
            proc.kill()
            proc.wait()
            bus.close()
            emu.close()
    return out


def bench_station(sim_s: float, devices: tuple[str, ...]) -> float:
    from cormorant.drivers.station import SimStation

    port = free_port()
    bus = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    s = Settings()
    s.sim.scenario = "uaav-nominal"
    station = SimStation(bus, s, VirtualClock(0.0), devices=devices)
    try:
        station.start()
        t0 = time.perf_counter()
        station.run_for(sim_s)
        wall = time.perf_counter() - t0
    finally:
        station.close()
        bus.close()
    return sim_s / wall


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    p = bench_parse(5000 if quick else 50000)
    print("line protocol: $P sentences parsed (frame, checksum, fields) vs json.loads")
    print(f"  ours {p['ours_lps']:>10.0f} lines/s   json {p['json_lps']:>10.0f} lines/s")
    print(
        f"  ratio ours/json {p['ours_lps'] / p['json_lps']:.2f}; headroom over 200 Hz "
        f"{p['ours_lps'] / 200:.0f}x (goal >= 100x)"
    )
    rt = bench_round_trip(100 if quick else 500)
    print("command round trip on a pty ($S -> $A), ms")
    for k in ("raw", "ours"):
        print(f"  {k:<5} p50 {_pct(rt[k], 50) * 1e3:7.3f}   p99 {_pct(rt[k], 99) * 1e3:7.3f}")
    print(f"  ratio p50 {_pct(rt['ours'], 50) / _pct(rt['raw'], 50):.2f}  (goal: ours p99 < 10 ms)")
    lv = bench_liveliness(1 if quick else 3)
    print(
        "liveliness loss after SIGKILL of `cormorant driver esp32`: "
        + ", ".join(f"{x * 1e3:.0f} ms" for x in lv)
        + f"  (max {max(lv) * 1e3:.0f} ms, goal <= 1000 ms)"
    )
    all_twins = bench_station(1.0 if quick else 3.0, ("stereo", "pressure", "clamp", "nav"))
    no_stereo = bench_station(2.0 if quick else 10.0, ("pressure", "clamp", "nav"))
    print("simulated station on a virtual clock (uaav-nominal), simulated s per wall s")
    print(f"  every twin incl. stereo at 30 Hz  {all_twins:6.2f}")
    print(f"  without the stereo twin           {no_stereo:6.2f}  (goal >= 1)")


if __name__ == "__main__":
    main()
