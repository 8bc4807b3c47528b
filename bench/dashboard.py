"""Dashboard under load: does watching the station slow the station?

One process holds what ``cormorant demo`` holds on one bus: the statechart service
(``ServiceNode``) and the door (``DashboardNode``, with the viser scene), fed by a load generator
on a second Zenoh peer (pressure 200 Hz, tactile 50 Hz, a 320x240 stereo pair at 30 Hz, gear
results at 30 Hz, clamp status at 50 Hz). The service's sensor-to-command latency is a tactile
``contact`` (gear already confirmed in the touchdown zone) published by the peer -> the service ->
the ``ClampCmd`` close received back by the peer, the same path as bench/service.py.

Two conditions, interleaved in blocks in the same run so that the machine's other load falls on
both alike: **without** any WebSocket client, and **with** 10 concurrent clients at full rate
(every pressure and tactile sample, 30 frames/s, results at 30 Hz, images at 10 Hz), which run in a
separate process as browsers would. Printed: p50/p99 of each, the p99 ratio (goal < 1.2), and
what the clients received (frames/s, MB/s, drops).

Run: ``python -m bench dashboard`` (``--quick`` for a short run).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.charts.node import ServiceNode, send_command
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import BusConfig, DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    GearResult,
    OperatorCommand,
    PressureSample,
    TactileEvent,
    TactileResult,
)

try:
    from bench._util import free_port, pct
except ImportError:  # run as a script: python bench/<name>.py
    from _util import free_port, pct


CLIENTS = 10
CLIENT_SCRIPT = textwrap.dedent(
    """
    import asyncio, json, sys, time
    import websockets

    async def one(url, stats, stop):
        async with websockets.connect(url, max_size=None) as ws:
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 1.0)
                except asyncio.TimeoutError:
                    continue
                stats["frames"] += 1
                stats["bytes"] += len(msg)

    async def main(url, n):
        stop = asyncio.Event()
        stats = [{"frames": 0, "bytes": 0} for _ in range(n)]
        tasks = [asyncio.create_task(one(url, s, stop)) for s in stats]
        print("ready", flush=True)
        t0 = time.monotonic()
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)  # until EOF
        seconds = time.monotonic() - t0
        stop.set()
        done = await asyncio.gather(*tasks, return_exceptions=True)
        errors = [repr(d) for d in done if isinstance(d, BaseException)]
        print(json.dumps({"stats": stats, "errors": errors, "seconds": seconds}), flush=True)

    asyncio.run(main(sys.argv[1], int(sys.argv[2])))
    """
)


class Load:
    """The station's sensor traffic, from the peer."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.stop = threading.Event()
        rng = np.random.default_rng(1)
        img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
        self.pair = StereoPair(stamp=0.0, left=img, right=img)
        self.threads = [
            threading.Thread(target=self._fast, daemon=True),
            threading.Thread(target=self._frames, daemon=True),
        ]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def _fast(self) -> None:  # 200 Hz pressure, 50 Hz tactile and clamp status
        i = 0
        nxt = time.perf_counter()
        while not self.stop.is_set():
            now = time.time()
            self.bus.publish(
                K.PRESSURE, PressureSample(stamp=now, forces_n=(2.2, 2.3, 2.1, 2.4), seq=i)
            )
            if i % 4 == 0:
                self.bus.publish(
                    K.TACTILE,
                    TactileResult(stamp=now, state="stable", total_n=9.0, baseline_n=9.0),
                )
                self.bus.publish(K.CLAMP_STATUS, ClampStatus(stamp=now, gap_m=0.2, load_n=0.0))
            i += 1
            nxt += 0.005
            time.sleep(max(0.0, nxt - time.perf_counter()))

    def _frames(self) -> None:  # 30 Hz stereo and gear results
        i = 0
        nxt = time.perf_counter()
        while not self.stop.is_set():
            self.pair.stamp = time.time()
            self.pair.seq = i
            self.bus.publish_stereo(self.pair)
            self.bus.publish(
                K.GEAR,
                GearResult(
                    stamp=time.time(), detected=False, points=0, rejected="bench: not a gear"
                ),
            )
            i += 1
            nxt += 1 / 30
            time.sleep(max(0.0, nxt - time.perf_counter()))

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join()


class Probe:
    """Measures contact -> clamp close through the service, from the peer."""

    def __init__(self, peer: Bus, node: ServiceNode, clk: VirtualClock) -> None:
        self.peer, self.node, self.clk = peer, node, clk
        self.got = threading.Event()
        self.arrived = 0.0
        peer.subscribe(K.CLAMP_CMD, ClampCmd, self._on_clamp)
        self.gear = GearResult(
            stamp=0.0,
            detected=True,
            in_touchdown_zone=True,
            feasible=True,
            spacing_m=0.12,
            target_gap_m=0.13,
        )
        self.contact = TactileResult(
            stamp=0.0, state="contact", total_n=9.0, events=[TactileEvent(t=0.0, type="contact")]
        )

    def _on_clamp(self, cmd: ClampCmd) -> None:
        if cmd.action == "close":
            self.arrived = time.perf_counter()
            self.got.set()

    def once(self) -> float | None:
        b, clk = self.peer, self.clk
        send_command(b, OperatorCommand(stamp=clk.now(), command="estop"))
        send_command(b, OperatorCommand(stamp=clk.now(), command="reset"))
        clk.advance(0.01)
        for _ in range(200):
            b.publish(K.GEAR, self.gear)
            time.sleep(0.002)
            if self.node.service.leaf == "touchdown":
                break
        else:
            return None
        time.sleep(0.005)
        self.got.clear()
        t0 = time.perf_counter()
        b.publish(K.TACTILE, self.contact)
        if not self.got.wait(2.0):
            return None
        return (self.arrived - t0) * 1000.0


