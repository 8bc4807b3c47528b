"""The shapes of the REST API's requests and answers, so the OpenAPI says what each route returns.

Request bodies forbid unknown fields: a misspelt ``target_gap_m`` must be refused (422 naming the
field), never read as a plain close that shuts the jaws fully.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from cormorant.msgs.types import StateMsg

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


class NodeInfo(BaseModel):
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


class Health(BaseModel):
    dock: str
    ok: bool = Field(description="the service and every driver that holds a token are alive")
    drivers: dict[str, DriverInfo]
    nodes: dict[str, NodeInfo]
    bus: BusInfo
    recorder: RecorderInfo
    streams: dict[str, StreamInfo]
    lease: LeaseInfo
    control: bool = Field(description="an operator token is configured")
    live_clients: int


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
