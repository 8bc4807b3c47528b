"""``cormorant dashboard``: the operator door on its own (e.g. a shore laptop through a router)."""

from __future__ import annotations

import signal
import socket
import threading

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def dashboard(
        host: str = typer.Option(None, "--host", help="address to serve on (default 127.0.0.1)"),
        port: int = typer.Option(None, "--port", help="port to serve on (default 8000)"),
        connect: list[str] = typer.Option(
            None, "--connect", "-e", help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447"
        ),
        viser_port: int = typer.Option(None, "--viser-port", help="loopback port of the 3D scene"),
        dock: str = typer.Option(None, "--dock", help="dock id to show (default: settings)"),
    ) -> None:
        """Serve the dashboard (REST, live stream, page, 3D scene) for the bus of one dock."""
        from cormorant.bus.session import Bus, BusError
        from cormorant.cli import fail
        from cormorant.clock import WallClock
        from cormorant.config import ConfigError, load_settings
        from cormorant.dashboard.node import DashboardNode

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        if host:
            settings.dashboard.host = host
        if port is not None:
            if not 0 < port < 65536:
                fail("--port must be 1-65535")
            settings.dashboard.port = port
        if viser_port is not None:
            settings.dashboard.viser_port = viser_port
        if connect:
            settings.bus.connect = list(connect)
        if dock:
            settings.dock = dock
        _check_port(settings.dashboard.host, settings.dashboard.port)
        try:
            bus = Bus(settings.bus, settings.dock)
        except (BusError, ValueError) as exc:
            fail(str(exc))
        node = DashboardNode(bus, settings, WallClock())
        try:
            node.start()
        except RuntimeError as exc:
            bus.close()
            fail(str(exc))
        typer.echo(
            f"Cormorant dashboard for dock {settings.dock}: {node.url}/  (API {node.url}/docs)"
        )
        if settings.dashboard.operator_token is None:
            typer.echo("  control disabled: set CORMORANT_OPERATOR_TOKEN to command the station")
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        try:
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        node.close()
        bus.close()


def _check_port(host: str, port: int) -> None:
    """A port in use is a one-line reason here, before uvicorn would log its own error."""
    from cormorant.cli import fail

    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, port))
    except OSError as exc:
        fail(f"cannot serve the dashboard on {host}:{port}: {exc.strerror or exc}")
