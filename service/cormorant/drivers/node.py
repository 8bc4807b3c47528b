"""Nodes that put one device on the bus: publish at the configured rate, take commands, hold the
device's liveliness token, and survive the device failing.

Every node follows the bus-node contract: ``XNode(bus, settings, clock, device_factory=...)``,
non-blocking :meth:`DeviceNode.start` (its own thread), idempotent :meth:`DeviceNode.close`.
The work of one instant is :meth:`DeviceNode.tick`, so the simulated station can instead drive the
nodes from its own stepping loop on a virtual clock, deterministically.

A device that fails (``DeviceError`` on open, read or command) is closed, its token undeclared,
one line logged, and it is reopened with exponential backoff (``drivers.retry_backoff_s`` doubling
to ``retry_backoff_max_s``); the token comes back when it works again. ``stats`` counts what
happened for the dashboard's health view.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.camera.link import CalibrationServer
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.drivers.base import DeviceError
from cormorant.drivers.clamp import ClampRefused
from cormorant.drivers.thrusters import zero_command
from cormorant.msgs.types import ClampCmd, ClampStatus, Event, NavReset, ThrusterCmd

log = logging.getLogger("cormorant.drivers")


class Rate:
    """Instants ``t0 + k / hz``: ``due(now)`` is true once per period, with no accumulated error.

    A caller a few periods late (scheduling jitter on a loaded machine) catches up one tick a
    poll, so the average rate holds; one more than ``CATCH_UP`` periods behind skips ahead
    instead of bursting stale readings; time that goes back more than that starts the instants
    again from there, rather than waiting for the old ones."""

    CATCH_UP = 5

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self._t0: float | None = None
        self._k = 0

    def due(self, now: float) -> bool:
        if self._t0 is None or now < self._t0 + (self._k - self.CATCH_UP) * self.period:
            self._t0, self._k = now, 0  # first call, or time went back (a stamp of a stepped clock)
        if now + 1e-9 < self._t0 + self._k * self.period:
            return False
        self._k += 1
        if now - (self._t0 + self._k * self.period) > self.CATCH_UP * self.period:
            self._t0, self._k = now, 1
        return True

    def next_at(self) -> float | None:
        return None if self._t0 is None else self._t0 + self._k * self.period


class DeviceNode:
    """Base of the device nodes: open/retry, liveliness token, thread, suspend/resume."""

    name = "device"
    poll_hz = 100.0

    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        device_factory: Callable[[], Any] | None = None,
        name: str | None = None,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        if name:
            self.name = name
        if device_factory is None:  # the real device of the configuration
            from cormorant.drivers.hardware import hardware_factory

            device_factory = hardware_factory(self.name, settings, clock)
        self.factory = device_factory
        self.device: Any = None
        self._dev_lock = threading.RLock()
        self._token: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._retry_at: float | None = None
        self._backoff = settings.drivers.retry_backoff_s
        self._last_error_logged: str | None = None
        self.suspended: str | None = None
        self.ended = False
        self.stats: dict[str, Any] = {
            "published": 0,
            "errors": 0,
            "opens": 0,
            "last_error": None,
            "refused": 0,
        }
        self._subs: list[Any] = []

    # -- lifetime --------------------------------------------------------------------------------
    def start(self, threaded: bool = True) -> None:
        """Subscribe to the node's commands and, when ``threaded``, run ticks in a thread."""
        if self._subs or self._thread is not None or self._closed:
            return  # started already (or closed): starting twice must not subscribe twice
        self._subscribe()
        if threaded and self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"{self.name}-node", daemon=True)
            self._thread.start()

    def _subscribe(self) -> None:
        """Declare command subscriptions (subclasses)."""

    def _run(self) -> None:
        """Ticks paced on the monotonic clock: a wall clock stepped back an hour must not
        stall the driver for that hour (stamps are the devices' own, in wall time)."""
        period = 1.0 / self.poll_hz
        next_t = self.clock.monotonic()
        last_bug = ""
        while not self._stop.is_set():
            try:
                self.tick(self.clock.monotonic())
            except Exception as exc:  # a bug in one tick must not end the node silently
                self.stats["bugs"] = self.stats.get("bugs", 0) + 1
                if repr(exc) != last_bug:  # the traceback once, not 100 times a second
                    last_bug = repr(exc)
                    log.exception("%s node tick failed", self.name)
            next_t += period
            now = self.clock.monotonic()
            if next_t < now - period:
                next_t = now
            self.clock.sleep(next_t - now)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=3.0)
        subs, self._subs = self._subs, []
        self.bus.undeclare(subs)
        self._drop_token()
        with self._dev_lock:
            self._close_device()

    # -- device handling -------------------------------------------------------------------------
    def _close_device(self) -> None:
        dev, self.device = self.device, None
        if dev is not None:
            try:
                dev.close()
            except Exception as exc:
                log.debug("%s: closing the device failed: %s", self.name, exc)

    def _declare_token(self) -> None:
        if self._token is None and not self._closed:
            self._token = self.bus.declare_alive(self.name)

    def _drop_token(self) -> None:
        tok, self._token = self._token, None
        self.bus.undeclare([tok])

    @property
    def alive(self) -> bool:
        return self._token is not None

    def retry_now(self) -> None:
        """What kept the device from opening has gone (a twin's world is heard): try again at
        the next tick, not after the backoff grown while waiting."""
        self._retry_at = None
        self._backoff = self.settings.drivers.retry_backoff_s

    def _try_open(self, now: float) -> None:
        if self._retry_at is not None and now < self._retry_at:
            return
        try:
            dev = self.factory()
        except DeviceError as exc:
            self._failed(str(exc), now)
            return
        with self._dev_lock:
            self.device = dev
        self.stats["opens"] += 1
        self._backoff = self.settings.drivers.retry_backoff_s
        self._retry_at = None
        if self._last_error_logged is not None:
            log.warning("%s: device back", self.name)
            self._info("device_back", f"{self.name} works again")
        self._last_error_logged = None
        self.on_open(now)
        if self.suspended is None:
            self._declare_token()

    def _failed(self, reason: str, now: float) -> None:
        """A device failure: token down, device closed, one line logged, reopen after backoff."""
        self.stats["errors"] += 1
        self.stats["last_error"] = reason
        self._drop_token()
        with self._dev_lock:
            self._close_device()
        if reason != self._last_error_logged:
            log.warning("%s: %s (retrying in %.1f s)", self.name, reason, self._backoff)
            self._info("device_error", reason)
            self._last_error_logged = reason
        self._retry_at = now + self._backoff
        self._backoff = min(self._backoff * 2, self.settings.drivers.retry_backoff_max_s)

    def tick(self, now: float) -> None:
        """Everything due at ``now`` (monotonic seconds: rates, retries and timeouts are
        intervals): open or reopen the device, poll it, publish."""
        if self._closed or self.ended:
            return
        if self.device is None:
            self._try_open(now)
            if self.device is None:
                return
        try:
            self.poll(now)
        except DeviceError as exc:
            self._failed(str(exc), now)

    def on_open(self, now: float) -> None:
        """Called when the device has just been opened (subclasses)."""

    def poll(self, now: float) -> None:
        raise NotImplementedError

    # -- fault injection (the simulated station's scenario faults) -------------------------------
    def suspend(self, reason: str = "stopped") -> None:
        """Stop publishing and drop the token, as a device that died would."""
        self.suspended = reason
        self._drop_token()

    def resume(self) -> None:
        self.suspended = None
        if self.device is not None:
            self._declare_token()

    def _publish(self, suffix: str, msg: Any) -> None:
        if self.suspended is None:
            self.bus.publish(suffix, msg)
            self.stats["published"] += 1

    def _refuse(self, what: str, reason: str, values: dict[str, Any]) -> None:
        self.stats["refused"] += 1
        log.warning("%s: refused %s: %s", self.name, what, reason)
        self._event("refusal", what, reason, values)

    def _info(self, what: str, reason: str) -> None:
        """A device failure or recovery, for the dashboard's event log (once per new reason)."""
        self._event("info", what, reason, {"device": self.name, "errors": self.stats["errors"]})

    def _event(self, kind: str, name: str, reason: str, values: dict[str, Any]) -> None:
        try:
            self.bus.publish(
                K.EVENT,
                Event(
                    stamp=self.clock.now(),
                    kind=kind,
                    name=name,
                    source=f"driver/{self.name}",
                    reason=reason,
                    values=values,
                ),
            )
        except Exception:  # the bus closing under us must not take the node down
            log.debug("%s: event not published", self.name)


