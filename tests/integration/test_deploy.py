"""Deployment: startup checks of every process, a router restart under running processes, and the
deploy/ files calling commands and options that exist."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import free_port, make_pki, wait_for

ROOT = Path(__file__).resolve().parents[2]
CLI = str(Path(sys.executable).with_name("cormorant"))


def env_of(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    env.update(
        {"CORMORANT_RECORD__ENABLED": "false", "CORMORANT_DASHBOARD__VISER_ENABLED": "false"}
    )
    env.update(extra)
    return env


def assert_one_line(res: subprocess.CompletedProcess, *needles: str) -> None:
    err = res.stderr.strip()
    assert res.returncode == 2, (res.returncode, res.stdout, err)
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and ".rs:" not in err, err  # no stack, no Rust source path
    for n in needles:
        assert n in err, (n, err)


def test_an_unreachable_zenoh_endpoint_is_one_line_and_exit_2() -> None:
    """The service and the dashboard in client mode, their router absent: a one-line reason
    naming the endpoint (the recorder and the bus tools open their session with the same code;
    the drivers' own check is in test_drivers_cli)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    env = env_of(CORMORANT_BUS__MODE="client", CORMORANT_BUS__CONNECT=json.dumps([endpoint]))
    commands = {
        "serve": ["serve"],
        "dashboard": ["dashboard", "--port", str(free_port())],
    }
    running = {
        name: subprocess.Popen(
            [CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        for name, args in commands.items()
    }
    for name, p in running.items():
        out, err = p.communicate(timeout=60)
        assert_one_line(subprocess.CompletedProcess(p.args, p.returncode, out, err), endpoint)
        assert "Timeout" in err or "unreachable" in err, (name, err)


def test_ports_in_use_are_one_line_and_exit_2() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        port = held.getsockname()[1]
        router = subprocess.run(
            [CLI, "router", "--listen", f"tcp/127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=60,
            env=env_of(),
        )
        assert_one_line(router, "cannot start the router", str(port))
        dash = subprocess.run(
            [CLI, "dashboard", "--port", str(port)],
            capture_output=True,
            text=True,
            timeout=60,
            env=env_of(CORMORANT_BUS__LISTEN=json.dumps([f"tcp/127.0.0.1:{free_port()}"])),
        )
        assert_one_line(dash, "cannot serve the dashboard", str(port))


def _health(port: int) -> dict[str, Any]:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=3) as r:
            return json.loads(r.read())
    except OSError:
        return {}


def _service_alive(port: int) -> bool:
    return bool(_health(port).get("nodes", {}).get("service", {}).get("alive"))


class _Procs:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, args: list[str], env: dict[str, str]) -> subprocess.Popen:
        with (self.tmp / f"{name}.log").open("a") as out:
            p = subprocess.Popen([CLI, *args], stdout=out, stderr=subprocess.STDOUT, env=env)
        self.procs[name] = p
        return p

    def logs(self) -> str:
        return "\n".join(
            f"--- {n}\n{(self.tmp / f'{n}.log').read_text(errors='replace')[-1500:]}"
            for n in self.procs
        )

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def _station_bus_env(endpoint: str, pki: Path) -> dict[str, str]:
    """The bus settings of deploy/station.yaml, its router moved to ``endpoint`` and its
    certificates made in ``pki`` (one for every process here: CN cormorant-service)."""
    import yaml

    bus = yaml.safe_load((ROOT / "deploy" / "station.yaml").read_text())["bus"]
    pki.mkdir(exist_ok=True)
    make_pki(pki, "station-ca", ["cormorant-service"])
    return env_of(
        CORMORANT_BUS__MODE=bus["mode"],
        CORMORANT_BUS__LISTEN=json.dumps(bus["listen"]),
        CORMORANT_BUS__CONNECT=json.dumps([endpoint]),
        CORMORANT_BUS__COMMAND_PUBLISHERS=json.dumps(bus["command_publishers"]),
        CORMORANT_BUS__TLS_ROOT_CA=str(pki / "station-ca.pem"),
        CORMORANT_BUS__TLS_CERTIFICATE=str(pki / "cormorant-service.pem"),
        CORMORANT_BUS__TLS_PRIVATE_KEY=str(pki / "cormorant-service.key"),
    )


def _state_stamp(port: int) -> float:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=3) as r:
            return float((json.loads(r.read()).get("state") or {}).get("stamp") or 0.0)
    except OSError:
        return 0.0


def test_station_processes_outlive_their_router(tmp_path: Path) -> None:
    """The station's layout (deploy/station.yaml: peers on loopback, meeting at the local
    router). A dashboard started before its router is degraded, not dead (ok false, no router);
    once the router is up, the service and the dashboard find each other; the router crashing
    does not separate them (they have meshed directly); the restarted router (systemd's
    Restart=always) is found again by the same processes. Ordering, not hard dependencies."""
    rport, dport = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{rport}"
    station = _station_bus_env(endpoint, tmp_path / "pki")
    ps = _Procs(tmp_path)
    try:
        ps.start("dashboard", ["dashboard", "--port", str(dport)], station)
        health = wait_for(lambda: _health(dport), 30)
        assert health, ps.logs()
        assert health["ok"] is False and not health["nodes"]["service"]["alive"]
        assert health["bus"]["routers"] == [] and health["bus"]["peers"] == []
        ps.start("router", ["router", "--listen", endpoint], env_of())
        ps.start("service", ["serve", "--profile", "uaav"], station)
        assert wait_for(lambda: _service_alive(dport), 30), ps.logs()
        assert _health(dport)["bus"]["routers"], "the dashboard is not linked to the router"

        ps.procs["router"].kill()  # a crash, not a clean stop
        ps.procs["router"].wait(5)
        assert wait_for(lambda: not _health(dport).get("bus", {}).get("routers"), 10)
        stamp = _state_stamp(dport)
        time.sleep(2.5)  # longer than the 1 s liveliness timeout and the 1 s state period
        assert _service_alive(dport), "the service vanished with the router\n" + ps.logs()
        assert _state_stamp(dport) > stamp, "the state stopped with the router"

        ps.start("router", ["router", "--listen", endpoint], env_of())
        assert wait_for(lambda: _health(dport).get("bus", {}).get("routers"), 20), ps.logs()
        assert _service_alive(dport)
        assert ps.procs["dashboard"].poll() is None and ps.procs["service"].poll() is None
    finally:
        ps.stop()


def _bus(mode: str, connect: str, dock: str, listen: list[str] | None = None) -> Any:
    from cormorant.bus.session import Bus, BusError
    from cormorant.config import BusConfig

    cfg = BusConfig(mode=mode, connect=[connect], listen=listen or [])  # type: ignore[arg-type]
    end = time.monotonic() + 20
    while True:
        try:
            return Bus(cfg, dock=dock)
        except BusError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


def test_station_routers_under_a_shore_router(tmp_path: Path) -> None:
    """Topology 3 of docs/deployment.md: each station has its router, the shore router connects
    to both (`cormorant router --connect ...`), the station processes are peers of their own
    router (station.yaml), the shore tools clients of the shore router. Each shore client sees its
    dock's samples and liveliness, never the other dock's."""
    from cormorant.msgs.types import PressureSample

    p1, p2, ps_ = free_port(), free_port(), free_port()
    ep = {n: f"tcp/127.0.0.1:{p}" for n, p in (("dock1", p1), ("dock2", p2), ("shore", ps_))}
    procs = _Procs(tmp_path)
    buses: list[Any] = []
    try:
        procs.start("router-dock1", ["router", "--listen", ep["dock1"]], env_of())
        procs.start("router-dock2", ["router", "--listen", ep["dock2"]], env_of())
        procs.start(
            "router-shore",
            ["router", "--listen", ep["shore"], "--connect", ep["dock1"], "--connect", ep["dock2"]],
            env_of(),
        )
        station = {d: _bus("peer", ep[d], d, ["tcp/127.0.0.1:0"]) for d in ("dock1", "dock2")}
        shore = {d: _bus("client", ep["shore"], d) for d in ("dock1", "dock2")}
        buses += [*station.values(), *shore.values()]
        got: dict[str, list[float]] = {"dock1": [], "dock2": []}
        alive: dict[str, list[tuple[str, bool]]] = {"dock1": [], "dock2": []}
        for d, b in shore.items():
            b.subscribe(
                "sensor/pressure", PressureSample, lambda m, d=d: got[d].append(m.forces_n[0])
            )
            b.watch_alive(lambda name, up, d=d: alive[d].append((name, up)))
        tokens = [station["dock1"].declare_alive("clamp"), station["dock2"].declare_alive("nav")]

        def publish_until_both_seen() -> bool:
            station["dock1"].publish(
                "sensor/pressure", PressureSample(stamp=0, forces_n=(1, 1, 1, 1))
            )
            station["dock2"].publish(
                "sensor/pressure", PressureSample(stamp=0, forces_n=(2, 2, 2, 2))
            )
            return bool(got["dock1"] and got["dock2"])

        assert wait_for(publish_until_both_seen, 20, poll=0.2), (got, procs.logs())
        assert set(got["dock1"]) == {1.0} and set(got["dock2"]) == {2.0}, got
        assert wait_for(lambda: ("clamp", True) in alive["dock1"], 10), alive
        assert wait_for(lambda: ("nav", True) in alive["dock2"], 10), alive
        assert all(n != "nav" for n, _ in alive["dock1"]) and all(
            n != "clamp" for n, _ in alive["dock2"]
        )
        for t in tokens:
            t.undeclare()
    finally:
        for b in reversed(buses):
            b.close()
        procs.stop()


# -- the deploy/ files call commands and options that exist -------------------------------------


def _options() -> dict[str, set[str]]:
    import typer.main
    from cormorant.cli import app

    group = typer.main.get_command(app)
    out: dict[str, set[str]] = {}
    for name, cmd in group.commands.items():  # type: ignore[attr-defined]
        opts: set[str] = set()
        for p in cmd.params:
            opts.update(p.opts)
            opts.update(p.secondary_opts)
        out[name] = opts
    return out


def _invocations() -> list[tuple[str, list[str]]]:
    """Every ``cormorant ...`` command line in deploy/: systemd ExecStart and the shore script."""
    found = []
    for unit in sorted((ROOT / "deploy" / "systemd").glob("*.service")):
        for line in unit.read_text().splitlines():
            if line.startswith("ExecStart="):
                found.append((unit.name, shlex.split(line.partition("=")[2])))
    script = ROOT / "deploy" / "shore-entrypoint.sh"
    for line in script.read_text().splitlines():
        line = line.strip()
        if line.startswith("cormorant "):
            found.append((script.name, shlex.split(re.sub(r'"\$\{[^}]*\}"', "X", line))))
    return found


def test_deploy_files_call_existing_commands_and_options() -> None:
    options = _options()
    calls = _invocations()
    assert {c[1][0].rsplit("/", 1)[-1] for c in calls} == {"cormorant"}
    seen = set()
    for where, argv in calls:
        command = argv[1]
        assert command in options, (where, command)
        seen.add(command)
        for arg in argv[2:]:
            if arg.startswith("-"):
                assert arg in options[command], (where, command, arg)
    assert {"router", "node", "recorder", "dashboard"} <= seen
    # every node of a station has a unit: each one `cormorant node NAME`
    from cormorant.supervisor.nodes import KINDS

    units = {u.name for u in (ROOT / "deploy" / "systemd").glob("*.service")}
    nodes = {argv[2] for w, argv in calls if argv[1] == "node" and not w.endswith("@.service")}
    templates = {w for w, argv in calls if argv[1] == "node" and w.endswith("@.service")}
    assert templates == {"cormorant-driver@.service", "cormorant-perception@.service"}, units
    assert nodes == {"sim", "service", "recorder", "dashboard"}
    assert {"stereo", "esp32", "nav", "thrusters", "gear", "tactile", "marker"} <= set(KINDS)


def test_shore_container_copies_what_the_dashboard_needs() -> None:
    text = (ROOT / "deploy" / "Containerfile").read_text()
    for path in (
        "service",
        "deploy/shore.yaml",
        "deploy/shore-entrypoint.sh",
    ):
        assert re.search(rf"^COPY {re.escape(path)}\b", text, re.M), path
        assert (ROOT / path).exists(), path


@pytest.mark.parametrize("name", ["station.yaml", "shore.yaml"])
def test_deploy_configs_name_a_router_endpoint(name: str) -> None:
    import yaml
    from cormorant.config import Settings

    s = Settings(**yaml.safe_load((ROOT / "deploy" / name).read_text()))
    assert all(re.fullmatch(r"(tcp|tls|quic)/[^:]+:\d+", e) for e in s.bus.connect), s.bus.connect
    assert s.dock and s.bus.mode in ("peer", "client")
