"""A soak: one simulated hour of trials back to back, one process per node, and what it cost.

``python bench/soak.py [--speed N] [--sim-s 3600] [--out FILE.json]`` runs ``cormorant demo
--speed N`` (the nominal UAAV landing, looped by the simulated world) on ports of its own until the
station's clock has run ``--sim-s`` seconds, and samples every ``--every-s`` wall seconds the
resident memory (RSS) and the open file descriptors of each node's process (from ``/proc``, pids
from ``cormorant/{dock}/nodes``). At the end it checks:

- RSS and descriptors of every process: growth under 5 % from the first 10 simulated minutes to
  the end (the median of the samples of minutes 10-12 against the median of the last two
  minutes; the first minutes are start-up: imports, compiled kernels, caches filling);
- every trial the service began was recorded and indexed (a row with an outcome, its file read in
  full by the ``mcap`` library);
- no emergency the scenario did not ask for, no node that died, and how far the world fell behind
  its clock (the simulated station's ``skipping ahead``: the speed the machine did not hold).

Not part of ``python -m bench`` (an hour): run it by hand, record its figures in
``docs/benchmarks.md`` and ``docs/reliability.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

GROWTH_LIMIT = 0.05


def rss_bytes(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def open_fds(pid: int) -> int | None:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


class Watch:
    """What the soak hears on the bus: node pids, trials, emergencies, deaths, pressure."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.pids: dict[str, int] = {}
        self.restarts: dict[str, int] = {}
        self.started: list[str] = []
        self.ended: dict[str, str] = {}
        self.emergencies: list[dict[str, Any]] = []
        self.deaths: list[str] = []
        self.pressure = 0
        self.last_stamp: float | None = None

    def on_nodes(self, msg: Any) -> None:
        with self.lock:
            for n in msg.nodes:
                if n.pid:
                    self.pids[n.name] = n.pid
                self.restarts[n.name] = n.restarts

    def on_event(self, ev: Any) -> None:
        with self.lock:
            if ev.kind == "trial" and ev.name == "start" and ev.trial_id:
                self.started.append(ev.trial_id)
            elif ev.kind == "trial" and ev.name == "end" and ev.trial_id:
                self.ended[ev.trial_id] = str(ev.values.get("outcome"))
            elif ev.kind == "emergency":
                self.emergencies.append({"reason": ev.reason, "trial": ev.trial_id})
            elif ev.kind == "supervisor" and ev.name == "node_died":
                self.deaths.append(ev.reason)

    def on_state(self, st: Any) -> None:
        with self.lock:
            self.last_stamp = st.stamp

    def on_pressure(self, _msg: Any) -> None:
        with self.lock:
            self.pressure += 1


def growth(samples: list[tuple[float, int]], t_base: float, span: float, t_end: float) -> dict:
    base = [v for t, v in samples if t_base <= t < t_base + span]
    last = [v for t, v in samples if t >= t_end - span]
    if not base or not last:
        return {"base": None, "end": None, "growth": None}
    b, e = statistics.median(base), statistics.median(last)
    return {"base": b, "end": e, "growth": (e - b) / b if b else None}


def read_trials(folder: Path, started: list[str]) -> dict[str, Any]:
    from cormorant.record.index import TrialIndex
    from mcap.reader import make_reader

    rows = {t.id: t for t in TrialIndex(folder).list()}
    missing = [t for t in started if t not in rows]
    unreadable = []
    messages = 0
    for t in rows.values():
        try:
            with (folder / t.path).open("rb") as fh:
                reader = make_reader(fh)
                messages += sum(1 for _ in reader.iter_messages())
        except Exception as exc:
            unreadable.append(f"{t.id}: {exc}")
    outcomes: dict[str, int] = {}
    for t in rows.values():
        outcomes[str(t.outcome)] = outcomes.get(str(t.outcome), 0) + 1
    return {
        "indexed": len(rows),
        "started": len(started),
        "missing": missing,
        "unreadable": unreadable,
        "outcomes": outcomes,
        "messages": messages,
        "bytes": sum(t.bytes for t in rows.values()),
    }


