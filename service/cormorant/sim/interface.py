"""What the simulated world offers to the simulated twins of the drivers.

The twins in ``cormorant.drivers`` (``SimStereoCamera``, ``SimPressureArray``, ``SimClamp``,
``SimNav``, ``SimThrusters``) hold a ``SimWorld`` and read or command it;
``cormorant.drivers.station.SimStation`` (and the in-process trial runner) steps it on a clock.
One world serves one dock and one scenario; ``cormorant.sim.make_world`` builds one.

Rendering is split in two on purpose: :meth:`SimWorld.scene` is the instant (cheap, taken while
the world holds still), ``render_setup.make()`` builds the renderer that draws it (tens of ms a
pair, done while the world goes on stepping, possibly in another process:
``cormorant.sim.scene_codec``). ``render_stereo`` is both at once, for single-threaded use.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.msgs.types import ClampCmd, ClampStatus, NavPose, NavReset, SimTruth, ThrusterCmd
from cormorant.sim.render import RenderSetup, Scene, StereoRenderer


class SimWorld(Protocol):
    profile: str  # "uaav" | "auv"
    scenario: str
    calibration: StereoCalibration

    @property
    def t(self) -> float:
        """Simulated time, seconds since the start of the scenario."""

    def step(self, dt: float) -> None:
        """Advance the physics by dt seconds (callers use dt <= 5 ms)."""

    render_setup: RenderSetup
    renderer: StereoRenderer  # render_setup.make(): the world's own, for render_stereo

    def scene(self) -> Scene:
        """What the camera would see now: primitives that no later step changes."""

    def scene_T_camera(self) -> np.ndarray:
        """The left camera's pose in the scene frame now (4x4)."""

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        """Unrectified left and right BGR images (calibration.size) of the scene now."""

    def render_frame(self, timeout_s: float = 0.0) -> tuple[None, np.ndarray, np.ndarray]:
        """(None, left, right): :meth:`render_stereo` as a :class:`WorldPort` gives it."""

    def pressure_forces_n(self) -> tuple[float, float, float, float]:
        """The four platform sensors now, newtons (with noise and hydrodynamic fluctuation)."""

    def clamp_command(self, cmd: ClampCmd) -> None: ...

    def clamp_status(self) -> ClampStatus: ...

    def nav_pose(self) -> NavPose:
        """Dead-reckoned pose with the integrated INS/DVL drift."""

    def nav_reset(self, reset: NavReset) -> None: ...

    def thruster_command(self, cmd: ThrusterCmd) -> None: ...

    def truth(self) -> SimTruth: ...

    def finished(self) -> bool:
        """True when the scenario's vehicle has left or the scenario's time is up."""


class WorldPort(Protocol):
    """The device half of a world: what the driver twins read and command.

    Two things implement it: ``cormorant.drivers.station.LockedWorld`` (the world in this
    process, behind its lock) and :class:`cormorant.sim.link.RemoteWorld` (a world stepping in
    another process, over the bus). A reading that cannot be had raises
    :class:`cormorant.sim.link.WorldUnavailable`.
    """

    @property
    def calibration(self) -> StereoCalibration | None:
        """The camera's calibration the pairs are drawn with (None: no scene heard yet)."""

    def render_frame(self, timeout_s: float) -> tuple[float | None, np.ndarray, np.ndarray]:
        """(stamp or None for "now", left, right): the next unrectified BGR pair."""

    def pressure_forces_n(self) -> tuple[float, float, float, float]: ...

    def clamp_command(self, cmd: ClampCmd) -> None: ...

    def clamp_status(self) -> ClampStatus: ...

    def nav_pose(self) -> NavPose: ...

    def nav_reset(self, reset: NavReset) -> None: ...

    def thruster_command(self, cmd: ThrusterCmd) -> None: ...
