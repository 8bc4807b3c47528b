"""Who may command the station: mutual TLS and Zenoh's access control on real sessions.

The certificates are made here (a station CA, one certificate per process, and a stranger's CA).
A clamp driver (the real node, on the simulated clamp) runs with ``bus.command_publishers``; the
service's command moves it, another station process's command is dropped at the driver's
ingress, a wildcard put is rejected, and a peer without a station certificate cannot link at all.
The router test does the same through ``cormorant router`` built from our configuration.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from cormorant.bus.session import Bus, BusError
from cormorant.clock import WallClock
from cormorant.config import BusConfig, Settings
from cormorant.msgs.types import ClampCmd, ClampStatus

from tests.conftest import free_port, make_pki, until_routed, wait_for

CLI = str(Path(sys.executable).with_name("cormorant"))
SERVICE = "cormorant-service"
DASHBOARD = "cormorant-dashboard"
DRIVER = "cormorant-driver-esp32"


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("pki")
    make_pki(d, "station-ca", [SERVICE, DASHBOARD, DRIVER, "cormorant-router"])
    make_pki(d, "stranger-ca", ["stranger"])
    return d


def tls_bus(pki: Path, cn: str, ca: str = "station-ca", **fields: Any) -> BusConfig:
    return BusConfig(
        tls_root_ca=pki / f"{ca}.pem",
        tls_certificate=pki / f"{cn}.pem",
        tls_private_key=pki / f"{cn}.key",
        **fields,
    )


def client(cfg: BusConfig, port: int) -> Bus:
    return Bus(cfg.model_copy(update={"mode": "client", "connect": [f"tls/127.0.0.1:{port}"]}))


@pytest.fixture
def clamp_driver(pki: Path) -> Iterator[dict[str, Any]]:
    """The real clamp node on the simulated clamp, in a process whose bus lets only the service
    publish actuator commands."""
    from cormorant.drivers.clamp import SimClamp
    from cormorant.drivers.node import ClampNode
    from cormorant.sim import make_world

    port = free_port()
    cfg = tls_bus(pki, DRIVER, listen=[f"tls/127.0.0.1:{port}"], command_publishers=[SERVICE])
    bus = Bus(cfg, dock="dock1")
    world = make_world("uaav-nominal", 1)
    node = ClampNode(bus, Settings(), WallClock(), lambda: SimClamp(world))
    node.start()
    yield {"port": port, "bus": bus, "node": node}
    node.close()
    bus.close()


def _clamp_cmd(target: float) -> ClampCmd:
    return ClampCmd(stamp=time.time(), action="close", target_gap_m=target)


def test_only_the_service_may_move_the_clamp(
    pki: Path, clamp_driver: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    port, node = clamp_driver["port"], clamp_driver["node"]
    service = client(tls_bus(pki, SERVICE), port)
    intruder = client(tls_bus(pki, DASHBOARD), port)  # a station process, not the service
    statuses: list[ClampStatus] = []
    service.subscribe("actuator/clamp/status", ClampStatus, statuses.append)
    try:
        assert wait_for(lambda: statuses), "no clamp status reached the service"
        opened = statuses[-1].target_gap_m
        audit = clamp_driver["bus"].audit
        assert wait_for(lambda: len(audit.seen) >= 2), audit.seen
        assert {(cn, may) for _zid, cn, may in audit.seen} == {(SERVICE, True), (DASHBOARD, False)}
        assert any(
            DASHBOARD in r.getMessage() and "dropped" in r.getMessage() for r in caplog.records
        )

        until_routed(intruder, "actuator/clamp/cmd")
        for _ in range(10):  # the intruder's commands, concrete and wildcard
            intruder.publish("actuator/clamp/cmd", _clamp_cmd(0.05))
            intruder.session.put("cormorant/dock1/actuator/**", _clamp_cmd(0.04).model_dump_json())
            time.sleep(0.02)
        rejected = wait_for(
            lambda: clamp_driver["bus"].rejections.snapshot().get("cormorant/dock1/actuator/**")
        )
        assert rejected and rejected["count"] == 10, rejected
        time.sleep(0.3)
        assert node.commands == 0 and node.stats["refused"] == 0, node.stats
        assert statuses[-1].target_gap_m == opened

        service.publish("actuator/clamp/cmd", _clamp_cmd(0.05))  # the same command, the service's
        assert wait_for(lambda: node.commands == 1), node.stats
        assert wait_for(lambda: statuses[-1].target_gap_m == pytest.approx(0.05))
    finally:
        intruder.close()
        service.close()


def test_a_peer_without_a_station_certificate_cannot_link(
    pki: Path, clamp_driver: dict[str, Any]
) -> None:
    port = clamp_driver["port"]
    with pytest.raises(BusError):  # signed by another CA: the driver refuses the handshake
        client(tls_bus(pki, "stranger", ca="station-ca"), port)
    with pytest.raises(BusError):  # and plain TCP on the TLS port gets nowhere
        Bus(BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
    assert not clamp_driver["bus"].audit.seen


def test_the_router_forwards_no_command_from_the_shore(pki: Path, tmp_path: Path) -> None:
    """``cormorant router`` from our configuration: mutual TLS toward the shore, plain loopback
    toward the station's peers, and no actuator command through it but the service's. Zenoh's
    own log (RUST_LOG) names each dropped put."""
    outside, inside = free_port(), free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    env.update(
        {
            "CORMORANT_BUS__TLS_ROOT_CA": str(pki / "station-ca.pem"),
            "CORMORANT_BUS__TLS_CERTIFICATE": str(pki / "cormorant-router.pem"),
            "CORMORANT_BUS__TLS_PRIVATE_KEY": str(pki / "cormorant-router.key"),
            "CORMORANT_BUS__COMMAND_PUBLISHERS": json.dumps([SERVICE]),
            "RUST_LOG": "warn,zenoh::net::routing::interceptor::access_control=trace",
        }
    )
    log_path = tmp_path / "router.log"
    with log_path.open("w") as out:
        router = subprocess.Popen(
            [
                CLI,
                "--log-level",
                "INFO",
                "router",
                "--listen",
                f"tls/127.0.0.1:{outside}",
                "--listen",
                f"tcp/127.0.0.1:{inside}",
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
    station = None
    shore: list[Bus] = []
    try:
        assert wait_for(lambda: '"router"' in log_path.read_text(), 20), log_path.read_text()
        station = Bus(BusConfig(connect=[f"tcp/127.0.0.1:{inside}"]), dock="dock1")
        got: list[ClampCmd] = []
        station.subscribe("actuator/clamp/cmd", ClampCmd, got.append)
        shore_service = client(tls_bus(pki, SERVICE), outside)
        shore_dashboard = client(tls_bus(pki, DASHBOARD), outside)
        shore += [shore_service, shore_dashboard]
        until_routed(shore_dashboard, "actuator/clamp/cmd")  # through the router: the ACL
        until_routed(shore_service, "actuator/clamp/cmd")  # drops what it puts, not the route
        for _ in range(5):
            shore_dashboard.publish("actuator/clamp/cmd", _clamp_cmd(0.05))
        for _ in range(5):
            shore_service.publish("actuator/clamp/cmd", _clamp_cmd(0.06))
        assert wait_for(lambda: len(got) >= 5), got
        time.sleep(0.3)
        assert [c.target_gap_m for c in got] == [0.06] * 5  # the dashboard's five never arrived
        text = log_path.read_text()
        assert "is unauthorized to Put (ingress) on cormorant/dock1/actuator/clamp/cmd" in text
        assert f"certificate '{DASHBOARD}'" in text and "are dropped" in text
    finally:
        for b in shore:
            b.close()
        if station is not None:
            station.close()
        router.terminate()
        router.wait(10)


def test_a_certificate_without_its_key_is_a_one_line_error(pki: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    env["CORMORANT_BUS__TLS_CERTIFICATE"] = str(pki / f"{SERVICE}.pem")
    res = subprocess.run(
        [CLI, "router", "--listen", f"tls/127.0.0.1:{free_port()}"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert res.stderr.strip().count("\n") == 0 and "tls_private_key" in res.stderr, res.stderr
