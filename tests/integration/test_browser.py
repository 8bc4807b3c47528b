"""The operator page in headless Chromium (Debian ``chromium``, driven over DevTools).

``test_page_runs_a_uaav_trial`` is the issue's acceptance test: the simulated station, the
perception nodes, the statechart service, the recorder and the door in one process, a uaav
trial; the page sees the state reach ``locked`` and the pressure trace move, an operator signs in
and holds *release*, and the page sees ``release`` and then ``detached``. A screenshot is saved.

``test_page_follows_the_bus_and_commands_through_it`` runs the page against real bus peers written
here (a state/pressure publisher and a command queryable), so the page's own behaviour is checked
even where the full pipeline is not the thing under test.
"""

from __future__ import annotations

import importlib.util
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from cormorant.bus.codec import decode, encode
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.msgs.types import (
    CommandReply,
    Event,
    OperatorCommand,
    PressureSample,
    StateMsg,
    TactileEvent,
    TactileResult,
)

from tests.conftest import Demo, connect_config, free_port, listen_config
from tests.integration.test_browser_cdp import Browser, needs_chromium

pytestmark = [pytest.mark.browser, needs_chromium]
OP = "op-browser-4242"

LEAF_LOG = """
(() => { if (window.leafLog) return true; window.leafLog = [];
  const el = document.getElementById('leaf');
  new MutationObserver(() => { const t = el.textContent;
    if (window.leafLog[window.leafLog.length - 1] !== t) window.leafLog.push(t); })
    .observe(el, {childList: true, characterData: true, subtree: true});
  return true; })()
"""


EVENT_NAMES = "[...document.querySelectorAll('#events li')].map((li) => li.dataset.name)"
DETACHED = f"{EVENT_NAMES}.includes('detached')"  # an event named so, not a guard's text


def open_page(b: Browser, url: str) -> None:
    b.goto(url)
    assert b.wait_for("window.cormorant && window.cormorant.ready === true", 30), b.console
    b.eval(LEAF_LOG)


def sign_in(b: Browser, token: str, name: str = "tester") -> None:
    b.type_into("#token", token)
    b.eval("document.getElementById('opname').value = ''")
    b.type_into("#opname", name)
    b.click("#login")
    assert b.wait_for("document.getElementById('role').textContent === 'operator'", 20), (
        b.eval("document.getElementById('cmdresult').textContent"),
        b.console,
    )


def pressure_moves(b: Browser, timeout: float = 15.0) -> bool:
    """The trace's data advances: a newer sample comes after the newest one now (on a loaded
    machine the dashboard's updates come in larger batches)."""
    newest = "(window.cormorant.pressure.at(-1) || [null])[0]"
    t0 = b.wait_for(f"{newest} !== null", timeout) and b.eval(newest)
    if t0 is None or t0 is False:
        return False
    moved = b.wait_for(f"{newest} > {float(t0)!r}", timeout)
    return bool(moved) and b.eval("window.cormorant.pressure.length") > 20


