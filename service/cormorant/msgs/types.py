"""The JSON messages of the bus.

Every non-image message is a JSON object with a ``stamp`` (seconds since the epoch, or since the
start of a virtual clock) and the fields below, in SI units and REP-103 / OpenCV optical frames.
Field names carry their unit (``_m``, ``_n``, ``_rad``, ``_s``, ``_mps``). Unknown extra fields are
ignored so that messages may grow; a missing or wrongly typed field makes the message invalid, and
so does a number that is not finite (``NaN``, ``Infinity``: a NaN force would poison every window
of the tactile detector it entered).

The camera frame is the left camera's optical frame (x right, y down, z forward). The platform
frame (``platform``) has its origin at the centre of the clamping region on the platform surface,
x along the clamp axis (jaw travel), y along the skids' nominal direction, z up (REP-103).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
#: the station's profiles: ``uaav`` (the clamp platform a multicopter lands on), ``auv`` (the dock
#: an underwater vehicle swims into); each has its chart (``cormorant.charts.uaav`` / ``.auv``)
ProfileName = Literal["uaav", "auv"]


class Message(BaseModel):
    """Base of every JSON message: a stamp in seconds."""

    model_config = ConfigDict(extra="ignore", frozen=False, allow_inf_nan=False)
    #: the key suffix after ``cormorant/{dock}/`` this type travels on (documentation and lookup)
    key: ClassVar[str] = ""
    rate: ClassVar[str] = ""

    stamp: float = Field(description="time of the measurement or decision, seconds")


class PressureSample(Message):
    """Four piezoresistive channels under the platform, one sample."""

    key: ClassVar[str] = "sensor/pressure"
    rate: ClassVar[str] = ">= 100 Hz"
    forces_n: tuple[float, float, float, float] = Field(
        description="force on sensors 1-4 (front-left, front-right, rear-left, rear-right), newtons"
    )
    seq: int = Field(0, description="sample counter of the sensor board, wraps at 2^32")


class NavPose(Message):
    """INS/DVL dead-reckoning pose of the vehicle in the ``odom`` frame (x forward, z up)."""

    key: ClassVar[str] = "sensor/nav"
    rate: ClassVar[str] = ">= 10 Hz"
    position_m: Vec3 = Field(description="x, y, z in the odom frame, metres")
    yaw_rad: float = Field(description="heading about z, radians")
    velocity_mps: Vec3 = Field((0.0, 0.0, 0.0), description="body-frame velocity, m/s")
    yaw_rate_radps: float = 0.0
    mode: int = Field(30, description="control mode: 30 = INS/DVL navigation, 32 = visual servo")
    resets: int = Field(0, description="how many times the INS error was reset")


class NavReset(Message):
    """Reset the integrated INS error: the vehicle is at a known pose (docked)."""

    key: ClassVar[str] = "sensor/nav/reset"
    rate: ClassVar[str] = "on docking"
    position_m: Vec3
    yaw_rad: float
    reason: str = ""


class CameraIntrinsics(BaseModel):
    """One camera of the stereo pair, as ROS's ``sensor_msgs/CameraInfo`` holds it (pixels)."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)
    distortion_model: str = Field(
        "plumb_bob", description="plumb_bob (5 coefficients) or rational_polynomial (8 or more)"
    )
    k: list[float] = Field(
        min_length=9, max_length=9, description="intrinsics K, row-major 3x3, pixels"
    )
    d: list[float] = Field(
        min_length=4, max_length=14, description="distortion, OpenCV order (k1 k2 p1 p2 k3 ...)"
    )
    r: list[float] = Field(
        min_length=9,
        max_length=9,
        description="rectification rotation (raw camera to rectified), row-major 3x3",
    )
    p: list[float] = Field(
        min_length=12,
        max_length=12,
        description="projection of the rectified camera, row-major 3x4, pixels (the right "
        "camera's p[3] = -focal_px * baseline_m)",
    )


