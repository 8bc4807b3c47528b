"""The shapes of the REST API's requests and answers, so the OpenAPI says what each route returns.

Request bodies forbid unknown fields: a misspelt ``target_gap_m`` must be refused (422 naming the
field), never read as a plain close that shuts the jaws fully.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from cormorant.dashboard.latency import Latency
from cormorant.msgs.types import (
    ClampStatus,
    Event,
    GearResult,
    MarkerResult,
    NavPose,
    RecorderStatus,
    StateMsg,
    TactileResult,
    ThrusterCmd,
)
from cormorant.msgs.types import NodeInfo as ProcessInfo
from cormorant.record.index import Bookmark

StreamStatus = Literal["live", "stale", "offline", "never"]
DriverStatus = Literal["alive", "stale", "lost", "unknown", "offline", "never", "live"]


class _Body(BaseModel):
    """A request body: exactly the fields and the JSON types its schema declares (strict: no
    ``"true"`` for true, no ``1`` for a flag), so what the schema refuses the server refuses."""

    model_config = ConfigDict(extra="forbid", strict=True)


class ClampMove(_Body):
    """Open the jaws fully, or stop them where they are."""

    action: Literal["open", "stop"] = Field(description="open | stop")


class ClampClose(_Body):
    """Close the jaws, fully or to a gap."""

    action: Literal["close"] = Field(description="close")
    target_gap_m: float | None = Field(
        None, ge=0.0, le=1.0, description="jaw gap to close to, metres (None = the chart's target)"
    )


ClampRequest = Annotated[ClampMove | ClampClose, Field(discriminator="action")]


class LoginRequest(_Body):
    token: str = Field(min_length=1, max_length=512, description="operator or viewer token")


class LeaseRequest(_Body):
    force: bool = Field(False, description="take the lease from its holder (operators only)")


class CommandAnswer(BaseModel):
    accepted: bool = Field(description="always true: a refusal is a 409 problem")
    reason: str = Field("", description="the statechart's reason")
    state: str = Field("", description="the active leaf state after the command")
    command: str
    operator: str = Field(description="who sent it (the X-Operator header)")


class LeaseInfo(BaseModel):
    holder: str | None = Field(description="operator holding the control lease, None = free")
    expires_in_s: float | None = Field(description="seconds until it lapses, None = free")
    lease_s: float = Field(description="how long a lease lasts after its last use, seconds")


class StreamInfo(BaseModel):
    age_s: float | None = Field(description="seconds since the last message, None = never")
    status: StreamStatus
    stale_after_s: float = Field(
        description="silence after which the stream is stale: the charts' freshness deadline "
        "of that input, dashboard.stale_s for the streams the charts do not read"
    )
    count: int = Field(description="messages received since the dashboard started")


class DriverInfo(BaseModel):
    status: DriverStatus = Field(
        description="alive (token held, stream live) | stale | lost (token gone) | unknown (no "
        "token seen) | or, with no token, the status of its stream"
    )
    token: bool | None = Field(description="its liveliness token: held, gone, or never seen")
    since: float | None = Field(description="when the token last changed, seconds")
    stream: StreamInfo | None = Field(description="the stream that shows the driver talking")


class NodeAlive(BaseModel):
    """A node of the station seen by its liveliness token."""

    alive: bool


class Rejection(BaseModel):
    count: int = Field(description="payloads rejected on this key, every process of the dock")
    last_reason: str
    nodes: dict[str, int] = Field(
        default_factory=dict, description="of which each process (node name) rejected"
    )


class BusInfo(BaseModel):
    zid: str
    peers: list[str]
    routers: list[str]
    rejections: dict[str, Rejection] = Field(
        description="malformed messages per key, as each process reports them (bus/report)"
    )
    reports: dict[str, float] = Field(
        default_factory=dict,
        description="the processes whose bus report the dashboard has, and its age, seconds",
    )


class RecorderInfo(BaseModel):
    alive: bool
    enabled: bool
    trials: int | None = Field(description="trials in the index, None when it cannot be read")
    status: RecorderStatus | None = Field(
        None, description="the recorder's last status (free space, trial), None = never heard"
    )


class Processes(BaseModel):
    """The station's processes, as its supervisor last said (``cormorant/{dock}/nodes``)."""

    supervisor_pid: int
    age_s: float | None = Field(description="seconds since the supervisor said it")
    nodes: list[ProcessInfo]


class Health(BaseModel):
    dock: str
    ok: bool = Field(description="the service and every driver that holds a token are alive")
    drivers: dict[str, DriverInfo]
    nodes: dict[str, NodeAlive]
    bus: BusInfo
    recorder: RecorderInfo
    streams: dict[str, StreamInfo]
    lease: LeaseInfo
    control: bool = Field(description="an operator token is configured")
    live_clients: int
    processes: Processes | None = Field(
        None, description="the supervisor's processes, None = no supervisor heard"
    )
    latency: Latency = Field(description="bus round trip and the service's decision latency")
    alarms: int = Field(description="alarms on the board not yet acknowledged")


