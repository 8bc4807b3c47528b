"""``cormorant demo`` and ``cormorant up``: the station, one OS process per node, supervised.

``up`` runs the station of the configuration: the router, the recorder, the driver processes
(each device the real one or its twin, as ``drivers.<device>`` says; the simulated world when
any is a twin), the perception of the profile, the statechart service and the dashboard, each
as ``cormorant node NAME`` under one supervisor (``cormorant.supervisor``). ``demo`` is ``up``
with everything simulated, an operator token made up if none is set, and one trial after
another: what ``make demo`` runs.

Each node's log lines come out prefixed with its name; a node that dies is restarted with
backoff (an event on the bus and on the dashboard says so); Ctrl-C or SIGTERM stops the nodes in
order (the service first, so the drivers going away is not taken for their loss) and leaves no
process behind.
"""

from __future__ import annotations

import secrets
import signal
import threading
from typing import Any

import typer


def _station_options(
    settings: Any,
    profile: str | None,
    scenario: str | None,
    seed: int | None,
    speed: float | None,
    host: str | None,
    port: int | None,
) -> None:
    from cormorant.charts.profiles import PROFILES
    from cormorant.cli import fail

    if profile is not None:
        if profile not in PROFILES:
            fail(f"--profile must be {' or '.join(PROFILES)}")
        settings.sim.profile = PROFILES[profile].name
    profile = settings.sim.profile
    if scenario:
        settings.sim.scenario = scenario
    elif not settings.sim.scenario.startswith(profile):
        settings.sim.scenario = PROFILES[profile].scenario
    if seed is not None:
        settings.sim.seed = seed
    if speed is not None:
        if speed <= 0:
            fail("--speed must be > 0")
        settings.sim.speed = speed
    if host:
        settings.dashboard.host = host
    if port:
        settings.dashboard.port = port


def run_station(settings: Any, router: str, banner: list[str]) -> None:
    """Start the station's processes, print ``banner`` once they are up, run until a signal."""
    from cormorant.cli import fail
    from cormorant.clock import EPOCH_ENV, ScaledClock
    from cormorant.supervisor.plan import node_env, station_plan
    from cormorant.supervisor.station import StationSupervisor

    env = node_env(settings, router)
    if settings.sim.speed != 1.0:  # every node reads one scaled clock
        env[EPOCH_ENV] = ScaledClock(settings.sim.speed).epoch
    specs = station_plan(settings, router)
    station = StationSupervisor(settings, specs, router, env=env)
    stop = threading.Event()
    # explicit handlers: with Zenoh's threads running, the default SIGINT is not always seen
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        station.start()
    except Exception as exc:  # pragma: no cover - a supervisor that cannot spawn at all
        station.stop()
        fail(f"cannot start the station: {exc}")
    for line in banner:
        typer.echo(line)
    typer.echo(f"  nodes          {', '.join(s.name for s in specs)} (one process each)")
    typer.echo("Ctrl-C to stop.")
    while not stop.wait(0.5):
        pass
    typer.echo("stopping…")
    station.stop()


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
        from cormorant.cli import fail
        from cormorant.config import ConfigError, load_settings

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        _station_options(settings, profile, scenario, seed, speed, host, port)
        for device in ("stereo", "pressure", "clamp", "nav", "thrusters"):
            setattr(settings.drivers, device, "sim")
        router = endpoint or settings.bus.demo_endpoint
        _check_endpoint_free(router)
        _check_port(settings.dashboard.host, settings.dashboard.port)
        generated = settings.dashboard.operator_token is None
        if generated:
            from pydantic import SecretStr

            settings.dashboard.operator_token = SecretStr(secrets.token_urlsafe(18))
        url = f"http://{settings.dashboard.host}:{settings.dashboard.port}/"
        token = settings.dashboard.operator_token.get_secret_value()
        banner = [
            f"Cormorant demo: profile {settings.sim.profile}, scenario {settings.sim.scenario}",
            f"  dashboard      {url}",
            f"  REST / OpenAPI {url}docs",
            f"  Zenoh bus      {router}  (cormorant echo 'cormorant/**' -e {router})",
            f"  trial logs     {settings.record.directory}/",
        ]
        if generated:
            banner.append(f"  operator token {token}  (generated; set CORMORANT_OPERATOR_TOKEN)")
        run_station(settings, router, banner)

    @app.command()
    def up(
        profile: str = typer.Option(None, "--profile", help="uaav or auv (default: sim.profile)"),
        scenario: str = typer.Option(None, "--scenario", help="scenario, where a twin runs"),
        endpoint: str = typer.Option(
            None,
            "--endpoint",
            help="where the station's router listens (default bus.demo_endpoint)",
        ),
    ) -> None:
        """Run the station of the configuration: one supervised process per node."""
        from cormorant.cli import fail
        from cormorant.config import ConfigError, load_settings

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        _station_options(settings, profile, scenario, None, None, None, None)
        router = endpoint or settings.bus.demo_endpoint
        _check_endpoint_free(router)
        _check_port(settings.dashboard.host, settings.dashboard.port)
        url = f"http://{settings.dashboard.host}:{settings.dashboard.port}/"
        banner = [
            f"Cormorant station {settings.dock}: profile {settings.sim.profile}",
            f"  dashboard      {url}",
            f"  Zenoh router   {router}",
        ]
        if settings.dashboard.operator_token is None:
            banner.append("  control disabled: set CORMORANT_OPERATOR_TOKEN to command the station")
        run_station(settings, router, banner)


def _check_port(host: str, port: int) -> None:
    from cormorant.cli.dashboard import _check_port as check

    check(host, port)


def _check_endpoint_free(endpoint: str) -> None:
    """A router endpoint in use (another demo) is a one-line reason before anything starts."""
    import socket

    from cormorant.cli import fail

    proto, _, where = endpoint.partition("/")
    host, _, port = where.rpartition(":")
    if proto != "tcp" or not port.isdigit() or int(port) == 0:
        return
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host.strip("[]"), int(port)))
        except OSError as exc:
            why = f"{exc.strerror} (is another demo running? use --endpoint)"
            fail(f"cannot listen on {endpoint}: {why}")
