"""`cormorant demo` (what `make demo` runs): prints where to look, runs one process per node,
publishes every key, stops and leaves no process behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from collections import Counter
from pathlib import Path

from cormorant.bus.session import Bus
from cormorant.msgs.types import NodesStatus

from tests.conftest import connect_config, free_port, wait_for

#: keys a uaav demo must keep publishing (suffixes of cormorant/dock1/)
UAAV_KEYS = {
    "sensor/stereo",
    "sensor/pressure",
    "actuator/clamp/status",
    "perception/gear",
    "perception/tactile",
    "state",
    "sim/truth",
}


def test_demo_prints_where_to_look_publishes_every_key_and_stops(tmp_path: Path) -> None:
    zport, hport = free_port(), free_port()
    env = dict(os.environ)
    env.update(
        CORMORANT_RECORD__DIRECTORY=str(tmp_path / "trials"),
        CORMORANT_DASHBOARD__VISER_PORT=str(free_port()),
    )
    env.pop("CORMORANT_OPERATOR_TOKEN", None)
    args = ["demo", "--port", str(hport), "--endpoint", f"tcp/127.0.0.1:{zport}"]
    out = tmp_path / "demo.out"
    with out.open("w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-c", "from cormorant.cli import main; main()", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=tmp_path,
        )
    bus = None
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while "Ctrl-C" not in out.read_text() and time.monotonic() < deadline:
            assert proc.poll() is None, out.read_text()
            time.sleep(0.2)
        text = out.read_text()
        assert f"http://127.0.0.1:{hport}/" in text, text
        assert "operator token" in text and f"tcp/127.0.0.1:{zport}" in text, text
        token = text.split("operator token", 1)[1].split()[0]
        assert len(token) >= 16

        seen: Counter[str] = Counter()
        bus = Bus(connect_config(zport), dock="dock1")
        bus.subscribe_raw(
            "cormorant/dock1/**", lambda k, _p: seen.update([k[len("cormorant/dock1/") :]])
        )
        deadline = time.monotonic() + 60
        while not UAAV_KEYS <= set(seen) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert UAAV_KEYS <= set(seen), f"never seen: {UAAV_KEYS - set(seen)}; seen {dict(seen)}"

        with urllib.request.urlopen(f"http://127.0.0.1:{hport}/api/health", timeout=10) as r:
            health = json.loads(r.read())
        for d in ("stereo", "pressure", "clamp"):
            assert health["drivers"][d]["token"], health["drivers"]
        assert bus.rejections.total == 0

        # one OS process a node, each named on its command line, as ps shows it
        status: list[NodesStatus] = []
        bus.subscribe("nodes", NodesStatus, status.append)
        assert wait_for(lambda: bool(status), 10)
        nodes = {n.name: n for n in status[-1].nodes}
        assert set(nodes) == {
            "router",
            "recorder",
            "sim",
            "stereo",
            "esp32",
            "tactile",
            "gear",
            "service",
            "dashboard",
        }
        for name, n in nodes.items():
            assert n.state == "running" and n.pid, n
            argv = Path(f"/proc/{n.pid}/cmdline").read_bytes().decode().split("\0")
            assert (["router"] if name == "router" else ["node", name]) == argv[
                2 : 2 + (1 if name == "router" else 2)
            ], argv
            pids.append(n.pid)
        esp32 = Path(f"/proc/{nodes['esp32'].pid}/cmdline").read_bytes().decode()
        assert "--streams\0pressure,clamp" in esp32
    finally:
        if bus is not None:
            bus.close()
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError("demo did not stop on SIGINT\n" + out.read_text()) from None
    assert rc == 0, out.read_text()
    assert "Traceback" not in out.read_text(), out.read_text()
    assert pids and not [p for p in pids if Path(f"/proc/{p}").exists()], "orphans left"
    for name in ("gear", "service", "esp32"):  # every line carries its node's name
        assert any(line.startswith(f"{name} ") for line in out.read_text().splitlines()), name