def soak(speed: float, sim_s: float, every_s: float, out: Path | None, keep: bool) -> int:
    from cormorant.bus.session import Bus
    from cormorant.config import BusConfig
    from cormorant.msgs.types import Event, NodesStatus, PressureSample, StateMsg

    from bench._station import demo_station

    tmp = Path(tempfile.mkdtemp(prefix="cormorant-soak-"))
    w = Watch()
    bus = None
    samples: dict[str, dict[str, list[tuple[float, int]]]] = {}
    t0_wall = time.monotonic()
    sim_at_start: float | None = None
    station = contextlib.ExitStack()
    try:
        st = station.enter_context(demo_station(tmp, ["--speed", repr(speed)]))
        proc, log_path = st.proc, st.log
        bus = Bus(BusConfig(connect=[st.endpoint]), dock="dock1")
        bus.subscribe("nodes", NodesStatus, w.on_nodes)
        bus.subscribe("event", Event, w.on_event)
        bus.subscribe("state", StateMsg, w.on_state)
        bus.subscribe("sensor/pressure", PressureSample, w.on_pressure)
        t_up = time.monotonic()
        print(f"soak: station up after {t_up - t0_wall:.0f} s, speed {speed}, in {tmp}", flush=True)
        while True:
            time.sleep(every_s)
            if proc.poll() is not None:
                raise SystemExit("the demo ended during the soak:\n" + log_path.read_text()[-3000:])
            with w.lock:
                pids = dict(w.pids)
                stamp = w.last_stamp
            if stamp is None:
                continue
            if sim_at_start is None:
                sim_at_start = stamp
            sim_t = stamp - sim_at_start
            pids["supervisor"] = proc.pid
            for name, pid in pids.items():
                row = samples.setdefault(name, {"rss": [], "fds": []})
                r, f = rss_bytes(pid), open_fds(pid)
                if r is not None and f is not None:
                    row["rss"].append((sim_t, r))
                    row["fds"].append((sim_t, f))
            if len(samples.get("supervisor", {}).get("rss", [])) % 30 == 1:
                print(f"soak: {sim_t:7.0f} s simulated, {len(w.started)} trials", flush=True)
            if sim_t >= sim_s:
                break
        wall = time.monotonic() - t_up
    finally:
        if bus is not None:
            bus.close()
        station.close()  # SIGINT, as Ctrl-C: the station stops in order
    text = log_path.read_text()
    t_end = sim_s
    procs = {}
    ok = True
    for name, row in sorted(samples.items()):
        g_rss = growth(row["rss"], 600.0, 120.0, t_end)
        g_fds = growth(row["fds"], 600.0, 120.0, t_end)
        procs[name] = {"rss": g_rss, "fds": g_fds}
        for g in (g_rss, g_fds):
            if g["growth"] is not None and g["growth"] >= GROWTH_LIMIT:
                ok = False
    # every trial the service ended must be indexed (the one running at the stop is left open)
    with w.lock:
        started = list(w.ended)
        emergencies = list(w.emergencies)
        deaths = list(w.deaths)
        pressure = w.pressure
    trials = read_trials(tmp / "trials", started)
    unexpected = [e for e in emergencies]  # the nominal scenario asks for none
    behind = text.count("skipping ahead")
    ok = ok and not trials["missing"] and not trials["unreadable"] and not unexpected and not deaths
    report = {
        "speed": speed,
        "simulated_s": sim_s,
        "wall_s": round(wall, 1),
        "trials": trials,
        "outcomes_on_the_bus": sorted(set(w.ended.values())),
        "emergencies": unexpected,
        "node_deaths": deaths,
        "world_fell_behind": behind,
        "pressure_hz_wall": round(pressure / wall, 1),
        "processes": procs,
        "ok": ok,
    }
    print(json.dumps(report, indent=2))
    if out is not None:
        out.write_text(json.dumps(report, indent=2) + "\n")
    if not keep:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


def cli() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=2.0, help="cormorant demo --speed")
    ap.add_argument("--sim-s", type=float, default=3600.0, help="simulated seconds to run")
    ap.add_argument("--every-s", type=float, default=10.0, help="wall seconds between samples")
    ap.add_argument("--out", type=Path, default=None, help="write the report here (JSON)")
    ap.add_argument("--keep", action="store_true", help="keep the trial folder")
    a = ap.parse_args()
    return soak(a.speed, a.sim_s, a.every_s, a.out, a.keep)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    raise SystemExit(cli())