class StereoCameraInfo(Message):
    """The stereo camera's calibration, from its driver: what every pair on ``sensor/stereo`` is.

    The stereo driver (or its twin) publishes it when the camera opens and whenever it changes,
    and answers a query on the same key with the newest one, so a node that starts later, or
    whose camera driver restarted, asks instead of waiting (ROS's ``camera_info``, latched).
    Poses follow ``cv2.stereoCalibrate``: ``X_r = right_R_left @ X_l + right_t_left_m``."""

    key: ClassVar[str] = "sensor/stereo/calibration"
    rate: ClassVar[str] = "on open, on change, on query"
    frame_id: str = Field("camera", description="the frame_id of the stereo pairs it describes")
    width_px: int = Field(gt=0, description="image width of both cameras, pixels")
    height_px: int = Field(gt=0, description="image height of both cameras, pixels")
    left: CameraIntrinsics = Field(description="the left camera")
    right: CameraIntrinsics = Field(description="the right camera")
    right_R_left: list[float] = Field(
        min_length=9, max_length=9, description="rotation left -> right camera, row-major 3x3"
    )
    right_t_left_m: Vec3 = Field(description="translation left -> right camera, metres")
    baseline_m: float = Field(gt=0, description="distance between the optical centres, metres")
    platform_T_camera: list[float] | None = Field(
        None,
        min_length=16,
        max_length=16,
        description="pose of the left camera in the platform frame, row-major 4x4 (metres), "
        "None when the rig's mounting is not calibrated",
    )
    source: str = Field(
        "", description="where the driver got it: the calibration file, or the simulated camera"
    )


class ClampCmd(Message):
    """Clamp target. The two jaws move symmetrically; ``gap_m`` is the distance between them."""

    key: ClassVar[str] = "actuator/clamp/cmd"
    rate: ClassVar[str] = "on change"
    action: Literal["open", "close", "stop", "move"] = Field(
        description="open: to the open limit; close: to target_gap_m (or until load); stop; "
        "move: to target_gap_m"
    )
    target_gap_m: float | None = Field(None, ge=0.0, description="jaw gap to reach, metres")
    speed_mps: float | None = Field(None, gt=0.0, description="jaw gap rate, m/s (capped)")
    max_load_n: float | None = Field(None, gt=0.0, description="stop closing at this jaw load, N")
    source: str = Field("service", description="who asked: service | operator | emergency")
    reason: str = ""


class ClampStatus(Message):
    """Measured clamp state."""

    key: ClassVar[str] = "actuator/clamp/status"
    rate: ClassVar[str] = ">= 20 Hz"
    gap_m: float = Field(description="measured jaw gap, metres")
    target_gap_m: float | None = None
    speed_mps: float = Field(0.0, description="signed gap rate, m/s (negative = closing)")
    load_n: float = Field(0.0, description="jaw clamping load, newtons")
    moving: bool = False
    limit_open: bool = False
    limit_closed: bool = False
    fault: str | None = Field(None, description="None, or stall | limit | comm | driver text")


class ThrusterCmd(Message):
    """Desired body velocities for the vehicle's thrusters (the output of eqs 2-5 of seed 001)."""

    key: ClassVar[str] = "actuator/thrusters/cmd"
    rate: ClassVar[str] = "30 Hz"
    surge_mps: float = 0.0
    sway_mps: float = 0.0
    heave_mps: float = 0.0
    yaw_radps: float = 0.0
    mode: int = Field(30, description="30 = navigation, 32 = visual servo, 0 = stop")


class Obstruction(BaseModel):
    """Something other than the gear's skids inside the jaws' sweep: closing would trap it."""

    model_config = ConfigDict(extra="ignore")
    kind: Literal["strand", "debris"] = Field(
        description="strand: long and thin (the twine of a net); debris: compact (a pebble, a "
        "shell)"
    )
    center_m: Vec3 = Field(description="middle of its points in the sweep, camera frame, metres")
    center_platform_m: Vec3 = Field(description="the same in the platform frame, metres")
    length_m: float = Field(description="its extent along its longest direction on the deck, m")
    width_m: float = Field(description="its extent across that direction on the deck, metres")
    height_m: float = Field(description="its highest point above the deck, metres")
    points: int = Field(description="points of it seen inside the sweep")


class GearResult(Message):
    """Landing gear seen by stereo (seed 000 II.C), in the camera frame."""

    key: ClassVar[str] = "perception/gear"
    rate: ClassVar[str] = "per frame"
    detected: bool
    center_m: Vec3 | None = Field(None, description="centre of the gear, camera frame, metres")
    direction: Vec3 | None = Field(None, description="unit vector along the skids, camera frame")
    spacing_m: float | None = Field(None, description="distance between the skid axes, metres")
    points: int = Field(0, description="points used in the fit")
    fit_rmse_m: float | None = None
    center_platform_m: Vec3 | None = Field(None, description="centre in the platform frame")
    yaw_platform_rad: float | None = Field(
        None, description="angle theta of the skids against the platform's y axis, radians"
    )
    feasible: bool | None = Field(None, description="clamp feasibility Phi <= 0 (eqs 1-3)")
    phi_m: float | None = Field(None, description="feasibility value Phi (eq 3), metres")
    theta_max_rad: float | None = None
    target_gap_m: float | None = Field(None, description="closure target for the clamp")
    in_touchdown_zone: bool = False
    rejected: str | None = Field(
        None, description="why no gear is reported: what of the gear could not be measured"
    )
    sweep_checked: bool = Field(
        False,
        description="the jaws' sweep (from the jaw gap now to target_gap_m) was searched for "
        "obstructions: needs the platform pose and a detected gear",
    )
    obstructions: list[Obstruction] = Field(
        default_factory=list,
        description="unrelated structure inside the jaws' sweep, largest first; the chart does "
        "not close while any is reported",
    )
    frame_stamp: float | None = Field(None, description="stamp of the stereo pair it came from")
    ms: float = Field(0.0, description="processing time, milliseconds")


