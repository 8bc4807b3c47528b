"""A profile as one object: what its chart decides on, whom it watches, how often it steers.

Each profile module declares one :class:`Profile` (:data:`cormorant.charts.uaav.UAAV`,
:data:`cormorant.charts.auv.AUV`); :mod:`cormorant.charts.profiles` finds them by name. The
service, its bus node, the supervisor's plan and the command line read the declaration instead of
testing the profile's name, so a profile's inputs, watched drivers, control tick and freshness
deadlines are written down once, beside its guards and actions.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from cormorant.charts.outputs import Outputs
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.frames import CameraMount
from cormorant.freshness import deadlines
from cormorant.msgs.types import Message, ProfileName

L = TypeVar("L")

#: a bound handler: one message in, the names of the chart events it implies out
Handler = Callable[[Message], list[str]]


@dataclass(frozen=True)
class Profile(Generic[L]):
    """One profile's declaration; ``L`` is its logic class (a ``ChartLogic``)."""

    name: ProfileName
    #: the guards and actions its chart calls, built as ``logic(settings, clock, outputs, self)``
    logic: Callable[[Settings, Clock, Outputs, Profile[L]], L]
    #: the streams the chart relies on: name -> message type (subscribed on the type's ``key``).
    #: Each has a freshness deadline derived from its nominal rate (:meth:`deadlines_s`); a
    #: decision never rests on one that is not fresh.
    streams: Mapping[str, type[Message]]
    #: message type -> the logic's handler, which returns the chart events the message implies;
    #: a stream without a handler counts by its arrival alone (the 200 Hz pressure samples)
    inputs: Mapping[type[Message], Callable[[L, Any], list[str]]]
    #: the drivers whose lost liveliness is an emergency (a setting of ``charts``)
    watched: Callable[[Settings], Sequence[str]]
    #: the devices whose drivers a station of this profile runs (inputs and actuators)
    devices: tuple[str, ...]
    #: the perception nodes that make its inputs (names of ``cormorant node``)
    perception: tuple[str, ...]
    #: the scenario a simulated station of this profile runs when none is named
    scenario: str
    #: the stream (a key of ``streams``) of the perception result its approach is judged by: the
    #: docking envelope the page, the replay and Foxglove show is this result's
    vision: str
    #: how its stereo camera sits when no calibration gives the pose
    #: (:func:`cormorant.frames.default_camera_pose`)
    camera_mount: CameraMount
    #: the period of the logic's control tick (``ChartLogic.control_tick``), seconds, from the
    #: settings; None: the profile has no periodic outputs
    control_period_s: Callable[[Settings], float] | None = None

    def __post_init__(self) -> None:
        if self.vision not in self.streams:
            raise ValueError(f"profile {self.name}: vision {self.vision!r} is none of its streams")

    def deadlines_s(self, settings: Settings) -> dict[str, float]:
        """Each stream's freshness deadline, seconds (:func:`cormorant.freshness.deadlines`)."""
        table = deadlines(settings)
        return {stream: table[stream].deadline_s for stream in self.streams}

    def make(self, settings: Settings, clock: Clock, outputs: Outputs) -> L:
        """The profile's logic, for one service."""
        return self.logic(settings, clock, outputs, self)

    def handlers(self, logic: L) -> dict[type[Message], Handler]:
        """The input handlers, bound to ``logic``."""
        return {t: functools.partial(h, logic) for t, h in self.inputs.items()}

    def stream_of(self) -> dict[type[Message], str]:
        """Message type -> the name of its stream."""
        return {t: name for name, t in self.streams.items()}
