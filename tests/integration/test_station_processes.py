"""The station as one OS process per node, hit from outside: a perception process killed, a
driver process stopped and continued, a clamp test asked for with a vehicle held. What the
supervisor and the charts did is read on the bus.

One demo station runs for the whole module (its start costs tens of seconds on two cores)."""

from __future__ import annotations

import os
import re
import signal
import time
from collections.abc import Iterator

import pytest

from tests.conftest import wait_for
from tests.integration.test_browser import OP
from tests.integration.test_browser_cdp import HAVE_CHROMIUM, Browser
from tests.integration.test_checklist_clamp import rest
from tests.station import Station, watched_station


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    # the checklist listens half a second before it judges: its clamp step reaches the chart
    # while the vehicle is still held
    env = {"CORMORANT_DASHBOARD__OPERATOR_TOKEN": OP, "CORMORANT_SELFTEST__LISTEN_S": "0.5"}
    with watched_station(tmp_path_factory.mktemp("station"), env=env) as s:
        yield s


def test_a_killed_gear_process_runs_again_with_its_token(station: Station) -> None:
    w = station.watch
    before = w.node("gear")
    assert before is not None and before.state == "running" and before.pid
    t0 = time.monotonic()
    os.kill(before.pid, signal.SIGKILL)
    # the supervisor restarts it; it says so on the bus; its token and its results come back
    assert wait_for(
        lambda: (
            (n := w.node("gear")) is not None
            and n.state == "running"
            and n.pid != before.pid
            and n.restarts == before.restarts + 1
        ),
        30,
    ), station.out.read_text()[-3000:]
    assert wait_for(lambda: any(t > t0 and d == "perception-gear" and a for t, d, a in w.alive), 30)
    back = next(t for t, d, a in w.alive if t > t0 and d == "perception-gear" and a)
    names = [(e.kind, e.name) for e in w.events_since(t0)]
    assert ("supervisor", "node_died") in names and ("supervisor", "node_restarted") in names
    died = next(e for e in w.events_since(t0) if e.name == "node_died")
    assert died.values["node"] == "gear" and "SIGKILL" in died.values["last_exit"]
    assert wait_for(lambda: any(t > back for t in w.gear), 30)
    # perception is not a watched driver: the chart did not call an emergency for it
    assert not [e for e in w.events_since(t0) if e.kind == "emergency"]
    text = station.out.read_text()
    assert "gear" in text and "restarting gear" in text


def test_a_stopped_driver_while_locked_holds_the_vehicle(station: Station) -> None:
    """SIGSTOP of the ESP32 node (pressure and clamp) while a vehicle is held: its streams go
    stale and its tokens go, the chart holds the vehicle and says so; SIGCONT: they come back,
    the alarm clears, and the trial ends with the vehicle's own release."""
    w = station.watch
    assert wait_for(lambda: w.leaf() == "locked", 150), w.leaves_since(0)
    esp32 = w.node("esp32")
    assert esp32 is not None and esp32.pid
    t0 = time.monotonic()
    os.kill(esp32.pid, signal.SIGSTOP)
    try:
        assert wait_for(lambda: w.named(t0, "sensor_stale", stream="pressure"), 5)
        time.sleep(2.0)  # past the Zenoh link lease: the driver's tokens go too
    finally:
        os.kill(esp32.pid, signal.SIGCONT)
    t_cont = time.monotonic()
    stale = w.named(t0, "sensor_stale", stream="pressure")[0]
    assert stale.kind == "fault" and stale.values["key"] == "sensor/pressure"
    assert w.named(t0, "sensor_stale", stream="clamp")
    assert wait_for(lambda: w.named(t0, "sensor_fresh", stream="pressure"), 20)
    assert wait_for(lambda: w.named(t0, "hold_cleared"), 20)
    holding = w.named(t0, "holding")
    assert holding and all(h.kind == "alarm" for h in holding)
    # held all along: still locked, no command to open the jaws, no emergency
    assert set(w.leaves_since(t0)) == {"locked"}
    with w.lock:
        opens = [c for t, c in w.clamp_cmds if t0 <= t <= t_cont + 1.0 and c.action == "open"]
    assert not opens
    # the vehicle leaves when it wants to: released, never an emergency
    assert wait_for(
        lambda: any(e.kind == "trial" and e.name == "end" for e in w.events_since(t0)), 90
    )
    end = next(e for e in w.events_since(t0) if e.kind == "trial" and e.name == "end")
    assert end.values["outcome"] == "released", end
    assert not [e for e in w.events_since(t0) if e.kind == "emergency"]


