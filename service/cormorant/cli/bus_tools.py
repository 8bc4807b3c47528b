"""Everyday bus tools: ``cormorant echo KEY``, ``cormorant pub KEY JSON``, ``cormorant config``."""

from __future__ import annotations

import json
import threading
import time

import typer

from cormorant.bus.codec import CodecError, decode
from cormorant.bus.session import Bus, BusError
from cormorant.config import ConfigError, Settings, load_settings
from cormorant.config_reference import settings_markdown
from cormorant.msgs.stereo import StereoDecodeError, decode_stereo_header
from cormorant.msgs.types import MESSAGE_TYPES


def _settings(connect: list[str] | None, dock: str | None) -> Settings:
    try:
        s = load_settings()
    except (ConfigError, ValueError) as exc:
        from cormorant.cli import fail

        fail(str(exc).splitlines()[0])
    if dock:
        s.dock = dock
    if connect:
        s.bus.connect = list(connect)
        s.bus.listen = []
    elif not s.bus.connect and not s.bus.listen:
        s.bus.connect = [s.bus.demo_endpoint]
    return s


def open_bus(connect: list[str] | None, dock: str | None) -> Bus:
    """A bus for a command-line tool: by default a peer connecting to the demo endpoint."""
    from cormorant.cli import fail

    s = _settings(connect, dock)
    try:
        return Bus(s.bus, s.dock)
    except (BusError, ValueError) as exc:
        fail(str(exc))


def _describe(key: str, payload: bytes) -> str:
    if payload[:4] == b"CST1":
        try:
            h, _ = decode_stereo_header(payload)
            return json.dumps({"key": key, "stereo": h, "bytes": len(payload)})
        except StereoDecodeError as exc:
            return json.dumps({"key": key, "invalid": str(exc)})
    try:
        return json.dumps({"key": key, "value": json.loads(payload)})
    except (UnicodeDecodeError, json.JSONDecodeError):
        return json.dumps({"key": key, "bytes": len(payload)})


def register(app: typer.Typer) -> None:
    @app.command()
    def echo(
        key: str = typer.Argument(
            ..., help="key suffix (sensor/pressure) or full expression (cormorant/**)"
        ),
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock", help="dock id (default from config)"),
        count: int = typer.Option(0, "--count", "-n", help="stop after N messages (0 = never)"),
        duration: float = typer.Option(0.0, "--duration", help="stop after S seconds (0 = never)"),
    ) -> None:
        """Print every message on KEY as one JSON line (images are summarised)."""
        from cormorant.cli import run_until_stopped, stop_on_sigterm

        bus = open_bus(connect, dock)
        expr = key if key.startswith("cormorant/") else bus.keys.key(key)
        done = threading.Event()
        seen = [0]

        def on(k: str, payload: bytes) -> None:
            typer.echo(_describe(k, payload))
            seen[0] += 1
            if count and seen[0] >= count:
                done.set()

        bus.subscribe_raw(expr, on)
        stop_on_sigterm(done)
        run_until_stopped(done, duration)
        bus.close()

    @app.command()
    def pub(
        key: str = typer.Argument(..., help="key suffix, e.g. actuator/clamp/cmd"),
        payload: str = typer.Argument(..., help="JSON object; stamp defaults to now"),
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock"),
        raw: bool = typer.Option(False, "--raw", help="send as given, without validation"),
    ) -> None:
        """Publish one JSON message on KEY, validated against the key's message type."""
        from cormorant.cli import fail

        try:
            data = json.loads(payload)
        except json.JSONDecodeError as exc:
            fail(f"payload is not JSON: {exc}")
        if not isinstance(data, dict):
            fail("payload must be a JSON object")
        data.setdefault("stamp", time.time())
        suffix = key
        if key.startswith("cormorant/"):
            suffix = key.split("/", 2)[2] if key.count("/") >= 2 else key
        if not raw:
            mtype = MESSAGE_TYPES.get(suffix)
            if mtype is None:
                fail(f"no message type is known for {suffix!r}; use --raw to send anyway")
            try:
                decode(json.dumps(data).encode(), mtype)
            except CodecError as exc:
                fail(str(exc))
        bus = open_bus(connect, dock)
        time.sleep(0.3)  # let the session meet its peers before the one put
        bus.publish_bytes(suffix, json.dumps(data).encode())
        time.sleep(0.2)
        bus.close()

    @app.command("config")
    def config_cmd(
        markdown: bool = typer.Option(False, "--markdown", help="the reference as Markdown"),
        bus_doc: bool = typer.Option(False, "--bus-doc", help="the generated part of docs/bus.md"),
        web_types: bool = typer.Option(
            False, "--web-types", help="the page's typedefs (web/types.gen.js)"
        ),
    ) -> None:
        """Print the effective configuration (secrets redacted) or its reference."""
        if web_types:
            from cormorant.dashboard.web_types import web_types_js

            typer.echo(web_types_js(), nl=False)
            return
        if bus_doc:
            from cormorant.msgs.schema import bus_markdown

            typer.echo(bus_markdown())
            return
        if markdown:
            typer.echo(settings_markdown())
            return
        s = _settings(None, None)
        typer.echo(s.model_dump_json(indent=2))
