"""Dashboard under load: does watching the station slow the station?

The statechart service and the dashboard each run in their own process (``cormorant node
service``, ``cormorant node dashboard``), started with the station's router by the station's
supervisor (:class:`~cormorant.supervisor.station.StationSupervisor`, the plan of ``cormorant
demo`` restricted to those three), at their nice levels. The bench process is the rest of the
station on that bus: a load generator with the drivers' and perception's traffic (pressure 200 Hz,
tactile 50 Hz, a 320x240 stereo pair at 30 Hz, gear results at 30 Hz, clamp status at 50 Hz), a
recorder status each second that says the trial disk is nearly full (so the dashboard's alarm
board holds a raised, unacknowledged alarm all along), and the probe.

The probe measures the service's decision latency as a sensor sees it: a tactile ``contact``
published by the bench -> the service -> the ``ClampCmd`` close received back by the bench. Each
probe first takes the chart back to where a landing starts: e-stop (each raises the emergency
alarm, then clears it), a tactile ``detached`` (the last probe's contact is over), reset
(approach), then gear results in the touchdown zone (feasible, the jaws' sweep looked at and
clear) until the state on the bus says touchdown, and only then the contact.

Two conditions, interleaved in blocks in the same run so that the machine's other load falls on
both alike: **without** any client of the dashboard, and **with** 10 concurrent WebSocket clients
at full rate (every pressure and tactile sample, 30 frames/s, results at 30 Hz, images at 10 Hz)
and one replay: a recorded trial played at 1x as the page plays it (its timeline, then the moment
every 100 ms, with its own 3D scene session). The clients run in a separate process, as browsers
would. Printed: the decision latency's p50/p95/p99 in each and their ratios (goal p99 < 1.2); the
CPU of the dashboard's process and of the service's, from ``/proc/<pid>/stat`` (user + system
seconds per wall second), in each; what the clients received; probes lost, by why.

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
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.charts.node import send_command
from cormorant.config import BusConfig, DashboardConfig, RecordConfig, Settings
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    GearResult,
    OperatorCommand,
    PressureSample,
    RecorderStatus,
    StateMsg,
    TactileEvent,
    TactileResult,
)
from cormorant.record.index import TrialIndex
from cormorant.supervisor.plan import node_env, station_plan
from cormorant.supervisor.station import StationSupervisor

try:
    from bench._util import free_port, pct
except ImportError:  # run as a script: python bench/<name>.py
    from _util import free_port, pct


CLIENTS = 10
#: the processes of the station this bench starts (the rest of the station is the bench)
NODES = ("router", "service", "dashboard")
#: the recorded trial the replay client plays (written by the tests' trial writer)
REPLAY_ID = "t-1"
CLIENT_SCRIPT = textwrap.dedent(
    """
    import asyncio, json, sys, time, uuid
    import httpx, websockets

    async def one(url, stats, stop, first):
        async with websockets.connect(url, max_size=None) as ws:
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 1.0)
                except asyncio.TimeoutError:
                    continue
                stats["frames"] += 1
                stats["bytes"] += len(msg)
                first.set()

    async def replay(base, trial, stats, stop, first):
        # as the page plays a trial at 1x: its timeline, then the moment every 100 ms
        session = uuid.uuid4().hex
        async with httpx.AsyncClient(base_url=base, timeout=10.0) as c:
            tl = (await c.get(f"/api/trials/{trial}/timeline")).raise_for_status().json()
            t, nxt = tl["start_s"], time.monotonic()
            while not stop.is_set():
                r = await c.get(f"/api/trials/{trial}/at", params={"t": t, "session": session})
                stats["moments"] += 1
                stats["errors"] += r.status_code != 200
                first.set()
                t = t + 0.1 if t + 0.1 <= tl["end_s"] else tl["start_s"]
                nxt += 0.1
                await asyncio.sleep(max(0.0, nxt - time.monotonic()))

    async def main(base, n, trial):
        url = base.replace("http://", "ws://") + "/api/live"
        stop = asyncio.Event()
        stats = [{"frames": 0, "bytes": 0} for _ in range(n)]
        rstats = {"moments": 0, "errors": 0}
        firsts = [asyncio.Event() for _ in range(n + 1)]
        tasks = [asyncio.create_task(one(url, s, stop, f)) for s, f in zip(stats, firsts)]
        tasks.append(asyncio.create_task(replay(base, trial, rstats, stop, firsts[-1])))
        # ready once every client streams and the replay has its first moment
        await asyncio.wait_for(asyncio.gather(*(f.wait() for f in firsts)), 120)
        for s in [*stats, rstats]:
            for k in s:
                s[k] = 0
        print("ready", flush=True)
        t0 = time.monotonic()
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)  # until EOF
        seconds = time.monotonic() - t0
        stop.set()
        done = await asyncio.gather(*tasks, return_exceptions=True)
        errors = [repr(d) for d in done if isinstance(d, BaseException)]
        out = {"stats": stats, "replay": rstats, "errors": errors, "seconds": seconds}
        print(json.dumps(out), flush=True)

    asyncio.run(main(sys.argv[1], int(sys.argv[2]), sys.argv[3]))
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

    def _fast(self) -> None:  # 200 Hz pressure, 50 Hz tactile and clamp status, 1 Hz recorder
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
                self.bus.publish(
                    K.CLAMP_STATUS,
                    ClampStatus(stamp=now, gap_m=0.36, load_n=0.0, limit_open=True),
                )
            if i % 200 == 0:  # the recorder's status: the trial disk nearly full (an alarm)
                self.bus.publish(
                    K.RECORDER_STATUS,
                    RecorderStatus(
                        stamp=now,
                        free_bytes=1024**3,
                        total_bytes=100 * 1024**3,
                        low_free_bytes=2 * 1024**3,
                        disk_low=True,
                        trial_id=None,
                        writing=True,
                    ),
                )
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
    """Measures tactile contact -> clamp close through the service, from the bench's peer."""

    def __init__(self, peer: Bus) -> None:
        self.peer = peer
        self.got = threading.Event()
        self.arrived = 0.0
        self._cond = threading.Condition()
        self.leaf: str | None = None
        self.states = 0  # state messages heard
        self.leaves: list[str] = []  # the leaves they named since the last reset
        self.lost: Counter[str] = Counter()
        peer.subscribe(K.CLAMP_CMD, ClampCmd, self._on_clamp)
        peer.subscribe(K.STATE, StateMsg, self._on_state)
        self.gear = GearResult(
            stamp=0.0,
            detected=True,
            in_touchdown_zone=True,
            feasible=True,
            spacing_m=0.12,
            target_gap_m=0.13,
            sweep_checked=True,  # the jaws' sweep looked at, nothing in it: the chart may close
        )
        self.contact = TactileResult(
            stamp=0.0, state="contact", total_n=9.0, events=[TactileEvent(t=0.0, type="contact")]
        )
        self.detached = TactileResult(
            stamp=0.0, state="empty", total_n=0.0, events=[TactileEvent(t=0.0, type="detached")]
        )

    def _on_clamp(self, cmd: ClampCmd) -> None:
        if cmd.action == "close":
            self.arrived = time.perf_counter()
            self.got.set()

    def _on_state(self, st: StateMsg) -> None:
        with self._cond:
            self.leaf = st.leaf
            self.states += 1
            self.leaves.append(st.leaf)
            self._cond.notify_all()

    def _command(self, command: str) -> str | None:
        """The leaf after ``command`` (None: no answer)."""
        rep = send_command(self.peer, OperatorCommand(stamp=time.time(), command=command), 10.0)
        return None if rep is None else rep.state

    def _lose(self, why: str) -> None:
        self.lost[why] += 1

    def once(self) -> float | None:
        b = self.peer
        if self._command("estop") != "emergency":
            return self._lose("e-stop not answered")
        # the last probe's vehicle is gone: a contact still standing would confirm the next
        # gear result by itself and close before the probe's own contact
        b.publish(K.TACTILE, self.detached.model_copy(update={"stamp": time.time()}))
        with self._cond:
            self.leaves.clear()
        if self._command("reset") != "approach":
            return self._lose("reset did not reach approach")
        end = time.monotonic() + 5.0
        while True:  # gear results in the zone until the state on the bus says touchdown
            b.publish(K.GEAR, self.gear.model_copy(update={"stamp": time.time()}))
            with self._cond:
                self._cond.wait_for(lambda: "touchdown" in self.leaves, 0.02)
                leaves = list(self.leaves)
            if "touchdown" in leaves:
                if leaves[-1] != "touchdown":  # closed (or left) before the contact came
                    return self._lose(f"went on to {leaves[-1]} before the contact")
                break
            if time.monotonic() > end:
                return self._lose(f"no touchdown within 5 s (states {'/'.join(leaves[-3:])})")
        self.got.clear()
        t0 = time.perf_counter()
        b.publish(K.TACTILE, self.contact.model_copy(update={"stamp": time.time()}))
        if not self.got.wait(5.0):
            return self._lose("no close within 5 s of the contact")
        return (self.arrived - t0) * 1000.0


