"""Thrusters: surge, sway, heave and yaw-rate demands for the vehicle's thruster controller.

Serial protocol (``docs/hardware.md``), framed as in :mod:`cormorant.drivers.lineproto`::

    host -> ctl  $CNTHR,<seq>,<surge_mps>,<sway_mps>,<heave_mps>,<yaw_radps>,<mode>*CS   <= 50 Hz
    ctl -> host  $CNTST,<t_ms>,<surge>,<sway>,<heave>,<yaw>,<mode>,<timed_out 0|1>*CS  10 Hz

The controller zeroes every thruster when no valid ``CNTHR`` has arrived for its timeout
(``thrusters_timeout_s``), so a dead driver or a dead service leaves the vehicle still, never
running away on its last command. The driver node applies the same timeout on the bus side.
"""

from __future__ import annotations

import threading

from cormorant.clock import Clock, WallClock
from cormorant.drivers.base import DeviceError
from cormorant.drivers.esp32_emulator import LineEmulator
from cormorant.drivers.lineproto import Sentence, encode_sentence, fnum
from cormorant.drivers.serial_line import SerialLine
from cormorant.msgs.types import ThrusterCmd
from cormorant.sim.interface import SimWorld, WorldPort


def encode_thrust(seq: int, c: ThrusterCmd) -> bytes:
    return encode_sentence(
        "CNTHR",
        seq,
        f"{c.surge_mps:.4f}",
        f"{c.sway_mps:.4f}",
        f"{c.heave_mps:.4f}",
        f"{c.yaw_radps:.4f}",
        c.mode,
    )


def zero_command(stamp: float) -> ThrusterCmd:
    return ThrusterCmd(stamp=stamp, mode=0)


class SerialThrusters:
    """The thruster controller over a serial line."""

    def __init__(self, port: str, baud: int, clock: Clock, comm_timeout_s: float = 0.5) -> None:
        self.clock = clock
        self.comm_timeout_s = comm_timeout_s
        self._seq = 0
        self._lock = threading.Lock()
        self.last_status: tuple[float, ...] | None = None
        self.timed_out = False
        self.line = SerialLine(port, baud, self._on_sentence, name="thrusters")

    def _on_sentence(self, s: Sentence) -> None:
        if s.type != "CNTST" or len(s.fields) != 7:
            self.line.parser.reject("unknown_type" if s.type != "CNTST" else "bad_fields")
            return
        try:
            vals = tuple(fnum(v) for v in s.fields[1:6])
        except ValueError:
            self.line.parser.reject("bad_fields")
            return
        self.last_status = vals
        self.timed_out = s.fields[6] == "1"

    def command(self, cmd: ThrusterCmd) -> None:
        with self._lock:
            self._seq = (self._seq + 1) % 2**32
            seq = self._seq
        self.line.write(encode_thrust(seq, cmd))

    def check(self) -> None:
        if self.line.error:
            raise DeviceError(self.line.error)
        silent = self.line.silent_for()
        if silent > self.comm_timeout_s:
            raise DeviceError(f"thruster controller on {self.line.port} silent for {silent:.2f} s")

    def close(self) -> None:
        try:
            self.command(zero_command(self.clock.now()))
        except DeviceError:
            pass
        self.line.close()


class SimThrusters:
    """The simulated thrusters: commands go to the world's vehicle."""

    def __init__(self, world: WorldPort) -> None:
        self.world = world

    def command(self, cmd: ThrusterCmd) -> None:
        self.world.thruster_command(cmd)

    def close(self) -> None:
        pass


class ThrusterEmulator(LineEmulator):
    """The thruster controller's side of the protocol, with its command timeout."""

    period_s = 0.005

    def __init__(
        self,
        fd: int,
        clock: Clock | None = None,
        world: SimWorld | None = None,
        timeout_s: float = 0.3,
        status_hz: float = 10.0,
    ) -> None:
        super().__init__(fd, clock or WallClock(), name="thruster-emulator")
        self.world = world
        self.timeout_s = timeout_s
        self.status_period = 1.0 / status_hz
        self.current = zero_command(self.clock.now())
        self.last_cmd_at: float | None = None
        self.timed_out = False
        self.received = 0
        self.timeouts = 0
        self._t0 = self.clock.now()
        self._next = self._t0

    def on_sentence(self, s: Sentence) -> None:
        if s.type != "CNTHR" or len(s.fields) != 6:
            self.parser.reject("unknown_type")
            return
        try:
            surge, sway, heave, yaw = (fnum(v) for v in s.fields[1:5])
            mode = int(s.fields[5])
        except ValueError:
            self.parser.reject("bad_fields")
            return
        now = self.clock.now()
        self.current = ThrusterCmd(
            stamp=now, surge_mps=surge, sway_mps=sway, heave_mps=heave, yaw_radps=yaw, mode=mode
        )
        self.last_cmd_at = now
        self.timed_out = False
        self.received += 1
        if self.world is not None:
            self.world.thruster_command(self.current)

    def tick(self, now: float) -> None:
        if (
            not self.timed_out
            and self.last_cmd_at is not None
            and now - self.last_cmd_at > self.timeout_s
        ):
            self.timed_out = True
            self.timeouts += 1
            self.current = zero_command(now)
            if self.world is not None:
                self.world.thruster_command(self.current)
        if now >= self._next:
            self._next = max(self._next + self.status_period, now - self.status_period)
            c = self.current
            self.write_line(
                encode_sentence(
                    "CNTST",
                    int(round((now - self._t0) * 1000)),
                    f"{c.surge_mps:.4f}",
                    f"{c.sway_mps:.4f}",
                    f"{c.heave_mps:.4f}",
                    f"{c.yaw_radps:.4f}",
                    c.mode,
                    self.timed_out,
                )
            )
