"""``cormorant node NAME [--streams a,b]``: one node of the station in this process.

This is what the supervisor (``cormorant demo``, ``cormorant up``) and the systemd units run, one
process a node, so that ``ps`` shows which process is which (``cormorant node esp32 --streams
pressure,clamp``). The configuration comes as for every command (``--config``, environment); the
supervisor passes the station's choices (profile, scenario, endpoints) in the environment.

Once the node has started, one JSON line ``{"node": ..., "ready": true, ...}`` is printed: the
supervisor starts the next node after it. SIGTERM or SIGINT closes the node and exits 0.
"""

from __future__ import annotations

import json
import os
import signal
import threading

import typer


def register(app: typer.Typer) -> None:
    app.command(
        "warmup",
        help="Compile the perception and renderer kernels into the on-disk cache (run once after "
        "installing), so that a perception node starting or restarting loads them instead of "
        "compiling.",
    )(_warmup)

    @app.command()
    def node(
        name: str = typer.Argument(..., help="sim | stereo | esp32 | nav | thrusters | gear | ..."),
        streams: str = typer.Option(
            None, "--streams", help="what it serves, comma-separated (drivers: its devices)"
        ),
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock", help="dock id (default: settings)"),
    ) -> None:
        """Run one node of the station (see `cormorant up`) until SIGTERM."""
        from cormorant.cli import fail
        from cormorant.cli.driver import _open_bus
        from cormorant.clock import clock_for
        from cormorant.config import ConfigError, load_settings
        from cormorant.supervisor.nodes import KINDS, build_node, check_streams
        from cormorant.supervisor.process import die_with_parent

        die_with_parent()
        kind = KINDS.get(name)
        if kind is None:
            fail(f"unknown node {name!r}; one of: {', '.join(KINDS)}")
        try:
            chosen = check_streams(kind, [s.strip() for s in (streams or "").split(",") if s])
        except ValueError as exc:
            fail(str(exc))
        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        if connect:
            settings.bus.connect = list(connect)
        if dock:
            settings.dock = dock
        try:
            clock = clock_for(settings.sim.speed)
        except ValueError as exc:
            fail(str(exc))
        bus, session = _open_bus(settings)
        from cormorant.bus.report import BusReporter

        reporter = BusReporter(bus, name, period_s=settings.bus.report_period_s)
        nodes = []
        try:
            nodes = build_node(name, chosen, bus, settings, clock)
            for n in nodes:
                n.start()
            reporter.start()
        except Exception as exc:  # a node that cannot start: one line, then the supervisor retries
            reporter.close()
            for n in reversed(nodes):
                _close(n)
            bus.close()
            session.close()
            fail(f"cannot start node {name}: {str(exc).splitlines()[0] if str(exc) else exc!r}")
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        typer.echo(
            json.dumps({"node": name, "ready": True, "pid": os.getpid(), "streams": chosen}),
        )
        while not stop.wait(0.5):
            pass
        reporter.close()
        for n in reversed(nodes):
            _close(n)
        bus.close()
        try:
            session.close()
        except Exception:
            pass


def _warmup() -> None:
    """Compile perception's shared kernels, the gear pipeline's and the renderer's into the on-disk
    cache (once per installation)."""
    import time

    from cormorant.jit import cache_report
    from cormorant.perception import kernels as shared_kernels
    from cormorant.perception.gear import kernels as gear_kernels
    from cormorant.sim import render_kernels

    t0 = time.monotonic()
    shared_kernels.warm_up()
    gear_kernels.warm_up()
    render_kernels.warm_up()
    kernels = {**shared_kernels.kernels(), **gear_kernels.kernels(), **render_kernels.kernels()}
    report = {**cache_report(kernels), "seconds": round(time.monotonic() - t0, 2)}
    typer.echo(json.dumps(report))


def _close(node: object) -> None:
    try:
        # the ignore below: the node is typed object here; every node keeps the bus-node contract (a
        # close())
        node.close()  # type: ignore[attr-defined]
    except Exception as exc:
        typer.echo(f"cormorant: warning: {type(node).__name__} did not close: {exc}", err=True)