def _probe_block(probe: Probe, block: int, into: list[float], cpu: list[float]) -> int:
    """``block`` probes into ``into``; adds (process CPU, wall) seconds to ``cpu``; lost count."""
    lost = 0
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(block):
        v = probe.once()
        if v is None:
            lost += 1
        else:
            into.append(v)
    cpu[0] += time.process_time() - c0
    cpu[1] += time.perf_counter() - w0
    return lost


def run(samples: int, block: int) -> dict[str, Any]:
    zport = free_port()
    settings = Settings(
        dock="bench",
        dashboard=DashboardConfig(
            port=free_port(),
            viser_port=free_port(),
            pressure_hz=200.0,
            live_tick_hz=30.0,
            result_hz=30.0,
            image_hz=10.0,
        ),
        record=RecordConfig(directory=Path(tempfile.mkdtemp(prefix="cormorant-bench-"))),
    )
    a = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{zport}"]), dock="bench")
    b = Bus(BusConfig(connect=[f"tcp/127.0.0.1:{zport}"]), dock="bench")
    clk = VirtualClock(1000.0)
    svc = ServiceNode(a, settings, clk, profile="uaav").start()
    door = DashboardNode(a, settings, WallClock())
    door.start()
    load = Load(b)
    load.start()
    probe = Probe(b, svc, clk)
    time.sleep(1.0)
    for _ in range(5):  # warm up
        probe.once()
    without: list[float] = []
    with_: list[float] = []
    url = door.url.replace("http://", "ws://") + "/api/live"
    client_runs: list[dict[str, Any]] = []
    lost = 0
    cpu = {"without": [0.0, 0.0], "with": [0.0, 0.0]}  # process CPU seconds, wall seconds
    while len(without) < samples or len(with_) < samples:
        lost += _probe_block(probe, block, without, cpu["without"])
        proc = subprocess.Popen(
            [sys.executable, "-c", CLIENT_SCRIPT, url, str(CLIENTS)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout is not None
        proc.stdout.readline()  # "ready"
        time.sleep(0.5)  # all connected and streaming (late-joiner bursts are over)
        lost += _probe_block(probe, block, with_, cpu["with"])
        out, _ = proc.communicate(input="", timeout=30)
        client_runs.append(json.loads(out.strip().splitlines()[-1]))
    dropped = door.app.state.dropped_clients
    load.close()
    door.close()
    svc.close()
    b.close()
    a.close()
    return {
        "without": without,
        "with": with_,
        "clients": client_runs,
        "dropped": dropped,
        "lost": lost,
        "cpu": {k: v[0] / v[1] for k, v in cpu.items()},
    }


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    r = run(samples=40 if quick else 200, block=10 if quick else 20)
    wo, wi = r["without"], r["with"]
    p50a, p99a = pct(wo, 0.5), pct(wo, 0.99)
    p50b, p99b = pct(wi, 0.5), pct(wi, 0.99)
    frames = sum(s["frames"] for c in r["clients"] for s in c["stats"])
    nbytes = sum(s["bytes"] for c in r["clients"] for s in c["stats"])
    secs = sum(c["seconds"] for c in r["clients"])
    errors = [e for c in r["clients"] for e in c["errors"]]
    print(f"dashboard under load: {CLIENTS} WebSocket clients at full rate (separate process)")
    print(f"   machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"   tactile contact -> service -> clamp close, {len(wo)} / {len(wi)} samples")
    p95a, p95b = pct(wo, 0.95), pct(wi, 0.95)
    print(f"   without clients  p50 {p50a:7.3f} ms  p95 {p95a:7.3f} ms  p99 {p99a:7.3f} ms")
    print(f"   with {CLIENTS} clients  p50 {p50b:7.3f} ms  p95 {p95b:7.3f} ms  p99 {p99b:7.3f} ms")
    print(
        f"   ratio with/without  p50 {p50b / p50a:5.2f}  p95 {p95b / p95a:5.2f}  "
        f"p99 {p99b / p99a:5.2f}  "
        f"(goal p99 < 1.20: {'met' if p99b / p99a < 1.2 else 'NOT met'})"
    )
    print(
        f"   CPU of the station process (service + door + load + probe): without "
        f"{r['cpu']['without'] * 100:4.0f} %, with {r['cpu']['with'] * 100:4.0f} % of one core"
    )
    print(
        f"   clients received {frames / secs / CLIENTS:6.1f} frames/s and "
        f"{nbytes / secs / CLIENTS / 1e6:5.2f} MB/s each; dropped {r['dropped']}, "
        f"client errors {len(errors)}, probes lost {r['lost']}"
    )


if __name__ == "__main__":
    main()