class FakeService:
    """A statechart stand-in on the bus: publishes state and pressure, answers commands; on
    ``release`` it walks release/opening -> release/detaching -> (detached) -> approach."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.leaf = ["station", "operating", "locked"]
        self.commands: list[str] = []
        self.pressure_paused = False  # a pressure driver that stops
        self._stop = threading.Event()
        self.q = bus.session.declare_queryable(bus.keys.service_command, self._on_query)
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _state(self) -> StateMsg:
        return StateMsg(
            stamp=time.time(),
            profile="uaav",
            active=self.leaf,
            leaf=self.leaf[-1],
            since=time.time(),
            trial_id="t-browser",
        )

    def _on_query(self, query: zenoh.Query) -> None:
        cmd = decode(query.payload.to_bytes(), OperatorCommand)
        self.commands.append(cmd.command)
        ok = cmd.command == "release" and self.leaf[-1] == "locked"
        rep = CommandReply(
            stamp=time.time(),
            accepted=ok,
            reason="operator release" if ok else f"{cmd.command} is not allowed in {self.leaf[-1]}",
            state="opening" if ok else self.leaf[-1],
        )
        query.reply(query.key_expr, encode(rep))
        if ok:
            threading.Thread(target=self._release, daemon=True).start()

    def _go(self, leaf: list[str], event: str, reason: str) -> None:
        src = self.leaf[-1]
        self.leaf = leaf
        self.bus.publish("state", self._state())
        self.bus.publish(
            "event",
            Event(
                stamp=time.time(),
                kind="transition",
                name=event,
                source=src,
                target=leaf[-1],
                reason=reason,
            ),
        )

    def _release(self) -> None:
        self._go(["station", "operating", "release", "opening"], "op_release", "operator release")
        time.sleep(1.0)
        self._go(["station", "operating", "release", "detaching"], "clamp_opened", "jaws open")
        time.sleep(1.0)
        self.bus.publish(
            "perception/tactile",
            TactileResult(
                stamp=time.time(),
                state="empty",
                total_n=0.1,
                baseline_n=9.0,
                threshold=0.2,
                events=[TactileEvent(t=time.time(), type="detached")],
            ),
        )
        self._go(["station", "operating", "approach"], "detached", "load gone: the vehicle left")

    def _run(self) -> None:
        i, last_state = 0, 0.0
        while not self._stop.is_set():
            now = time.time()
            w = 9.0 if self.leaf[-1] != "approach" else 0.0
            wobble = 0.3 * ((i % 40) / 40.0)
            if not self.pressure_paused:
                self.bus.publish(
                    "sensor/pressure",
                    PressureSample(
                        stamp=now, forces_n=(w / 4 + wobble, w / 4, w / 4 - wobble, w / 4)
                    ),
                )
            if i % 5 == 0 and not self.pressure_paused:
                self.bus.publish(
                    "perception/tactile",
                    TactileResult(
                        stamp=now,
                        state="stable" if w else "empty",
                        total_n=w + wobble,
                        baseline_n=w or None,
                        threshold=0.2,
                    ),
                )
            if now - last_state > 0.5:
                self.bus.publish("state", self._state())
                last_state = now
            i += 1
            time.sleep(0.01)

    def close(self) -> None:
        self._stop.set()
        self._t.join()
        self.q.undeclare()


@pytest.fixture(params=["open", "closed"])
def door(
    request: pytest.FixtureRequest, tmp_path: Path, zport: int
) -> Iterator[tuple[DashboardNode, FakeService]]:
    """The door with viewing open, or closed behind a viewer token."""
    viewer = "view-browser-1717" if request.param == "closed" else None
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(
            port=free_port(), operator_token=OP, viewer_token=viewer, viser_enabled=False
        ),
        record=RecordConfig(directory=tmp_path / "trials"),
    )
    bus = Bus(listen_config(zport), dock="test")
    peer = Bus(connect_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    svc = FakeService(peer)
    yield node, svc
    svc.close()
    node.close()
    peer.close()
    bus.close()


def test_page_follows_the_bus_and_commands_through_it(
    door: tuple[DashboardNode, FakeService], tmp_path: Path
) -> None:
    node, svc = door
    closed = node.settings.dashboard.viewer_token is not None
    b = Browser()
    try:
        open_page(b, node.url + "/")
        # a viewer's controls are disabled; the e-stop is on the page anyway
        assert b.eval("document.querySelector('[data-cmd=release]').disabled") is True
        assert b.eval("getComputedStyle(document.getElementById('estop')).display") != "none"
        if closed:  # nothing to see before signing in
            time.sleep(1.0)
            assert b.eval("document.getElementById('leaf').textContent") == "–"
            assert b.eval("document.getElementById('conn').textContent").startswith("offline")
        else:
            assert b.wait_for("document.getElementById('leaf').textContent === 'locked'", 20)
        sign_in(b, OP)
        assert b.wait_for("document.getElementById('leaf').textContent === 'locked'", 20)
        assert b.wait_for("document.getElementById('conn').textContent === 'live'", 5)
        assert pressure_moves(b)
        assert b.eval("document.querySelector('[data-cmd=release]').disabled") is False
        # a refused command shows the chart's reason
        b.hold("[data-cmd=reset]", 1.3)
        assert b.wait_for(
            "document.getElementById('cmdresult').textContent.includes('not allowed in locked')", 5
        ), b.eval("document.getElementById('cmdresult').textContent")
        # a short press does nothing: hold-to-confirm
        n = len(svc.commands)
        b.hold("[data-testid=release]", 0.3)
        time.sleep(0.5)
        assert len(svc.commands) == n
        b.hold("[data-testid=release]", 1.3)
        assert b.wait_for("window.leafLog.includes('approach')", 15), b.eval("window.leafLog")
        log = b.eval("window.leafLog")
        assert log.index("opening") < log.index("detaching") < log.index("approach")
        events = b.eval("document.getElementById('events').textContent")
        assert b.eval(DETACHED) and "operator release" in events
        assert svc.commands[-1] == "release"
        # the staleness marks read the charts' freshness deadlines, served with the page's meta
        assert b.eval("staleAfter('pressure')") == node.settings.freshness.floor_s
        assert b.eval("staleAfter('state')") == node.settings.dashboard.stale_s
        svc.pressure_paused = True
        mark = "document.querySelector('.mark[data-stream=pressure]')"
        assert b.wait_for(f"{mark}.classList.contains('stale')", 10), b.eval(f"{mark}.className")
        assert "stale" in b.eval(f"{mark}.textContent")
        assert "live" in b.eval("document.querySelector('.mark[data-stream=state]').className")
        svc.pressure_paused = False
        assert b.wait_for(f"{mark}.classList.contains('live')", 10)
        shot = b.screenshot(
            tmp_path / f"dashboard-fake-service-{'closed' if closed else 'open'}.png"
        )
        assert shot.stat().st_size > 10_000
        assert not [c for c in b.console if c.startswith("EXCEPTION")], b.console
    finally:
        b.close()


# -- the full station ------------------------------------------------------------------------
FULL_STACK = all(
    importlib.util.find_spec(m) is not None
    for m in (
        "cormorant.drivers.station",
        "cormorant.charts.service",
        "cormorant.perception.gear.node",
        "cormorant.perception.tactile.node",
        "cormorant.record.recorder",
    )
)

SCENARIO = """
name: uaav-browser
profile: uaav
description: nominal landing held long enough for an operator to release it; the vehicle lifts
  off when it presses 60 s after touchdown and finds the jaws open
