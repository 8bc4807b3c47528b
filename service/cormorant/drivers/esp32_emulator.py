"""The device side of the ESP32 protocol, in Python, on a pty or any file descriptor.

:class:`Esp32Emulator` answers exactly as the firmware in ``docs/hardware.md`` is specified to: it
streams ``$P`` samples at 200 Hz and ``$C`` status at 50 Hz, answers every command with ``$A``,
runs the same interlocks (target range, speed cap, latched faults) and the watchdog (stops the
stepper and latches ``watchdog`` when the host is silent while the jaws move). Behind it is either
the built-in :class:`BallScrewModel` or a ``SimWorld``, so the real serial drivers can run against
the simulator. Tests use it on ``os.openpty()``; :func:`open_pty` gives the path the host opens.

:class:`LineEmulator` is the shared base (a thread, non-blocking reads, a parser) that the nav
and thruster emulators use too.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import threading
import tty
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cormorant.clock import Clock, WallClock
from cormorant.drivers.esp32 import (
    FLAG_ENABLED,
    FLAG_LIMIT_CLOSED,
    FLAG_LIMIT_OPEN,
    FLAG_MOVING,
    PROTOCOL_VERSION,
    SEQ_MOD,
    ClampLine,
    PressureLine,
    encode_clamp,
    encode_pressure,
)
from cormorant.drivers.lineproto import LineParser, Sentence, encode_sentence, fnum
from cormorant.msgs.types import ClampCmd
from cormorant.sim.interface import SimWorld

log = logging.getLogger("cormorant.drivers")
FIRMWARE = "cormorant-emu-1.0"


def open_pty() -> tuple[int, int, str]:
    """A raw pty: (master fd, slave fd, slave path). Keep the slave fd open while in use."""
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class LineEmulator:
    """A device that speaks sentences on ``fd``: a thread calling :meth:`tick` and handlers."""

    period_s = 0.001

    def __init__(self, fd: int, clock: Clock | None = None, name: str = "emulator") -> None:
        self.fd = fd
        self.clock = clock or WallClock()
        self.name = name
        self.parser = LineParser()
        self.mute = False  # stop transmitting (a device that hangs or a cut TX wire)
        self.tx_lines = 0
        self.tx_dropped = 0
        self.last_host_rx: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wlock = threading.Lock()
        self._owned_fds: list[int] = []

    def start(self) -> LineEmulator:
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def write_line(self, line: bytes) -> None:
        """Transmit a line; bytes nobody reads are dropped, as a UART would."""
        if self.mute:
            return
        with self._wlock:
            try:
                os.write(self.fd, line)
                self.tx_lines += 1
            except BlockingIOError:
                self.tx_dropped += 1
            except OSError as exc:
                if exc.errno not in (errno.EIO, errno.EBADF):
                    raise
                self.tx_dropped += 1

    def inject(self, raw: bytes) -> None:
        """Write raw bytes (tests: noise and malformed lines)."""
        with self._wlock:
            try:
                os.write(self.fd, raw)
            except OSError:
                pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self.fd], [], [], self.period_s)
            except (OSError, ValueError):
                return
            if r:
                try:
                    data = os.read(self.fd, 4096)
                except BlockingIOError:
                    data = b""
                except OSError:
                    data = b""
                    self._stop.wait(0.01)  # EIO: no host has the slave open yet
                for s in self.parser.feed(data):
                    self.last_host_rx = self.clock.now()
                    try:
                        self.on_sentence(s)
                    except Exception:
                        log.exception("%s: handler failed on %s", self.name, s.type)
            try:
                self.tick(self.clock.now())
            except Exception:
                log.exception("%s: tick failed", self.name)

    def on_sentence(self, s: Sentence) -> None:
        raise NotImplementedError

    def tick(self, now: float) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in self._owned_fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._owned_fds.clear()

    def adopt(self, *fds: int) -> None:
        """Close these descriptors (e.g. the pty's two ends) when the emulator closes."""
        self._owned_fds.extend(fds)

    @classmethod
    # the ignore below: returns (cls instance, str) for any subclass; the constructor's arguments
    # pass through
    def on_pty(cls, *args: object, **kw: object):  # type: ignore[no-untyped-def]
        """Build the emulator on a fresh pty; returns (emulator, slave path). Not started."""
        master, slave, path = open_pty()
        # the ignore below: the constructor's arguments, passed through from on_pty
        emu = cls(master, *args, **kw)  # type: ignore[arg-type]
        emu.adopt(master, slave)
        return emu, path


# -- the mechanism ------------------------------------------------------------------------------
@dataclass
class MechanismStatus:
    gap_m: float
    target_gap_m: float | None
    speed_mps: float
    load_n: float
    moving: bool
    limit_open: bool
    limit_closed: bool
    fault: str | None


class BallScrewModel:
    """A stepper on a bidirectional ball screw: both jaws mirror one nut, gap = 2 x nut travel.

    The jaws move at the commanded gap rate toward the target; a gear of ``gear_width_m`` between
    them is a spring (``stiffness_n_per_m``), so the load rises as the jaws squeeze it. Closing
    stops at ``max_load_n`` (held, no fault); at ``stall_load_n`` the stepper stalls (fault
    ``stall``, latched). The limit switches stop travel at ``gap_min_m`` and ``gap_open_m``.
    """

    def __init__(
        self,
        gap_open_m: float = 0.36,
        gap_min_m: float = 0.05,
        speed_max_mps: float = 0.08,
        stall_load_n: float = 60.0,
        gear_width_m: float | None = None,
        stiffness_n_per_m: float = 5000.0,
        gap_m: float | None = None,
    ) -> None:
        self.gap_open_m, self.gap_min_m = gap_open_m, gap_min_m
        self.speed_max_mps, self.stall_load_n = speed_max_mps, stall_load_n
        self.gear_width_m, self.stiffness = gear_width_m, stiffness_n_per_m
        self.gap_m = gap_open_m if gap_m is None else gap_m
        self.target_gap_m: float | None = None
        self.rate_mps = 0.0
        self.max_load_n: float | None = None
        self.moving = False
        self.fault: str | None = None
        self._signed = 0.0

    def load_at(self, gap: float) -> float:
        if self.gear_width_m is None or gap >= self.gear_width_m:
            return 0.0
        return self.stiffness * (self.gear_width_m - gap)

    def move(self, target_m: float, speed_mps: float, max_load_n: float | None) -> None:
        self.target_gap_m = min(max(target_m, self.gap_min_m), self.gap_open_m)
        self.rate_mps = min(speed_mps, self.speed_max_mps)
        self.max_load_n = max_load_n
        self.moving = abs(self.target_gap_m - self.gap_m) > 1e-6

    def open(self, speed_mps: float) -> None:
        self.move(self.gap_open_m, speed_mps, None)

    def stop(self) -> None:
        self.moving = False
        self._signed = 0.0

    def clear_fault(self) -> None:
        self.fault = None

    def trip(self, kind: str) -> None:
        """Latch a fault and stop (also the firmware's reaction to an unexpected limit switch)."""
        self.fault = kind
        self.stop()

    def step(self, dt: float) -> None:
        if not self.moving or self.target_gap_m is None:
            self._signed = 0.0
            return
        before = self.gap_m
        d = self.target_gap_m - before
        new = before + np.sign(d) * min(abs(d), self.rate_mps * dt)
        done = abs(self.target_gap_m - new) <= 1e-7
        width = self.gear_width_m  # None: no gear between the jaws, nothing pushes back
        if new < before and width is not None:  # closing: the gear pushes back; the load grows
            load = self.load_at(new)  # as the gap shrinks, so of the two limits the lower one
            limit = self.max_load_n  # is met first (the holding load, when below the stall)
            if limit is not None and limit < self.stall_load_n and load >= limit:
                new = width - limit / self.stiffness
                done = True
            elif load >= self.stall_load_n:
                new = width - self.stall_load_n / self.stiffness
                self.trip("stall")
        new = min(max(new, self.gap_min_m), self.gap_open_m)
        if new <= self.gap_min_m or new >= self.gap_open_m:
            done = True
        self.gap_m = float(new)
        self._signed = (new - before) / dt if dt > 0 else 0.0
        if done:
            self.moving = False
        if self.fault in ("stall", "watchdog") and new >= self.gap_open_m:
            self.fault = None  # reaching the open limit clears a stall or watchdog latch

    def status(self) -> MechanismStatus:
        return MechanismStatus(
            gap_m=self.gap_m,
            target_gap_m=self.target_gap_m,
            speed_mps=self._signed,
            load_n=self.load_at(self.gap_m),
            moving=self.moving,
            limit_open=self.gap_m >= self.gap_open_m - 1e-5,
            limit_closed=self.gap_m <= self.gap_min_m + 1e-5,
            fault=self.fault,
        )


class WorldMechanism:
    """The clamp of a ``SimWorld`` seen as a mechanism (the world's physics moves it)."""

    def __init__(self, world: SimWorld, clock: Clock, gap_open_m: float, gap_min_m: float) -> None:
        self.world, self.clock = world, clock
        self.gap_open_m, self.gap_min_m = gap_open_m, gap_min_m
        self.fault: str | None = None

    def _cmd(self, action: str, **kw: object) -> None:
        self.world.clamp_command(
            ClampCmd(stamp=self.clock.now(), action=action, source="esp32", **kw)
        )

    def move(self, target_m: float, speed_mps: float, max_load_n: float | None) -> None:
        self._cmd("move", target_gap_m=target_m, speed_mps=speed_mps, max_load_n=max_load_n)

    def open(self, speed_mps: float) -> None:
        self._cmd("open", speed_mps=speed_mps)

    def stop(self) -> None:
        self._cmd("stop")

    def clear_fault(self) -> None:
        self.fault = None

    def trip(self, kind: str) -> None:
        self.fault = kind
        self.stop()

    def step(self, dt: float) -> None:
        """The world steps itself (the station does); nothing to do here."""

    def status(self) -> MechanismStatus:
        s = self.world.clamp_status()
        fault = self.fault or s.fault
        return MechanismStatus(
            s.gap_m,
            s.target_gap_m,
            s.speed_mps,
            s.load_n,
            s.moving,
            s.limit_open,
            s.limit_closed,
            fault,
        )


# -- the emulator -------------------------------------------------------------------------------
class Esp32Emulator(LineEmulator):
    """The ESP32 firmware's behaviour on a file descriptor (see the module docstring)."""

    period_s = 0.002  # ticks at 500 Hz: a 200 Hz stream without burning a core

    def __init__(
        self,
        fd: int,
        mechanism: BallScrewModel | WorldMechanism | None = None,
        clock: Clock | None = None,
        pressure_fn: Callable[[], tuple[float, float, float, float]] | None = None,
        sample_rate_hz: float = 200.0,
        status_rate_hz: float = 50.0,
        watchdog_ms: int = 500,
        seed: int = 1,
    ) -> None:
        super().__init__(fd, clock, name="esp32-emulator")
        self.mech = mechanism or BallScrewModel()
        self._rng = np.random.default_rng(seed)
        self.load_n = (0.0, 0.0, 0.0, 0.0)  # what rests on the platform (built-in pressure model)
        self.pressure_fn = pressure_fn or self._default_pressure
        self.sample_period = 1.0 / sample_rate_hz
        self.status_period = 1.0 / status_rate_hz
        self.watchdog_ms = watchdog_ms
        self.skip_samples = 0  # tests: samples to lose (their seq numbers are consumed)
        self.commands: list[Sentence] = []
        self._t0 = self.clock.now()
        self._next_p = self._t0
        self._next_c = self._t0
        self._last_step = self._t0
        self._pseq = 0
        self._cseq = 0
        self._last_c: tuple | None = None
        self._lock = threading.Lock()
        self.watchdog_trips = 0
        self._fault_sent: str | None = None

    @classmethod
    def for_world(
        cls, fd: int, world: SimWorld, clock: Clock, gap_open_m: float, gap_min_m: float, **kw
    ) -> Esp32Emulator:
        mech = WorldMechanism(world, clock, gap_open_m, gap_min_m)
        return cls(fd, mech, clock, pressure_fn=world.pressure_forces_n, **kw)

    def _default_pressure(self) -> tuple[float, float, float, float]:
        noise = self._rng.normal(0.0, 0.02, 4)
        # the ignore below: a tuple from a generator has no length for mypy; load_n has the four
        # channels
        return tuple(float(v + n) for v, n in zip(self.load_n, noise, strict=True))  # type: ignore[return-value]

    def _ms(self, now: float) -> int:
        return int(round((now - self._t0) * 1000.0)) % SEQ_MOD

    # host commands
    def on_sentence(self, s: Sentence) -> None:
        if s.type == "K":
            return
        with self._lock:
            self.commands.append(s)
        if not s.fields:
            self.parser.reject("bad_fields")
            return
        cid = s.fields[0]
        try:
            ok, reason = self._command(s)
        except (ValueError, IndexError):
            ok, reason = False, "bad fields"
        self.write_line(encode_sentence("A", cid, "OK" if ok else "ERR", reason or None))
        if s.type in ("M", "O", "S", "R"):
            self._send_status(self.clock.now())

    def _command(self, s: Sentence) -> tuple[bool, str]:
        f = s.fields
        m = self.mech
        if s.type == "M":
            if len(f) != 4:
                return False, "bad fields"
            target, speed, max_load = fnum(f[1]) / 1000, fnum(f[2]) / 1000, fnum(f[3])
            if m.fault:
                return False, f"fault {m.fault}"
            if not m.gap_min_m - 1e-6 <= target <= m.gap_open_m + 1e-6:
                return False, "target out of range"
            if speed <= 0 or max_load <= 0:
                return False, "speed and load must be > 0"
            m.move(target, speed, max_load)
            return True, ""
        if s.type == "O":
            speed = fnum(f[1]) / 1000 if len(f) > 1 else 0.04
            if speed <= 0:
                return False, "speed must be > 0"
            m.open(speed)
            return True, ""
        if s.type == "S":
            m.stop()
            return True, ""
        if s.type == "R":
            m.clear_fault()
            return True, ""
        if s.type == "W":
            ms = int(f[1])
            if not 100 <= ms <= 5000:
                return False, "watchdog out of range"
            self.watchdog_ms = ms
            return True, ""
        if s.type == "V":
            self.write_line(
                encode_sentence(
                    "H", self._ms(self.clock.now()), FIRMWARE, PROTOCOL_VERSION, self.watchdog_ms
                )
            )
            return True, ""
        return False, "unknown command"

    # periodic work
    def tick(self, now: float) -> None:
        dt = now - self._last_step
        if dt > 0:
            self.mech.step(dt)
            self._last_step = now
        st = self.mech.status()
        if (
            st.moving
            and self.last_host_rx is not None
            and (now - self.last_host_rx) * 1000.0 > self.watchdog_ms
        ):
            self.mech.trip("watchdog")
            self.watchdog_trips += 1
            self.write_line(encode_sentence("F", "watchdog", f"{self.watchdog_ms}ms"))
            self._send_status(now)
        n = 0
        while now >= self._next_p and n < 20:  # catch up a little, never flood
            t_sample = self._next_p  # a timer-driven ADC: the sample's own time, not the loop's
            self._next_p += self.sample_period
            n += 1
            if self.skip_samples > 0:
                self.skip_samples -= 1
                self._pseq = (self._pseq + 1) % SEQ_MOD
                continue
            forces = self.pressure_fn()
            line = PressureLine(self._pseq, self._ms(t_sample), forces)
            self.write_line(encode_pressure(line))
            self._pseq = (self._pseq + 1) % SEQ_MOD
        if now - self._next_p > 1.0:
            self._next_p = now
        if st.fault and st.fault != self._fault_sent and st.fault != "watchdog":
            self.write_line(encode_sentence("F", st.fault, f"gap {st.gap_m * 1000:.1f}mm"))
        self._fault_sent = st.fault
        key = (st.moving, st.limit_open, st.limit_closed, st.fault)
        if now >= self._next_c or key != self._last_c:
            self._next_c = max(self._next_c + self.status_period, now)
            self._send_status(now)

    def _send_status(self, now: float) -> None:
        st = self.mech.status()
        flags = FLAG_ENABLED
        flags |= FLAG_MOVING if st.moving else 0
        flags |= FLAG_LIMIT_OPEN if st.limit_open else 0
        flags |= FLAG_LIMIT_CLOSED if st.limit_closed else 0
        self._last_c = (st.moving, st.limit_open, st.limit_closed, st.fault)
        line = ClampLine(
            self._cseq,
            self._ms(now),
            st.gap_m * 1000,
            None if st.target_gap_m is None else st.target_gap_m * 1000,
            st.speed_mps * 1000,
            st.load_n,
            flags,
            st.fault,
        )
        self._cseq = (self._cseq + 1) % SEQ_MOD
        self.write_line(encode_clamp(line))