class StereoNode(DeviceNode):
    """``sensor/stereo`` at ``drivers.stereo_rate_hz``, and the camera's calibration on
    ``sensor/stereo/calibration`` (:mod:`cormorant.camera.link`): published before the first pair
    after each open and whenever the device's calibration changes (a twin's new world), and
    answered to every query."""

    name = "stereo"

    def __init__(
        self, bus: Bus, settings: Settings, clock: Clock, device_factory: Callable | None = None
    ) -> None:
        super().__init__(bus, settings, clock, device_factory)
        self.rate = Rate(settings.drivers.stereo_rate_hz)
        self.poll_hz = max(2 * settings.drivers.stereo_rate_hz, 60.0)
        self.calibration_server = CalibrationServer(bus, clock)
        self._calibration_sent: Any = None

    def _subscribe(self) -> None:
        self._subs.append(self.calibration_server.start())

    def on_open(self, now: float) -> None:
        self._calibration_sent = None  # a reopened camera tells its calibration again

    def poll(self, now: float) -> None:
        if self.suspended is not None or not self.rate.due(now):
            return
        with self._dev_lock:
            pair = self.device.read()
            # the calibration the device's images are of (a twin's is its world's camera)
            cal = getattr(self.device, "calibration", None)
        if pair is None:
            self.ended = True
            self._drop_token()
            log.warning("%s: end of the video stream", self.name)
            return
        if cal is not None and cal is not self._calibration_sent:
            self.calibration_server.publish(cal, pair.frame_id)
            self._calibration_sent = cal
        self.bus.publish_stereo(pair, self.settings.drivers.stereo_encoding)
        self.stats["published"] += 1


