"""The clamp: a stepper on a bidirectional ball screw, driven by the ESP32 (or the simulator).

Interlocks live in the driver as well as in the firmware, because the driver is the last place
that knows the configured mechanism (``Settings.clamp``) before a command reaches metal:

- a target gap outside ``[gap_min_m, gap_open_m]`` is refused (:class:`ClampRefused`, with why);
- the speed is capped at ``speed_max_mps`` and the load limit at ``max_load_n``;
- a stall (load at ``stall_load_n``), a limit switch that disagrees with the position, or a lost
  serial line stops the jaws and reports ``fault`` (``stall`` | ``limit`` | ``comm``) in the
  status. A fault latches until an ``open`` or ``stop`` command acknowledges it.
"""

from __future__ import annotations

import logging
import threading

from cormorant.clock import Clock, WallClock
from cormorant.config import ClampConfig, DriversConfig
from cormorant.drivers.base import DeviceError
from cormorant.drivers.esp32 import (
    FLAG_MOVING,
    Esp32Link,
    acquire_link,
    clamp_status_of,
    release_link,
)
from cormorant.msgs.types import ClampCmd, ClampStatus
from cormorant.sim.interface import WorldPort

log = logging.getLogger("cormorant.drivers")
LIMIT_TOLERANCE_M = 0.005


class ClampRefused(ValueError):
    """A clamp command the interlocks refuse; the message says why in one line."""


class ClampInterlock:
    """Turns a :class:`ClampCmd` into one the mechanism may execute, or refuses it."""

    def __init__(self, cfg: ClampConfig) -> None:
        self.cfg = cfg

    def check(self, cmd: ClampCmd) -> ClampCmd:
        c = self.cfg
        if cmd.action == "stop":
            return cmd
        if cmd.action == "open":
            speed = min(cmd.speed_mps or c.speed_max_mps, c.speed_max_mps)
            return cmd.model_copy(update={"target_gap_m": c.gap_open_m, "speed_mps": speed})
        target = cmd.target_gap_m
        if target is None:
            if cmd.action == "move":
                raise ClampRefused("move needs target_gap_m")
            target = c.gap_min_m  # close without a target: until the load limit
        if not c.gap_min_m - 1e-9 <= target <= c.gap_open_m + 1e-9:
            raise ClampRefused(
                f"target gap {target:.3f} m outside [{c.gap_min_m:.3f}, {c.gap_open_m:.3f}] m"
            )
        default_speed = c.close_speed_mps if cmd.action == "close" else c.speed_max_mps
        speed = min(cmd.speed_mps or default_speed, c.speed_max_mps)
        default_load = c.hold_load_n if cmd.action == "close" else c.max_load_n
        load = min(cmd.max_load_n or default_load, c.max_load_n)
        return cmd.model_copy(
            update={"target_gap_m": target, "speed_mps": speed, "max_load_n": load}
        )


class FaultGuard:
    """Watches statuses for a stall or an inconsistent limit switch and latches the fault."""

    def __init__(self, cfg: ClampConfig) -> None:
        self.cfg = cfg
        self.fault: str | None = None

    def observe(self, st: ClampStatus) -> tuple[ClampStatus, bool]:
        """The status with the latched fault, and whether the jaws must be stopped now."""
        c = self.cfg
        found: str | None = None
        if st.load_n >= c.stall_load_n:
            found = "stall"
        elif (st.limit_closed and st.gap_m > c.gap_min_m + LIMIT_TOLERANCE_M) or (
            st.limit_open and st.gap_m < c.gap_open_m - LIMIT_TOLERANCE_M
        ):
            found = "limit"
        stop = False
        if found and self.fault is None:
            self.fault = found
            stop = True
            log.warning(
                "clamp fault %s (gap %.3f m, load %.1f N): stopping", found, st.gap_m, st.load_n
            )
        if st.fault is None and self.fault is not None:
            st = st.model_copy(update={"fault": self.fault})
        return st, stop

    def acknowledge(self) -> None:
        self.fault = None