class StateAnswer(BaseModel):
    state: StateMsg | None = Field(description="the newest state message, None = never heard")
    age_s: float | None
    status: StreamStatus
    lease: LeaseInfo


class WhoAmI(BaseModel):
    role: Literal["viewer", "operator"]
    name: str
    control: bool
    viewing_open: bool
    lease: LeaseInfo


class LoginAnswer(BaseModel):
    role: Literal["viewer", "operator"]


class LogoutAnswer(BaseModel):
    ok: bool


class Probe(BaseModel):
    """A health probe's answer: nothing beyond up or ready."""

    status: Literal["up", "ready"]


class ChartState(BaseModel):
    model_config = ConfigDict(extra="allow")

    name: str
    parent: str | None
    children: list[str]
    initial: str | None
    kind: str


class ChartTransition(BaseModel):
    model_config = ConfigDict(extra="allow")

    source: str
    target: str | None
    event: str | None
    guard: str | None


class Chart(BaseModel):
    model_config = ConfigDict(extra="allow")

    name: str
    root: str
    profile: str
    states: list[ChartState]
    transitions: list[ChartTransition]


class CameraModel(BaseModel):
    model_config = ConfigDict(extra="allow")

    raw_R_rect: list[list[float]] = Field(description="rectified to raw left camera rotation")
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


class Meta(BaseModel):
    dock: str
    profile: Literal["uaav", "auv"]
    stale_s: float
    stale_after_s: dict[str, float] = Field(description="each stream's staleness deadline, s")
    offline_s: float
    control: bool
    viewing_open: bool
    viser: bool
    clamp_gap_open_m: float
    clamp_gap_min_m: float
    camera: CameraModel


#: the running configuration: the settings' own shape, secrets replaced by asterisks
ConfigAnswer = dict[str, Any]


class EventsAnswer(BaseModel):
    events: list[Event] = Field(description="the recent events, oldest first")


# -- alarms ------------------------------------------------------------------------------------
class AlarmAck(_Body):
    note: str = Field("", max_length=200, description="what the operator adds, for the record")


# -- replay ------------------------------------------------------------------------------------
class LaneEntry(BaseModel):
    t: float = Field(description="when the chart entered this configuration, seconds (log time)")
    leaf: str
    active: list[str]


class ReplayEvent(Event):
    t: float = Field(description="when the recorder received it, seconds (log time)")


class TrialTimelineAnswer(BaseModel):
    """A recorded trial for replay: its span, state lane, events, traces and bookmarks."""

    id: str
    start_s: float = Field(description="first message, seconds (log time)")
    end_s: float = Field(description="last message, seconds (log time)")
    profile: str | None
    lane: list[LaneEntry] = Field(description="each change of the active configuration")
    events: list[ReplayEvent]
    traces: dict[str, dict[str, list[float | None]]] = Field(
        description="columns by trace (pressure p1-p4; load total, baseline, threshold; clamp "
        "gap_m, load_n; nav x, y, z, yaw; thrusters surge, sway, heave, yaw; fitness), each with "
        "its t, bucketed to bucket_s"
    )
    bucket_s: float = Field(description="the traces' time resolution, seconds")
    bookmarks: list[Bookmark]


class ReplayImage(BaseModel):
    t: float = Field(description="when the recorder received the pair, seconds (log time)")
    width: int
    height: int
    jpeg_b64: str = Field(description="the left image, JPEG, base64")


class TrialMoment(BaseModel):
    """What the station showed at one moment of a recorded trial."""

    t: float = Field(description="the moment, seconds (log time)")
    state: LaneEntry | None = Field(description="the chart's configuration then")
    gear: GearResult | None = None
    marker: MarkerResult | None = None
    clamp: ClampStatus | None = None
    nav: NavPose | None = None
    tactile: TactileResult | None = None
    thrusters: ThrusterCmd | None = None
    envelope: dict[str, Any] | None = Field(None, description="the docking envelope then")
    image: ReplayImage | None = None


class BookmarkRequest(_Body):
    t: float = Field(ge=0.0, le=1e11, description="the moment to mark, seconds (log time)")
    note: str = Field("", max_length=500, description="what happened there")


class ChecklistRequest(_Body):
    planned_trials: int | None = Field(
        None,
        ge=1,
        le=10000,
        description="trials the disk must hold (None = selftest.planned_trials)",
    )
    clamp: bool = Field(
        False, description="also close the empty clamp to its closed limit and open it again"
    )
