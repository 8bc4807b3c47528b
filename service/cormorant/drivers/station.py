"""The simulated station: the world stepping on a clock, and the driver twins on the bus.

:class:`SimStation` is a bus node like the others. It builds the world of ``settings.sim``
(``cormorant.sim.make_world``), steps its physics at ``drivers.station_dt_s`` (<= 5 ms) following
the clock, runs the twin node of each device it is asked for (the others can be real drivers or
external processes on the same bus), publishes ``sim/truth``, and applies the scenario's
``faults`` at their simulated times (``cormorant.drivers.twins``: stop, freeze, noise, stall).

With ``serve_link`` it also serves the world to twins in other processes
(:mod:`cormorant.sim.link`): every physics step's readings on ``sim/world/sample``, the scene at
the camera's rate on ``sim/world/scene``, the twins' commands taken from ``sim/world/command``,
and the faults of their devices forwarded on ``sim/world/fault``. That is the ``sim`` node of a
station whose every device is a process of its own (``cormorant demo``).

Two ways to run it. With a real-time or scaled clock, :meth:`start` runs the physics and each
twin in their own threads. With a :class:`~cormorant.clock.VirtualClock`, nothing runs by itself:
:meth:`run_for` / :meth:`step_until` step the world, advance the clock and tick the twins in the
caller's thread, deterministically, so a test can count messages per simulated second.

The world is shared between threads through :class:`LockedWorld` (one lock, never held across a
render); the twins hold that proxy, so :meth:`restart` can swap in a new world for the next
trial under their feet. In real time (``loop_trials``, the default there) a finished scenario is
followed, 2 s later, by the next trial with ``seed + 1``; each end and restart is an
``Event(kind="sim")``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.clock import Clock, VirtualClock
from cormorant.config import Settings
from cormorant.drivers.node import NODE_TYPES, DeviceNode, Rate
from cormorant.drivers.pressure import SimPressureArray
from cormorant.drivers.twins import (
    DEVICES,
    FAULT_KINDS,
    FaultyDevice,
    apply_fault,
    make_twin,
    reset_twin,
)
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    Event,
    NavPose,
    NavReset,
    SimTruth,
    WorldCommand,
    WorldSample,
)
from cormorant.sim.interface import SimWorld
from cormorant.sim.link import WorldServer
from cormorant.sim.render import RenderSetup, Scene

__all__ = ["DEVICES", "FAULT_KINDS", "FaultyDevice", "LockedWorld", "SimStation"]

log = logging.getLogger("cormorant.drivers")


class LockedWorld:
    """A ``SimWorld`` whose every call holds one lock (physics thread vs twins vs bus callbacks)."""

    def __init__(self, world: SimWorld, lock: threading.RLock | None = None) -> None:
        self.world = world
        self.lock = lock or threading.RLock()
        self._held: dict[str, Any] = {}

    def _sample(self, key: str, read: Callable[[], Any]) -> Any:
        """Sample and hold: a read while the renderer holds the world (tens of ms) gets the
        last value instead of waiting, as an ADC keeps sampling whatever the camera does. The
        value is still the world's: it cannot step while the lock is held."""
        if self.lock.acquire(timeout=0.002):
            try:
                value = read()
            finally:
                self.lock.release()
            self._held[key] = value
            return value
        if key in self._held:
            return self._held[key]
        with self.lock:
            value = self._held[key] = read()
            return value

    def __getattr__(self, name: str) -> Any:  # profile, scenario, calibration, extras
        return getattr(self.world, name)

    @property
    def t(self) -> float:
        with self.lock:
            return self.world.t

    def step(self, dt: float) -> None:
        with self.lock:
            self.world.step(dt)

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        """Rendering takes tens of ms, stepping microseconds: only the instant (the scene and
        the camera's pose) is taken under the lock, and it is drawn after the lock is let go.
        Holding the lock across a render starved the physics thread (Python's locks are not
        fair: a renderer that takes the lock again at once can hold it for seconds)."""
        with self.lock:
            world = self.world
            scene, pose = world.scene(), world.scene_T_camera()
        return world.renderer.render(pose, scene)

    def render_frame(self, timeout_s: float = 0.0) -> tuple[None, np.ndarray, np.ndarray]:
        """The pair of the world now (stamped by the caller): :class:`WorldPort`'s camera."""
        left, right = self.render_stereo()
        return None, left, right

    def scene_frame(self) -> tuple[Scene, np.ndarray, RenderSetup]:
        """The instant a camera in another process draws (see ``cormorant.sim.scene_codec``)."""
        with self.lock:
            return self.world.scene(), self.world.scene_T_camera(), self.world.render_setup

    def pressure_forces_n(self) -> tuple[float, float, float, float]:
        return self._sample("pressure_forces_n", self.world.pressure_forces_n)

    def clamp_command(self, cmd: ClampCmd) -> None:
        with self.lock:
            self.world.clamp_command(cmd)

    def clamp_status(self) -> ClampStatus:
        return self._sample("clamp_status", self.world.clamp_status)

    def nav_pose(self) -> NavPose:
        return self._sample("nav_pose", self.world.nav_pose)

    def nav_reset(self, reset: NavReset) -> None:
        with self.lock:
            self.world.nav_reset(reset)

    def thruster_command(self, cmd: Any) -> None:
        with self.lock:
            self.world.thruster_command(cmd)

    def truth(self) -> SimTruth:
        return self._sample("truth", self.world.truth)  # exact: the world cannot step meanwhile

    def finished(self) -> bool:
        with self.lock:
            return self.world.finished()


