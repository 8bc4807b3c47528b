"""Statechart service benchmark: what a chart step costs, how fast a sensor message becomes an
actuator command over the bus, and the scenario timings against the papers'.

Printed, all measured in the same run (the machine is shared, so only ratios mean much):

1. chart step cost: ``ChartService.handle`` of a message that implies one chart event (a
   gear result the chart ignores, one that moves it, a marker result with the docking conditions),
   and of a pressure sample (decoded, its arrival noted for freshness, no chart event), beside a
   bare sismic interpreter stepping a one-state chart (the library's own floor);
2. latency over the bus, two Zenoh peers in one process on loopback TCP: a ``TactileResult``
   carrying ``contact`` (the gear already confirmed in the touchdown zone) published by one peer
   -> ``ServiceNode`` -> the ``ClampCmd`` close received back by that peer, p50/p99, beside a raw
   Zenoh round trip (put -> subscriber that puts back -> subscriber) of the same bytes;
3. scenario timings on a virtual clock with the real perception: uaav-nominal clamp time (contact
   to locked) and release time (intent to detached) against seed 000's 6 s and 5.5 s; auv-iterative
   docking times against seed 002's ~100 s per docking (and the wall time each run took).

Run: ``python -m bench service`` (``--quick`` for a short run).
"""

from __future__ import annotations

import statistics
import sys
import threading
import time

import zenoh
from cormorant.bus import keys as K
from cormorant.bus.codec import decode, encode
from cormorant.bus.session import Bus
from cormorant.charts.node import ServiceNode, send_command
from cormorant.charts.outputs import ListOutputs
from cormorant.charts.service import ChartService
from cormorant.clock import VirtualClock
from cormorant.config import BusConfig, Settings
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    GearResult,
    MarkerResult,
    NavPose,
    OperatorCommand,
    PressureSample,
    TactileEvent,
    TactileResult,
)

try:
    from bench._util import free_port, pct
except ImportError:  # run as a script: python bench/<name>.py
    from _util import free_port, pct


