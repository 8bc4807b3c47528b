"""Two docks under one router: each runs its own trial; one dock's operator commands never reach
the other; each dashboard (``--dock``) shows its own dock.

Processes, all on loopback through one ``cormorant router``: two simulated stations
(``cormorant serve --sim all --perception --dock dockN``), two dashboards (``--dock dockN``), and
this test as one more client of the router, watching both docks' state, events and operator
commands.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from cormorant.bus.codec import decode, encode
from cormorant.bus.session import Bus, BusError
from cormorant.config import BusConfig
from cormorant.msgs.types import CommandReply, Event, OperatorCommand, StateMsg

from tests.conftest import free_port, wait_for

CLI = str(Path(sys.executable).with_name("cormorant"))
TOKEN = "multidock-operator-token"
DOCKS = ("dock1", "dock2")


def base_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    env.update(
        {
            "CORMORANT_RECORD__ENABLED": "false",
            "CORMORANT_DASHBOARD__VISER_ENABLED": "false",
            # two stations with perception share a loaded test machine: fewer pairs per second,
            # and a vision-lost timeout (perception's matter, not this test's) that a starved
            # gear node cannot trip
            "CORMORANT_DRIVERS__STEREO_RATE_HZ": "8",
            "CORMORANT_CHARTS__VISION_LOST_S": "60",
        }
    )
    env.update(extra)
    return env


class Procs:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def run(self, name: str, args: list[str], **env: str) -> subprocess.Popen:
        with (self.tmp / f"{name}.log").open("w") as out:
            p = subprocess.Popen(
                [CLI, *args],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=base_env(**env),
                start_new_session=True,
            )
        self.procs.append((name, p))
        return p

    def logs(self) -> str:
        parts = []
        for name, _ in self.procs:
            lines = (self.tmp / f"{name}.log").read_text(errors="replace").splitlines()
            parts.append(f"--- {name}\n" + "\n".join(lines[-12:]))
        return "\n".join(parts)

    def close(self) -> None:
        for _, p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for _, p in reversed(self.procs):
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.close()


def http(port: int, path: str, method: str = "GET", token: str = "") -> tuple[int, Any]:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}{path}", method=method, data=b"" if method == "POST" else None
    )
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read() or b"{}")
    except OSError as exc:
        return 0, {"error": str(exc)}


class Watch:
    """This test's own view of both docks through the router: states, events, commands."""

    def __init__(self, port: int) -> None:
        cfg = BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"])
        end = time.monotonic() + 20
        while True:
            try:
                self.bus = Bus(cfg, dock="dock1")
                break
            except BusError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.2)
        self.states: dict[str, list[StateMsg]] = {d: [] for d in DOCKS}
        self.events: dict[str, list[Event]] = {d: [] for d in DOCKS}
        self.commands: dict[str, list[str]] = {d: [] for d in DOCKS}
        self.bus.subscribe_raw("cormorant/*/state", self._on(self.states, StateMsg))
        self.bus.subscribe_raw("cormorant/*/event", self._on(self.events, Event))
        self.bus.subscribe_raw(
            "cormorant/*/operator/cmd",
            lambda k, p: self.commands.setdefault(k.split("/")[1], []).append(
                decode(p, OperatorCommand).command
            ),
        )

    @staticmethod
    def _on(store: dict[str, list[Any]], typ: type) -> Callable[[str, bytes], None]:
        def cb(key: str, payload: bytes) -> None:
            store.setdefault(key.split("/")[1], []).append(decode(payload, typ))

        return cb

    def leaf(self, dock: str) -> str | None:
        s = self.states[dock]
        return s[-1].leaf if s else None

    def trial_starts(self, dock: str) -> list[str]:
        return [
            e.trial_id or "" for e in self.events[dock] if e.kind == "trial" and e.name == "start"
        ]

    def query(self, dock: str, cmd: OperatorCommand) -> list[CommandReply]:
        """Every reply to one command query on ``dock``'s service key (one service = one)."""
        key = f"cormorant/{dock}/service/command"
        replies = self.bus.session.get(key, payload=encode(cmd), timeout=3.0)
        return [decode(r.ok.payload.to_bytes(), CommandReply) for r in replies if r.ok]

    def close(self) -> None:
        self.bus.close()


def dashboard_state(port: int) -> dict[str, Any] | None:
    """``GET /api/state`` once the dashboard has a state to show, else None."""
    code, st = http(port, "/api/state")
    return st if code == 200 and st.get("state") else None


def trial_ids(watch: Watch, dock: str) -> set[str]:
    return {s.trial_id for s in watch.states[dock] if s.trial_id}


