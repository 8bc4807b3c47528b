"""The driver twins: how a simulated device is made, and how a scenario's fault reaches it.

A twin reads and commands a :class:`~cormorant.sim.interface.WorldPort`: the world in this
process (``station.LockedWorld``, the one-process station of the tests and ``cormorant sim``) or
a world in another process (:class:`~cormorant.sim.link.RemoteWorld`, the station's processes).
Either way a twin is wrapped in :class:`FaultyDevice`, and a scenario's fault is applied by
:func:`apply_fault`, so both arrangements fail the same way:

- ``stop``: the twin stops publishing and drops its liveliness token (a dead device);
- ``freeze``: the twin keeps publishing its last reading, restamped (a stuck device);
- ``noise``: the readings get heavy noise (a failing sensor);
- ``stall``: the clamp's stepper stalls (fault ``stall``);
- ``resume``: back to normal.

:class:`TwinDrivers` is the twins of one driver process (``cormorant node esp32``: pressure
and clamp) against a world in another process.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.drivers.base import DeviceError
from cormorant.drivers.camera import SimStereoCamera
from cormorant.drivers.clamp import SimClamp
from cormorant.drivers.nav import SimNav
from cormorant.drivers.node import NODE_TYPES, DeviceNode
from cormorant.drivers.pressure import SimPressureArray
from cormorant.drivers.thrusters import SimThrusters
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import ClampCmd, ClampStatus, NavPose, WorldFault, WorldSample
from cormorant.sim.interface import WorldPort
from cormorant.sim.link import RemoteWorld, WorldUnavailable

log = logging.getLogger("cormorant.drivers")
DEVICES = ("stereo", "pressure", "clamp", "nav", "thrusters")
FAULT_KINDS = ("stop", "freeze", "noise", "stall", "resume")


class FaultyDevice:
    """Wraps a twin so a scenario fault can freeze or corrupt its readings; a world that cannot
    be read (another process gone quiet) is a device error, as a sensor's silence would be."""

    def __init__(self, inner: Any, clock: Clock, seed: int = 1) -> None:
        self.inner = inner
        self.clock = clock
        self.mode: str | None = None
        self._frozen: Any = None
        self._rng = np.random.default_rng(seed)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def set_mode(self, mode: str | None) -> None:
        self.mode = mode
        self._frozen = None

    def _filter(self, value: Any) -> Any:
        if self.mode == "freeze":
            if self._frozen is None:
                self._frozen = value
            return _restamp(self._frozen, self.clock.now())
        if self.mode == "noise":
            return _noisy(value, self._rng)
        return value

    def read(self) -> Any:
        try:
            value = self.inner.read()
        except WorldUnavailable as exc:
            raise DeviceError(str(exc)) from exc
        if isinstance(value, list):  # pressure: a batch of samples
            if self.mode == "freeze":
                if self._frozen is None and value:
                    self._frozen = value[0]
                if self._frozen is None:
                    return value
                return [_restamp(self._frozen, s.stamp, seq=s.seq) for s in value]
            return [self._filter(s) for s in value]
        return self._filter(value)

    def status(self) -> ClampStatus:
        try:
            # the ignore below: inner is the wrapped twin (typed Any: any device); _filter returns
            # what it is given
            return self._filter(self.inner.status())  # type: ignore[no-any-return]
        except WorldUnavailable as exc:
            raise DeviceError(str(exc)) from exc


def _restamp(value: Any, stamp: float, seq: int | None = None) -> Any:
    if isinstance(value, StereoPair):
        return StereoPair(stamp, value.left, value.right, value.seq, value.frame_id)
    update: dict[str, Any] = {"stamp": stamp}
    if seq is not None:
        update["seq"] = seq
    return value.model_copy(update=update)


def _noisy(value: Any, rng: np.random.Generator) -> Any:
    if isinstance(value, StereoPair):
        noise = rng.normal(0.0, 40.0, value.left.shape)
        left = np.clip(value.left + noise, 0, 255).astype(np.uint8)
        right = np.clip(value.right + rng.normal(0.0, 40.0, value.right.shape), 0, 255)
        return StereoPair(value.stamp, left, right.astype(np.uint8), value.seq, value.frame_id)
    if hasattr(value, "forces_n"):
        f = np.asarray(value.forces_n) + rng.normal(0.0, 2.0, 4)
        return value.model_copy(update={"forces_n": tuple(float(v) for v in f)})
    if isinstance(value, NavPose):
        p = np.asarray(value.position_m) + rng.normal(0.0, 0.2, 3)
        return value.model_copy(update={"position_m": tuple(float(v) for v in p)})
    return value


def make_twin(name: str, world: WorldPort, settings: Settings, clock: Clock, seed: int) -> Any:
    """The twin of device ``name`` on ``world``, wrapped for faults."""
    inner: Any
    if name == "stereo":
        inner = SimStereoCamera(world, clock, frame_timeout_s=2.0 / settings.drivers.stereo_rate_hz)
    elif name == "pressure":
        inner = SimPressureArray(
            world, settings.drivers.pressure_rate_hz, clock, external_pump=True
        )
    elif name == "clamp":
        inner = SimClamp(world, settings.clamp, clock)
    elif name == "nav":
        inner = SimNav(world, clock)
    elif name == "thrusters":
        inner = SimThrusters(world)
    else:
        raise ValueError(f"unknown device {name!r}; known: {', '.join(DEVICES)}")
    return FaultyDevice(inner, clock, seed=seed)