class PressureNode(DeviceNode):
    """``sensor/pressure``: every sample of the array, as it comes (200 Hz by default)."""

    name = "pressure"
    poll_hz = 100.0

    def poll(self, now: float) -> None:
        with self._dev_lock:
            samples = self.device.read()
        for s in samples:
            self._publish(K.PRESSURE, s)
        dropped = getattr(self.device, "dropped", None)
        if dropped is not None:
            self.stats["dropped"] = dropped


class ClampNode(DeviceNode):
    """``actuator/clamp/status`` at ``drivers.clamp_status_rate_hz`` and on change; commands from
    ``actuator/clamp/cmd`` go through the driver's interlocks (refusals become Events)."""

    name = "clamp"
    poll_hz = 100.0

    def __init__(
        self, bus: Bus, settings: Settings, clock: Clock, device_factory: Callable | None = None
    ) -> None:
        super().__init__(bus, settings, clock, device_factory)
        self.rate = Rate(settings.drivers.clamp_status_rate_hz)
        self._last_key: tuple | None = None
        self.last_status: ClampStatus | None = None
        self.commands = 0

    def _subscribe(self) -> None:
        self._subs.append(self.bus.subscribe(K.CLAMP_CMD, ClampCmd, self.on_command))

    def on_command(self, cmd: ClampCmd) -> None:
        if self.suspended is not None:
            return
        with self._dev_lock:
            dev = self.device
            if dev is None:
                self._refuse("clamp_cmd", "clamp device not available", {"action": cmd.action})
                return
            try:
                dev.command(cmd)
                self.commands += 1
            except ClampRefused as exc:
                self._refuse(
                    "clamp_cmd", str(exc), {"action": cmd.action, "target_gap_m": cmd.target_gap_m}
                )
                return
            except DeviceError as exc:
                self._refuse("clamp_cmd", str(exc), {"action": cmd.action})
                return
        self._last_key = None  # publish the status right after a command

    def poll(self, now: float) -> None:
        check = getattr(self.device, "check", None)
        if check is not None:
            check()
        with self._dev_lock:
            st = self.device.status()
        key = (st.moving, st.limit_open, st.limit_closed, st.fault, st.target_gap_m)
        due = self.rate.due(now)
        if due or key != self._last_key:
            self._last_key = key
            self.last_status = st
            self._publish(K.CLAMP_STATUS, st)


