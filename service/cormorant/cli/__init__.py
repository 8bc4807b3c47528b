"""The ``cormorant`` command line.

Each room of the package registers its own commands from a module here, so this file only
assembles them. Errors a user can fix are printed as one line with a non-zero exit, never a
traceback (see :func:`fail`).
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import NoReturn

import typer

app = typer.Typer(
    name="cormorant",
    help="Underwater docking station: simulate, perceive, decide, record, watch.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# one module a room; each defines register(app)
_COMMAND_MODULES = [
    "cormorant.cli.bus_tools",  # echo, pub, config
    "cormorant.cli.demo",  # demo, up
    "cormorant.cli.node",  # node
    "cormorant.cli.sim",  # sim
    "cormorant.cli.driver",  # driver
    "cormorant.cli.record",  # record, replay, trials
    "cormorant.cli.export",  # export
    "cormorant.cli.foxglove",  # foxglove (live WebSocket)
    "cormorant.cli.perceive",  # the `perceive` group and `marker` group
    "cormorant.cli.perceive_gear",  # perceive gear, clamp-map
    "cormorant.cli.perceive_marker",  # perceive marker, marker hue
    "cormorant.cli.perceive_tactile",  # perceive tactile
    "cormorant.cli.serve",  # serve
    "cormorant.cli.dashboard",  # dashboard
    "cormorant.cli.router",  # router
    "cormorant.cli.bench",  # bench
    "cormorant.cli.operator",  # status, cmd, selftest (through a dashboard)
]


def fail(message: str, code: int = 2) -> NoReturn:
    """Print a one-line error for the user and exit non-zero."""
    typer.echo(f"cormorant: error: {message}", err=True)
    raise typer.Exit(code)


def stop_on_sigterm(done: threading.Event | None = None) -> threading.Event:
    """``done`` (a new event if None), set by SIGTERM from now on: a long-running command installs
    this before it says it is up, so that a stop right after that line ends it cleanly."""
    event = threading.Event() if done is None else done
    signal.signal(signal.SIGTERM, lambda *_: event.set())
    return event


def run_until_stopped(done: threading.Event, duration_s: float) -> None:
    """Block until ``done`` is set (SIGTERM, or the command's own reason), Ctrl-C, or
    ``duration_s`` seconds have passed (0: no limit): how a long-running command ends."""
    try:
        done.wait(duration_s if duration_s > 0 else None)
    except KeyboardInterrupt:
        pass


@app.callback()
def _root(
    config: Path | None = typer.Option(
        None, "--config", "-c", help="YAML configuration file (else CORMORANT_CONFIG)"
    ),
    log_level: str = typer.Option("WARNING", "--log-level", help="DEBUG, INFO, WARNING, ERROR"),
) -> None:
    if config is not None:
        if not config.is_file():
            fail(f"config file {config} does not exist")
        os.environ["CORMORANT_CONFIG"] = str(config)
    logging.basicConfig(
        level=getattr(logging, log_level.upper(), logging.WARNING),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


for _name in _COMMAND_MODULES:
    importlib.import_module(_name).register(app)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)