class MarkerResult(Message):
    """3D marker pose from RM-GA (seeds 001/002): marker frame in the camera frame."""

    key: ClassVar[str] = "perception/marker"
    rate: ClassVar[str] = "per frame"
    detected: bool = Field(description="fitness >= the recognition threshold (0.3)")
    fitness: float
    position_m: Vec3 | None = None
    quaternion_xyzw: Quat | None = None
    generations: int = 0
    projected_left_px: list[tuple[float, float, float]] = Field(
        default_factory=list, description="per sphere: u, v, radius in the left image, pixels"
    )
    projected_right_px: list[tuple[float, float, float]] = Field(default_factory=list)
    frame_stamp: float | None = None
    ms: float = 0.0


class TactileEvent(BaseModel):
    """One event of the tactile detector (seed 000 Sec. II.D-E), at the sample that completed it."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)
    t: float = Field(description="time of the event, seconds")
    type: Literal["contact", "settled", "release_intent", "detached", "static_load"]
    detail: dict[str, Any] = Field(default_factory=dict)


class TactileResult(Message):
    """Tactile interaction state (seed 000 II.D), one per pressure sample or decimated."""

    key: ClassVar[str] = "perception/tactile"
    rate: ClassVar[str] = "per sample (decimated to >= 50 Hz)"
    state: Literal["empty", "contact", "stable", "interaction"] = Field(
        description="empty: nothing on the platform; stable/interaction: eq 13"
    )
    total_n: float = Field(
        description="aggregate load of the valid channels above the empty tare, newtons"
    )
    eta: float = Field(0.0, description="relative variation |delta mu| / B (eq 12)")
    baseline_n: float | None = Field(None, description="baseline load B (eq 11), newtons")
    threshold: float = Field(0.0, description="relative threshold theta of eq 13")
    mu_ref_n: float = Field(0.0, description="reference-window mean above the tare, newtons")
    mu_det_n: float = Field(0.0, description="detection-window mean above the tare, newtons")
    channels_ok: tuple[bool, bool, bool, bool] = Field(
        (True, True, True, True), description="healthy channels (False: dead, stuck or zero)"
    )
    events: list[TactileEvent] = Field(default_factory=list, description="events since the last")
    phase: str = Field(
        "empty",
        description="detector phase: empty | candidate | occupied | contact | settled | rise |"
        " releasing | static",
    )
    tare_n: float = Field(0.0, description="empty-platform offset of the aggregate, newtons")
    valid: bool = Field(
        True, description="aggregate valid: enough healthy channels, activated together"
    )


class PointCloud(Message):
    """Decimated gear point cloud for the dashboard, camera frame."""

    key: ClassVar[str] = "perception/gear/cloud"
    rate: ClassVar[str] = "<= 5 Hz"
    points_m: list[Vec3] = Field(default_factory=list)


class StateMsg(Message):
    """Active statechart configuration."""

    key: ClassVar[str] = "state"
    rate: ClassVar[str] = "on change + 1 Hz"
    profile: ProfileName
    active: list[str] = Field(description="active states, outermost first")
    leaf: str = Field(description="the innermost active state")
    last_event: str | None = None
    since: float = Field(description="when the leaf state was entered, seconds")
    trial_id: str | None = None
    lease_holder: str | None = Field(None, description="operator holding the control lease")
    timers_s: dict[str, float] = Field(
        default_factory=dict,
        description="the chart's pending named timeouts: seconds left at stamp, by name",
    )


class Event(Message):
    """A decision with its reason: every transition and refusal, faults and alarms."""

    key: ClassVar[str] = "event"
    rate: ClassVar[str] = "on change"
    kind: str = Field(
        description="transition | refusal | emergency | operator | trial | info | fault "
        "(sensor_stale, sensor_fresh, disk_low, disk_ok, recorder_disk_full) | alarm (holding, "
        "hold_cleared, alarm_acknowledged) | supervisor (node_died, node_restarted) | selftest"
    )
    name: str = Field(description="the chart event or command")
    source: str | None = Field(None, description="state left")
    target: str | None = Field(None, description="state entered")
    reason: str = ""
    values: dict[str, Any] = Field(default_factory=dict, description="the values that decided it")
    trial_id: str | None = None


class OperatorCommand(Message):
    """An operator's command as received by the service (also recorded)."""

    key: ClassVar[str] = "operator/cmd"
    rate: ClassVar[str] = "on command"
    command: Literal[
        "open", "close", "stop", "estop", "reset", "release", "start", "abort", "clamp_test"
    ] = Field(
        description="clamp_test: close the empty clamp to its closed limit and open it again "
        "(the pre-trial check; refused with a vehicle on the platform)"
    )
    target_gap_m: float | None = Field(None, ge=0.0)
    operator: str = Field("operator", description="who (never the token)")
    request_id: str | None = None