def _per_call_us(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


#: what the uaav chart needs fresh before a landing may begin, besides the gear
INPUTS = (
    PressureSample(stamp=0.0, forces_n=(0.0, 0.0, 0.0, 0.0)),
    TactileResult(stamp=0.0, state="empty", total_n=0.0),
    ClampStatus(stamp=0.0, gap_m=0.36, limit_open=True),
)


# -- 1. chart step cost ---------------------------------------------------------------------------
def step_cost(n: int) -> None:
    from sismic.interpreter import Interpreter
    from sismic.io import import_from_yaml

    bare = import_from_yaml(
        "statechart:\n  name: bare\n  root state:\n    name: s\n"
        "    transitions:\n      - event: e\n        action: x = 1\n"
    )
    it = Interpreter(bare)
    it.execute()

    def sismic_step() -> None:
        it.queue("e")
        it.execute()

    base = _per_call_us(sismic_step, n)
    clk = VirtualClock(0.0)
    uaav = ChartService(Settings(), clk, ListOutputs(), "uaav")
    for msg in INPUTS:  # the streams a landing needs fresh (the clock stands still here)
        uaav.handle(msg)
    away = GearResult(stamp=0.0, detected=True, in_touchdown_zone=False)
    ignored = _per_call_us(lambda: uaav.handle(away), n)
    inz = GearResult(
        stamp=0.0, detected=True, in_touchdown_zone=True, feasible=True, spacing_m=0.12
    )
    gone = GearResult(stamp=0.0, detected=True, in_touchdown_zone=True, feasible=False, phi_m=0.1)

    def moving() -> None:  # approach -> touchdown -> approach (two transitions)
        uaav.handle(inz)
        uaav.handle(gone)

    moved = _per_call_us(moving, n // 4) / 2
    raw = encode(PressureSample(stamp=0.0, forces_n=(2.2, 2.3, 2.1, 2.4), seq=1))

    def pressure_sample() -> None:  # what the service's pressure subscription does per sample
        uaav.handle(decode(raw, PressureSample))

    pressure = _per_call_us(pressure_sample, n)
    auv = ChartService(Settings(), clk, ListOutputs(keep_thrusters=False), "auv")
    mk = MarkerResult(
        stamp=0.0,
        detected=True,
        fitness=0.6,
        position_m=(0.03, 0.0, 0.7),
        quaternion_xyzw=(0.0, 0.0, 0.0, 1.0),
    )
    marker = _per_call_us(lambda: auv.handle(mk), n)

    def tick() -> None:
        clk.advance(1 / 30)
        for stream in ("marker", "nav"):  # kept fresh, as their arrivals would
            auv.logic.freshness.note(stream, clk.monotonic())
        auv.tick()

    auv.handle(NavPose(stamp=0.0, position_m=(-0.5, 0.0, 0.0), yaw_rad=0.0))

    control = _per_call_us(tick, n)
    print("1. chart step cost (us per message, one chart event each)")
    print(f"   bare sismic step, one-state chart       {base:8.1f}   (baseline)")
    print(
        f"   uaav gear result, no transition          {ignored:8.1f}   ratio {ignored / base:5.1f}"
    )
    print(f"   uaav gear result, one transition         {moved:8.1f}   ratio {moved / base:5.1f}")
    ratio = pressure / base
    print(f"   uaav pressure sample (decode, arrival)   {pressure:8.1f}   ratio {ratio:5.1f}")
    print(f"   auv marker result (conditions, hold)     {marker:8.1f}   ratio {marker / base:5.1f}")
    print(
        f"   auv control tick (eqs 2-5, thruster cmd) {control:8.1f}   ratio {control / base:5.1f}"
    )
    load = (30 * ignored + 30 * control) / 1e4
    print(f"   -> 30 gear results + 30 control ticks a second: {load:.2f} % of one core")
    print(
        f"   -> 200 pressure samples a second (freshness): {200 * pressure / 1e4:.2f} % of one core"
    )


# -- 2. latency over the bus ---------------------------------------------------------------------
def latency(n: int) -> None:
    port = free_port()
    a = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    b = Bus(BusConfig(connect=[f"tcp/127.0.0.1:{port}"]), dock="bench")
    clk = VirtualClock(1000.0)
    node = ServiceNode(a, Settings(dock="bench"), clk, profile="uaav").start()
    got = threading.Event()
    arrived: list[float] = []

    def on_clamp(cmd: ClampCmd) -> None:
        if cmd.action == "close":
            arrived.append(time.perf_counter())
            got.set()

    b.subscribe(K.CLAMP_CMD, ClampCmd, on_clamp)
    gear = GearResult(
        stamp=0.0,
        detected=True,
        in_touchdown_zone=True,
        feasible=True,
        spacing_m=0.12,
        target_gap_m=0.13,
        sweep_checked=True,  # the jaws' sweep looked at, nothing in it: the chart may close
    )
    contact = TactileResult(
        stamp=0.0, state="contact", total_n=9.0, events=[TactileEvent(t=0.0, type="contact")]
    )
    # the last sample's vehicle is gone: a contact still standing would confirm the next gear
    # result by itself, and the chart would close before this sample's contact
    detached = TactileResult(
        stamp=0.0, state="empty", total_n=0.0, events=[TactileEvent(t=0.0, type="detached")]
    )
    # raw zenoh round trip of the same bytes between the same two sessions, interleaved
    payload = encode(contact)
    back = threading.Event()
    echo_pub = a.session.declare_publisher("bench/raw/back")
    a.session.declare_subscriber("bench/raw/go", lambda s: echo_pub.put(s.payload.to_bytes()))
    b.session.declare_subscriber("bench/raw/back", lambda s: back.set())
    go = b.session.declare_publisher("bench/raw/go", encoding=zenoh.Encoding.APPLICATION_JSON)
    time.sleep(0.5)
    ours: list[float] = []
    raw: list[float] = []
    for i in range(n + 5):
        # back to touchdown: emergency, reset, gear in the zone
        send_command(b, OperatorCommand(stamp=clk.now(), command="estop"))
        b.publish(K.TACTILE, detached)
        send_command(b, OperatorCommand(stamp=clk.now(), command="reset"))
        clk.advance(0.01)
        for _ in range(100):
            for msg in INPUTS:
                b.publish(msg.key, msg)
            b.publish(K.GEAR, gear)
            time.sleep(0.002)
            if node.service.leaf == "touchdown":
                break
        time.sleep(0.005)
        back.clear()
        t0 = time.perf_counter()
        go.put(payload)
        if back.wait(2.0) and i >= 5:
            raw.append((time.perf_counter() - t0) * 1000)
        got.clear()
        t0 = time.perf_counter()
        b.publish(K.TACTILE, contact)
        if got.wait(2.0) and i >= 5:
            ours.append((arrived[-1] - t0) * 1000)
    node.close()
    b.close()
    a.close()
    if not ours or not raw:
        print("2. latency: no samples (bus not connected?)")
        return
    r50, r99 = pct(raw, 0.5), pct(raw, 0.99)
    o50, o99 = pct(ours, 0.5), pct(ours, 0.99)
    print(f"2. sensor message -> actuator command over the bus ({len(ours)} samples)")
    print(f"   raw zenoh round trip (put -> echo -> sub)   p50 {r50:6.3f} ms  p99 {r99:6.3f} ms")
    print(
        f"   tactile contact -> service -> clamp close   p50 {o50:6.3f} ms  p99 {o99:6.3f} ms"
        f"   ratio {o50 / r50:4.1f} / {o99 / r99:4.1f}"
    )
    print(f"   (mean {statistics.fmean(ours):.3f} ms; the 165 ms hold and the 6 s clamp dwarf it)")


# -- 3. scenarios -------------------------------------------------------------------------------
def scenarios(quick: bool) -> None:
    from cormorant.harness.trial import run_trial

    print("3. scenario timings (virtual clock, real perception; paper figures beside)")
    s = run_trial("uaav", "uaav-nominal", vision="pipeline")
    print(
        f"   uaav-nominal: {s.outcome}; clamp {s.clamp_time_s} s (seed 000: 6 s), release "
        f"{s.release_time_s} s (seed 000: 5.5 s); {s.vision_frames} frames, wall "
        f"{s.wall_time_s} s for {s.sim_time_s} s simulated"
    )
    n = 1 if quick else 3
    a = run_trial("auv", "auv-iterative", vision="pipeline", dockings=n)
    times = ", ".join(f"{t:.1f}" for t in a.docking_times_s)
    print(
        f"   auv-iterative x{n} (RM-GA): {a.outcome}; docking times {times} s (seed 002: ~100 s; "
        f"advance alone (d_s - d_f) / 30 mm/s = 12.7 s); wall {a.wall_time_s} s for "
        f"{a.sim_time_s} s simulated"
    )
    t = run_trial("auv", "auv-iterative", vision="truth", dockings=10)
    mean = sum(t.docking_times_s) / max(1, len(t.docking_times_s))
    print(
        f"   auv-iterative x10 (truth vision): {t.dockings}/10 docked, mean {mean:.1f} s, "
        f"wall {t.wall_time_s} s"
    )
    r = run_trial("auv", "auv-ins-reset", vision="truth")
    for e in r.ins_errors:
        print(
            f"   auv-ins-reset: INS error {e['before_m'] * 1000:.1f} mm before the reset, "
            f"{e['after_m'] * 1000:.2f} mm after (goal <= 5 mm)"
        )


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    step_cost(2000 if quick else 20000)
    latency(50 if quick else 300)
    scenarios(quick)


if __name__ == "__main__":
    main()
