"""`cormorant router` relays between sessions that only know the router (station + shore)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cormorant.bus.session import Bus, BusError
from cormorant.config import BusConfig
from cormorant.msgs.types import PressureSample

from tests.conftest import free_port, until_routed, wait_for

ROOT = Path(__file__).resolve().parents[2]
CORMORANT = str(Path(sys.executable).parent / "cormorant")


def _client(port: int, dock: str) -> Bus:
    cfg = BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"])
    end = time.monotonic() + 20
    while True:
        try:
            return Bus(cfg, dock=dock)
        except BusError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


@pytest.fixture
def router_port() -> object:
    port = free_port()
    proc = subprocess.Popen(
        [CORMORANT, "router", "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert line, proc.stderr.read()  # type: ignore[union-attr]
        assert json.loads(line)["router"]
        yield port
    finally:
        proc.terminate()
        assert proc.wait(10) == 0  # SIGTERM is a clean stop


def test_router_relays_between_two_clients_and_keeps_docks_apart(router_port: int) -> None:
    station = _client(router_port, "dock1")
    shore = _client(router_port, "dock1")
    other_dock = _client(router_port, "dock2")
    try:
        got: list[int] = []
        wrong: list[str] = []
        shore.subscribe("sensor/pressure", PressureSample, lambda m: got.append(m.seq))
        shore.subscribe_raw(
            "cormorant/dock1/**", lambda k, p: None if "dock1" in k else wrong.append(k)
        )
        until_routed(station, "sensor/pressure")
        for i in range(20):
            station.publish(
                "sensor/pressure", PressureSample(stamp=i, forces_n=(1, 2, 3, 4), seq=i)
            )
            other_dock.publish(
                "sensor/pressure", PressureSample(stamp=i, forces_n=(0, 0, 0, 0), seq=1000 + i)
            )
            time.sleep(0.01)
        assert wait_for(lambda: len(got) >= 20)
        time.sleep(0.2)
        assert got == list(range(20)) and not wrong  # dock2's samples never reach dock1's keys
        # liveliness crosses the router too
        seen: list[tuple[str, bool]] = []
        shore.watch_alive(lambda d, a: seen.append((d, a)))
        tok = station.declare_alive("clamp")
        assert wait_for(lambda: ("clamp", True) in seen)
        tok.undeclare()
        assert wait_for(lambda: ("clamp", False) in seen)
    finally:
        for b in (other_dock, shore, station):
            b.close()


def test_router_errors_are_one_line(tmp_path: Path) -> None:
    res = subprocess.run(
        [CORMORANT, "router", "--zenoh-config", str(tmp_path / "nope.json5")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert res.returncode == 2 and "does not exist" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_deploy_router_config_is_valid_zenoh_json5() -> None:
    import zenoh

    conf = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh-router.json5"))
    assert json.loads(conf.get_json("mode")) == "router"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def _unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """A systemd unit file as {section: {key: [values]}} (keys may repeat)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            out[section] = {}
            continue
        key, _, value = line.partition("=")
        assert section is not None and _, f"{path.name}: {raw!r}"
        out[section].setdefault(key, []).append(value)
    return out


def test_station_units_restart_and_order_after_the_router() -> None:
    import typer.main
    from cormorant.cli import app

    commands = set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    units = sorted((ROOT / "deploy" / "systemd").glob("*.service"))
    names = {u.name for u in units}
    assert {
        "cormorant-router.service",
        "cormorant-driver@.service",
        "cormorant-service.service",
        "cormorant-recorder.service",
        "cormorant-dashboard.service",
    } <= names
    target = _unit(ROOT / "deploy" / "systemd" / "cormorant.target")
    wanted = " ".join(target["Unit"]["Wants"]).split()
    for u in units:
        unit = _unit(u)
        svc = unit["Service"]
        assert svc["Restart"][0] in ("always", "on-failure"), u.name
        exec_args = svc["ExecStart"][0].split()
        assert exec_args[0].endswith("/cormorant")
        assert exec_args[1] in commands, (u.name, exec_args[1])
        if u.name != "cormorant-router.service":
            assert "cormorant-router.service" in " ".join(unit["Unit"]["After"]), u.name
            # each process shows its own certificate on the station's TLS links
            env = " ".join(svc.get("Environment", []))
            assert "CORMORANT_BUS__TLS_CERTIFICATE=" in env, u.name
            assert "CORMORANT_BUS__TLS_PRIVATE_KEY=" in env, u.name
        base = u.name.replace("@.service", "@")
        if u.name == "cormorant-sim.service":  # a bench station's world, not a station's unit
            continue
        assert any(w.startswith(base) for w in wanted), f"{u.name} not in cormorant.target"


def test_station_units_rank_by_cpu_weight_as_by_nice() -> None:
    """Each station unit is a session of its own, so with the kernel's autogroups on and no CPU
    weight its ``Nice=`` would rank it only against its own threads. Every unit (and the tactile
    drop-in) sets ``CPUWeight=``, which gives it a CPU cgroup of its own, and the weights order
    the units as their nice levels do: a unit nicer than another never weighs more."""
    systemd = ROOT / "deploy" / "systemd"
    files = [*sorted(systemd.glob("*.service")), *sorted(systemd.glob("*.service.d/*.conf"))]
    ranks: dict[str, tuple[int, int]] = {}
    for f in files:
        svc = _unit(f)["Service"]
        assert "Nice" in svc and "CPUWeight" in svc, f.name
        ranks[f.name] = (int(svc["Nice"][-1]), int(svc["CPUWeight"][-1]))
    for a, (nice_a, weight_a) in ranks.items():
        assert 1 <= weight_a <= 10000, a
        for b, (nice_b, weight_b) in ranks.items():
            if nice_a < nice_b:
                assert weight_a > weight_b, (a, b)
            if nice_a == nice_b:
                assert weight_a == weight_b, (a, b)
    assert ranks["cormorant-dashboard.service"][0] == 0  # its page lagged seconds at nice 10


def test_deploy_configs_are_valid_settings() -> None:
    import yaml
    from cormorant.config import Settings

    for name in ("station.yaml", "shore.yaml"):
        data = yaml.safe_load((ROOT / "deploy" / name).read_text())
        s = Settings(**data)
        for section, values in data.items():
            if isinstance(values, dict):
                fields = type(getattr(s, section)).model_fields
                assert set(values) <= set(fields), (name, section, set(values) - set(fields))
        assert s.bus.connect and not s.bus.multicast_scouting


def test_deploy_router_config_has_the_access_control_our_settings_build() -> None:
    """deploy/zenoh-router.json5 writes out the rules `bus.command_publishers` builds; the two
    must not drift apart (both read by Zenoh, compared as Zenoh understood them)."""
    import zenoh
    from cormorant.bus.access import access_control

    cfg = BusConfig(
        tls_root_ca=Path("ca.pem"),
        tls_certificate=Path("c.pem"),
        tls_private_key=Path("c.key"),
        command_publishers=["cormorant-service"],
    )
    built = zenoh.Config()
    built.insert_json5("access_control", json.dumps(access_control(cfg)))
    deployed = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh-router.json5"))
    assert json.loads(deployed.get_json("access_control")) == json.loads(
        built.get_json("access_control")
    )
    tls = json.loads(deployed.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True
    endpoints = json.loads(deployed.get_json("listen/endpoints"))
    assert all(e.startswith(("tls/", "tcp/127.0.0.1:")) for e in endpoints), endpoints