class CommandReply(Message):
    """The service's answer to an operator command (reply to a query on ``service/command``).

    Operator commands go through the statechart, never around it: the dashboard (or any client)
    sends an :class:`OperatorCommand` as the payload of a Zenoh query on
    ``cormorant/{dock}/service/command`` and gets this back. A command the current state does not
    allow is refused with the reason (the dashboard answers 409 with it).
    """

    key: ClassVar[str] = "service/command"
    rate: ClassVar[str] = "query reply"
    accepted: bool
    reason: str = ""
    state: str = Field("", description="leaf state after the command")
    request_id: str | None = None


class DecisionLatency(BaseModel):
    """How long the service took to decide, over its recent decisions."""

    model_config = ConfigDict(extra="ignore")
    count: int = Field(0, description="decisions in the window")
    p50_ms: float | None = Field(None, description="median, milliseconds")
    p99_ms: float | None = Field(None, description="99th percentile, milliseconds")
    max_ms: float | None = Field(None, description="longest, milliseconds")


class ServiceStatus(Message):
    """The statechart service's answer to a status query (``service/status``).

    The dashboard asks once a second: the query's round trip is the bus latency it shows. A
    decision is one input message that sent the chart an event, from the moment the service's
    subscriber received it to the moment its chart step and outputs were done."""

    key: ClassVar[str] = "service/status"
    rate: ClassVar[str] = "query reply"
    profile: ProfileName
    leaf: str = Field(description="the innermost active state")
    decisions: DecisionLatency = Field(description="decision latency over the recent decisions")
    timers_s: dict[str, float] = Field(
        default_factory=dict, description="pending named timeouts, seconds left"
    )


class RecorderStatus(Message):
    """The recorder's disk and what it writes, once a second."""

    key: ClassVar[str] = "recorder/status"
    rate: ClassVar[str] = "1 Hz"
    free_bytes: int = Field(description="free space of the trial folder's file system, bytes")
    total_bytes: int = Field(description="size of that file system, bytes")
    low_free_bytes: int = Field(
        description="below this much free space the disk is nearly full (record.disk_low_bytes)"
    )
    disk_low: bool = Field(description="free_bytes < low_free_bytes")
    trial_id: str | None = Field(None, description="the trial being recorded, None between trials")
    writing: bool = Field(
        True, description="false after a write failure until the next trial's file opens"
    )


class SimTruth(Message):
    """Ground truth, simulator only."""

    key: ClassVar[str] = "sim/truth"
    rate: ClassVar[str] = "per step"
    scenario: str
    profile: ProfileName
    gear_center_m: Vec3 | None = Field(None, description="gear centre, camera frame")
    gear_direction: Vec3 | None = Field(None, description="along the skids, camera frame")
    gear_spacing_m: float | None = None
    gear_center_platform_m: Vec3 | None = None
    gear_yaw_platform_rad: float | None = None
    marker_position_m: Vec3 | None = Field(None, description="marker origin, camera frame")
    marker_quaternion_xyzw: Quat | None = None
    vehicle_position_m: Vec3 | None = Field(None, description="vehicle, world frame")
    vehicle_yaw_rad: float | None = None
    ins_error_m: float | None = None
    clamp_gap_m: float | None = None
    held: bool = Field(False, description="the clamp holds the gear / the poles are in the holes")
    phase: str = Field("", description="what the simulated vehicle is doing")
    extras: dict[str, Any] = Field(default_factory=dict)

    @field_validator("scenario")
    @classmethod
    def _nonempty(cls, v: str) -> str:
        if not v:
            raise ValueError("scenario must not be empty")
        return v


