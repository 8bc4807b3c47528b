"""``cormorant driver NAME``: one device (or the whole simulated station) on the bus.

NAME is ``stereo``, ``pressure``, ``clamp``, ``nav``, ``thrusters``, ``esp32`` (pressure and clamp
on one ESP32, one process holding the port) or ``station`` (the simulated world and every twin).
``--hardware`` drives the real device, ``--sim`` its simulated twin (a world of its own).

Startup checks give one line and exit 2, never a traceback: camera absent, serial port missing or
busy, calibration missing or not matching the camera's image size, Zenoh endpoint unreachable.
After startup, a device that fails is reopened with backoff while its liveliness token is down.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

import typer

DEVICE_NAMES = ("stereo", "pressure", "clamp", "nav", "thrusters", "esp32", "station")


def _open_bus(settings: Any) -> Any:
    """A bus that fails fast (one line) when a connect endpoint cannot be reached."""
    import zenoh

    from cormorant.bus.session import Bus, BusError, zenoh_config, zenoh_log_from_env
    from cormorant.cli import fail

    zenoh_log_from_env()
    try:
        conf = zenoh_config(settings.bus)
    except ValueError as exc:  # e.g. a TLS certificate without its key
        fail(str(exc))
    if settings.bus.connect:
        conf.insert_json5("connect/exit_on_failure", "true")
        conf.insert_json5("connect/timeout_ms", "2000")
    try:
        session = zenoh.open(conf)
    except Exception as exc:
        text = str(exc).strip().splitlines()
        where = ", ".join(settings.bus.connect or settings.bus.listen) or "(no endpoint)"
        reason = text[0].split(" at ")[0] if text else type(exc).__name__
        fail(f"Zenoh endpoint {where} unreachable: {reason}")
    try:
        return Bus(settings.bus, settings.dock, session=session), session
    except (BusError, ValueError) as exc:
        session.close()
        fail(str(exc))


def _first_then(opened: Any, factory: Any) -> Any:
    """A device factory that hands out the already-opened device first, then opens anew."""
    box = [opened]

    def make() -> Any:
        if box[0] is not None:
            dev, box[0] = box[0], None
            return dev
        return factory()

    return make


def _hardware_devices(name: str, settings: Any, clock: Any) -> list[tuple[Any, Any]]:
    """Open the real device(s) once (the startup checks): (node class, device factory) pairs."""
    from cormorant.cli import fail
    from cormorant.drivers.base import DeviceError
    from cormorant.drivers.hardware import hardware_factory
    from cormorant.drivers.node import NODE_TYPES

    devices = ("pressure", "clamp") if name == "esp32" else (name,)
    nodes: list[tuple[Any, Any]] = []
    opened: list[Any] = []
    try:
        for dev in devices:
            factory = hardware_factory(dev, settings, clock)
            nodes.append((NODE_TYPES[dev], _first_then(_keep(opened, factory()), factory)))
    except DeviceError as exc:
        for d in opened:
            d.close()
        fail(str(exc))
    return nodes


def _keep(opened: list[Any], dev: Any) -> Any:
    opened.append(dev)
    return dev


def register(app: typer.Typer) -> None:
    @app.command()
    def driver(
        name: str = typer.Argument(
            ..., help="stereo | pressure | clamp | nav | thrusters | esp32 | station"
        ),
        sim: bool = typer.Option(
            None, "--sim/--hardware", help="simulated twin or real device (default: drivers.NAME)"
        ),
        port: str = typer.Option(
            None, "--port", help="serial device of the ESP32 / nav / thrusters"
        ),
        baud: int = typer.Option(None, "--baud", help="serial line speed, bit/s"),
        camera: str = typer.Option(None, "--camera", help="left (or side-by-side) camera source"),
        camera_right: str = typer.Option(None, "--camera-right", help="right camera source"),
        calib: Path = typer.Option(None, "--calib", help="stereo calibration FileStorage YAML"),
        connect: list[str] = typer.Option(
            None, "--connect", "-e", help="Zenoh endpoint to connect to"
        ),
        listen: list[str] = typer.Option(None, "--listen", help="Zenoh endpoint to listen on"),
        dock: str = typer.Option(None, "--dock", help="dock id (default: settings)"),
        scenario: str = typer.Option(None, "--scenario", help="simulated scenario"),
        seed: int = typer.Option(None, "--seed", help="random seed of the simulated world"),
        speed: float = typer.Option(None, "--speed", help="simulation speed (1 = real time)"),
        duration: float = typer.Option(
            0.0, "--duration", help="stop after this many seconds (0 = run)"
        ),
        emulate: list[str] = typer.Option(
            None,
            "--emulate",
            help="station only: serve esp32 | nav | thrusters on a pty backed by the world "
            "(instead of the twin), for the real serial drivers",
        ),
    ) -> None:
        """Run one device driver (or the simulated station) on the bus until interrupted."""
        from cormorant.cli import fail
        from cormorant.clock import ScaledClock, WallClock
        from cormorant.config import ConfigError, load_settings

        if name not in DEVICE_NAMES:
            fail(f"unknown driver {name!r}; one of: {', '.join(DEVICE_NAMES)}")
        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        d = settings.drivers
        if dock:
            settings.dock = dock
        if connect or listen:
            settings.bus.connect = list(connect or [])
            settings.bus.listen = list(listen or [])
        elif not settings.bus.connect and not settings.bus.listen:
            settings.bus.connect = [settings.bus.demo_endpoint]
        if port:
            if name == "nav":
                d.nav_port = port
            elif name == "thrusters":
                d.thrusters_port = port
            else:
                d.serial_port = port
        if baud:
            if name == "nav":
                d.nav_baud = baud
            elif name == "thrusters":
                d.thrusters_baud = baud
            else:
                d.serial_baud = baud
        if camera:
            d.camera_left = camera
        if camera_right:
            d.camera_right = camera_right
        if calib:
            d.calibration = calib
        if scenario:
            settings.sim.scenario = scenario
        if seed is not None:
            settings.sim.seed = seed
        if speed is not None:
            settings.sim.speed = speed
        emulated = list(dict.fromkeys(emulate or []))
        for e in emulated:
            if e not in EMULATED:
                fail(f"--emulate {e!r}: one of {', '.join(EMULATED)}")
        if emulated and name != "station":
            fail("--emulate is for the station")
        devices = ("pressure", "clamp") if name == "esp32" else (name,)
        if name == "station":
            use_sim = True
        elif sim is None:
            use_sim = all(getattr(d, dv) == "sim" for dv in devices)
        else:
            use_sim = sim
        if use_sim:
            from cormorant.sim.scenarios import list_scenarios

            known = list_scenarios([settings.sim.scenarios_dir])
            if settings.sim.scenario not in known and not settings.sim.scenario.endswith(".yaml"):
                fail(f"unknown scenario {settings.sim.scenario!r}; known: {', '.join(known)}")

        # hardware runs on the wall clock; a simulated station may run faster (sim.speed)
        speed = settings.sim.speed if use_sim else 1.0
        if speed <= 0:
            fail(f"sim.speed must be > 0, not {speed}")
        clock = WallClock() if speed == 1.0 else ScaledClock(speed)
        hardware = [] if use_sim else _hardware_devices(name, settings, clock)
        bus, session = _open_bus(settings)
        nodes: list[Any] = []
        try:
            if use_sim:
                from cormorant.drivers.station import DEVICES, SimStation

                try:
                    station = SimStation(
                        bus,
                        settings,
                        clock,
                        devices=_station_devices(DEVICES, emulated)
                        if name == "station"
                        else devices,
                        loop_trials=name == "station",
                    )
                except Exception as exc:  # a world that cannot be built: one line
                    fail(f"cannot build the simulated world: {str(exc).splitlines()[0]}")
                nodes = [station]
                for e in emulated:
                    emu, path = _emulator(e, station, settings, clock)
                    nodes.append(emu)
                    typer.echo(f"{e} emulated on {path}")
            else:
                nodes = [cls(bus, settings, clock, factory) for cls, factory in hardware]
            for n in nodes:
                n.start()
            where = ", ".join(settings.bus.connect or settings.bus.listen)
            mode = "sim" if use_sim else "hardware"
            typer.echo(f"cormorant driver {name} ({mode}) on dock {settings.dock} via {where}")
            stop = threading.Event()
            signal.signal(signal.SIGTERM, lambda *_: stop.set())
            signal.signal(signal.SIGINT, lambda *_: stop.set())
            end = time.monotonic() + duration if duration > 0 else None
            while not stop.wait(0.2):
                if end is not None and time.monotonic() >= end:
                    break
            stats = _stats(nodes)
            typer.echo(json.dumps(stats))
        finally:
            for n in reversed(nodes):
                try:
                    n.close()
                except Exception:
                    pass
            bus.close()
            try:
                session.close()
            except Exception:
                pass


EMULATED = {"esp32": ("pressure", "clamp"), "nav": ("nav",), "thrusters": ("thrusters",)}


def _station_devices(all_devices: tuple[str, ...], emulated: list[str]) -> tuple[str, ...]:
    gone = {d for e in emulated for d in EMULATED[e]}
    return tuple(d for d in all_devices if d not in gone)


class _Emulator:
    """An emulator on a pty as a node of this command (start/close)."""

    def __init__(self, emu: Any) -> None:
        self.emu = emu

    def start(self) -> None:
        self.emu.start()

    def close(self) -> None:
        self.emu.close()


def _emulator(kind: str, station: Any, settings: Any, clock: Any) -> tuple[_Emulator, str]:
    """The device side of ``kind`` on a fresh pty, backed by the station's world."""
    from cormorant.drivers.esp32_emulator import Esp32Emulator, open_pty
    from cormorant.drivers.nav import NavEmulator
    from cormorant.drivers.thrusters import ThrusterEmulator

    master, slave, path = open_pty()
    w, c = station.world, settings.clamp
    emu: Any
    if kind == "esp32":
        emu = Esp32Emulator.for_world(
            master,
            w,
            clock,
            c.gap_open_m,
            c.gap_min_m,
            sample_rate_hz=settings.drivers.pressure_rate_hz,
            status_rate_hz=settings.drivers.clamp_status_rate_hz,
        )
    elif kind == "nav":
        emu = NavEmulator(master, clock=clock, world=w, rate_hz=settings.drivers.nav_rate_hz)
    else:
        emu = ThrusterEmulator(
            master, clock=clock, world=w, timeout_s=settings.drivers.thrusters_timeout_s
        )
    emu.adopt(master, slave)
    return _Emulator(emu), path


def _stats(nodes: list[Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for n in nodes:
        if hasattr(n, "truth_published"):  # the station itself
            out["sim"] = {
                "truth": n.truth_published,
                "steps": n.steps,
                "skipped_s": round(n.skipped_s, 3),
                "faults": n.faults_applied,
                "scenario": n.scenario,
                "seed": n.seed,
            }
        for name, node in getattr(n, "nodes", {n.name: n} if hasattr(n, "name") else {}).items():
            out[name] = dict(node.stats)
    return out
