"""``cormorant status``, ``cmd`` and ``selftest`` as separate processes against a real dashboard
(uvicorn) on a real bus, with a statechart stand-in answering the commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode

from tests.conftest import connect_config, free_port, listen_config, wait_for
from tests.integration.test_browser import OP
from tests.integration.test_browser_operator import EstopService


@pytest.fixture
def door(tmp_path: Path, zport: int) -> Iterator[tuple[DashboardNode, EstopService]]:
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(port=free_port(), operator_token=OP, viser_enabled=False),
        record=RecordConfig(directory=tmp_path / "trials"),
    )
    bus = Bus(listen_config(zport), dock="test")
    peer = Bus(connect_config(zport), dock="test")
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    svc = EstopService(peer)
    yield node, svc
    svc.close()
    node.close()
    peer.close()
    bus.close()


def run(url: str, *args: str, token: str | None = OP) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    if token is not None:
        env["CORMORANT_OPERATOR_TOKEN"] = token
    argv = [sys.executable, "-c", "from cormorant.cli import main; main()", *args, "--url", url]
    return subprocess.run(argv, capture_output=True, text=True, env=env, timeout=120)


def test_status_cmd_and_selftest_through_the_dashboard(
    door: tuple[DashboardNode, EstopService],
) -> None:
    node, svc = door
    assert wait_for(lambda: node.app is not None, 10)
    url = node.url
    assert wait_for(lambda: "locked" in run(url, "status", "--json").stdout, 30)
    st = run(url, "status")
    assert st.returncode == 0, st.stderr
    assert st.stdout.startswith("dock test: locked (live)"), st.stdout
    assert "lease    free" in st.stdout and "health" in st.stdout
    # without the operator token a command is not even sent
    no = run(url, "cmd", "estop", token=None)
    assert no.returncode == 2 and "CORMORANT_OPERATOR_TOKEN" in no.stderr
    assert "estop" not in svc.commands
    bad = run(url, "cmd", "estop", token="wrong-token-123")
    assert bad.returncode == 1 and "401" in bad.stderr, bad.stderr
    # e-stop goes through the chart; a command the chart refuses says why and exits 1
    stop = run(url, "cmd", "estop", "--name", "lee", "--json")
    assert stop.returncode == 0, stop.stderr
    ans = json.loads(stop.stdout)
    assert ans["state"] == "emergency" and ans["operator"] == "lee"
    assert svc.commands == ["estop"]
    refused = run(url, "cmd", "release", "--name", "lee")
    assert refused.returncode == 1
    assert "not allowed in emergency" in refused.stderr, refused.stderr
    after = run(url, "status", "--events", "3")
    assert "emergency" in after.stdout.splitlines()[0]
    assert "op_estop" in after.stdout and "e-stop by lee" in after.stdout, after.stdout
    assert "lease    lee" in after.stdout  # release took the lease before the chart said no
    # the checklist: no driver holds a token here, so it is not ready and exits 1
    chk = run(url, "selftest", "--planned-trials", "1", "--name", "lee")
    assert chk.returncode == 1, (chk.stdout, chk.stderr)
    lines = chk.stdout.splitlines()
    assert lines[-1] == "NOT ready"
    assert any(line.startswith("FAIL drivers") for line in lines), lines
    assert run(url, "cmd", "jump").returncode == 2