def run_two_docks(procs: Procs, perception: bool, speed: float, held_within_s: float) -> None:
    rport = free_port()
    router = f"tcp/127.0.0.1:{rport}"
    procs.run("router", ["router", "--listen", router])
    watch = Watch(rport)
    try:
        client = {"CORMORANT_BUS__MODE": "client", "CORMORANT_BUS__CONNECT": json.dumps([router])}
        extra = ["--perception"] if perception else []
        ports = {}
        for dock in DOCKS:
            procs.run(
                f"station-{dock}",
                ["serve", "--dock", dock, "--sim", "all", *extra, "--speed", str(speed)],
                **client,
            )
            ports[dock] = free_port()
            procs.run(
                f"dashboard-{dock}",
                ["dashboard", "--dock", dock, "--port", str(ports[dock]), "-e", router],
                CORMORANT_BUS__MODE="client",
                CORMORANT_OPERATOR_TOKEN=TOKEN,
            )

        # each dock runs its own trial, under its own trial id (with perception: to a held
        # vehicle; without, the trial waits in approach for a gear nobody looks for)
        goal = "locked" if perception else "approach"

        def both_there() -> bool:
            return all(any(s.leaf == goal and s.trial_id for s in watch.states[d]) for d in DOCKS)

        assert wait_for(both_there, held_within_s), (
            {d: [(e.kind, e.name, e.reason) for e in watch.events[d]][-6:] for d in DOCKS},
            procs.logs(),
        )
        t1, t2 = (trial_ids(watch, d) for d in DOCKS)
        assert t1 and t2 and not t1 & t2, (t1, t2)

        # each dashboard shows its own dock
        for dock in DOCKS:
            st = wait_for(lambda d=dock: dashboard_state(ports[d]), 15)
            assert st and st["state"]["trial_id"] in trial_ids(watch, dock), (dock, st)
            health = wait_for(
                lambda d=dock: (
                    (h := http(ports[d], "/api/health")[1])["nodes"]["service"]["alive"] and h
                ),
                10,
            )
            assert health and health["dock"] == dock, (dock, health)

        # an operator stops dock1 from dock1's dashboard; dock2 never hears of it
        code, ans = http(ports["dock1"], "/api/estop", method="POST", token=TOKEN)
        assert code == 200 and ans["accepted"], ans
        assert wait_for(lambda: watch.leaf("dock1") == "emergency", 5)
        # a command query on dock1's key is answered by dock1's service alone
        replies = watch.query(
            "dock1", OperatorCommand(stamp=time.time(), command="abort", operator="test")
        )
        assert len(replies) == 1 and replies[0].state == "emergency", replies
        time.sleep(1.5)  # anything leaking to dock2 would have arrived by now
        assert watch.commands["dock1"] == ["estop", "abort"]
        assert watch.commands.get("dock2", []) == []
        assert not [e for e in watch.events["dock2"] if e.kind in ("operator", "emergency")]
        assert all(s.leaf != "emergency" for s in watch.states["dock2"])
        code, st2 = http(ports["dock2"], "/api/state")
        assert st2["state"]["leaf"] != "emergency", st2
        assert st2["state"]["trial_id"] in trial_ids(watch, "dock2"), st2

        # and the other way round: dock2's operator commands dock2 only
        code, ans = http(ports["dock2"], "/api/abort", method="POST", token=TOKEN)
        assert code in (200, 409), ans  # accepted or refused by dock2's chart, never dock1's
        assert wait_for(lambda: watch.commands.get("dock2") == ["abort"], 5), watch.commands
        assert watch.commands["dock1"] == ["estop", "abort"]
        assert watch.leaf("dock1") == "emergency"
        if not perception:
            return

        # dock2's trial carries on to its own end while dock1 stays stopped
        def dock2_ended() -> Event | None:
            ends = [e for e in watch.events["dock2"] if e.kind == "trial" and e.name == "end"]
            return ends[0] if ends else None

        end = wait_for(dock2_ended, 40)
        assert end is not None and end.trial_id in t2, procs.logs()
        assert watch.leaf("dock1") == "emergency"
    finally:
        watch.close()


def test_two_docks_under_one_router_keep_their_trials_and_commands_apart(
    procs: Procs,
) -> None:
    run_two_docks(procs, perception=False, speed=1.0, held_within_s=40)


@pytest.mark.slow
def test_two_docks_each_hold_a_vehicle_and_keep_commands_apart(procs: Procs) -> None:
    """The same with perception: both docks clamp their own vehicle (heavy: two gear
    pipelines on one machine)."""
    run_two_docks(procs, perception=True, speed=1.0, held_within_s=150)
