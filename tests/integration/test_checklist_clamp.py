"""The pre-trial checklist's clamp step on the whole simulated station (``cormorant demo``, one
process per node, a real bus): ``cormorant selftest --clamp`` asks the dashboard, the dashboard
asks the statechart service (``clamp_test``), the chart commands the clamp's driver, and the gap
the driver reports on ``actuator/clamp/status`` is what is judged. The result is kept with the
trial being recorded: in the trial index and in the trial's MCAP file, as a download serves it.

Nothing lands in this module's scenario, so the platform stays empty; the refusal with a vehicle
held is in ``test_station_processes`` (its station lands one)."""

from __future__ import annotations

import io
import json
import threading
import time
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest
from cormorant.config import Settings
from cormorant.msgs.types import ClampStatus
from mcap.reader import make_reader

from tests.cli.test_cli_operator import run
from tests.conftest import wait_for
from tests.integration.test_browser import OP
from tests.station import Station, watched_station

EMPTY = """\
name: test-empty-platform
profile: uaav
description: nothing lands; the platform stays empty for the pre-trial checklist
duration_s: 3600
uaav:
  object: none
"""
#: the clamp's travel may take three times its nominal time here (two cores shared with other
#: work): a failure is then the clamp's, not the machine's; nothing is to be seen, so the camera
#: runs slower and leaves the cores to the rest
ENV = {
    "CORMORANT_DASHBOARD__OPERATOR_TOKEN": OP,
    "CORMORANT_SELFTEST__CLAMP_MARGIN": "3",
    "CORMORANT_DRIVERS__STEREO_RATE_HZ": "10",
}


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    with watched_station(tmp_path_factory.mktemp("checklist"), EMPTY, ENV) as s:
        yield s


def rest(url: str, method: str, path: str, name: str, body: Any = None) -> tuple[int, Any]:
    """One call of the dashboard's REST API as operator ``name``: (status, JSON answer)."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, data=data, method=method)
    req.add_header("Authorization", f"Bearer {OP}")
    req.add_header("X-Operator", name)
    req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read() or b"null")


def get(url: str, path: str) -> Any:
    status, ans = rest(url, "GET", path, "test")
    assert status == 200, (path, status, ans)
    return ans


def test_the_clamp_step_moves_the_empty_clamp_through_its_range_and_is_kept_with_the_trial(
    station: Station,
) -> None:
    w, url, c = station.watch, station.url, Settings().clamp
    assert wait_for(lambda: w.leaf() == "approach", 60), w.leaves_since(0)
    gaps: list[ClampStatus] = []
    lock = threading.Lock()

    def keep(st: ClampStatus) -> None:
        with lock:
            gaps.append(st)

    station.bus.subscribe("actuator/clamp/status", ClampStatus, keep)
    assert wait_for(lambda: bool(gaps), 20)

    # another operator holds the control lease: the clamp does not move, and the CLI says why
    assert rest(url, "POST", "/api/lease", "kim")[0] == 200
    held = run(url, "selftest", "--clamp", "--name", "lee")
    assert held.returncode == 1 and "held by kim" in held.stderr, (held.stdout, held.stderr)
    assert rest(url, "DELETE", "/api/lease", "kim")[0] == 200
    with w.lock:
        assert not [cmd for _, cmd in w.clamp_cmds if "clamp test" in cmd.reason]

    # the lease free: the checklist runs, and its clamp step moves the clamp
    with lock:
        n0 = len(gaps)
    t0 = time.monotonic()
    chk = run(url, "selftest", "--clamp", "--planned-trials", "1", "--name", "lee", "--json")
    res = json.loads(chk.stdout)
    assert chk.returncode == (0 if res["ok"] else 1), (chk.stdout, chk.stderr)
    assert [x["name"] for x in res["checks"]] == ["drivers", "calibration", "tare", "disk", "clamp"]
    clamp = res["checks"][-1]
    assert clamp["ok"] is True, clamp
    vals = clamp["values"]
    assert vals["closed_gap_m"] <= c.gap_min_m + 0.003 + 1e-9, vals
    assert vals["open_gap_m"] >= c.gap_open_m - 0.005 - 1e-9, vals
    assert 0 < vals["close_s"] <= vals["limit_s"] and 0 < vals["open_s"] <= vals["limit_s"], vals

    # through the chart to the driver: one close to the closed limit, then one open
    with w.lock:
        cmds = [cmd for _, cmd in w.clamp_cmds if "clamp test" in cmd.reason]
    assert [x.action for x in cmds] == ["close", "open"], cmds
    assert cmds[0].source == "operator" and cmds[0].target_gap_m == pytest.approx(c.gap_min_m)
    # and the driver's own reports, heard here too, went there and back
    with lock:
        seen = gaps[n0:]
    lowest = min(range(len(seen)), key=lambda i: seen[i].gap_m)
    assert seen[lowest].gap_m <= c.gap_min_m + 0.003, seen[lowest]
    assert any(st.gap_m >= c.gap_open_m - 0.005 for st in seen[lowest:]), seen[-1]
    assert wait_for(lambda: w.leaf() == "approach", 20), w.leaves_since(0)
    went = [e.target for e in w.events_since(t0) if e.kind == "transition"]
    assert went[:3] == ["test_closing", "test_opening", "approach"], went

    # kept with the trial being recorded (the one the next landing will be in): its index row
    # and the MCAP file a download serves
    # the recorder runs nicer than the drivers: on a busy machine it may be minutes behind
    trial = wait_for(
        lambda: next((t for t in get(url, "/api/trials") if t["end"] is None), None), 300, 1.0
    )
    assert trial, get(url, "/api/trials")
    row = wait_for(
        lambda: (get(url, f"/api/trials/{trial['id']}")["selftest"] or {}).get("id") == res["id"],
        300,
        poll=1.0,
    )
    assert row, get(url, f"/api/trials/{trial['id']}")["selftest"]
    kept_row = get(url, f"/api/trials/{trial['id']}")["selftest"]
    assert kept_row["checks"][-1]["name"] == "clamp" and kept_row["checks"][-1]["ok"] is True
    assert kept_row["operator"] == "lee" and "(asked by lee)" in kept_row["reason"]
    req = urllib.request.Request(f"{url}/api/trials/{trial['id']}/log")
    with urllib.request.urlopen(req, timeout=120) as r:
        data = r.read()
    reader = make_reader(io.BytesIO(data))
    kept = [
        json.loads(m.metadata["json"])
        for m in reader.iter_metadata()
        if m.name == "cormorant.selftest"
    ]
    mine = [k for k in kept if k["id"] == res["id"]]
    assert len(mine) == 1, [k["id"] for k in kept]
    assert mine[0]["operator"] == "lee" and mine[0]["checks"][-1] == clamp
