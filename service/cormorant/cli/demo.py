"""``cormorant demo``: the whole simulated station, service and dashboard in one process.

This is what ``make demo`` runs. It opens one bus that listens on the documented demo endpoint (so
outside Zenoh clients can watch and inject), starts the simulated station (world + driver twins),
the perception nodes of the profile, the statechart service, the recorder and the dashboard, prints
where to look, and keeps running trials one after another until interrupted.
"""

from __future__ import annotations

import secrets
import signal
import threading
from typing import Any

import typer

from cormorant.clock import ScaledClock, WallClock


def _node_factories(bus: Any, settings: Any, clock: Any, profile: str) -> list[Any]:
    """The demo's nodes, as constructors in start order (stopped in reverse).

    Each node is made only once the ones before it have started: the service announces its
    first trial as soon as it is made, and the recorder must already be listening.
    """
    from cormorant.charts.service import ServiceNode
    from cormorant.dashboard.node import DashboardNode
    from cormorant.drivers.station import SimStation
    from cormorant.record.recorder import RecorderNode

    made: list[Any] = []
    if settings.record.enabled:
        made.append(lambda: RecorderNode(bus, settings, clock))
    made.append(lambda: ServiceNode(bus, settings, clock, profile=profile))
    if profile == "uaav":
        from cormorant.perception.gear_node import GearNode
        from cormorant.perception.tactile_node import TactileNode

        made += [lambda: GearNode(bus, settings, clock), lambda: TactileNode(bus, settings, clock)]
    else:
        from cormorant.perception.marker_node import MarkerNode

        made.append(lambda: MarkerNode(bus, settings, clock))
    made.append(lambda: SimStation(bus, settings, clock))
    made.append(lambda: DashboardNode(bus, settings, clock))
    return made


def register(app: typer.Typer) -> None:
    @app.command()
    def demo(
        profile: str = typer.Option("uaav", "--profile", help="uaav (clamp platform) or auv"),
        scenario: str = typer.Option(None, "--scenario", help="default: <profile>-nominal"),
        seed: int = typer.Option(None, "--seed", help="random seed of the simulated world"),
        speed: float = typer.Option(1.0, "--speed", help="1 = real time; 2 = twice as fast"),
        host: str = typer.Option(None, "--host", help="dashboard host (default 127.0.0.1)"),
        port: int = typer.Option(None, "--port", help="dashboard port (default 8000)"),
        endpoint: str = typer.Option(None, "--endpoint", help="Zenoh endpoint to listen on"),
    ) -> None:
        """Run the simulated station, service, recorder and dashboard; print where to look."""
        from cormorant.bus.session import Bus, BusError
        from cormorant.cli import fail
        from cormorant.config import ConfigError, load_settings

        if profile not in ("uaav", "auv"):
            fail("--profile must be uaav or auv")
        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        settings.sim.profile = profile  # type: ignore[assignment]
        if scenario:
            settings.sim.scenario = scenario
        elif not settings.sim.scenario.startswith(profile):
            settings.sim.scenario = "uaav-nominal" if profile == "uaav" else "auv-iterative"
        if seed is not None:
            settings.sim.seed = seed
        settings.sim.speed = speed
        if host:
            settings.dashboard.host = host
        if port:
            settings.dashboard.port = port
        listen = endpoint or settings.bus.demo_endpoint
        settings.bus.listen = [listen]
        settings.bus.connect = []
        generated = settings.dashboard.operator_token is None
        if generated:
            from pydantic import SecretStr

            settings.dashboard.operator_token = SecretStr(secrets.token_urlsafe(18))
        try:
            bus = Bus(settings.bus, settings.dock)
        except BusError as exc:
            fail(f"{exc} (is another demo running? use --endpoint)")
        clock = WallClock() if speed == 1.0 else ScaledClock(speed)
        stop = threading.Event()
        nodes: list[Any] = []
        try:
            for make in _node_factories(bus, settings, clock, profile):
                nodes.append(make())
                nodes[-1].start()
        except Exception as exc:  # a node that cannot start: say which and why, in one line
            for n in reversed(nodes):
                n.close()
            bus.close()
            fail(f"cannot start the demo: {exc}")
        url = f"http://{settings.dashboard.host}:{settings.dashboard.port}/"
        token = settings.dashboard.operator_token.get_secret_value()  # type: ignore[union-attr]
        typer.echo(f"Cormorant demo: profile {profile}, scenario {settings.sim.scenario}")
        typer.echo(f"  dashboard      {url}")
        typer.echo(f"  REST / OpenAPI {url}docs")
        typer.echo(f"  Zenoh bus      {listen}  (cormorant echo 'cormorant/**' -e {listen})")
        typer.echo(f"  trial logs     {settings.record.directory}/")
        if generated:
            typer.echo(f"  operator token {token}  (generated; set CORMORANT_OPERATOR_TOKEN)")
        typer.echo("Ctrl-C to stop.")
        # explicit handlers: with Zenoh's threads running, the default SIGINT is not always seen
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        while not stop.wait(0.5):
            pass
        typer.echo("stopping…")
        # the service goes first, so that shutting the drivers down is not taken for their loss
        # (an emergency in the log of the last trial); the recorder goes last, to keep it all
        rank = {"ServiceNode": 0, "RecorderNode": 2}
        for n in sorted(reversed(nodes), key=lambda n: rank.get(type(n).__name__, 1)):
            try:
                n.close()
            except Exception as exc:
                typer.echo(f"cormorant: warning: {type(n).__name__} did not close cleanly: {exc}")
        bus.close()
