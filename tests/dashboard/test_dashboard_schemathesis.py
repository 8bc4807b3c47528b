"""The REST API against its own OpenAPI, tried by schemathesis as an outside client would.

A real uvicorn server (the dashboard node), a real Zenoh bus with a statechart stand-in that
refuses one command, and a recorded trial. schemathesis runs every check (``--checks all``: server
errors, documented statuses, content types, headers, response schemas, schema-invalid requests
refused and schema-valid ones accepted, ``ignored_auth``, ...) in all its phases, the stateful one
following the schema's links, once with each token and once with none. The work of a run is fixed
(examples per operation and phase, seeded), so a failure reproduces and a loaded machine makes it
slower, never shorter: about 500 requests a run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np
import pytest
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.msgs.stereo import StereoPair
from cormorant.record.index import TrialIndex

from tests.conftest import connect_config, free_port, listen_config
from tests.dashboard.test_dashboard_api import OP, VIEW, Responder, write_mcap

ST = str(Path(sys.executable).with_name("st"))
#: per operation and phase: the work of a run is fixed (seeded), its time follows the machine
MAX_EXAMPLES = 5
SEED = 17


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("st-trials")
    write_mcap(tmp / "t-0001.mcap", 20)
    idx = TrialIndex(tmp)
    idx.begin("t-0001", 100.0, "t-0001.mcap", profile="uaav", scenario="uaav-nominal")
    idx.finish("t-0001", 130.0, "released", {}, (tmp / "t-0001.mcap").stat().st_size, {})
    zport = free_port()
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(
            port=free_port(),
            operator_token=OP,
            viewer_token=VIEW,
            viser_enabled=False,
            command_timeout_s=0.5,
            lease_s=0.5,  # schemathesis's operators take the lease in turns
        ),
        record=RecordConfig(directory=tmp),
    )
    bus = Bus(listen_config(zport), dock="test")
    peer = Bus(connect_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    responder = Responder(peer, {"release": "release is not allowed in approach"})
    service = peer.declare_alive("service")  # a station that is ready (/readyz 200)
    image = np.full((48, 64, 3), 90, np.uint8)  # one camera frame, so left.jpg has one to give
    deadline = time.monotonic() + 10
    while node.hub is not None and node.hub.jpeg(0.0) is None:
        assert time.monotonic() < deadline, "the dashboard never got the camera frame"
        peer.publish_stereo(StereoPair(stamp=1.0, left=image, right=image))
        time.sleep(0.1)
    yield {"url": node.url, "dir": tmp}
    service.undeclare()
    responder.close()
    node.close()
    peer.close()
    bus.close()


@pytest.mark.parametrize("who", ["operator", "viewer", "nobody"])
def test_schemathesis_finds_no_failure(served: dict[str, Any], who: str, tmp_path: Path) -> None:
    headers = {
        "operator": [f"Authorization: Bearer {OP}"],
        "viewer": [f"Authorization: Bearer {VIEW}"],
    }
    args = [
        ST,
        "run",
        f"{served['url']}/openapi.json",
        "--checks",
        "all",
        "--phases",
        "examples,coverage,fuzzing,stateful",
        "--max-examples",
        str(MAX_EXAMPLES),
        "--seed",
        str(SEED),
        "--workers",
        "1",
        "--request-timeout",
        "5",
        "--no-color",
        "--report",
        "junit",
        "--report-dir",
        str(tmp_path),
    ]
    for h in headers.get(who, []):
        args += ["-H", h]
    res = subprocess.run(
        args, capture_output=True, text=True, timeout=180, env=dict(os.environ), cwd=tmp_path
    )
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-12000:]
    (report,) = tmp_path.glob("junit-*.xml")
    suite = ElementTree.parse(report).getroot()
    assert suite.get("failures") == "0" and suite.get("errors") == "0", out[-4000:]
    ran = {case.get("name") for case in suite.iter("testcase")}
    assert "Stateful tests" in ran and "POST /api/clamp" in ran, sorted(ran)
    assert len(ran) >= 24, sorted(ran)  # every operation of the schema, and the stateful run
    cases = [line.strip() for line in out.splitlines() if " generated, " in line]
    print(who, cases[-1] if cases else "?")  # the count docs/reliability.md quotes (pytest -s)
