"""``cormorant serve``: the statechart service on the bus (and, on request, simulated drivers).

A station runs the service as ``cormorant node service``, one process among its nodes. ``serve``
is the same service with, on request, more in its one process, for benches and tests that put
several docks or network drills on one machine: ``--sim stereo,clamp`` runs the simulated twins of
those devices in this process (the world is stepped here); the other devices are expected from
real drivers or other processes on the same bus. ``--perception`` adds the perception nodes of
the profile. ``--diagram`` and ``--describe`` print the loaded chart (mermaid / JSON) and exit.
"""

from __future__ import annotations

import json
import signal
import threading
from typing import Any

import typer

DEVICES = ("stereo", "pressure", "clamp", "nav", "thrusters")


def _perception_nodes(bus: Any, settings: Any, clock: Any, profile: str) -> list[Any]:
    """The perception nodes the profile declares, built as ``cormorant node NAME`` builds them."""
    from cormorant.charts.profiles import profile_of
    from cormorant.supervisor.nodes import KINDS, build_node

    return [
        node
        for name in profile_of(profile).perception
        for node in build_node(name, KINDS[name].streams, bus, settings, clock)
    ]


def parse_devices(text: str | None) -> list[str]:
    """``stereo,clamp`` -> ["stereo", "clamp"]; ``all`` -> every device; unknown names fail."""
    from cormorant.cli import fail

    if not text:
        return []
    if text.strip() == "all":
        return list(DEVICES)
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in DEVICES]
    if bad:
        fail(f"unknown device {bad[0]!r} in --sim; known: {', '.join(DEVICES)}, all")
    return names


def wait_until_interrupted() -> None:
    """Block until SIGINT or SIGTERM. Both get an explicit handler: a library in the process may
    have taken SIGINT's default (KeyboardInterrupt) away, and then Ctrl-C would do nothing."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass


def register(app: typer.Typer) -> None:
    @app.command()
    def serve(
        profile: str = typer.Option(None, "--profile", help="uaav or auv (default: sim.profile)"),
        sim: str = typer.Option(
            None, "--sim", help="devices simulated in this process, e.g. stereo,clamp (or all)"
        ),
        scenario: str = typer.Option(None, "--scenario", help="scenario of the simulated world"),
        perception: bool = typer.Option(
            False, "--perception/--no-perception", help="also run the profile's perception nodes"
        ),
        speed: float = typer.Option(1.0, "--speed", help="simulated devices: 1 = real time"),
        diagram: str = typer.Option(None, "--diagram", help="print a profile's mermaid chart"),
        describe: str = typer.Option(None, "--describe", help="print a profile's chart as JSON"),
        dock: str = typer.Option(None, "--dock", help="dock id (default: settings)"),
    ) -> None:
        """Run the statechart service: bus messages in, decisions and actuator commands out."""
        from cormorant.charts.loader import ChartError
        from cormorant.cli import fail

        if diagram or describe:
            from cormorant.charts.diagram import describe as describe_chart
            from cormorant.charts.diagram import to_mermaid

            try:
                if diagram:
                    typer.echo(to_mermaid(diagram), nl=False)
                else:
                    typer.echo(json.dumps(describe_chart(describe), indent=2))
            except ChartError as exc:
                fail(str(exc))
            return
        from cormorant.bus.session import Bus, BusError
        from cormorant.charts.node import ServiceNode
        from cormorant.clock import ScaledClock, WallClock
        from cormorant.config import ConfigError, load_settings

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        from cormorant.charts.profiles import PROFILES

        profile = profile or settings.sim.profile
        if profile not in PROFILES:
            fail(f"--profile must be {' or '.join(PROFILES)}")
        devices = parse_devices(sim)
        if scenario:
            settings.sim.scenario = scenario
        elif not settings.sim.scenario.startswith(profile):
            settings.sim.scenario = PROFILES[profile].scenario
        if speed <= 0:
            fail("--speed must be > 0")
        clock = WallClock() if speed == 1.0 else ScaledClock(speed)
        if dock:
            settings.dock = dock
        try:
            bus = Bus(settings.bus, settings.dock)
        except (BusError, ValueError) as exc:
            fail(str(exc))
        nodes: list[Any] = []
        try:
            nodes.append(
                ServiceNode(
                    bus,
                    settings,
                    clock,
                    profile=profile,
                    scenario=settings.sim.scenario if devices else None,
                )
            )
            if perception:
                nodes += _perception_nodes(bus, settings, clock, profile)
            if devices:
                from cormorant.drivers.station import SimStation

                nodes.append(SimStation(bus, settings, clock, devices=devices, loop_trials=True))
            for n in nodes:
                n.start()
        except (ChartError, ValueError, ImportError, OSError) as exc:
            for n in reversed(nodes):
                n.close()
            bus.close()
            fail(f"cannot start the service: {exc}")
        where = ", ".join(settings.bus.listen + settings.bus.connect) or "peer (no endpoint)"
        typer.echo(
            f"cormorant serve: profile {profile}, dock {settings.dock}, bus {where}"
            + (f", simulating {','.join(devices)} ({settings.sim.scenario})" if devices else "")
        )
        wait_until_interrupted()
        for n in reversed(nodes):
            try:
                n.close()
            except Exception as exc:
                typer.echo(f"cormorant: warning: {type(n).__name__} did not close: {exc}", err=True)
        bus.close()