class Esp32Clamp:
    """The clamp over the ESP32 link (shared with the pressure array)."""

    def __init__(self, port: str, cfg: DriversConfig, clamp_cfg: ClampConfig, clock: Clock) -> None:
        self.clock = clock
        self.interlock = ClampInterlock(clamp_cfg)
        self.guard = FaultGuard(clamp_cfg)
        self.cfg = clamp_cfg
        self.link: Esp32Link = acquire_link(
            port,
            cfg.serial_baud,
            clock,
            heartbeat_s=cfg.esp32_heartbeat_s,
            watchdog_ms=cfg.esp32_watchdog_ms,
            comm_timeout_s=cfg.comm_timeout_s,
        )
        self._lock = threading.Lock()
        self._comm_stop_sent = False
        self._closed = False

    def command(self, cmd: ClampCmd) -> None:
        c = self.interlock.check(cmd)
        with self._lock:
            if c.action == "stop":
                self._ack("S")
                dev = self.link.clamp
                if self.guard.fault or (dev is not None and dev.fault):
                    self._ack("R")
                self.guard.acknowledge()
                return
            if c.action == "open":
                self._ack("O", _mm(c.speed_mps))
                self.guard.acknowledge()
                return
            if self.guard.fault:
                raise ClampRefused(f"clamp fault {self.guard.fault}: open or stop first")
            self._ack("M", _mm(c.target_gap_m), _mm(c.speed_mps), f"{c.max_load_n:.2f}")

    def _ack(self, type_: str, *fields: object) -> None:
        ack = self.link.request(type_, *fields)
        if not ack.ok:
            raise ClampRefused(f"ESP32 refused ${type_}: {ack.reason}")

    def status(self) -> ClampStatus:
        dev = self.link.clamp
        lost = self.link.comm_lost
        if dev is None or lost:
            # A device not heard from *yet* (the first status line is still on its way) is not a
            # lost one: stopping it then would cancel the move just commanded. Only a line silent
            # for ``comm_timeout_s`` (or failed) earns the stop.
            if lost and not self._comm_stop_sent:
                self._comm_stop_sent = True
                try:  # best effort: the firmware's watchdog stops it anyway
                    self.link.send("S")
                except DeviceError:
                    pass
            gap = dev.gap_mm / 1000.0 if dev else 0.0  # last known; 0 = never heard
            return ClampStatus(stamp=self.clock.now(), gap_m=gap, fault="comm")
        self._comm_stop_sent = False
        st, stop = self.guard.observe(clamp_status_of(dev, self.link.clamp_stamp))
        if stop:
            try:
                self.link.send("S")
            except DeviceError:
                pass
        return st

    def check(self) -> None:
        """DeviceError when the serial line failed (a silent device is a ``comm`` fault)."""
        if self.link.line.error:
            raise DeviceError(self.link.line.error)

    def close(self) -> None:
        """Leave the jaws still (a moving clamp stops; a holding one keeps holding), then let go
        of the line. The firmware's watchdog would stop them anyway."""
        if self._closed:
            return
        self._closed = True
        dev = self.link.clamp
        moving = dev is None or bool(dev.flags & FLAG_MOVING)  # never heard: maybe our own move
        if moving and not self.link.comm_lost:
            try:
                self.link.send("S")
            except DeviceError:
                pass
        release_link(self.link)


def _mm(v: float | None) -> str:
    return f"{(v or 0.0) * 1000.0:.2f}"


class SimClamp:
    """The simulated clamp: the same interlocks, then ``world.clamp_command``."""

    def __init__(
        self, world: WorldPort, clamp_cfg: ClampConfig | None = None, clock: Clock | None = None
    ) -> None:
        self.world = world
        self.clock = clock or WallClock()
        clamp_cfg = clamp_cfg or ClampConfig()
        self.interlock = ClampInterlock(clamp_cfg)
        self.guard = FaultGuard(clamp_cfg)

    def command(self, cmd: ClampCmd) -> None:
        c = self.interlock.check(cmd)
        if c.action in ("open", "stop"):
            self.guard.acknowledge()
        elif self.guard.fault:
            raise ClampRefused(f"clamp fault {self.guard.fault}: open or stop first")
        self.world.clamp_command(c)

    def status(self) -> ClampStatus:
        raw = self.world.clamp_status().model_copy(update={"stamp": self.clock.now()})
        st, stop = self.guard.observe(raw)
        if stop:
            self.world.clamp_command(
                ClampCmd(
                    stamp=self.clock.now(), action="stop", source="driver", reason=st.fault or ""
                )
            )
        return st

    def close(self) -> None:
        pass
