"""INS/DVL navigation: dead-reckoned pose with integrating drift, and the reset at docking.

The hardware adapter speaks a NMEA-like serial protocol (``docs/hardware.md``), framed and
checksummed as in :mod:`cormorant.drivers.lineproto`::

    nav -> host  $CNNAV,<t_ms>,<x_m>,<y_m>,<z_m>,<yaw_rad>,<vx_mps>,<vy_mps>,<vz_mps>,
                 <yaw_rate_radps>,<mode>,<resets>*CS                          20 Hz
    host -> nav  $CNRST,<id>,<x_m>,<y_m>,<z_m>,<yaw_rad>*CS                   reset the INS error
    nav -> host  $CNACK,<id>,OK|ERR,<reason|->*CS                           reply to CNRST

Positions are in the ``odom`` frame (x forward, z up, REP-103), velocities in the body frame.
:class:`NavEmulator` is the device side (built-in drifting model, or a ``SimWorld``);
:class:`SimNav` reads the world directly.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from cormorant.clock import Clock, WallClock
from cormorant.drivers.base import DeviceError
from cormorant.drivers.esp32 import TimeMap
from cormorant.drivers.esp32_emulator import LineEmulator
from cormorant.drivers.lineproto import Sentence, encode_sentence, fnum
from cormorant.drivers.serial_line import SerialLine
from cormorant.msgs.types import NavPose, NavReset
from cormorant.sim.interface import SimWorld, WorldPort


def encode_nav(t_ms: int, p: NavPose) -> bytes:
    return encode_sentence(
        "CNNAV",
        t_ms,
        *(f"{v:.4f}" for v in p.position_m),
        f"{p.yaw_rad:.5f}",
        *(f"{v:.4f}" for v in p.velocity_mps),
        f"{p.yaw_rate_radps:.5f}",
        p.mode,
        p.resets,
    )


def decode_nav(s: Sentence, stamp_of: TimeMap, now: float) -> NavPose | str:
    """A pose from a ``CNNAV`` sentence, or the reason it is invalid."""
    f = s.fields
    if len(f) != 11:
        return "bad_fields"
    try:
        t_ms = int(f[0])
        v = [fnum(x) for x in f[1:9]]
        mode, resets = int(f[9]), int(f[10])
    except ValueError:
        return "bad_fields"
    if t_ms < 0:
        return "bad_fields"
    return NavPose(
        stamp=stamp_of.stamp(t_ms, now),
        position_m=(v[0], v[1], v[2]),
        yaw_rad=v[3],
        velocity_mps=(v[4], v[5], v[6]),
        yaw_rate_radps=v[7],
        mode=mode,
        resets=resets,
    )


class SerialNav:
    """The INS/DVL over a serial line. ``read`` is the latest pose (waits for the first one)."""

    def __init__(self, port: str, baud: int, clock: Clock, comm_timeout_s: float = 0.5) -> None:
        self.clock = clock
        self.comm_timeout_s = comm_timeout_s
        self._cond = threading.Condition()
        self._pose: NavPose | None = None
        self._acks: dict[int, tuple[bool, str]] = {}
        self._next_id = 1
        self._tmap = TimeMap()
        self.poses = 0
        self.line = SerialLine(port, baud, self._on_sentence, name="nav")

    def _on_sentence(self, s: Sentence) -> None:
        if s.type == "CNNAV":
            pose = decode_nav(s, self._tmap, self.clock.now())
            if isinstance(pose, str):
                self.line.parser.reject(pose)
                return
            with self._cond:
                self._pose = pose
                self.poses += 1
                self._cond.notify_all()
        elif s.type == "CNACK" and len(s.fields) == 3 and s.fields[0].isdigit():
            with self._cond:
                self._acks[int(s.fields[0])] = (s.fields[1] == "OK", s.fields[2])
                self._cond.notify_all()
        else:
            self.line.parser.reject("unknown_type")

    def read(self) -> NavPose:
        with self._cond:
            if self._pose is None:
                self._cond.wait_for(lambda: self._pose is not None, self.comm_timeout_s)
            pose = self._pose
        if self.line.error:
            raise DeviceError(self.line.error)
        silent = self.line.silent_for()
        if pose is None or silent > self.comm_timeout_s:
            raise DeviceError(f"nav on {self.line.port} silent for {silent:.2f} s")
        return pose

    def reset(self, reset: NavReset) -> None:
        with self._cond:
            cid = self._next_id
            self._next_id = self._next_id % 999999 + 1
        x, y, z = reset.position_m
        self.line.write(
            encode_sentence(
                "CNRST", cid, f"{x:.4f}", f"{y:.4f}", f"{z:.4f}", f"{reset.yaw_rad:.5f}"
            )
        )
        end = time.monotonic() + 0.5
        with self._cond:
            while cid not in self._acks:
                left = end - time.monotonic()
                if left <= 0:
                    raise DeviceError(f"nav on {self.line.port} did not answer the reset")
                self._cond.wait(left)
            ok, reason = self._acks.pop(cid)
        if not ok:
            raise DeviceError(f"nav refused the reset: {reason}")

    def close(self) -> None:
        self.line.close()


class SimNav:
    """The simulated INS/DVL: the world's dead-reckoned pose, stamped on the station clock."""

    def __init__(self, world: WorldPort, clock: Clock | None = None) -> None:
        self.world = world
        self.clock = clock or WallClock()

    def read(self) -> NavPose:
        return self.world.nav_pose().model_copy(update={"stamp": self.clock.now()})

    def reset(self, reset: NavReset) -> None:
        self.world.nav_reset(reset)

    def close(self) -> None:
        pass