def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (``/proc/<pid>/stat``)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class CpuMeter:
    """CPU seconds per wall second of some processes over the blocks of one condition."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids
        self.cpu = dict.fromkeys(pids, 0.0)
        self.wall = 0.0

    def block(self) -> Any:
        meter = self

        class _Block:
            def __enter__(self) -> None:
                self.c0 = {n: proc_cpu_s(p) for n, p in meter.pids.items()}
                self.w0 = time.perf_counter()

            def __exit__(self, *exc: object) -> None:
                meter.wall += time.perf_counter() - self.w0
                for n, p in meter.pids.items():
                    meter.cpu[n] += proc_cpu_s(p) - self.c0[n]

        return _Block()

    def share(self, name: str) -> float:
        return self.cpu[name] / self.wall if self.wall else 0.0


def _probe_block(probe: Probe, block: int, into: list[float]) -> None:
    for _ in range(block):
        v = probe.once()
        if v is not None:
            into.append(v)


def _replay_trial(folder: Path) -> None:
    """A recorded trial in the dashboard's folder, for the replay client (the tests' writer:
    a 40 s uaav trial with its state lane, traces and images)."""
    root = Path(__file__).resolve().parents[1]
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from tests.conftest import TRIAL_SPAN_S, write_trial

    t0 = 1000.0
    write_trial(folder / f"{REPLAY_ID}.mcap", dock="bench", t0=t0, trial_id=REPLAY_ID)
    index = TrialIndex(folder / "index.sqlite")
    index.begin(REPLAY_ID, t0, f"{REPLAY_ID}.mcap", profile="uaav", scenario="bench-replay")
    size = (folder / f"{REPLAY_ID}.mcap").stat().st_size
    index.finish(REPLAY_ID, t0 + TRIAL_SPAN_S, "released", {}, size, {})


def run(samples: int, block: int) -> dict[str, Any]:
    folder = Path(tempfile.mkdtemp(prefix="cormorant-bench-"))
    trials = folder / "trials"
    trials.mkdir()
    _replay_trial(trials)
    router = f"tcp/127.0.0.1:{free_port()}"
    settings = Settings(
        dock="bench",
        dashboard=DashboardConfig(port=free_port()),
        record=RecordConfig(directory=trials),
    )
    env = node_env(settings, router)
    env.update(
        CORMORANT_DASHBOARD__VISER_PORT=str(free_port()),
        CORMORANT_DASHBOARD__PRESSURE_HZ="200",
        CORMORANT_DASHBOARD__LIVE_TICK_HZ="30",
        CORMORANT_DASHBOARD__RESULT_HZ="30",
        CORMORANT_DASHBOARD__IMAGE_HZ="10",
    )
    lines: list[str] = []
    specs = [s for s in station_plan(settings, router) if s.name in NODES]
    station = StationSupervisor(
        settings, specs, router, env=env, on_line=lambda n, line: lines.append(f"{n}: {line}")
    )
    station.start()
    pids = {n: station.sup.pid(n) for n in ("dashboard", "service")}
    if not all(pids.values()):
        station.stop()
        raise SystemExit("the station did not start:\n" + "\n".join(lines[-40:]))
    peer_cfg = BusConfig(mode="peer", connect=[router], listen=["tcp/127.0.0.1:0"])
    b = Bus(peer_cfg, dock="bench")
    base = f"http://127.0.0.1:{settings.dashboard.port}"
    load = Load(b)
    probe = Probe(b)
    without: list[float] = []
    with_: list[float] = []
    client_runs: list[dict[str, Any]] = []
    meters = {"without": CpuMeter(pids), "with": CpuMeter(pids)}  # type: ignore[arg-type]
    try:
        load.start()
        time.sleep(2.0)  # every stream heard by the service and the dashboard
        for _ in range(5):  # warm up
            probe.once()
        probe.lost.clear()
        while len(without) < samples or len(with_) < samples:
            with meters["without"].block():
                _probe_block(probe, block, without)
            proc = subprocess.Popen(
                [sys.executable, "-c", CLIENT_SCRIPT, base, str(CLIENTS), REPLAY_ID],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert proc.stdout is not None
            if proc.stdout.readline().strip() != "ready":  # every client streams, replay plays
                proc.kill()
                raise SystemExit("the clients never streamed (see their error above)")
            time.sleep(0.5)  # late-joiner bursts are over
            with meters["with"].block():
                _probe_block(probe, block, with_)
            out, _ = proc.communicate(input="", timeout=60)
            client_runs.append(json.loads(out.strip().splitlines()[-1]))
        alarms = json.loads(_get(base + "/api/alarms"))
    finally:
        load.close()
        b.close()
        station.stop()
    return {
        "without": without,
        "with": with_,
        "clients": client_runs,
        "lost": dict(probe.lost),
        "cpu": {cond: {n: m.share(n) for n in pids} for cond, m in meters.items()},
        "alarms": alarms,
    }


def _get(url: str) -> str:
    import urllib.request

    with urllib.request.urlopen(url, timeout=30) as r:
        return r.read().decode()


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    r = run(samples=20 if quick else 200, block=10 if quick else 20)
    wo, wi = r["without"], r["with"]
    p50a, p95a, p99a = pct(wo, 0.5), pct(wo, 0.95), pct(wo, 0.99)
    p50b, p95b, p99b = pct(wi, 0.5), pct(wi, 0.95), pct(wi, 0.99)
    frames = sum(s["frames"] for c in r["clients"] for s in c["stats"])
    nbytes = sum(s["bytes"] for c in r["clients"] for s in c["stats"])
    secs = sum(c["seconds"] for c in r["clients"])
    moments = sum(c["replay"]["moments"] for c in r["clients"])
    replay_errors = sum(c["replay"]["errors"] for c in r["clients"])
    errors = [e for c in r["clients"] for e in c["errors"]]
    cpu = r["cpu"]
    raised = [a["id"] for a in r["alarms"] if a.get("state") != "cleared"]
    print(
        f"dashboard under load: service and dashboard in their own processes, {CLIENTS} "
        "WebSocket clients at full rate and one replay at 1x (separate process)"
    )
    print(f"   machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"   decision latency, tactile contact -> service -> clamp close, {len(wo)} / {len(wi)}")
    print(f"   without clients  p50 {p50a:7.3f} ms  p95 {p95a:7.3f} ms  p99 {p99a:7.3f} ms")
    print(f"   with {CLIENTS} clients  p50 {p50b:7.3f} ms  p95 {p95b:7.3f} ms  p99 {p99b:7.3f} ms")
    print(
        f"   ratio with/without  p50 {p50b / p50a:5.2f}  p95 {p95b / p95a:5.2f}  "
        f"p99 {p99b / p99a:5.2f}  "
        f"(goal p99 < 1.20: {'met' if p99b / p99a < 1.2 else 'NOT met'})"
    )
    for name in ("dashboard", "service"):
        print(
            f"   CPU of the {name} process: without {cpu['without'][name] * 100:5.1f} %, "
            f"with {cpu['with'][name] * 100:5.1f} % of one core"
        )
    print(
        f"   clients received {frames / secs / CLIENTS:6.1f} frames/s and "
        f"{nbytes / secs / CLIENTS / 1e6:5.2f} MB/s each; the replay {moments / secs:4.1f} "
        f"moments/s ({replay_errors} errors); client errors {len(errors)}"
    )
    print(f"   alarms raised at the end: {', '.join(raised) or 'none'}")
    lost = r["lost"]
    print(f"   probes lost {sum(lost.values())}" + "".join(f"; {k}: {v}" for k, v in lost.items()))


if __name__ == "__main__":
    main()
