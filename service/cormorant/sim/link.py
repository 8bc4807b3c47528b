"""The simulated world across processes: the world's side (:class:`WorldServer`) and the driver
twins' side (:class:`RemoteWorld`).

On a station each device is a process of its own (``cormorant node esp32``, ``node stereo``...),
and so is each device's simulated twin: the world steps in the ``sim`` node, the camera twin
renders in the ``stereo`` node, the pressure and clamp twins run in the ``esp32`` node. What a
real device gets from the real world — light, load, the jaws' position — the twin gets from the
world's process over these simulator-only keys:

- ``sim/world/sample`` (:class:`~cormorant.msgs.types.WorldSample`): each physics step's sensor
  readings (the four forces, the clamp mechanism, the dead-reckoned pose);
- ``sim/world/scene`` (:mod:`cormorant.sim.scene_codec`): the instant the camera draws, at the
  camera's rate; ``sim/world/asset/{hash}`` answers for the textures it refers to;
- ``sim/world/command`` (:class:`~cormorant.msgs.types.WorldCommand`): what a twin does to the
  world (the clamp's move after its interlocks, an INS reset, thrust);
- ``sim/world/fault`` (:class:`~cormorant.msgs.types.WorldFault`): a scenario's fault for a twin,
  at its simulated time, and ``restart`` when a new world begins.

:class:`RemoteWorld` offers the twins the same methods as the world they would hold in one
process (:class:`~cormorant.sim.interface.SimWorld`'s device half), so the twins are the same
classes in both arrangements.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.clock import Clock
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    NavPose,
    NavReset,
    ThrusterCmd,
    WorldCommand,
    WorldFault,
    WorldSample,
)
from cormorant.sim.render import RenderSetup, Scene, StereoRenderer
from cormorant.sim.scene_codec import (
    AssetTable,
    SceneDecodeError,
    SceneDecoder,
    SceneFrame,
    check_frame,
    encode_asset,
    encode_frame,
    scene_textures,
)

log = logging.getLogger("cormorant.sim")


class WorldUnavailable(RuntimeError):
    """The world's process has not been heard (yet, or for too long); the message says which."""


class WorldServer:
    """The world's process side: publishes samples and scene frames, takes the twins' commands.

    ``apply(cmd)`` is called with each :class:`WorldCommand` (from a Zenoh thread); the owner
    applies it to the world under the world's lock.
    """

    def __init__(self, bus: Bus, apply: Callable[[WorldCommand], None]) -> None:
        self.bus = bus
        self.assets = AssetTable()
        #: the previous world's textures, for its frames still on their way to a camera twin
        self._previous = AssetTable()
        self._seq = 0
        self.samples = 0
        self.frames = 0
        self._handles = [
            bus.subscribe(K.WORLD_COMMAND, WorldCommand, apply),
            bus.queryable(bus.keys.world_asset("*"), self._answer_asset),
        ]

    def _answer_asset(self, key: str, _payload: bytes) -> bytes | None:
        aid = key.rsplit("/", 1)[-1]
        arr = self.assets.get(aid)
        if arr is None:
            arr = self._previous.get(aid)
        return None if arr is None else encode_asset(arr)

    def publish_sample(self, sample: WorldSample) -> None:
        self.bus.publish(K.WORLD_SAMPLE, sample)
        self.samples += 1

    def publish_scene(
        self, stamp: float, scene: Scene, scene_T_camera: np.ndarray, setup: RenderSetup
    ) -> None:
        frame = SceneFrame(stamp, scene_T_camera, scene, setup, self._seq)
        self._seq += 1
        self.bus.publish_bytes(K.WORLD_SCENE, encode_frame(frame, self.assets))
        self.frames += 1

    def publish_fault(self, stamp: float, device: str, kind: str) -> None:
        self.bus.publish(K.WORLD_FAULT, WorldFault(stamp=stamp, device=device, kind=kind))

    @staticmethod
    def prepare(scene: Scene) -> AssetTable:
        """The textures of a new world's ``scene``, hashed: called in the thread that builds the
        next trial's world, so that its first frame does not hash megabytes of textures on the
        world's stepping thread (which would stall the pressure and truth streams)."""
        table = AssetTable()
        for arr in scene_textures(scene):
            table.ref(arr)
        return table

    def new_world(self, assets: AssetTable | None = None) -> None:
        """A new world's textures (from :meth:`prepare`, else hashed as frames refer to them)
        replace the old world's, which are kept one world longer for frames on their way."""
        self._previous, self.assets = self.assets, assets if assets is not None else AssetTable()

    def close(self) -> None:
        handles, self._handles = self._handles, []
        self.bus.undeclare(handles)


