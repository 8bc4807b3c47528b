"""``cormorant foxglove``: serve the station's channels live to Foxglove, on loopback.

Runs :class:`cormorant.foxglove.node.FoxgloveNode` until Ctrl-C / SIGTERM: the same channels a
trial file holds, over the Foxglove WebSocket protocol on ``127.0.0.1:<foxglove.port>``. Set
``foxglove.enabled: true`` in the dashboard's configuration to reach it through the dashboard at
``/foxglove`` (under the viewer's session) from other machines.
"""

from __future__ import annotations

import json

import typer

from cormorant.clock import WallClock


def register(app: typer.Typer) -> None:
    @app.command()
    def foxglove(
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock", help="dock id (default from config)"),
        port: int = typer.Option(None, "--port", help="WebSocket port on 127.0.0.1"),
        duration: float = typer.Option(0.0, "--duration", help="stop after S seconds (0 = never)"),
    ) -> None:
        """Serve the trial channels live over the Foxglove WebSocket protocol (loopback)."""
        from cormorant.cli import fail, run_until_stopped, stop_on_sigterm
        from cormorant.cli.bus_tools import _settings, open_bus
        from cormorant.foxglove.node import FoxgloveNode

        settings = _settings(connect, dock)
        if port is not None:
            settings.foxglove.port = port
        bus = open_bus(connect, dock)
        node = FoxgloveNode(bus, settings, WallClock())
        try:
            node.start()
        except Exception as exc:  # the port is taken: one line, not a traceback
            bus.close()
            fail(f"cannot start the Foxglove server on 127.0.0.1:{settings.foxglove.port}: {exc}")
        typer.echo(json.dumps({"foxglove": f"ws://127.0.0.1:{node.port}", "dock": bus.keys.dock}))
        done = stop_on_sigterm()
        run_until_stopped(done, duration)
        node.close()
        bus.close()
