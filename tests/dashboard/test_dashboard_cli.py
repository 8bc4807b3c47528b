"""``cormorant dashboard``: the door on its own, as a shore laptop would run it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from cormorant.bus.session import Bus
from cormorant.msgs.types import StateMsg

from tests.conftest import free_port, listen_config


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    code = "from cormorant.cli import main; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **(env or {})},
    )


def test_bad_port_is_a_one_line_error() -> None:
    r = run_cli("dashboard", "--port", "70000")
    assert r.returncode == 2
    assert r.stderr.strip() == "cormorant: error: --port must be 1-65535"


def test_dashboard_serves_a_remote_bus_and_stops_on_sigterm(tmp_path: Path, zport: int) -> None:
    bus = Bus(listen_config(zport), dock="shore")
    port = free_port()
    env = {
        **os.environ,
        "CORMORANT_DOCK": "shore",
        "CORMORANT_OPERATOR_TOKEN": "cli-op-token-99",
        "CORMORANT_RECORD__DIRECTORY": str(tmp_path),
        "CORMORANT_DASHBOARD__VISER_ENABLED": "false",
    }
    code = "from cormorant.cli import main; main()"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            code,
            "dashboard",
            "--port",
            str(port),
            "--connect",
            f"tcp/127.0.0.1:{zport}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        url = f"http://127.0.0.1:{port}"
        state = None
        end = time.monotonic() + 30
        while time.monotonic() < end:
            bus.publish(
                "state",
                StateMsg(
                    stamp=1.0,
                    profile="auv",
                    active=["station", "approach"],
                    leaf="approach",
                    since=1.0,
                ),
            )
            try:
                state = httpx.get(url + "/api/state", timeout=1).json()["state"]
            except httpx.HTTPError:
                state = None
            if state:
                break
            time.sleep(0.2)
        assert state is not None and state["leaf"] == "approach"
        r = httpx.post(url + "/api/estop", headers={"Authorization": "Bearer cli-op-token-99"})
        assert r.status_code == 503  # no service on that bus: said so, not a hang or a 500
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert f"{url}/" in out
        assert "cli-op-token-99" not in out + err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        bus.close()