duration_s: 150
uaav:
  object: gear
  offset_x_m: 0.02
  offset_y_m: 0.01
  angle_deg: 4
  hold_s: 60
expect: {outcome: released}
"""


@pytest.mark.skipif(not FULL_STACK, reason="the gear perception node is not in the tree yet")
def test_page_runs_a_uaav_trial(tmp_path: Path) -> None:
    """The whole station as `make demo` runs it (one process per node), through the page."""
    scen = tmp_path / "scenarios"
    scen.mkdir()
    (scen / "uaav-browser.yaml").write_text(SCENARIO)
    demo = Demo(
        tmp_path,
        ["--scenario", "uaav-browser"],
        {
            "CORMORANT_SIM__SCENARIOS_DIR": str(scen),
            "CORMORANT_DASHBOARD__OPERATOR_TOKEN": OP,
            # the vehicle leaves when it wants to (hold_s after touchdown): let the chart wait
            "CORMORANT_CHARTS__DETACH_TIMEOUT_S": "90",
        },
    )
    b = None
    try:
        demo.wait_up()
        b = Browser()
        open_page(b, demo.url + "/")
        sign_in(b, OP, "browser-test")
        assert b.wait_for("window.leafLog.includes('locked')", 150), b.eval("window.leafLog")
        assert pressure_moves(b)
        before = b.eval("document.getElementById('cmdresult').textContent")
        answered = f"document.getElementById('cmdresult').textContent !== {json.dumps(before)}"
        assert b.hold_until("[data-testid=release]", answered, 20), "the page never answered"
        result = b.eval("document.getElementById('cmdresult').textContent")
        assert "accepted" in result, result
        assert b.wait_for("window.leafLog.some((l) => ['opening', 'detaching'].includes(l))", 20)
        assert b.wait_for(DETACHED, 90), (b.eval("window.leafLog"), b.eval(EVENT_NAMES))
        # the trial ends after the release and the station starts the next: the page shows the end
        # event and the next trial's approach, where the chart stays: the departing gear, still
        # seen in the touchdown zone for a moment, is no new landing
        back = (
            "(() => { const log = window.leafLog;"
            " const r = Math.max(log.lastIndexOf('opening'), log.lastIndexOf('detaching'));"
            " return r >= 0 && log.slice(r + 1).includes('approach')"
            f" && {EVENT_NAMES}.includes('end'); }})()"
        )
        assert b.wait_for(back, 20), (b.eval("window.leafLog"), b.eval(EVENT_NAMES))
        time.sleep(3.0)  # the vehicle is gone by now; nothing lands again
        log = b.eval("window.leafLog")
        r = max(i for i, leaf in enumerate(log) if leaf in ("opening", "detaching"))
        assert "touchdown" not in log[r + 1 :], log
        b.screenshot(tmp_path / "dashboard-uaav-trial.png")
        log = b.eval("window.leafLog")
        first_release = min(log.index(x) for x in ("opening", "detaching") if x in log)
        assert log.index("locked") < first_release
        trials = json.loads(b.eval("fetch('/api/trials').then((r) => r.text())"))
        assert trials, "the recorder listed no trial"
    finally:
        if b is not None:
            b.close()
        assert demo.stop() == 0, demo.text()[-3000:]