class WorldSample(Message):
    """One physics step of the simulated world, for the driver twins in other processes.

    Simulator only. The world's process publishes one per physics step; the pressure twin turns
    it into ``sensor/pressure`` samples, the clamp and nav twins hold its readings. ``stamp`` is
    the station clock at the end of the step."""

    key: ClassVar[str] = "sim/world/sample"
    rate: ClassVar[str] = "per physics step (200 Hz)"
    world: int = Field(description="which world: the simulated station's restarts so far")
    t_s: float = Field(description="simulated time since the world was made, seconds")
    forces_n: tuple[float, float, float, float] = Field(
        description="the four platform sensors after this step, newtons"
    )
    clamp: ClampStatus = Field(description="the clamp mechanism after this step")
    nav: NavPose = Field(description="the dead-reckoned pose after this step")


class WorldCommand(Message):
    """What a driver twin in another process does to the simulated world.

    Simulator only: the clamp twin's command after its interlocks, the nav twin's INS reset, the
    thruster twin's command, as the real devices act on the real world."""

    key: ClassVar[str] = "sim/world/command"
    rate: ClassVar[str] = "on command"
    device: Literal["clamp", "nav", "thrusters"]
    clamp: ClampCmd | None = None
    nav_reset: NavReset | None = None
    thrusters: ThrusterCmd | None = None


class WorldFault(Message):
    """A scenario's fault for a driver twin in another process, at its simulated time.

    Simulator only. ``restart`` says a new world began (the next trial): every twin resumes and
    forgets its fault."""

    key: ClassVar[str] = "sim/world/fault"
    rate: ClassVar[str] = "on fault"
    device: str = Field(description="stereo | pressure | clamp | nav | thrusters | all")
    kind: Literal["stop", "freeze", "noise", "stall", "resume", "restart"]


class NodeInfo(BaseModel):
    """One supervised process of the station."""

    model_config = ConfigDict(allow_inf_nan=False)

    name: str = Field(description="node name, e.g. gear, esp32, service")
    pid: int | None = Field(None, description="process id while running")
    state: Literal["starting", "running", "backoff", "stopping", "stopped", "failed"]
    restarts: int = Field(0, description="times it was restarted after dying")
    since: float = Field(description="when it entered this state, seconds (wall time)")
    last_exit: str | None = Field(None, description="how it last ended: exit code or signal")
    nice: int = Field(0, description="scheduling niceness the supervisor gave it")
    command: str = Field("", description="its command line, as ps shows it")


class NodesStatus(Message):
    """The station's processes as the supervisor sees them (``cormorant demo`` / ``up``)."""

    key: ClassVar[str] = "nodes"
    rate: ClassVar[str] = "on change + 1 Hz"
    supervisor_pid: int
    nodes: list[NodeInfo] = Field(default_factory=list)


class KeyRejections(BaseModel):
    """The payloads one process rejected on one key."""

    model_config = ConfigDict(allow_inf_nan=False)
    count: int = Field(ge=0, description="payloads rejected since the process started")
    last_reason: str = Field("", description="why the last one was rejected")


class BusReport(Message):
    """What one process of the station subscribes to, and what it rejected there.

    Each process counts the malformed payloads its subscribers reject, per key; the dashboard
    reads these reports (``/api/health`` ``bus.rejections``) instead of reaching into another
    process. Sent when the counts change (at most once per ``bus.report_period_s``) and every
    ``bus.report_period_s`` besides, so a dashboard that starts late has them soon."""

    key: ClassVar[str] = "bus/report"
    rate: ClassVar[str] = "on change (at most 1 Hz) + every 5 s"
    node: str = Field(description="the process: its node name (cormorant node NAME)")
    pid: int = Field(description="its process id (a restarted node counts from zero again)")
    subscriptions: list[str] = Field(
        default_factory=list, description="key expressions it subscribes to or answers queries on"
    )
    rejections: dict[str, KeyRejections] = Field(
        default_factory=dict, description="rejected payloads per key"
    )


#: every JSON message type, by the key suffix it travels on
MESSAGE_TYPES: dict[str, type[Message]] = {
    t.key: t
    for t in (
        StereoCameraInfo,
        PressureSample,
        NavPose,
        NavReset,
        ClampCmd,
        ClampStatus,
        ThrusterCmd,
        GearResult,
        PointCloud,
        MarkerResult,
        TactileResult,
        StateMsg,
        Event,
        OperatorCommand,
        CommandReply,
        SimTruth,
        WorldSample,
        WorldCommand,
        WorldFault,
        NodesStatus,
        ServiceStatus,
        RecorderStatus,
        BusReport,
    )
}
