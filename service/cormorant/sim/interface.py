"""What the simulated world offers to the simulated twins of the drivers.

The twins in ``cormorant.drivers`` (``SimStereoCamera``, ``SimPressureArray``, ``SimClamp``,
``SimNav``, ``SimThrusters``) hold a ``SimWorld`` and read or command it;
``cormorant.drivers.station.SimStation`` (and the in-process trial runner) steps it on a clock.
One world serves one dock and one scenario; ``cormorant.sim.make_world`` builds one.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from cormorant.msgs.types import ClampCmd, ClampStatus, NavPose, NavReset, SimTruth, ThrusterCmd
from cormorant.perception.calibration import StereoCalibration


class SimWorld(Protocol):
    profile: str  # "uaav" | "auv"
    scenario: str
    calibration: StereoCalibration

    @property
    def t(self) -> float:
        """Simulated time, seconds since the start of the scenario."""

    def step(self, dt: float) -> None:
        """Advance the physics by dt seconds (callers use dt <= 5 ms)."""

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        """Unrectified left and right BGR images (calibration.size) of the scene now."""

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
