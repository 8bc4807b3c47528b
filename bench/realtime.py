"""Does the station hold its rates and decisions on a busy machine? Measured from outside.

A ``cormorant demo`` station (one process per node) runs; an outside Zenoh client of our own,
subscribed to every key including the stereo pairs, notes when each message arrives. Printed,
all from one run:

1. **idle**, then **with two CPU-bound processes** (``sh -c 'while :; do :; done'`` at the
   default nice level) beside the station: stereo pairs and gear results per second; pressure
   samples per second and the longest silence; the trials that ended, their outcomes and any
   emergency;
2. the **contact-to-clamp-command latency** over the bus in both conditions: from the arrival of
   the tactile result carrying ``contact`` to the arrival of the clamp's close command the chart
   sent for it (the service's decision and one hop more), beside a **raw Zenoh round trip**
   between this client and an echo process of our own, in the same run and condition; and, as
   a second figure, the same close from the arrival of the pressure sample the tactile result is
   stamped with (what the tactile node's detection window and its hops add). Counted
   apart: contacts that came while the chart was still in ``approach`` (the gear not yet seen in
   the touchdown zone), whose close waited for a gear result as well (vision and touch must
   both confirm);
3. a **stopped pressure driver** (SIGSTOP of the ``esp32`` node): how long until the service
   reports ``sensor_stale`` for pressure; and a **killed gear process** (SIGKILL of ``gear``):
   how long until it runs again with its liveliness token;
4. the **stereo hop between processes** through shared memory: a pair published with
   ``Bus.publish_stereo`` and decoded by ``subscribe_stereo`` in another process, beside a raw
   Zenoh shared-memory put of the same payload to a raw subscriber there; and where the rest
   goes (encoding into the buffer, decoding).

**The client must not be the bottleneck.** Silences and rates are measured from the arrival times
at this client (that is the contract: what an outside subscriber sees). One Python process
holding the GIL serves every callback of this client, so a callback that decoded or copied the
30 Hz stereo pairs (1.8 MB each) or the simulator's scene frames delayed the pressure callbacks
queued behind it: in one run the client then saw a 617 ms longest pressure silence where a client
subscribed to pressure alone, in the same run, saw 97 ms. So the heavy keys (``sensor/stereo``,
``sim/world/scene``, ``sim/world/sample``) are only counted, stamped with their arrival and sized
(``len`` of the payload Zenoh holds: nothing copied, nothing decoded), the other keys are copied
and parsed only where a figure needs them, and a second client in a process of its own,
subscribed to ``sensor/pressure`` alone, notes its arrivals too: each window prints its longest
pressure silence beside this client's, so a reader sees whether the client added to it.

At start it prints each node's nice level and its session's (autogroup's) nice level as the
kernel has them (``/proc``), so a reader sees that the priorities held. The two CPU-bound
competitors each run in a session of their own, as a competitor from another login does.

Goals: idle stereo >= 27 Hz, gear >= 10/s, pressure 200 Hz with no silence over 50 ms; loaded
pressure >= 190 Hz, no silence over 0.2 s, stereo >= 20 Hz, every trial released without an
emergency; idle latency p50 within 1 ms of the raw round trip and p99 <= 2x raw; stale within
1.5 s; gear back within 10 s; stereo hop <= 2x raw.

Run: ``python bench/realtime.py [--idle-s 120] [--load-s 120]`` (``--quick``: 40 s each).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh
from cormorant.bus.session import Bus
from cormorant.config import BusConfig
from cormorant.supervisor.process import autogroup_nice

try:
    from bench._util import free_port, pct
except ImportError:  # run as a script: python bench/<name>.py
    from _util import free_port, pct

DOCK = "cormorant/dock1/"
BURN = ["sh", "-c", "while :; do :; done"]
#: counted, stamped and sized only: never copied out of Zenoh nor decoded (see the docstring)
HEAVY = ("sensor/stereo", "sim/world/scene", "sim/world/sample")
#: the keys whose content a figure needs; every other key is only counted
PARSED = ("sensor/pressure", "perception/tactile", "actuator/clamp/cmd", "event", "state", "nodes")


@dataclass
class Seen:
    """Arrival times (monotonic) of everything the outside client received."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    times: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    pressure: dict[float, float] = field(default_factory=dict)  # sample stamp -> arrival
    contacts: list[float] = field(default_factory=list)  # tactile result stamp with a contact
    closes: list[float] = field(default_factory=list)  # arrival of clamp close commands
    leaves: list[tuple[float, str]] = field(default_factory=list)  # arrival, the chart's leaf
    events: list[tuple[float, dict]] = field(default_factory=list)
    alive: list[tuple[float, str, bool]] = field(default_factory=list)
    nodes: dict = field(default_factory=dict)
    nbytes: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def sample(self, sample: zenoh.Sample) -> None:
        """A Zenoh subscriber's callback: what it must do and no more (see the docstring)."""
        now = time.monotonic()
        key = str(sample.key_expr)
        suffix = key[len(DOCK) :] if key.startswith(DOCK) else key
        if suffix in HEAVY or suffix not in PARSED:
            with self.lock:
                self.times[suffix].append(now)
                self.nbytes[suffix] += len(sample.payload)
            return
        self.on(key, sample.payload.to_bytes(), now)

    def on(self, key: str, payload: bytes, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        suffix = key[len(DOCK) :] if key.startswith(DOCK) else key
        with self.lock:
            self.times[suffix].append(now)
            self.nbytes[suffix] += len(payload)
        if suffix not in PARSED:
            return  # counted only
        try:
            msg = json.loads(payload)
        except ValueError:
            return
        with self.lock:
            if suffix == "sensor/pressure":
                self.pressure[msg["stamp"]] = now
            elif suffix == "perception/tactile":
                if any(e["type"] == "contact" for e in msg.get("events", [])):
                    self.contacts.append((msg["stamp"], now))
            elif suffix == "actuator/clamp/cmd" and msg.get("action") == "close":
                self.closes.append(now)
            elif suffix == "event":
                self.events.append((now, msg))
            elif suffix == "state":
                self.leaves.append((now, msg["leaf"]))
            elif suffix == "nodes":
                self.nodes = {n["name"]: n for n in msg["nodes"]}

    def window(self, t0: float, t1: float) -> dict[str, object]:
        with self.lock:

            def rate(k: str) -> float:
                return sum(1 for t in self.times.get(k, []) if t0 <= t < t1) / (t1 - t0)

            p = [t for t in self.times.get("sensor/pressure", []) if t0 <= t < t1]
            gap_ms = longest_silence_ms(p, t0, t1)
            trials = [
                e
                for t, e in self.events
                if t0 <= t < t1 and e["kind"] == "trial" and e["name"] == "end"
            ]
            emergencies = [e for t, e in self.events if t0 <= t < t1 and e["kind"] == "emergency"]
            lat, lat_sensed, lat_vision = [], [], []
            for stamp, heard in self.contacts:
                if not t0 <= heard < t1:
                    continue
                after = [c for c in self.closes if c >= heard]
                if not after or after[0] - heard >= 5.0:
                    continue
                before = [leaf for t, leaf in self.leaves if t <= heard]
                # the chart already in touchdown: vision had confirmed, the contact was all it
                # waited for; else the close waited for a gear result too
                if bool(before) and before[-1] == "touchdown":
                    lat.append(after[0] - heard)  # the tactile result -> the close
                    sensed = self.pressure.get(stamp)  # the sample the contact is stamped with
                    if sensed is not None:
                        lat_sensed.append(after[0] - sensed)
                else:
                    lat_vision.append(after[0] - heard)
        return {
            "stereo_hz": rate("sensor/stereo"),
            "gear_per_s": rate("perception/gear"),
            "pressure_hz": rate("sensor/pressure"),
            "pressure_max_gap_ms": gap_ms,
            "trials": [e["values"].get("outcome") for e in trials],
            "emergencies": [e.get("reason") for e in emergencies],
            "latency_ms": [1000 * x for x in lat],
            "latency_sensed_ms": [1000 * x for x in lat_sensed],
            "latency_vision_ms": [1000 * x for x in lat_vision],
        }


def longest_silence_ms(arrivals: list[float], t0: float, t1: float) -> float:
    """The longest interval without an arrival within [t0, t1), ms (the window's length for
    fewer than two arrivals)."""
    a = sorted(t for t in arrivals if t0 <= t < t1)
    return 1000 * float(np.diff(a).max()) if len(a) > 1 else 1000 * (t1 - t0)


#: a client subscribed to pressure alone, in a process of its own and joined as the all-keys
#: client is (a peer meeting the station at its router): the reference that shows whether the
#: all-keys client delays its own pressure callbacks. Each line on its stdin: it prints the
#: monotonic arrival times so far (CLOCK_MONOTONIC is one clock for the machine).
PRESSURE_ONLY = """
import json, sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"'); c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
s = zenoh.open(c)
got = []
sub = s.declare_subscriber(sys.argv[2], lambda smp: got.append(time.monotonic()))
print("ready", flush=True)
for _ in sys.stdin:
    print(json.dumps(got), flush=True)
"""


def pressure_only_arrivals(proc: subprocess.Popen[str]) -> list[float]:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("\n")
    proc.stdin.flush()
    return list(json.loads(proc.stdout.readline()))


def priorities(nodes: dict) -> None:
    """Each node's nice level and its session's autogroup nice level, read from the kernel."""
    print("priorities (nice / autogroup nice, from /proc):")
    for name, n in nodes.items():
        pid = n.get("pid")
        if not pid:
            print(f"  {name:10s} not running")
            continue
        try:
            nice = os.getpriority(os.PRIO_PROCESS, pid)
        except OSError:
            print(f"  {name:10s} pid {pid} gone")
            continue
        group = autogroup_nice(pid)
        planned = n.get("nice", 0)
        print(
            f"  {name:10s} pid {pid:7d}  nice {nice:3d}  autogroup"
            f" {'-' if group is None else f'{group:3d}'}  (planned {planned})"
        )


ECHO = """
import json, sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"'); c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
s = zenoh.open(c)
pub = s.declare_publisher("bench/pong")
sub = s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload.to_bytes()))
print("ready", flush=True)
sys.stdin.read()
"""


def round_trips(bus: Bus, n: int, every_s: float = 0.02) -> list[float]:
    """Raw Zenoh round trips, ms: this client -> echo process -> this client, one at a time."""
    got = threading.Event()
    back: list[float] = []
    sub = bus.session.declare_subscriber(
        "bench/pong", lambda s: (back.append(time.monotonic()), got.set())
    )
    pub = bus.session.declare_publisher("bench/ping")
    out = []
    try:
        for i in range(n):
            got.clear()
            t0 = time.monotonic()
            pub.put(json.dumps({"i": i, "stamp": t0}).encode())
            if got.wait(1.0):
                out.append(1000 * (back[-1] - t0))
            time.sleep(every_s)
    finally:
        sub.undeclare()
        pub.undeclare()
    return out


def start_station(tmp: Path, zport: int, hport: int) -> subprocess.Popen[bytes]:
    env = dict(os.environ)
    env.update(
        CORMORANT_RECORD__DIRECTORY=str(tmp / "trials"),
        CORMORANT_DASHBOARD__VISER_PORT=str(free_port()),
    )
    args = ["demo", "--port", str(hport), "--endpoint", f"tcp/127.0.0.1:{zport}"]
    log = (tmp / "station.log").open("w")
    return subprocess.Popen(
        [sys.executable, "-c", "from cormorant.cli import main; main()", *args],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
        cwd=tmp,
    )


def wait(pred, timeout: float) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return bool(pred())


def _p(xs: list[float]) -> str:
    return f"p50 {pct(xs, 0.5):.2f} ms, p99 {pct(xs, 0.99):.2f} ms"


def report(name: str, w: dict, rtt: list[float], reference_ms: float | None = None) -> None:
    lat = w["latency_ms"]
    print(f"\n{name}")
    print(f"  stereo {w['stereo_hz']:.1f} Hz   gear results {w['gear_per_s']:.1f}/s")
    ref = "" if reference_ms is None else f" (a pressure-only client: {reference_ms:.0f} ms)"
    print(
        f"  pressure {w['pressure_hz']:.1f} Hz,"
        f" longest silence {w['pressure_max_gap_ms']:.0f} ms{ref}"
    )
    print(f"  trials ended: {w['trials']}   emergencies: {w['emergencies'] or 'none'}")
    if rtt:
        print(f"  raw Zenoh round trip: {_p(rtt)} (n={len(rtt)})")
    if lat and rtt:
        r50, r99 = pct(rtt, 0.5), pct(rtt, 0.99)
        l50, l99 = pct(lat, 0.5), pct(lat, 0.99)
        print(
            f"  contact -> clamp command (vision had confirmed): p50 {l50:.2f} ms"
            f" ({l50 - r50:+.2f} ms vs raw), p99 {l99:.2f} ms ({l99 / r99:.2f}x raw)"
            f" (n={len(lat)})"
        )
        ls = w["latency_sensed_ms"]
        if ls:
            print(
                "  the same from the pressure sample the contact is stamped with (the tactile"
                f" detector's window included): p50 {pct(ls, 0.5):.0f} ms, max {max(ls):.0f} ms"
            )
    else:
        print("  contact -> clamp command (vision had confirmed): no such contact in this window")
    lv = w["latency_vision_ms"]
    if lv:
        print(
            f"  contact -> clamp command (contact first, the close waited for a gear result):"
            f" p50 {pct(lv, 0.5):.0f} ms, max {max(lv):.0f} ms (n={len(lv)})"
        )


def stale_and_restart(seen: Seen) -> None:
    """SIGSTOP the esp32 node until pressure is reported stale; SIGKILL gear until it is back."""
    esp32 = seen.nodes.get("esp32", {}).get("pid")
    if esp32:
        t0 = time.monotonic()
        os.kill(esp32, signal.SIGSTOP)
        try:
            ok = wait(
                lambda: any(
                    t > t0 and e["name"] == "sensor_stale" and "pressure" in json.dumps(e)
                    for t, e in list(seen.events)
                ),
                10,
            )
        finally:
            os.kill(esp32, signal.SIGCONT)
        if ok:
            t = min(
                t
                for t, e in seen.events
                if t > t0 and e["name"] == "sensor_stale" and "pressure" in json.dumps(e)
            )
            print(f"\nstopped pressure driver reported stale after {1000 * (t - t0):.0f} ms")
        else:
            print("\nstopped pressure driver: no sensor_stale event within 10 s")
    gear = seen.nodes.get("gear", {}).get("pid")
    if gear:
        time.sleep(3.0)
        t0 = time.monotonic()
        os.kill(gear, signal.SIGKILL)
        ok = wait(
            lambda: (
                any(t > t0 and d == "perception-gear" and a for t, d, a in list(seen.alive))
                and seen.nodes.get("gear", {}).get("state") == "running"
            ),
            30,
        )
        if ok:
            t = min(t for t, d, a in seen.alive if t > t0 and d == "perception-gear" and a)
            print(f"killed gear process running again with its token after {t - t0:.2f} s")
        else:
            print("killed gear process: not back within 30 s")


HOP = """
import json, sys, time, zenoh
from cormorant.bus.session import Bus
from cormorant.config import BusConfig
bus = Bus(BusConfig(connect=[sys.argv[1]]), dock="hop")
lat = {"ours": [], "raw": []}
def ours(pair):
    lat["ours"].append(time.monotonic() - pair.stamp)
def raw(sample):
    b = sample.payload.to_bytes()
    lat["raw"].append(time.monotonic() - float(b[:32].split(b" ")[0]))
bus.subscribe_stereo(ours)
bus.session.declare_subscriber("bench/hop/raw", raw)
print("ready", flush=True)
sys.stdin.readline()
print(json.dumps(lat), flush=True)
"""


def stereo_hop(n: int = 150) -> None:
    """Our stereo pair vs a raw SHM put of as many bytes, to a subscriber in another process."""
    import zenoh.shm as zshm
    from cormorant.msgs.stereo import StereoPair, decode_stereo, stereo_parts

    port = free_port()
    pub = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), dock="hop")
    sub = subprocess.Popen(
        [sys.executable, "-c", HOP, f"tcp/127.0.0.1:{port}"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert sub.stdout is not None and sub.stdin is not None
        assert sub.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        rng = np.random.default_rng(1)
        left = rng.integers(0, 255, (480, 640, 3), np.uint8)
        right = rng.integers(0, 255, (480, 640, 3), np.uint8)
        provider = zshm.ShmProvider.default_backend(32 * 1024 * 1024)
        raw_pub = pub.session.declare_publisher("bench/hop/raw")
        size = sum(len(x) for x in stereo_parts(StereoPair(0.0, left, right)))
        encode_ms, decode_ms = [], []
        for i in range(n):
            for mode in ("ours", "raw") if i % 2 == 0 else ("raw", "ours"):
                if mode == "ours":
                    t = time.monotonic()
                    pub.publish_stereo(StereoPair(t, left, right, seq=i))
                    encode_ms.append(1000 * (time.monotonic() - t))
                else:
                    t = time.monotonic()  # the same bytes: a header as long, then the pixels
                    head = f"{t!r} ".encode().ljust(size - left.nbytes - right.nbytes)
                    buf = provider.alloc(size, policy=zshm.BlockOn(zshm.GarbageCollect()))
                    buf[0 : len(head)] = head
                    buf[len(head) : len(head) + left.nbytes] = left.tobytes()
                    buf[len(head) + left.nbytes : size] = right.tobytes()
                    raw_pub.put(buf)
                time.sleep(0.03)
        payload = b"".join(bytes(x) for x in stereo_parts(StereoPair(0.0, left, right)))
        for _ in range(50):
            t = time.perf_counter()
            decode_stereo(payload)
            decode_ms.append(1000 * (time.perf_counter() - t))
        time.sleep(0.5)
        sub.stdin.write("\n")
        sub.stdin.flush()
        lat = json.loads(sub.stdout.readline())
        ours = [1000 * x for x in lat["ours"]]
        raw = [1000 * x for x in lat["raw"]]
        mb = size / 1e6
        print(f"\nstereo hop between processes ({mb:.2f} MB, shared memory, n={len(ours)})")
        print(f"  raw SHM put -> raw subscriber:      {_p(raw)}")
        print(f"  publish_stereo -> subscribe_stereo: {_p(ours)}")
        r50 = pct(ours, 0.5) / pct(raw, 0.5)
        r99 = pct(ours, 0.99) / pct(raw, 0.99)
        print(f"  ratio p50 {r50:.2f}, p99 {r99:.2f}")
        print(
            f"  where it goes: publish_stereo (encode into the buffer + put) p50"
            f" {pct(encode_ms, 0.5):.2f} ms; decode_stereo p50 {pct(decode_ms, 0.5):.3f} ms"
        )
    finally:
        if sub.poll() is None:
            sub.kill()
        pub.close()


def main() -> None:
    quick = "--quick" in sys.argv
    idle_s = 40.0 if quick else 120.0
    load_s = 40.0 if quick else 120.0
    for i, a in enumerate(sys.argv):
        if a == "--idle-s":
            idle_s = float(sys.argv[i + 1])
        if a == "--load-s":
            load_s = float(sys.argv[i + 1])
    stereo_hop()
    tmp = Path(tempfile.mkdtemp(prefix="bench-realtime-"))
    zport, hport = free_port(), free_port()
    station = start_station(tmp, zport, hport)
    seen = Seen()
    echo = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(ECHO), f"tcp/127.0.0.1:{zport}"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    pressure_only: subprocess.Popen[str] | None = None
    burners: list[subprocess.Popen[bytes]] = []
    bus = None
    every_key = None
    try:
        log = tmp / "station.log"
        if not wait(lambda: "Ctrl-C" in log.read_text() or station.poll() is not None, 180):
            raise SystemExit("the station did not start in 180 s")
        pressure_only = subprocess.Popen(  # once the station's router is up
            [
                sys.executable,
                "-c",
                PRESSURE_ONLY,
                f"tcp/127.0.0.1:{zport}",
                f"{DOCK}sensor/pressure",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        bus = Bus(BusConfig(connect=[f"tcp/127.0.0.1:{zport}"]), dock="dock1")
        # one subscriber for every key, whose callback copies and decodes only what a figure
        # needs (Seen.sample): the stereo pairs are counted and sized, never copied
        every_key = bus.session.declare_subscriber(f"{DOCK}**", seen.sample)
        bus.watch_alive(lambda d, a: seen.alive.append((time.monotonic(), d, a)))
        assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
        assert pressure_only.stdout is not None
        assert pressure_only.stdout.readline().strip() == "ready"
        wait(lambda: bool(seen.times.get("perception/gear")), 60)
        time.sleep(5.0)  # settle
        print(f"station up: {', '.join(seen.nodes) or '?'} ({tmp})")
        priorities(seen.nodes)
        t0 = time.monotonic()
        rtt_idle = []
        while time.monotonic() - t0 < idle_s:
            rtt_idle += round_trips(bus, 50)
            time.sleep(1.0)
        t1 = time.monotonic()
        ref = longest_silence_ms(pressure_only_arrivals(pressure_only), t0, t1)
        report(f"idle, {idle_s:.0f} s", seen.window(t0, t1), rtt_idle, ref)

        # each in a session of its own, as a competitor from another login is (with the
        # kernel's autogroups, a session's share of the CPU is what counts)
        burners = [subprocess.Popen(BURN, start_new_session=True) for _ in range(2)]
        t2 = time.monotonic()
        rtt_load = []
        while time.monotonic() - t2 < load_s:
            rtt_load += round_trips(bus, 50)
            time.sleep(1.0)
        t3 = time.monotonic()
        ref = longest_silence_ms(pressure_only_arrivals(pressure_only), t2, t3)
        report(
            f"two CPU-bound processes beside it, {load_s:.0f} s",
            seen.window(t2, t3),
            rtt_load,
            ref,
        )
        for b in burners:
            b.kill()
        burners = []
        time.sleep(3.0)
        stale_and_restart(seen)
    finally:
        for b in burners:
            b.kill()
        if every_key is not None:
            every_key.undeclare()
        if bus is not None:
            bus.close()
        echo.kill()
        if pressure_only is not None:
            pressure_only.kill()
        station.send_signal(signal.SIGINT)
        try:
            station.wait(60)
        except subprocess.TimeoutExpired:
            station.kill()


if __name__ == "__main__":
    main()