class SimStation:
    """The simulated world and the twins of ``devices`` on the bus (see the module docstring)."""

    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        world: SimWorld | None = None,
        devices: Iterable[str] = DEVICES,
        threaded: bool | None = None,
        loop_trials: bool | None = None,
        world_factory: Callable[[str, int], SimWorld] | None = None,
        serve_link: bool = False,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        self.devices = tuple(devices)
        for d in self.devices:
            if d not in DEVICES:
                raise ValueError(f"unknown device {d!r}; known: {', '.join(DEVICES)}")
        self._make_world = world_factory or (
            lambda scenario, seed: _default_world_factory(scenario, seed, settings)
        )
        self.scenario = settings.sim.scenario
        self.seed = settings.sim.seed
        self.world = LockedWorld(
            world if world is not None else self._make_world(self.scenario, self.seed)
        )
        self.threaded = not isinstance(clock, VirtualClock) if threaded is None else threaded
        # real time (the demo): when the scenario is over, the next trial starts with seed + 1
        self.loop_trials = self.threaded if loop_trials is None else loop_trials
        self.dt = settings.drivers.station_dt_s
        self._truth_rate = Rate(settings.drivers.truth_rate_hz)
        self._scene_rate = Rate(settings.drivers.stereo_rate_hz)
        self._faults = self._load_faults()
        self._twins: dict[str, FaultyDevice] = {}
        self.nodes: dict[str, DeviceNode] = {}
        for name in self.devices:
            self.nodes[name] = NODE_TYPES[name](bus, settings, clock, self._factory(name))
        self.link: WorldServer | None = WorldServer(bus, self._on_command) if serve_link else None
        if self.link is not None:  # the first world's textures hashed here, not while stepping
            self.link.new_world(self.link.prepare(self.world.world.scene()))
        self._samples: list[WorldSample] = []
        self._scene: tuple[float, Scene, np.ndarray, RenderSetup] | None = None
        #: held while a scene frame is encoded and while a new world (and its textures) comes
        #: in, so that an old world's frame is never encoded against the new world's textures
        self._link_lock = threading.Lock()
        self.world_n = 0  # restarts so far: which world the samples are of
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._token: Any = None
        self._started = False
        self._closed = False
        self.truth_published = 0
        self.steps = 0
        self._truths: list[SimTruth] = []
        self.skipped_s = 0.0  # simulated time dropped because the machine could not keep up
        self._skip_logged = False
        self.faults_applied: list[dict[str, Any]] = []
        self._finished_reported = False

    # -- twins -----------------------------------------------------------------------------------
    def _factory(self, name: str) -> Callable[[], Any]:
        def make() -> Any:
            twin = make_twin(name, self.world, self.settings, self.clock, self.seed)
            self._twins[name] = twin
            return twin

        return make

    def _on_command(self, cmd: WorldCommand) -> None:
        """A twin of another process acts on the world (``sim/world/command``)."""
        if cmd.device == "clamp" and cmd.clamp is not None:
            self.world.clamp_command(cmd.clamp)
        elif cmd.device == "nav" and cmd.nav_reset is not None:
            self.world.nav_reset(cmd.nav_reset)
        elif cmd.device == "thrusters" and cmd.thrusters is not None:
            self.world.thruster_command(cmd.thrusters)

    def _load_faults(self) -> list[dict[str, Any]]:
        try:
            from cormorant.sim.scenarios import load_scenario

            sc = load_scenario(self.scenario, [self.settings.sim.scenarios_dir])
        except Exception as exc:  # a world given directly may have no scenario file
            log.debug("station: no scenario faults for %s: %s", self.scenario, exc)
            return []
        return sorted(
            ({"t_s": f.t_s, "device": f.device, "kind": f.kind} for f in sc.faults),
            key=lambda f: f["t_s"],
        )

    # -- lifetime --------------------------------------------------------------------------------
    def start(self) -> None:
        if self._started:
            return
        self._started = True
        self._token = self.bus.declare_alive("sim")
        self._m_start = self.clock.monotonic()
        self._world_t0 = self.world.t
        for node in self.nodes.values():
            node.start(threaded=self.threaded)
        if not self.threaded:
            for node in self.nodes.values():
                node.tick(self.clock.now())  # open the twins and declare their tokens now
            return
        self._thread = threading.Thread(target=self._run, name="sim-station", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        for node in self.nodes.values():
            node.close()
        if self.link is not None:
            self.link.close()
        token, self._token = self._token, None
        self.bus.undeclare([token])

    # -- stepping --------------------------------------------------------------------------------
    def _run(self) -> None:
        """Real or scaled time: keep the world's time on the clock's, at most 1 s behind.

        The steps due are taken in one batch under the world's lock: one acquisition instead of
        several a step, because on a loaded machine every contended lock costs a GIL hand-off.
        What the batch produced (truth, the link's samples and scene) is published after."""
        while not self._stop.is_set():
            # the world keeps to the monotonic clock (a wall clock step neither freezes it nor
            # makes it race); its stamps are wall time, the offset read once a batch
            mono = self.clock.monotonic()
            wall = self.clock.now() - mono
            target = mono - self._m_start
            with self.world.lock:
                done = self.world.t - self._world_t0
                n = 0
                while done + self.dt / 2 <= target and n < 400 and not self._stop.is_set():
                    self.world.step(self.dt)
                    self.steps += 1
                    done += self.dt
                    n += 1
                    stamp = wall + self._m_start + done
                    self._pump(stamp)
                    self._capture_truth(stamp)
                    self._capture_link(stamp)
            # publishing and faults outside the lock: a bus callback may want the world
            self._after_step(wall + self._m_start + done, tick_nodes=False)
            if target - done > 1.0:  # the machine cannot keep up: drop time rather than lag
                self.skipped_s += target - done
                log_once = log.warning if not self._skip_logged else log.debug
                self._skip_logged = True
                log_once("sim station %.1f s behind the clock: skipping ahead", target - done)
                self._m_start += target - done
            self.clock.sleep(self.dt)

    def step_until(self, t: float) -> None:
        """Virtual clock only: step the world, advance the clock and tick the twins up to ``t``."""
        if not isinstance(self.clock, VirtualClock):
            raise RuntimeError("step_until needs a VirtualClock (use start() on real time)")
        if not self._started:
            self.start()
        while self.clock.now() + self.dt / 2 <= t:
            self.world.step(self.dt)
            self.steps += 1
            self.clock.advance(self.dt)
            self._pump(self.clock.now())
            self._capture_link(self.clock.now())
            self._after_step(self.clock.now(), tick_nodes=True)

    def run_for(self, seconds: float) -> None:
        """Virtual clock only: :meth:`step_until` ``seconds`` from now."""
        self.step_until(self.clock.now() + seconds)

    def _pump(self, now: float) -> None:
        """Pressure is sampled right after each physics step, so each sample is the world at
        its stamp even when the pressure node's thread runs late."""
        twin = self._twins.get("pressure")
        if twin is not None and isinstance(twin.inner, SimPressureArray):
            twin.inner.pump(now)

    def _capture_truth(self, now: float) -> None:
        """The truth at its rate in simulated time (kept to publish after the step batch)."""
        if self._truth_rate.due(now):
            self._truths.append(self.world.truth().model_copy(update={"stamp": now}))

    def _capture_link(self, now: float) -> None:
        """The step's readings for the twins of other processes, and the scene at the camera's
        rate (only the newest of a batch: a frame the camera would have missed is not drawn)."""
        if self.link is None:
            return
        w = self.world.world
        self._samples.append(
            WorldSample(
                stamp=now,
                world=self.world_n,
                t_s=w.t,
                forces_n=w.pressure_forces_n(),
                clamp=w.clamp_status().model_copy(update={"stamp": now}),
                nav=w.nav_pose().model_copy(update={"stamp": now}),
            )
        )
        if self._scene_rate.due(now):
            self._scene = (now, w.scene(), w.scene_T_camera(), w.render_setup)

    def _publish_link(self) -> None:
        if self.link is None:
            return
        samples, self._samples = self._samples, []
        for sample in samples:
            self.link.publish_sample(sample)
        with self._link_lock:  # not across a new world's arrival: its frame, its textures
            scene, self._scene = self._scene, None
            if scene is not None:
                self.link.publish_scene(*scene)

    def _after_step(self, now: float, tick_nodes: bool) -> None:
        self._apply_faults()
        if not self.threaded:
            self._capture_truth(now)
        truths, self._truths = self._truths, []
        for truth in truths:
            self.bus.publish(K.SIM_TRUTH, truth)
            self.truth_published += 1
        self._publish_link()
        if tick_nodes:
            for node in self.nodes.values():
                node.tick(now)
        if not self._finished_reported and self.world.finished():
            self._finished_reported = True
            self._event("finished", f"scenario {self.scenario} finished", {"t_s": self.world.t})
            if self.loop_trials and self.threaded:
                threading.Thread(
                    target=self._next_trial, name="sim-next-trial", daemon=True
                ).start()

    def _next_trial(self) -> None:
        if not self._stop.wait(2.0):
            self.restart(self.scenario, self.seed + 1)

    # -- faults ----------------------------------------------------------------------------------
    def _apply_faults(self) -> None:
        t = self.world.t - self._world_t0
        while self._faults and self._faults[0]["t_s"] <= t + 1e-9:
            f = self._faults.pop(0)
            self.apply_fault(f["device"], f["kind"])

    def apply_fault(self, device: str, kind: str) -> None:
        """Inject a fault now (also used by the scenario's ``faults`` list): on the twin of this
        process, else on the twin of another (``sim/world/fault``) when serving the link."""
        node = self.nodes.get(device)
        self.faults_applied.append({"t": self.clock.now(), "device": device, "kind": kind})
        if node is None and self.link is None:
            log.info("station: fault %s on %s, which is not simulated here: ignored", kind, device)
            return
        if kind not in FAULT_KINDS:
            log.warning("station: unknown fault %s on %s: ignored", kind, device)
            return
        log.warning("station: injecting fault %s on %s", kind, device)
        if node is not None:
            if not apply_fault(node, self._twins.get(device), kind, self.world.clamp_command):
                log.warning("station: fault %s does not apply to %s: ignored", kind, device)
                return
        elif self.link is not None:
            self.link.publish_fault(self.clock.now(), device, kind)
        self._event("fault", f"{device} {kind}", {"device": device, "kind": kind})

    def _event(self, name: str, reason: str, values: dict[str, Any]) -> None:
        try:
            self.bus.publish(
                K.EVENT,
                Event(
                    stamp=self.clock.now(),
                    kind="sim",
                    name=name,
                    source="sim",
                    reason=reason,
                    values=values,
                ),
            )
        except Exception:
            pass

    # -- trials ----------------------------------------------------------------------------------
    def restart(self, scenario: str | None = None, seed: int | None = None) -> None:
        """A new world for the next trial: faults re-armed, suspended twins back."""
        self.scenario = scenario or self.scenario
        self.seed = self.seed if seed is None else seed
        new = self._make_world(self.scenario, self.seed)
        # in this (the world-building) thread, not on the stepping thread: hashing the new
        # world's textures (megabytes) there, at its first frame, stalled the pressure and truth
        # streams at each new trial
        assets = None if self.link is None else self.link.prepare(new.scene())
        with self.world.lock, self._link_lock:
            self.world.world = new
            self.world._held.clear()
            self._m_start = self.clock.monotonic()
            self._world_t0 = new.t
            self._faults = self._load_faults()
            self._finished_reported = False
            self.world_n += 1
            self._samples, self._scene = [], None
            if self.link is not None:  # with the world: its first frame finds them
                self.link.new_world(assets)
        for name, node in self.nodes.items():
            reset_twin(node, self._twins.get(name))
        if self.link is not None:
            self.link.publish_fault(self.clock.now(), "all", "restart")
        self._event("restart", f"scenario {self.scenario} seed {self.seed}", {"seed": self.seed})


def _default_world_factory(scenario: str, seed: int, settings: Settings) -> SimWorld:
    from cormorant.sim import make_world  # the simulator room

    return make_world(scenario, seed, settings=settings)
