"""The one interface of each device. A hardware adapter and its simulated twin both implement it,
so the nodes that put devices on the bus (``cormorant.drivers.node``) do not know which they drive.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    NavPose,
    NavReset,
    PressureSample,
    ThrusterCmd,
)


class DeviceError(RuntimeError):
    """A device that cannot be opened or has failed; the message says why in one line."""


@runtime_checkable
class StereoCamera(Protocol):
    def read(self) -> StereoPair | None:
        """The next pair (blocking up to about one frame period), or None at end of stream."""

    def close(self) -> None: ...


@runtime_checkable
class PressureArray(Protocol):
    def read(self) -> list[PressureSample]:
        """The samples that arrived since the last call (possibly none)."""

    def close(self) -> None: ...


@runtime_checkable
class ClampActuator(Protocol):
    def command(self, cmd: ClampCmd) -> None: ...

    def status(self) -> ClampStatus: ...

    def close(self) -> None: ...


@runtime_checkable
class NavSensor(Protocol):
    def read(self) -> NavPose: ...

    def reset(self, reset: NavReset) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class ThrusterSet(Protocol):
    def command(self, cmd: ThrusterCmd) -> None: ...

    def close(self) -> None: ...