class NavNode(DeviceNode):
    """``sensor/nav`` at ``drivers.nav_rate_hz``; ``sensor/nav/reset`` resets the INS error."""

    name = "nav"

    def __init__(
        self, bus: Bus, settings: Settings, clock: Clock, device_factory: Callable | None = None
    ) -> None:
        super().__init__(bus, settings, clock, device_factory)
        self.rate = Rate(settings.drivers.nav_rate_hz)
        self.poll_hz = max(2 * settings.drivers.nav_rate_hz, 20.0)
        self.resets = 0

    def _subscribe(self) -> None:
        self._subs.append(self.bus.subscribe(K.NAV_RESET, NavReset, self.on_reset))

    def on_reset(self, reset: NavReset) -> None:
        with self._dev_lock:
            if self.device is None or self.suspended is not None:
                self._refuse("nav_reset", "nav device not available", {})
                return
            try:
                self.device.reset(reset)
                self.resets += 1
            except DeviceError as exc:
                self._refuse("nav_reset", str(exc), {})

    def poll(self, now: float) -> None:
        if not self.rate.due(now):
            return
        with self._dev_lock:
            pose = self.device.read()
        self._publish(K.NAV, pose)


class ThrusterNode(DeviceNode):
    """Commands from ``actuator/thrusters/cmd`` to the thrusters; none for
    ``drivers.thrusters_timeout_s`` sends zero thrust once (the controller does the same)."""

    name = "thrusters"
    poll_hz = 50.0

    def __init__(
        self, bus: Bus, settings: Settings, clock: Clock, device_factory: Callable | None = None
    ) -> None:
        super().__init__(bus, settings, clock, device_factory)
        self.timeout_s = settings.drivers.thrusters_timeout_s
        self._last_cmd_at: float | None = None
        self._zeroed = True
        self.commands = 0
        self.timeouts = 0

    def _subscribe(self) -> None:
        self._subs.append(self.bus.subscribe(K.THRUSTERS_CMD, ThrusterCmd, self.on_command))

    def on_command(self, cmd: ThrusterCmd) -> None:
        if self.suspended is not None:
            return
        with self._dev_lock:
            if self.device is None:
                return
            try:
                self.device.command(cmd)
            except DeviceError as exc:
                self.stats["last_error"] = str(exc)
                return
            self._last_cmd_at = self.clock.monotonic()
            self._zeroed = cmd.mode == 0 and not (
                cmd.surge_mps or cmd.sway_mps or cmd.heave_mps or cmd.yaw_radps
            )
            self.commands += 1

    def poll(self, now: float) -> None:
        check = getattr(self.device, "check", None)
        if check is not None:
            check()
        if (
            not self._zeroed
            and self._last_cmd_at is not None
            and now - self._last_cmd_at > self.timeout_s
        ):
            with self._dev_lock:
                self.device.command(zero_command(self.clock.now()))
            self._zeroed = True
            self.timeouts += 1
            log.warning("%s: no command for %.2f s: zero thrust", self.name, self.timeout_s)


NODE_TYPES: dict[str, type[DeviceNode]] = {
    "stereo": StereoNode,
    "pressure": PressureNode,
    "clamp": ClampNode,
    "nav": NavNode,
    "thrusters": ThrusterNode,
}
