"""Which processes a station runs, in which order and at which priority.

One process a node, linked only by the bus (a Zenoh router the nodes meet at, then peer to peer over
loopback, stereo pairs through shared memory). Every node starts once the router is up, all
together; the simulated world once every other node is ready, so a scenario starts when the
station watches. They stop in reverse order. Priorities
are nice levels, as on a real station: what keeps the vehicle safe and the data flowing (router,
world, drivers, tactile, service) runs at the default priority; what may fall behind without harm
(the stereo perception, the recorder) runs nicer, so that a busy computer slows the gear results
before it slows the pressure stream or a decision. The dashboard runs at the default priority as
well: it is light, and at nice 10 beside two CPU-bound processes its page updates lagged seconds
behind the station. Each node's session gets its nice level too (the kernel's autogroups: see
:mod:`cormorant.supervisor.process`).

========== ====== ===================================================================
node       nice   why
========== ====== ===================================================================
router     0      every link of the station goes through its discovery
recorder   5      must keep up on average, never ahead of a decision
stereo     0      a driver (the camera, or its twin rendering the world)
esp32      0      a driver: pressure array and clamp
nav        0      a driver (AUV profile)
thrusters  0      a driver (AUV profile)
tactile    0      on the clamp's decision path (contact, release intent), and cheap
gear       5      stereo perception: the heaviest load, may drop frames
marker     5      stereo perception (AUV profile)
service    0      the statecharts: every decision
sim        0      the simulated world is the physics the twins sense
dashboard  0      the operators' view: light, and nicer it lagged seconds behind
========== ====== ===================================================================
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from cormorant.charts.profiles import profile_of
from cormorant.config import Settings
from cormorant.supervisor.process import ProcessSpec

READY = '"ready": true'
NICE = {
    "router": 0,
    "recorder": 5,
    "sim": 0,
    "stereo": 0,
    "esp32": 0,
    "nav": 0,
    "thrusters": 0,
    "tactile": 0,
    "gear": 5,
    "marker": 5,
    "service": 0,
    "dashboard": 0,
}
#: the driver process of a device that does not run under its own name: the ESP32 board carries
#: the pressure array and the clamp (the devices of a profile are in its declaration,
#: ``cormorant.charts.profile.Profile.devices``)
BOARD = {"pressure": "esp32", "clamp": "esp32"}


def driver_processes(devices: Sequence[str]) -> list[tuple[str, str]]:
    """(process, its devices comma-separated) of ``devices``, in their order: ``stereo,
    pressure, clamp`` -> ``[("stereo", "stereo"), ("esp32", "pressure,clamp")]``."""
    procs: dict[str, list[str]] = {}
    for d in devices:
        procs.setdefault(BOARD.get(d, d), []).append(d)
    return [(name, ",".join(ds)) for name, ds in procs.items()]


def cormorant_exe() -> str:
    """The ``cormorant`` script of this installation (beside the running interpreter)."""
    exe = Path(sys.executable).with_name("cormorant")
    return str(exe) if exe.exists() else "cormorant"


def node_env(settings: Settings, router: str) -> dict[str, str]:
    """What every node of the station gets in its environment beyond the supervisor's own: the
    station's choices as configuration overrides (``CORMORANT_<SECTION>__<FIELD>``)."""
    env = {
        "CORMORANT_DOCK": settings.dock,
        "CORMORANT_BUS__MODE": "peer",
        "CORMORANT_BUS__CONNECT": json.dumps([router]),
        # each node listens on an ephemeral loopback port that the router hands to the others,
        # so nodes talk to each other directly and survive the router restarting
        "CORMORANT_BUS__LISTEN": json.dumps(["tcp/127.0.0.1:0"]),
        "CORMORANT_SIM__PROFILE": settings.sim.profile,
        "CORMORANT_SIM__SCENARIO": settings.sim.scenario,
        "CORMORANT_SIM__SEED": str(settings.sim.seed),
        "CORMORANT_SIM__SPEED": repr(settings.sim.speed),
        "CORMORANT_DASHBOARD__HOST": settings.dashboard.host,
        "CORMORANT_DASHBOARD__PORT": str(settings.dashboard.port),
        "CORMORANT_RECORD__DIRECTORY": str(settings.record.directory),
    }
    if settings.dashboard.operator_token is not None:
        env["CORMORANT_DASHBOARD__OPERATOR_TOKEN"] = (
            settings.dashboard.operator_token.get_secret_value()
        )
    return env


def station_plan(settings: Settings, router: str, exe: str | None = None) -> list[ProcessSpec]:
    """The processes of a station of profile ``settings.sim.profile`` (see the module doc).

    ``router`` is the endpoint the station's router listens on (and outside clients reach).
    The world (``sim``) runs when any device of the profile is simulated."""
    exe = exe or cormorant_exe()
    profile = profile_of(settings.sim.profile)
    router_spec = ProcessSpec(
        "router", [exe, "router", "--listen", router], NICE["router"], ready_line='"router"'
    )
    # every node needs only the router to start; they start together, which on a busy 2-core
    # machine saves most of a minute of one-after-another imports
    first = ("router",)
    specs = [router_spec]
    if settings.record.enabled:
        specs.append(_node(exe, "recorder", None, first))
    drivers = driver_processes(profile.devices)
    specs += [_node(exe, name, streams, first) for name, streams in drivers]
    specs += [_node(exe, name, None, first) for name in profile.perception]
    specs.append(_node(exe, "service", None, first))
    # the simulated world starts once the station watches and records: its scenario's vehicle
    # arrives then, not while the perception is still starting (a twin waits for the world,
    # token down)
    devices = [d for _, streams in drivers for d in streams.split(",")]
    if any(getattr(settings.drivers, d) == "sim" for d in devices):
        watchers = tuple(s.name for s in specs[1:])
        specs.append(_node(exe, "sim", None, watchers))
    specs.append(_node(exe, "dashboard", None, first))
    return specs


def _node(exe: str, name: str, streams: str | None, after: tuple[str, ...]) -> ProcessSpec:
    argv = [exe, "node", name] + (["--streams", streams] if streams else [])
    return ProcessSpec(name, argv, NICE[name], ready_line=READY, after=after)