class DriftingNavModel:
    """A vehicle at constant body velocity whose INS position error random-walks and grows.

    ``drift_mps`` is the error growth rate (a DVL-aided INS drifts a fraction of a percent of the
    distance travelled); ``reset`` puts the estimate at the given pose and zeroes the error.
    """

    def __init__(
        self,
        velocity_mps: tuple[float, float, float] = (0.1, 0.0, 0.0),
        drift_mps: float = 0.002,
        seed: int = 1,
    ) -> None:
        self.true = np.zeros(3)
        self.yaw = 0.0
        self.velocity = np.array(velocity_mps, float)
        self.error = np.zeros(3)
        self.drift_mps = drift_mps
        self.resets = 0
        self._rng = np.random.default_rng(seed)

    def step(self, dt: float) -> None:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vx, vy, vz = self.velocity
        self.true += np.array([c * vx - s * vy, s * vx + c * vy, vz]) * dt
        direction = self._rng.normal(0.0, 1.0, 3)
        direction /= np.linalg.norm(direction) or 1.0
        self.error += direction * self.drift_mps * dt

    def pose(self, stamp: float) -> NavPose:
        est = self.true + self.error
        return NavPose(
            stamp=stamp,
            position_m=(float(est[0]), float(est[1]), float(est[2])),
            yaw_rad=self.yaw,
            velocity_mps=(
                float(self.velocity[0]),
                float(self.velocity[1]),
                float(self.velocity[2]),
            ),
            resets=self.resets,
        )

    def reset(self, position_m: tuple[float, float, float], yaw_rad: float) -> None:
        self.true = np.array(position_m, float)
        self.yaw = yaw_rad
        self.error = np.zeros(3)
        self.resets += 1


class NavEmulator(LineEmulator):
    """The INS/DVL's side of the nav protocol, on a file descriptor."""

    period_s = 0.005

    def __init__(
        self,
        fd: int,
        model: DriftingNavModel | None = None,
        clock: Clock | None = None,
        world: SimWorld | None = None,
        rate_hz: float = 20.0,
    ) -> None:
        super().__init__(fd, clock or WallClock(), name="nav-emulator")
        self.model = model or DriftingNavModel()
        self.world = world
        self.period = 1.0 / rate_hz
        self._t0 = self.clock.now()
        self._last = self._t0
        self._next = self._t0

    def on_sentence(self, s: Sentence) -> None:
        if s.type != "CNRST" or len(s.fields) != 5:
            self.parser.reject("unknown_type")
            return
        cid = s.fields[0]
        try:
            x, y, z, yaw = (fnum(v) for v in s.fields[1:])
        except ValueError:
            self.write_line(encode_sentence("CNACK", cid, "ERR", "bad fields"))
            return
        if self.world is not None:
            self.world.nav_reset(
                NavReset(stamp=self.clock.now(), position_m=(x, y, z), yaw_rad=yaw)
            )
        else:
            self.model.reset((x, y, z), yaw)
        self.write_line(encode_sentence("CNACK", cid, "OK", None))

    def tick(self, now: float) -> None:
        if self.world is None:
            self.model.step(now - self._last)
        self._last = now
        if now < self._next:
            return
        self._next = max(self._next + self.period, now - self.period)
        pose = self.world.nav_pose() if self.world is not None else self.model.pose(now)
        self.write_line(encode_nav(int(round((now - self._t0) * 1000)), pose))
