"""Faults from outside the processes: SIGKILL and SIGSTOP of each node of a running station in
turn, while a vehicle is held (``locked``) and while one comes (``approach``), each against its
documented outcome (the table in ``docs/reliability.md``; ``OUTCOMES`` here is the same table).

Every row, whatever its outcome, must also show that the station came back by itself: the node
runs again (a killed one restarted by the supervisor, a stopped one continued), no other process
was restarted, and the pressure stream and the chart's state reach an outside client again. The
router's row is the Zenoh router restart: the nodes keep talking peer to peer, the outside
client's stream comes back through the new router, and no node restarts.

One station runs for the module (a long-hold landing looped by the world). The rows of one
phase follow each other, each waiting for its phase again. The default run keeps a few rows
(``FAST``); the sweep is ``-m slow``."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from cormorant.bus.codec import encode
from cormorant.msgs.types import OperatorCommand

from tests.conftest import wait_for
from tests.station import LONG_HOLD, Station, watched_station

NODES = ("router", "recorder", "stereo", "esp32", "tactile", "gear", "service", "sim", "dashboard")
PHASES = ("locked", "approach")
SIGNALS = ("SIGKILL", "SIGSTOP")
STOP_S = 3.0  # a stopped process stays stopped this long: past the bus's link lease
SETTLE_S = 8.0
EARLY_S = 15.0  # a row starts at most this long after its phase was entered
#: the long-hold landing held longer still: a locked row and what follows it fit in one hold
SCENARIO = LONG_HOLD.replace("duration_s: 90", "duration_s: 120").replace(
    "hold_s: 25", "hold_s: 50"
)  # what the station does after the node is back is watched this long
#: a row waits for its phase (up to a whole trial) and the first one for the station's start
pytestmark = pytest.mark.timeout(600)
FAST = {
    ("locked", "SIGKILL", "router"),
    ("locked", "SIGKILL", "esp32"),
    ("locked", "SIGKILL", "service"),
}


@dataclass(frozen=True)
class Outcome:
    """What a row may show between the fault and ``SETTLE_S`` after the node is back."""

    leaves: frozenset[str]  # the chart's states it may pass through
    emergency: bool  # whether an emergency is the documented reaction
    clamp: frozenset[str] = frozenset()  # the clamp commands it may send meanwhile


def _o(leaves: str, emergency: bool = False, clamp: str = "") -> Outcome:
    return Outcome(frozenset(leaves.split()), emergency, frozenset(clamp.split()))


HELD = _o("locked")  # held all along, no clamp command; alarms while an input is stale
#: in approach the landing may go on within the row's window (the vehicle comes on): touchdown,
#: a close confirmed by vision and touch, the lock. Nothing else closes the clamp.
LANDING = _o("approach touchdown clamping locked", clamp="close stop")
#: a watched driver's token gone before the lock: an emergency, whose safe state opens the clamp
DRIVER_LOST = _o("approach touchdown clamping emergency", emergency=True, clamp="close open")
#: (phase, signal, node) -> its documented outcome (docs/reliability.md, "Faults from outside
#: the processes"); every row has one.
OUTCOMES: dict[tuple[str, str, str], Outcome] = {
    ("locked", "SIGKILL", "router"): HELD,
    ("locked", "SIGSTOP", "router"): HELD,
    ("locked", "SIGKILL", "recorder"): HELD,
    ("locked", "SIGSTOP", "recorder"): HELD,
    ("locked", "SIGKILL", "stereo"): HELD,
    ("locked", "SIGSTOP", "stereo"): HELD,
    ("locked", "SIGKILL", "esp32"): HELD,
    ("locked", "SIGSTOP", "esp32"): HELD,
    ("locked", "SIGKILL", "tactile"): HELD,
    ("locked", "SIGSTOP", "tactile"): HELD,
    ("locked", "SIGKILL", "gear"): HELD,
    ("locked", "SIGSTOP", "gear"): HELD,
    # the drivers' devices are the world's twins: with the world gone they fail, their tokens
    # go (driver_lost) and the vehicle is held, as for any lost driver
    ("locked", "SIGKILL", "sim"): HELD,
    ("locked", "SIGSTOP", "sim"): HELD,
    ("locked", "SIGKILL", "dashboard"): HELD,
    ("locked", "SIGSTOP", "dashboard"): HELD,
    # the restarted service hears the clamp first (starting), then resumes the hold
    ("locked", "SIGKILL", "service"): _o("starting locked"),
    # continued, it stops the jaws where they are (the load it missed) and holds on
    ("locked", "SIGSTOP", "service"): _o("locked", clamp="stop"),
    ("approach", "SIGKILL", "router"): LANDING,
    ("approach", "SIGSTOP", "router"): LANDING,
    ("approach", "SIGKILL", "recorder"): LANDING,
    ("approach", "SIGSTOP", "recorder"): LANDING,
    ("approach", "SIGKILL", "stereo"): DRIVER_LOST,
    ("approach", "SIGSTOP", "stereo"): DRIVER_LOST,
    ("approach", "SIGKILL", "esp32"): DRIVER_LOST,
    ("approach", "SIGSTOP", "esp32"): DRIVER_LOST,
    ("approach", "SIGKILL", "tactile"): LANDING,
    ("approach", "SIGSTOP", "tactile"): LANDING,
    ("approach", "SIGKILL", "gear"): LANDING,
    ("approach", "SIGSTOP", "gear"): LANDING,
    # the restarted service hears the clamp open (starting) and watches for a landing again
    ("approach", "SIGKILL", "service"): _o(
        "starting approach touchdown clamping locked", clamp="close stop"
    ),
    # continued, it sees every token gone at once; they come back before the loss is
    # confirmed (charts.driver_lost_confirm_s), so no driver is lost (before: an emergency)
    ("approach", "SIGSTOP", "service"): LANDING,
    ("approach", "SIGKILL", "sim"): DRIVER_LOST,
    ("approach", "SIGSTOP", "sim"): DRIVER_LOST,
    ("approach", "SIGKILL", "dashboard"): LANDING,
    ("approach", "SIGSTOP", "dashboard"): LANDING,
}
#: the vehicle's own release may come within a row's window: what follows it is no outcome
RELEASE = _o("opening approach touchdown", clamp="open")


def _rows() -> Iterator[object]:
    # the phase innermost: a locked row, then an approach row in the next trial, then a locked
    # row in that same trial, so that one trial serves two rows
    for node in NODES:
        for sig in SIGNALS:
            for phase in PHASES:
                row = (phase, sig, node)
                marks: tuple[pytest.MarkDecorator, ...] = () if row in FAST else (pytest.mark.slow,)
                yield pytest.param(*row, id=f"{phase}-{sig}-{node}", marks=marks)


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    with watched_station(tmp_path_factory.mktemp("faults"), SCENARIO) as s:
        yield s


def _fresh_in(station: Station, phase: str) -> bool:
    """In ``phase``, entered less than ``EARLY_S`` ago: what the row sets off fits in it."""
    with station.watch.lock:
        states = list(station.watch.states)
    if not states or states[-1][1].leaf != phase:
        return False
    entered = states[-1][0]
    for t, st in reversed(states):
        if st.leaf != phase:
            break
        entered = t
    return time.monotonic() - entered < EARLY_S


def _reset(station: Station) -> None:
    """The operator's reset of a latched emergency (as the dashboard sends it)."""
    cmd = OperatorCommand(stamp=time.time(), command="reset")
    station.bus.query(station.bus.keys.service_command, encode(cmd))