class RemoteWorld:
    """The driver twins' view of a world stepping in another process.

    It holds the newest :class:`WorldSample` and scene frame. ``on_sample`` callbacks run for
    every sample as it arrives (the pressure twin samples there, so each pressure sample is the
    world at its step however late this process runs); ``on_fault`` callbacks for every fault.
    Readings older than ``stale_s`` (a stopped world) raise :class:`WorldUnavailable`, which the
    twins turn into a device error: their liveliness tokens drop, as a sensor's would.
    """

    def __init__(self, bus: Bus, clock: Clock, stale_s: float = 1.0) -> None:
        self.bus = bus
        self.clock = clock
        self.stale_s = stale_s
        self._lock = threading.Condition()
        self._sample: WorldSample | None = None
        self._sample_at: float | None = None
        self._frame_bytes: bytes | None = None
        self._frame_at: float | None = None
        self._frame_n = 0
        self._drawn_n = 0
        self._decoder = SceneDecoder(self._fetch_asset)
        self._good: SceneFrame | None = None  # the newest frame that decoded
        self._renderers: dict[int, tuple[RenderSetup, StereoRenderer]] = {}
        self.on_sample: list[Callable[[WorldSample], None]] = []
        self.on_fault: list[Callable[[WorldFault], None]] = []
        self.on_frame: list[Callable[[], None]] = []
        self.samples = 0
        self.frames = 0
        self.rendered = 0
        self._handles: list[Any] = []

    def start(self, samples: bool = True) -> RemoteWorld:
        """Subscribe to the world's faults and, with ``samples``, to its samples (200 a second:
        a process whose only twin is the camera needs none of them, and decoding them would
        cost it CPU for nothing)."""
        if not self._handles:
            self._handles = [self.bus.subscribe(K.WORLD_FAULT, WorldFault, self._on_fault)]
            if samples:
                self._handles.append(
                    self.bus.subscribe(K.WORLD_SAMPLE, WorldSample, self._on_sample)
                )
        return self

    def watch_scenes(self) -> None:
        """Subscribe to the scene frames too (the camera twin's process only: 30 frames/s)."""
        self._handles.append(
            self.bus.subscribe_raw(self.bus.keys.key(K.WORLD_SCENE), self._on_frame)
        )

    def close(self) -> None:
        handles, self._handles = self._handles, []
        self.bus.undeclare(handles)
        with self._lock:
            self._lock.notify_all()

    # -- from the bus ---------------------------------------------------------------------------
    def _on_sample(self, s: WorldSample) -> None:
        with self._lock:
            self._sample, self._sample_at = s, self.clock.monotonic()
            self.samples += 1
        for cb in list(self.on_sample):
            cb(s)

    def _on_fault(self, f: WorldFault) -> None:
        for cb in list(self.on_fault):
            cb(f)

    def _on_frame(self, key: str, payload: bytes) -> None:
        try:  # a payload that is no scene frame never replaces the last one
            check_frame(payload)
        except SceneDecodeError as exc:
            self.bus.rejections.reject(key, str(exc))
            return
        with self._lock:
            self._frame_bytes, self._frame_at = payload, self.clock.monotonic()
            self._frame_n += 1
            self.frames += 1
            self._lock.notify_all()
        for cb in list(self.on_frame):
            cb()

    def _fetch_asset(self, aid: str) -> bytes | None:
        got = self.bus.query(self.bus.keys.world_asset(aid), timeout_s=2.0)
        return got[0] if got else None

    # -- what the twins read --------------------------------------------------------------------
    def scene_heard(self) -> bool:
        """A scene frame has come (the camera twin draws nothing before one)."""
        with self._lock:
            return self._frame_bytes is not None

    def scene_fresh(self) -> bool:
        """A scene frame has come within ``stale_s`` (what the camera twin opens on)."""
        with self._lock:
            at = self._frame_at
        return at is not None and self.clock.monotonic() - at <= self.stale_s

    def latest(self) -> WorldSample:
        """The newest sample, or :class:`WorldUnavailable` when there is none fresh."""
        with self._lock:
            s, at = self._sample, self._sample_at
        if s is None or at is None:
            raise WorldUnavailable("the simulated world has not been heard yet")
        age = self.clock.monotonic() - at
        if age > self.stale_s:
            raise WorldUnavailable(f"the simulated world has been silent for {age:.1f} s")
        return s

    def pressure_forces_n(self) -> tuple[float, float, float, float]:
        return self.latest().forces_n

    def clamp_status(self) -> ClampStatus:
        return self.latest().clamp

    def nav_pose(self) -> NavPose:
        return self.latest().nav

    @property
    def t(self) -> float:
        return self.latest().t_s

    def clamp_command(self, cmd: ClampCmd) -> None:
        self._command(WorldCommand(stamp=cmd.stamp, device="clamp", clamp=cmd))

    def nav_reset(self, reset: NavReset) -> None:
        self._command(WorldCommand(stamp=reset.stamp, device="nav", nav_reset=reset))

    def thruster_command(self, cmd: ThrusterCmd) -> None:
        self._command(WorldCommand(stamp=cmd.stamp, device="thrusters", thrusters=cmd))

    def _command(self, cmd: WorldCommand) -> None:
        self.bus.publish(K.WORLD_COMMAND, cmd)

    # -- the camera -----------------------------------------------------------------------------
    def next_frame(self, timeout_s: float) -> SceneFrame:
        """The newest scene frame not drawn yet, waiting up to ``timeout_s`` for one."""
        with self._lock:
            if self._frame_n == self._drawn_n:
                self._lock.wait(timeout_s)
            payload, at, n = self._frame_bytes, self._frame_at, self._frame_n
            self._drawn_n = n
        if payload is None or at is None:
            raise WorldUnavailable("no scene from the simulated world yet")
        age = self.clock.monotonic() - at
        if age > self.stale_s:
            raise WorldUnavailable(f"no scene from the simulated world for {age:.1f} s")
        try:
            frame = self._decoder.decode(payload)
        except SceneDecodeError as exc:  # framed, but not a scene: counted, the last one kept
            self.bus.rejections.reject(self.bus.keys.key(K.WORLD_SCENE), str(exc))
            if self._good is None:
                raise WorldUnavailable(f"scene frame unusable: {exc}") from exc
            return self._good
        self._good = frame
        return frame

    def renderer(self, setup: RenderSetup) -> StereoRenderer:
        """One renderer per setup (a new world of another seed or camera gets a new one)."""
        hit = self._renderers.get(id(setup))
        if hit is None or hit[0] is not setup:
            for _, old in self._renderers.values():  # the old world's goes, with its worker
                old.close()
            self._renderers = {id(setup): (setup, setup.make())}
            hit = self._renderers[id(setup)]
        return hit[1]

    @property
    def calibration(self) -> StereoCalibration | None:
        """The camera of the newest scene frame drawn (None before the first)."""
        good = self._good
        return None if good is None else good.setup.calibration

    def render_frame(self, timeout_s: float) -> tuple[float | None, np.ndarray, np.ndarray]:
        """(stamp, left, right) of the next scene frame: the exposure is the world's instant."""
        frame = self.next_frame(timeout_s)
        left, right = self.renderer(frame.setup).render(frame.scene_T_camera, frame.scene)
        self.rendered += 1
        return frame.stamp, left, right