def test_a_clamp_test_with_a_vehicle_held_is_refused(station: Station) -> None:
    """The checklist's clamp step asked for while a vehicle is on the clamp: the chart refuses
    the clamp test and says why, the jaws get no command, and the checklist fails its clamp step
    (and its tare: the platform is loaded)."""
    w, url = station.watch, station.url
    assert wait_for(lambda: w.leaf() == "locked", 150), w.leaves_since(0)
    t0 = time.monotonic()
    status, res = rest(url, "POST", "/api/checklist", "lee", {"clamp": True})
    assert status == 202, res
    run_id = res["id"]

    def finished() -> dict | None:  # type: ignore[type-arg]
        got = rest(url, "GET", "/api/checklist", "lee")[1]
        return got if got["id"] == run_id and not got["running"] else None

    res = wait_for(finished, 60, poll=0.5)
    assert res, rest(url, "GET", "/api/checklist", "lee")
    assert res["ok"] is False
    checks = {c["name"]: c for c in res["checks"]}
    assert checks["clamp"]["ok"] is False, checks["clamp"]
    # held, or (on a very busy machine) already being released: refused because of the vehicle
    why = (
        r"^refused: ('clamp_test' is not allowed in (locked|opening|detaching)"
        r"|clamp test refused: (the platform is not empty|a gear is in the touchdown zone))"
    )
    assert re.search(why, checks["clamp"]["detail"]), checks["clamp"]
    assert checks["tare"]["ok"] is False and "not empty" in checks["tare"]["detail"]
    refused = wait_for(lambda: [e for e in w.named(t0, "clamp_test") if e.kind == "refusal"], 10)
    assert refused and refused[0].reason in checks["clamp"]["detail"], w.named(t0, "clamp_test")
    with w.lock:
        tested = [c for t, c in w.clamp_cmds if t >= t0 and "clamp test" in c.reason]
    assert not tested, tested
    assert not {"test_closing", "test_opening"} & set(w.leaves_since(t0))


def test_a_stopped_driver_in_approach_closes_nothing(station: Station) -> None:
    """SIGSTOP of the ESP32 node with no vehicle held: stale, then lost; the documented reaction
    in approach is an emergency, whose safe state (open) is where the clamp is already."""
    w = station.watch
    assert wait_for(lambda: w.leaf() == "approach", 60)
    esp32 = w.node("esp32")
    assert esp32 is not None and esp32.pid
    t0 = time.monotonic()
    os.kill(esp32.pid, signal.SIGSTOP)
    try:
        assert wait_for(lambda: w.named(t0, "sensor_stale", stream="pressure"), 5)
        time.sleep(2.0)
    finally:
        os.kill(esp32.pid, signal.SIGCONT)
    assert wait_for(lambda: w.named(t0, "sensor_fresh", stream="pressure"), 20)
    with w.lock:
        closes = [c for t, c in w.clamp_cmds if t >= t0 and c.action in ("close", "move")]
    assert not closes
    leaves = set(w.leaves_since(t0))
    assert leaves <= {"approach", "emergency"}, leaves
    for e in w.events_since(t0):
        if e.kind == "emergency":
            assert "liveliness" in e.reason, e


@pytest.mark.skipif(not HAVE_CHROMIUM, reason="Debian chromium not installed")
def test_the_page_shows_a_restarted_node(station: Station) -> None:
    """The dashboard's processes table follows the supervisor without a reload: the gear process
    killed, its row shows a new pid and one more restart, and the kill as its last exit."""
    w = station.watch
    row = "document.querySelector('#processes tr[data-node=gear]')"
    cell = f"(i) => {row}.children[i].textContent"
    b = Browser()
    try:
        b.goto(station.url + "/")
        assert b.wait_for("window.cormorant && window.cormorant.ready === true", 60), b.console
        assert b.wait_for(f"!!{row} && ({cell})(1) === 'running'", 30), b.console
        pid, restarts = int(b.eval(f"({cell})(2)")), int(b.eval(f"({cell})(3)"))
        gear = w.node("gear")
        assert gear is not None and gear.pid == pid and gear.restarts == restarts
        os.kill(pid, signal.SIGKILL)
        back = (
            f"!!{row} && ({cell})(1) === 'running' && +({cell})(2) !== {pid}"
            f" && +({cell})(3) === {restarts + 1}"
        )
        assert b.wait_for(back, 60), (b.eval(f"{row} && {row}.textContent"), w.node("gear"))
        assert "SIGKILL" in b.eval(f"({cell})(4)")
        health = b.eval("fetch('/api/health').then((r) => r.json())")
        nodes = {n["name"]: n for n in health["processes"]["nodes"]}
        assert nodes["gear"]["restarts"] == restarts + 1 and nodes["gear"]["pid"] != pid
    finally:
        b.close()
