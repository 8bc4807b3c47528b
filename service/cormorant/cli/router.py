"""``cormorant router``: a Zenoh router from our configuration, for station + shore topologies.

A router is what links sessions that cannot reach each other directly: the station's processes
and a shore laptop over a tether or radio link, or several docks sharing one network. Every
Cormorant process connects to it (``bus.connect``), in peer or client mode; since every key is
namespaced ``cormorant/{dock}/...``, docks under one router never mix.

The router listens on ``--listen`` (default: ``bus.listen`` from the configuration, else
``tcp/0.0.0.0:7447``), may itself connect to other routers (``--connect``), and has multicast
scouting off unless configured. ``--zenoh-config FILE`` uses a Zenoh JSON5 file as it is instead
(``deploy/zenoh-router.json5``), for settings our configuration does not cover (TLS, ACLs).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import typer

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def register(app: typer.Typer) -> None:
    @app.command()
    def router(
        listen: list[str] = typer.Option(
            None, "--listen", "-l", help=f"endpoint(s) to listen on (default {DEFAULT_LISTEN})"
        ),
        connect: list[str] = typer.Option(
            None, "--connect", "-e", help="other routers to connect to"
        ),
        zenoh_config: Path = typer.Option(
            None, "--zenoh-config", help="a Zenoh JSON5 config file, used as it is"
        ),
        duration: float = typer.Option(0.0, "--duration", help="stop after S seconds (0 = never)"),
    ) -> None:
        """Run a Zenoh router that relays the bus between stations, docks and shore."""
        import zenoh

        from cormorant.bus.access import LinkAudit
        from cormorant.bus.session import zenoh_config as make_config
        from cormorant.bus.session import zenoh_log_from_env
        from cormorant.cli import fail, run_until_stopped, stop_on_sigterm
        from cormorant.config import ConfigError, load_settings
        from cormorant.supervisor.process import die_with_parent

        die_with_parent()
        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        if zenoh_config is not None:
            if not zenoh_config.is_file():
                fail(f"Zenoh config {zenoh_config} does not exist")
            try:
                conf = zenoh.Config.from_file(str(zenoh_config))
            except Exception as exc:
                fail(f"cannot read Zenoh config {zenoh_config}: {_first_line(exc)}")
            where = f"as configured in {zenoh_config}"
        else:
            cfg = settings.bus.model_copy(
                update={
                    "mode": "router",
                    "listen": list(listen or settings.bus.listen or [DEFAULT_LISTEN]),
                    "connect": list(connect or []),
                }
            )
            try:
                conf = make_config(cfg)
            except ValueError as exc:  # e.g. a TLS certificate without its key
                fail(str(exc))
            where = ", ".join(cfg.listen)
        zenoh_log_from_env()
        try:
            session = zenoh.open(conf)
        except Exception as exc:
            fail(f"cannot start the router on {where}: {_first_line(exc)}")
        audit = (
            LinkAudit(session, settings.bus)
            if settings.bus.command_publishers is not None
            else None
        )
        done = stop_on_sigterm()
        locators = [str(x) for x in _locators(session)]
        typer.echo(
            json.dumps({"router": str(session.info.zid()), "listening": locators or where}),
        )
        run_until_stopped(done, duration)
        if audit is not None:
            audit.close()
        session.close()


def _locators(session: object) -> list[object]:
    try:
        # the ignore below: the session is a zenoh.Session, passed as object since not every zenoh
        # 1.x has info.locators
        return list(session.info.locators())  # type: ignore[attr-defined]
    except Exception:  # not every zenoh-python 1.x exposes the locators
        return []


def _first_line(exc: Exception) -> str:
    """Zenoh's error text without its source locations, on one line."""
    text = str(exc).strip().splitlines()
    line = text[0] if text else type(exc).__name__
    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", line).strip()