def apply_fault(
    node: DeviceNode, twin: FaultyDevice | None, kind: str, stop_clamp: Callable[[ClampCmd], None]
) -> bool:
    """Apply fault ``kind`` to one twin's node; False when the kind is unknown (ignored).

    ``stop_clamp`` is how a stalled stepper stops the jaws in the world."""
    if kind == "stop":
        node.suspend("fault stop")
    elif kind == "resume":
        node.resume()
        if twin is not None:
            twin.set_mode(None)
    elif kind in ("freeze", "noise") and twin is not None:
        twin.set_mode(kind)
    elif kind == "stall" and twin is not None and isinstance(twin.inner, SimClamp):
        twin.inner.guard.fault = "stall"
        stop_clamp(ClampCmd(stamp=node.clock.now(), action="stop", source="driver", reason="stall"))
    else:
        return False
    return True


def reset_twin(node: DeviceNode, twin: FaultyDevice | None) -> None:
    """A new world (the next trial): faults forgotten, a suspended twin back."""
    if twin is not None:
        twin.set_mode(None)
        if isinstance(twin.inner, SimClamp):
            twin.inner.guard.acknowledge()
    node.resume()


class TwinDrivers:
    """The twins of one driver process, on a world that steps in another (see the module doc).

    ``XNode(bus, settings, clock, twin factory)`` for each of ``devices``, all reading one
    :class:`RemoteWorld`; the pressure twin is pumped by each world sample as it arrives, the
    camera twin draws the world's scene frames (a process with no twin but the camera takes no
    samples), and the world's faults (``sim/world/fault``) are applied to the devices of this
    process.
    """

    def __init__(self, bus: Bus, settings: Settings, clock: Clock, devices: Iterable[str]) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        self.devices = tuple(devices)
        for d in self.devices:
            if d not in DEVICES:
                raise ValueError(f"unknown device {d!r}; known: {', '.join(DEVICES)}")
        stale = max(1.0, 0.5 * settings.bus.liveliness_timeout_s)
        self.world = RemoteWorld(bus, clock, stale_s=stale)
        self.twins: dict[str, FaultyDevice] = {}
        self.nodes: dict[str, DeviceNode] = {
            name: NODE_TYPES[name](bus, settings, clock, self._factory(name))
            for name in self.devices
        }
        self.faults_applied: list[dict[str, Any]] = []
        self._started = False

    def _factory(self, name: str) -> Callable[[], Any]:
        def make() -> Any:
            if name == "stereo":
                # the camera opens on a fresh scene frame and needs nothing else (its process
                # takes no samples when the camera is its only twin). Opened on the world's
                # samples, which come first, it failed its first read and dropped its token at
                # once, and the chart took that for a lost driver
                if not self.world.scene_fresh():
                    raise DeviceError("no scene from the simulated world yet")
            else:
                try:  # no world heard yet: not open, and the token stays down
                    self.world.latest()
                except WorldUnavailable as exc:
                    raise DeviceError(str(exc)) from exc
            twin = make_twin(name, self.world, self.settings, self.clock, self.settings.sim.seed)
            self.twins[name] = twin
            return twin

        return make

    def start(self) -> None:
        if self._started:
            return
        self._started = True
        # the world's samples only where a twin senses them: a camera-only process (the
        # ``stereo`` node) needs the scene frames alone, and 200 samples a second decoded for
        # nothing cost it CPU beside its renders
        samples = any(d != "stereo" for d in self.devices)
        if samples:
            self.world.on_sample.append(self._pump)
        self.world.on_fault.append(self._on_fault)
        self.world.start(samples=samples)
        if "stereo" in self.devices:
            self.world.on_frame.append(self._frame_heard)
            self.world.watch_scenes()
        for node in self.nodes.values():
            node.start()

    def _frame_heard(self) -> None:
        """A scene frame has come: a camera twin waiting for one opens now."""
        node = self.nodes["stereo"]
        if node.device is None:
            node.retry_now()

    def _pump(self, s: WorldSample) -> None:
        for name, node in self.nodes.items():  # the world is heard: a twin waiting opens now
            if node.device is None and name != "stereo":
                node.retry_now()
        twin = self.twins.get("pressure")
        if twin is not None and isinstance(twin.inner, SimPressureArray):
            twin.inner.pump(s.stamp, s.forces_n)

    def _on_fault(self, f: WorldFault) -> None:
        if f.kind == "restart":
            for name, node in self.nodes.items():
                reset_twin(node, self.twins.get(name))
            return
        node = self.nodes.get(f.device)
        if node is None:
            return  # a device of another process
        self.faults_applied.append({"t": self.clock.now(), "device": f.device, "kind": f.kind})
        log.warning("twin: fault %s on %s", f.kind, f.device)
        # the world's process has published the fault's event; this one only applies it
        apply_fault(node, self.twins.get(f.device), f.kind, self.world.clamp_command)

    def close(self) -> None:
        for node in self.nodes.values():
            node.close()
        self.world.close()