def _pids(station: Station) -> dict[str, tuple[int | None, int]]:
    with station.watch.lock:
        last = station.watch.nodes[-1]
    return {n.name: (n.pid, n.restarts) for n in last.nodes}


@pytest.mark.parametrize(("phase", "sig", "node"), list(_rows()))
def test_a_node_killed_or_stopped(station: Station, phase: str, sig: str, node: str) -> None:
    w = station.watch
    last_reset = [0.0]

    def ready() -> bool:
        if w.leaf() == "emergency" and time.monotonic() - last_reset[0] > 5.0:
            last_reset[0] = time.monotonic()  # an earlier row's latched emergency: reset it
            _reset(station)
        return _fresh_in(station, phase) and w.all_running()

    assert wait_for(ready, 400), (
        w.leaf(),
        station.out.read_text()[-3000:],
    )
    before = _pids(station)
    pid, restarts = before[node]
    assert pid
    t0 = time.monotonic()
    if sig == "SIGKILL":
        os.kill(pid, signal.SIGKILL)
        back = wait_for(
            lambda: (
                (n := w.node(node)) is not None
                and n.state == "running"
                and n.pid != pid
                and n.restarts == restarts + 1
            ),
            90,
        )
    else:
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(STOP_S)
        finally:
            os.kill(pid, signal.SIGCONT)
        back = wait_for(lambda: (n := w.node(node)) is not None and n.state == "running", 30)
    assert back, (w.node(node), station.out.read_text()[-3000:])
    t_back = time.monotonic()
    # the streams reach an outside client again (through the router, restarted or not)
    assert wait_for(
        lambda: any(t > t_back for t in w.pressure) and any(t > t_back for t, _ in w.states), 30
    ), station.out.read_text()[-3000:]
    time.sleep(SETTLE_S)
    # no other process was restarted for it
    after = _pids(station)
    others = {k: v for k, v in after.items() if k != node}
    assert others == {k: v for k, v in before.items() if k != node}, (before, after)
    events = w.events_since(t0)
    with w.lock:
        clamp = {c.action for t, c in w.clamp_cmds if t >= t0}
    seen = {
        "leaves": sorted(set(w.leaves_since(t0))),
        "emergency": [e.reason for e in events if e.kind == "emergency"],
        "clamp": sorted(clamp),
        "faults": sorted(
            {
                f"{e.kind}:{e.name}" + (f"({e.values['stream']})" if "stream" in e.values else "")
                for e in events
                if e.kind not in ("trial", "supervisor")
            }
        ),
        "trial_end": [
            e.values.get("outcome") for e in events if e.kind == "trial" and e.name == "end"
        ],
        "back_after_s": round(t_back - t0, 1),
    }
    print(f"fault row {phase} {sig} {node}: {seen}")
    want = OUTCOMES[(phase, sig, node)]
    leaves, clamps = set(want.leaves), set(want.clamp)
    if "transition:release_intent" in seen["faults"]:
        leaves |= RELEASE.leaves
        clamps |= RELEASE.clamp
    try:
        assert set(seen["leaves"]) <= leaves, seen
        assert bool(seen["emergency"]) == want.emergency, seen
        assert clamp <= clamps, seen
    finally:
        if w.leaf() == "emergency":  # the operator's reset, so that the next row can run
            _reset(station)


def test_every_row_has_a_documented_outcome() -> None:
    """The sweep skips no row: each (phase, signal, node) has its outcome above."""
    assert set(OUTCOMES) == {(p, s, n) for p in PHASES for s in SIGNALS for n in NODES}
