"""Every parameter of the station, in one place.

Values come, in order of precedence, from keyword arguments, environment variables
(``CORMORANT_<SECTION>__<FIELD>``, e.g. ``CORMORANT_BUS__CONNECT='["tcp/10.0.0.2:7447"]'``), a YAML
file named by ``CORMORANT_CONFIG`` or ``--config``, and the defaults below. Each section is owned by
one room of the package; ``docs/configuration.md`` is generated from these models
(``cormorant config --markdown``) and a test keeps it in step.

Units are SI (metres, seconds, newtons, radians) unless a field name says otherwise (``_deg``,
``_mm``, ``_hz``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict


class BusConfig(BaseModel):
    """The Zenoh session. Peer mode on explicit loopback endpoints; multicast scouting off."""

    mode: Literal["peer", "client", "router"] = Field("peer", description="Zenoh mode")
    listen: list[str] = Field(
        default_factory=list,
        description="endpoints this process listens on, e.g. tcp/127.0.0.1:7447",
    )
    connect: list[str] = Field(
        default_factory=list, description="endpoints this process connects to"
    )
    multicast_scouting: bool = Field(False, description="Zenoh multicast scouting (off: explicit)")
    demo_endpoint: str = Field(
        "tcp/127.0.0.1:7447",
        description="where `cormorant demo` listens, so outside Zenoh clients can watch and inject",
    )
    liveliness_timeout_s: float = Field(
        1.0, description="a driver whose token is gone is reported lost within this time"
    )
    shared_memory: bool = Field(
        True,
        description="stereo pairs to processes of the same machine through shared memory "
        "(Zenoh SHM); peers elsewhere still get the bytes",
    )
    shared_memory_bytes: int = Field(
        32 * 1024 * 1024,
        ge=4 * 1024 * 1024,
        description="size of a publisher's shared-memory pool, bytes (a 640x480 pair: 1.8 MB)",
    )
    tls_root_ca: Path | None = Field(
        None,
        description="PEM certificate of the CA that signs the station's certificates: the other "
        "end of a tls/ link must show one it signed",
    )
    tls_certificate: Path | None = Field(
        None,
        description="PEM certificate of this process for tls/ links (its common name is who it "
        "is to the others' access control); None = no TLS",
    )
    tls_private_key: Path | None = Field(None, description="PEM private key of tls_certificate")
    tls_mutual: bool = Field(
        True,
        description="mutual TLS: a process listening on tls/ asks the other end for its "
        "certificate too (needed wherever command_publishers names who may command)",
    )
    tls_verify_name: bool = Field(
        True,
        description="check that the certificate of the end connected to names the host of the "
        "endpoint (its subject alternative names)",
    )
    max_message_bytes: int = Field(
        4 * 1024 * 1024,
        ge=64 * 1024,
        description="a JSON message longer than this is rejected before it is parsed, bytes "
        "(the largest the station sends, a gear point cloud, is under 100 kB; stereo pairs are "
        "binary and checked against their own header instead)",
    )
    report_period_s: float = Field(
        5.0,
        gt=0,
        description="each process publishes what it subscribes to and what it rejected "
        "(bus/report) when that changes, at most once a second, and at least this often",
    )
    command_publishers: list[str] | None = Field(
        None,
        description="certificate common names that may publish actuator commands "
        "(actuator/clamp/cmd, actuator/thrusters/cmd, sensor/nav/reset): Zenoh's access control "
        "drops them from anyone else at this process's ingress; [] = from no one; None = no "
        "access control",
    )


class DriversConfig(BaseModel):
    """Which device is real and which is simulated, and where the real ones are."""

    stereo: Literal["sim", "hardware"] = "sim"
    pressure: Literal["sim", "hardware"] = "sim"
    clamp: Literal["sim", "hardware"] = "sim"
    nav: Literal["sim", "hardware"] = "sim"
    thrusters: Literal["sim", "hardware"] = "sim"
    camera_left: str = Field("0", description="cv2.VideoCapture source of the left (or SBS) camera")
    camera_right: str | None = Field(None, description="right camera; None = side-by-side frame")
    calibration: Path | None = Field(
        None,
        description="stereo calibration FileStorage YAML; the stereo driver loads it and "
        "publishes it on sensor/stereo/calibration",
    )
    serial_port: str = Field("/dev/ttyUSB0", description="ESP32 serial device (pressure + clamp)")
    serial_baud: int = Field(921600, description="ESP32 line speed, bit/s")
    stereo_rate_hz: float = Field(30.0, gt=0, description="stereo pairs published per second")
    stereo_encoding: Literal["bgr8", "jpeg", "png"] = Field(
        "bgr8", description="payload encoding of sensor/stereo (jpeg: less bandwidth, more CPU)"
    )
    pressure_rate_hz: float = Field(
        200.0, gt=0, description="pressure samples per second (ESP32 sample rate / sim twin)"
    )
    nav_rate_hz: float = Field(20.0, gt=0, description="nav poses published per second")
    clamp_status_rate_hz: float = Field(
        50.0, gt=0, description="clamp status per second (also published on every change)"
    )
    esp32_heartbeat_s: float = Field(0.1, gt=0, description="host keep-alive period, seconds")
    esp32_watchdog_ms: int = Field(
        500, ge=100, le=5000, description="firmware stops the stepper after this silence, ms"
    )
    comm_timeout_s: float = Field(
        0.5, gt=0, description="a serial device silent this long is lost (clamp fault comm), s"
    )
    nav_port: str = Field("/dev/ttyUSB1", description="INS/DVL serial device")
    nav_baud: int = Field(115200, description="INS/DVL line speed, bit/s")
    thrusters_port: str = Field("/dev/ttyUSB2", description="thruster controller serial device")
    thrusters_baud: int = Field(115200, description="thruster controller line speed, bit/s")
    thrusters_timeout_s: float = Field(
        0.3, gt=0, description="no thruster command for this long = zero thrust, seconds"
    )
    retry_backoff_s: float = Field(
        0.5, gt=0, description="first wait before reopening a failed device, seconds (doubles)"
    )
    retry_backoff_max_s: float = Field(5.0, gt=0, description="longest wait between reopens, s")
    station_dt_s: float = Field(
        0.005, gt=0, le=0.005, description="physics step of the simulated station, seconds"
    )
    truth_rate_hz: float = Field(50.0, gt=0, description="sim/truth messages per second")


class ClampConfig(BaseModel):
    """The clamp: shovel-chamfer geometry of seed 000 (eqs 1-4) and the ball-screw mechanism.

    Geometry (Fig. 3): ``d_eff_m`` width of the clamper, ``beta_deg`` shovel-chamfer angle (0 = the
    flat design), ``l_m`` axial distance from the clampers' front tip to the centre of the clamping
    region, ``w_m`` width of the landing gear used by eq 1. The jaws move symmetrically (one
    bidirectional ball screw); ``gap`` is the distance between them.
    """

    d_eff_m: float = Field(0.08, gt=0, description="clamper width d_eff, metres")
    beta_deg: float = Field(15.0, ge=0, lt=90, description="shovel-chamfer angle beta, degrees")
    l_m: float = Field(0.15, gt=0, description="front tip to clamping centre l, metres")
    w_m: float = Field(0.06, gt=0, description="landing-gear width w of eq 1, metres")
    gap_open_m: float = Field(0.36, gt=0, description="jaw gap at the open limit switch, metres")
    gap_min_m: float = Field(0.05, ge=0, description="jaw gap at the closed limit switch, metres")
    speed_max_mps: float = Field(0.08, gt=0, description="fastest jaw gap rate, m/s")
    close_speed_mps: float = Field(0.04, gt=0, description="gap rate when closing onto a gear")
    hold_load_n: float = Field(20.0, gt=0, description="jaw load that holds a gear, newtons")
    max_load_n: float = Field(40.0, gt=0, description="jaw load never to exceed, newtons")
    stall_load_n: float = Field(60.0, gt=0, description="load at which the stepper stalls, N")
    squeeze_m: float = Field(0.002, ge=0, description="closure beyond the measured gear width")
    jaw_thickness_m: float = Field(
        0.03, gt=0, description="jaw thickness across the gap (x), metres; jaws span y = +-l_m"
    )
    jaw_height_m: float = Field(0.045, gt=0, description="jaw height above the deck, metres")


class GearConfig(BaseModel):
    """Landing-gear perception (seed 000 Sec. II.C): SGBM depth, DDMF masks, skid-model priors.

    SGBM disparities are chosen from the depth range and the calibration (``d = f B / Z``). The
    priors describe the gear (two parallel skids of equal radius, level and symmetric about the
    centre), never a particular scene; clutter among the gear's points (a net, pebbles) is left out
    point by point, and what lies in the jaws' sweep is reported beside the gear.
    """

    depth_min_m: float = Field(0.25, gt=0, description="nearest depth SGBM searches, metres")
    depth_max_m: float = Field(1.2, gt=0, description="farthest depth SGBM searches, metres")
    block_size: int = Field(5, ge=1, le=11, description="SGBM block size, pixels (odd)")
    sgbm_p1: int | None = Field(
        None, ge=0, description="SGBM P1 of eq 5 (None = 8 * block_size^2), per disparity step 1"
    )
    sgbm_p2: int | None = Field(
        None, ge=0, description="SGBM P2 of eq 5 (None = 32 * block_size^2), for steps > 1"
    )
    uniqueness_ratio: int = Field(5, ge=0, le=100, description="SGBM uniqueness margin, percent")
    speckle_window_px: int = Field(100, ge=0, description="SGBM speckle filter window, pixels")
    speckle_range_px: int = Field(2, ge=0, description="SGBM speckle disparity range, pixels")
    disp12_max_diff_px: int = Field(1, description="SGBM left-right check, pixels (-1 = off)")
    refraction_index: float | None = Field(
        None,
        gt=1.0,
        description="flat-port refraction compensation: water/air index ratio (e.g. 1.333); "
        "None = off (calibration made in water)",
    )
    deck_band: bool = Field(
        True,
        description="search SGBM only in a band around the platform deck once its plane is known "
        "(from platform_T_camera or the previous frame); False = the whole depth range always",
    )
    parallel_2d: bool = Field(
        True,
        description="run the 2D mask source in a second thread beside SGBM (which leaves part "
        "of a second core idle); False = one thread",
    )
    track: bool = Field(
        True,
        description="once the gear is found, measure only a window around it in the next "
        "frames (a whole frame when it is lost, nears the window's edge, or every "
        "track_full_every frames); False = every frame whole",
    )
    track_margin_px: int = Field(
        16, ge=4, description="tracking: window margin around the gear last seen, pixels"
    )
    track_full_every: int = Field(
        30, ge=1, description="tracking: a whole frame at least every this many frames"
    )
    band_above_m: float = Field(
        0.08, gt=0, description="deck band: how far above the deck SGBM searches, metres"
    )
    band_below_m: float = Field(
        0.02, ge=0, description="deck band: how far below the deck SGBM searches, metres"
    )
    refine_disparity: bool = Field(
        True,
        description="re-match the low-contrast points the gear fit takes with a local cost "
        "(normalised cross-correlation over the fused mask) after SGBM, whose smoothness pulls a "
        "skid's disparity towards the deck's where the matching cost is weak (turbid water); "
        "False = SGBM's disparity as it is",
    )
    refine_contrast_max: float = Field(
        4.5,
        ge=0,
        description="refinement: only pixels whose 7x7 window varies by at most this "
        "(standard deviation, grey levels, about 1.5 times the sensor noise) are re-matched; "
        "where the texture is stronger SGBM's disparity is kept",
    )
    tau: float = Field(0.5, ge=0, le=1, description="DDMF confidence threshold tau of eq 7")
    onnx_model: Path | None = Field(
        None, description="YOLO-seg ONNX model for the learned 2D mask source (None = classical)"
    )
    onnx_input_px: int = Field(640, ge=32, description="square input size of the ONNX model")
    onnx_class: int | None = Field(None, description="class id of the gear (None = any class)")
    height_min_m: float = Field(0.004, ge=0, description="3D mask: least height above platform")
    height_max_m: float = Field(0.30, gt=0, description="3D mask: greatest height above platform")
    plane_tol_px: float = Field(
        0.5, gt=0, description="platform RANSAC inlier band, as disparity error in pixels"
    )
    skid_radius_min_m: float = Field(0.003, gt=0, description="prior: least skid radius, m")
    skid_radius_max_m: float = Field(0.015, gt=0, description="prior: greatest skid radius, m")
    skid_length_min_m: float = Field(0.06, gt=0, description="prior: least visible skid length")
    spacing_min_m: float = Field(0.08, gt=0, description="prior: least skid spacing, metres")
    spacing_max_m: float = Field(0.34, gt=0, description="prior: greatest skid spacing, metres")
    parallel_tol_deg: float = Field(6.0, gt=0, description="prior: skids parallel within, deg")
    radius_tol_m: float = Field(0.004, gt=0, description="prior: skid radii equal within, m")
    level_tol_m: float = Field(
        0.01, gt=0, description="prior: the skid axes stand as high above the deck within, m"
    )
    symmetry_tol_m: float = Field(
        0.04, gt=0, description="prior: skid mid-points level along the skids within, metres"
    )
    jaw_margin_m: float = Field(
        0.001,
        ge=0,
        description="points this close to a jaw (known from the clamp status gap and the "
        "platform pose) are left out of the gear fit, metres",
    )
    skid_ends: Literal["round", "flat"] = Field(
        "round",
        description="shape of the skids' ends: round (tube bent or capped, the far end shows "
        "less of itself) or flat (cut tube); sets where the seen ends put the centre",
    )
    max_fit_rmse_m: float = Field(0.004, gt=0, description="reject a skid fit worse than this")
    sor_neighbours: int = Field(8, ge=1, description="statistical outlier removal: neighbours k")
    sor_std: float = Field(2.0, gt=0, description="SOR: drop points beyond mean + std * sigma")
    max_points: int = Field(6000, ge=100, description="points kept for the fit (subsampled)")
    touchdown_radius_m: float = Field(
        0.15, gt=0, description="touchdown zone: centre within this of the platform origin"
    )
    touchdown_height_m: float = Field(
        0.06, gt=0, description="touchdown zone: skid axes at most this above the platform"
    )
    result_rate_hz: float = Field(
        3.0,
        gt=0,
        description="gear results per second the station counts on (one per processed frame: "
        "about 10 on an idle 2-core station, 3 beside two CPU-bound processes, since the gear "
        "node runs nicer and drops frames rather than delay a driver); sets the freshness "
        "deadline of perception/gear",
    )
    cloud_rate_hz: float = Field(5.0, gt=0, description="point cloud published at most this often")
    cloud_max_points: int = Field(2000, ge=1, description="points per published cloud")


class MarkerConfig(BaseModel):
    """3D marker tracking by model-based matching and RM-GA (seeds 001/002)."""

    model: str = Field(
        "seed001", description="marker model YAML file, or the name of a shipped one (seed001)"
    )
    calibration: Path | None = Field(
        None,
        description="a stereo calibration file for the marker pipeline alone; None = the camera "
        "driver's (sensor/stereo/calibration)",
    )
    threshold: float = Field(0.3, description="fitness at or above which the marker is recognised")
    population: int = Field(60, ge=8, description="assumed models (individuals) in the GA")
    time_box_s: float = Field(
        0.02, gt=0, description="evolution time per frame, seconds (frame period 33 ms)"
    )
    generations_per_frame: int | None = Field(
        None, ge=1, description="fixed generations per frame instead of the time box (tests)"
    )
    max_generations: int = Field(400, ge=1, description="cap on generations per frame")
    elite: int = Field(4, ge=1, description="best individuals copied unchanged each generation")
    crossover_rate: float = Field(0.7, ge=0, le=1, description="probability of blend crossover")
    mutation_rate: float = Field(0.4, ge=0, le=1, description="probability of mutating a child")
    mutation_position_m: float = Field(0.01, gt=0, description="position mutation sigma, metres")
    mutation_rotation_deg: float = Field(4.0, gt=0, description="rotation mutation sigma, degrees")
    immigrants: float = Field(
        0.1, ge=0, le=0.5, description="fraction of each generation drawn fresh from the volume"
    )
    lost_frames: int = Field(3, ge=1, description="frames below threshold before a full re-seed")
    inner_points: int = Field(36, ge=4, description="sample points in each ball's inner disc")
    outer_points: int = Field(24, ge=4, description="sample points on each ball's envelope ring")
    outer_radius_ratio: float = Field(
        1.4, gt=1, description="envelope ring radius over the ball's projected radius"
    )
    search_min_m: tuple[float, float, float] = Field(
        (-0.35, -0.3, 0.15), description="search volume corner, camera frame x y z, metres"
    )
    search_max_m: tuple[float, float, float] = Field(
        (0.35, 0.3, 1.3), description="opposite search volume corner, metres"
    )
    search_max_tilt_deg: float = Field(
        35.0, gt=0, description="largest rotation from facing the camera squarely, degrees"
    )
    refine: bool = Field(True, description="sub-pixel local search on the best pose each frame")
    refine_iterations: int = Field(40, ge=0, description="local search iterations per frame")
    min_saturation: float = Field(
        0.25, ge=0, le=1, description="HSV saturation (0-1) below which a pixel has no hue"
    )
    min_value: float = Field(
        0.2, ge=0, le=1, description="HSV value (0-1) below which a pixel has no hue"
    )
    glare_value: float = Field(
        0.55,
        ge=0,
        le=1,
        description="HSV value (0-1) from which a colourless pixel is glare (bubble, speck): "
        "no evidence either way",
    )
    seed: int = Field(1, description="random seed of the GA (deterministic runs)")
    result_rate_hz: float = Field(
        30.0,
        gt=0,
        description="nominal marker results per second (one per 33 ms frame); sets the "
        "freshness deadline of perception/marker",
    )


class ControlConfig(BaseModel):
    """AUV docking control of seed 001: P control (eqs 2-5), docking conditions (eq 6), advance.

    The relative pose is the marker seen from the vehicle: ``x`` forward distance, ``y`` offset to
    the vehicle's left, ``z`` height above the camera, ``yaw`` the vehicle's heading away from
    facing the marker squarely (counter-clockwise positive). Velocities are body-frame FLU.
    """

    kp_yaw: float = Field(0.4, description="k_p1 of eq 2, (rad/s) per rad of yaw error")
    kp_surge: float = Field(0.5, description="k_p2 of eq 3, (m/s) per metre of surge error")
    kp_sway: float = Field(0.4, description="k_p3 of eq 4, (m/s) per metre of sway error")
    kp_heave: float = Field(1.0, description="k_p4 of eq 5, (m/s) per metre of heave error")
    max_speed_mps: float = Field(0.15, gt=0, description="saturation of each linear velocity, m/s")
    max_yaw_rate_radps: float = Field(0.3, gt=0, description="saturation of the yaw rate, rad/s")
    y_d_m: float = Field(
        -0.03,
        description="desired sway offset y_d of the marker seen from the left camera, metres "
        "(minus half the stereo baseline centres the vehicle on the marker)",
    )
    z_d_m: float = Field(0.0, description="desired heave offset z_d of the marker, metres")
    yaw_d_deg: float = Field(0.0, description="desired yaw epsilon_3d, degrees")
    d_s_m: float = Field(0.6, gt=0, description="start distance d_s of the docking advance, metres")
    d_f_m: float = Field(0.22, gt=0, description="final (docked) distance d_f, metres")
    r_s_m: float = Field(0.04, gt=0, description="sway/heave condition range r_s at d_s, metres")
    r_f_m: float = Field(0.02, gt=0, description="sway/heave condition range r_f at d_f, metres")
    yaw_tol_deg: float = Field(5.0, gt=0, description="|yaw error| bound of the conditions, deg")
    hold_s: float = Field(0.165, ge=0, description="conditions held this long start the advance, s")
    advance_mps: float = Field(0.03, gt=0, description="x_d = d_s - v t: the advance speed, m/s")
    seated_tol_m: float = Field(0.01, gt=0, description="x within this of d_f = docked, metres")
    docked_hold_s: float = Field(5.0, ge=0, description="time docked before launching, seconds")
    launch_tol_m: float = Field(0.05, gt=0, description="x within this of d_s = launched, metres")
    thruster_rate_hz: float = Field(30.0, gt=0, description="thruster command rate, Hz")
    fitness_threshold: float = Field(0.3, description="RM-GA fitness that recognises the marker")
    marker_lost_s: float = Field(1.0, gt=0, description="no recognised marker this long = lost, s")
    approach_point_m: tuple[float, float, float] = Field(
        (-0.9, 0.0, 0.0), description="mode-30 waypoint in front of the dock, odom frame, metres"
    )
    approach_yaw_rad: float = Field(0.0, description="mode-30 heading at the waypoint, radians")
    docked_position_m: tuple[float, float, float] = Field(
        (-0.22, 0.0, 0.0),
        description="known vehicle position when docked at d_f (INS reset), odom frame, metres",
    )
    docked_yaw_rad: float = Field(0.0, description="known vehicle heading when docked, radians")
    backoff_mps: float = Field(0.05, ge=0, description="emergency back-off surge speed, m/s")
    backoff_s: float = Field(3.0, ge=0, description="emergency back-off duration, seconds")


class ChartsConfig(BaseModel):
    """The statechart service: timeouts the charts name, filters, and what is watched."""

    charts_dir: Path | None = Field(None, description="folder of chart files; None = shipped")
    vision_lost_s: float = Field(
        3.0,
        gt=0,
        description="T_v: gear results arriving without a gear this long while locked = "
        "emergency release, seconds (no results at all is not a negative: the vehicle is held)",
    )
    vision_lost_frames: int = Field(
        5,
        ge=1,
        description="and at least this many processed frames without the gear in that time "
        "(a few results a second apart on a loaded station are no evidence that it has gone)",
    )
    vision_confirm_age_s: float = Field(
        0.5, gt=0, description="a gear result older than this does not confirm a clamp, seconds"
    )
    sweep_clear_s: float = Field(
        0.5,
        ge=0,
        description="the jaws close only once no gear result has reported anything in their "
        "sweep for this long (a strand seen in one frame and missed in the next), seconds",
    )
    touchdown_timeout_s: float = Field(
        15.0, gt=0, description="gear in the zone but no contact this long: back to approach, s"
    )
    clamp_timeout_s: float = Field(12.0, gt=0, description="closing longer than this is a fault")
    open_timeout_s: float = Field(10.0, gt=0, description="opening longer than this is a fault")
    detach_timeout_s: float = Field(
        15.0, gt=0, description="jaws open, no detachment this long: trial ends anyway, s"
    )
    preclose_margin_m: float = Field(
        0.03, ge=0, description="after confirmation, fast close to target + margin, then slow, m"
    )
    skid_diameter_m: float = Field(
        0.012, gt=0, description="skid tube diameter added to the axis spacing for the target, m"
    )
    state_period_s: float = Field(1.0, gt=0, description="state is republished this often, s")
    tick_period_s: float = Field(0.01, gt=0, description="timer and control loop period, s")
    driver_lost_confirm_s: float = Field(
        0.5,
        ge=0,
        description="a watched driver's liveliness token must stay gone this long, counted while "
        "the service runs, before it is lost (a service that was stopped or starved sees every "
        "token go at once when it runs again, and come back as its links reconnect), s",
    )
    watched_uaav: list[str] = Field(
        default_factory=lambda: ["stereo", "pressure", "clamp"],
        description="drivers whose liveliness loss is an emergency (uaav)",
    )
    watched_auv: list[str] = Field(
        default_factory=lambda: ["stereo", "nav", "thrusters"],
        description="drivers whose liveliness loss is an emergency (auv)",
    )


class FreshnessConfig(BaseModel):
    """Freshness deadlines: how long an input of the charts may be silent before it is stale.

    Each stream's deadline is ``max(floor_s, periods / rate_hz)`` from its nominal rate:
    ``drivers.pressure_rate_hz`` (pressure), ``tactile.publish_rate_hz`` (tactile),
    ``drivers.clamp_status_rate_hz`` (clamp), ``drivers.nav_rate_hz`` (nav),
    ``gear.result_rate_hz`` (gear), ``marker.result_rate_hz`` (marker) and
    ``drivers.stereo_rate_hz`` (stereo, read by the dashboard only), unless ``deadline_s`` names
    the stream. Silence is measured from the arrival of the last message, on a monotonic clock.

    Why these defaults. The deadline must sit between two limits. Below: on a 2-core station
    running two CPU-bound processes beside it, the 200 Hz pressure stream has silences of up to
    about 0.2 s that are load, not faults; a 0.5 s floor is 2.5 times that. Above: a stopped
    process must be reported stale well before its Zenoh link lease (0.8 s, from
    ``bus.liveliness_timeout_s``) runs out and its liveliness token goes, and a stopped pressure
    driver within 1.5 s; with 0.5 s it is reported after 0.5 s and at most one service tick
    (``charts.tick_period_s``, 10 ms). With the shipped rates every deadline is the floor but the
    gear results': the gear node drops frames on a busy computer by design, so its deadline is
    five periods of the 3 results a second it still gives there (1.7 s); it is not a driver, and
    no liveliness lease is raced. A stream never heard is stale only after
    ``startup_grace_s``; what each state of the charts does about a stale input is in
    statecharts.md.
    """

    floor_s: float = Field(0.5, gt=0, description="no stream's deadline is shorter, seconds")
    periods: float = Field(
        5.0, gt=0, description="nominal periods a stream may miss before it is stale"
    )
    deadline_s: dict[str, float] = Field(
        default_factory=dict,
        description="per-stream deadlines that replace the derived ones, seconds, e.g. "
        "{gear: 1.0} (streams: pressure, tactile, clamp, nav, gear, marker, stereo)",
    )
    startup_grace_s: float = Field(
        10.0,
        ge=0,
        description="a stream never heard since the service started is stale after this, s "
        "(time for every node to start and its first message to arrive)",
    )
    self_stall_s: float = Field(
        0.25,
        gt=0,
        description="the service's own checks more than this apart (its process was not "
        "running) restart the count of silence, so a stalled service does not blame its inputs, s",
    )


class TactileConfig(BaseModel):
    """Tactile interaction-state recognition (seed 000 Sec. II.D-E, eqs 9-13).

    Windows are in seconds of sample time (the detector runs on sample stamps, any rate >= 100 Hz).
    Every event threshold is relative: to the baseline load B, to the noise measured in the
    reference window, or to the load itself; only the channel-fault rules use sensor figures.
    """

    w_ref_s: float = Field(1.0, gt=0, description="reference window R length W_r (eq 9), seconds")
    w_det_s: float = Field(0.04, gt=0, description="detection window D length W_d (eq 10), seconds")
    theta: float = Field(
        0.1, gt=0, lt=1, description="relative threshold theta of eq 13, fraction of B (1)"
    )
    k_sigma: float = Field(
        6.0, gt=0, description="a sharp rise exceeds the reference mean by this many reference stds"
    )
    noise_floor_n: float = Field(
        0.005, gt=0, description="smallest per-channel std assumed (sensor resolution), newtons"
    )
    warmup_s: float = Field(
        0.3, gt=0, description="reference data needed before a first contact is recognised, s"
    )
    confirm_s: float = Field(
        0.05, gt=0, description="a contact rise must hold this long (> W_d: no spike confirms), s"
    )
    activation_window_s: float = Field(
        0.15, gt=0, description="all healthy channels must activate within this time, seconds"
    )
    min_channels: int = Field(
        3, ge=1, le=4, description="fewest healthy channels that can validate a contact"
    )
    settle_s: float = Field(
        0.2,
        gt=0,
        description="settled: the load stays within theta of its running mean over this window "
        "for this long; B (eq 11) is then taken over the stable segment, up to W_r, s",
    )
    intent_s: float = Field(
        0.15, gt=0, description="a rise above (1 + theta) B held this long is a release intent, s"
    )
    k_intent: float = Field(
        3.0, gt=0, description="an intent rise also exceeds this many reference stds at its onset"
    )
    intent_grace_s: float = Field(
        0.3, gt=0, description="a rise that has not reached (1 + theta) B by then is dropped, s"
    )
    rearm_s: float = Field(
        1.0, gt=0, description="back within theta of B this long after an intent: re-armed, s"
    )
    detach_s: float = Field(0.1, gt=0, description="load below theta B this long = detached, s")
    static_s: float = Field(
        2.0, gt=0, description="a load without live fluctuation this long is a static load, s"
    )
    live_fluctuation: float = Field(
        0.004,
        gt=0,
        description="live-vehicle level: std beyond the empty platform's, over the load (1)",
    )
    empty_noise_margin: float = Field(
        1.2, ge=1, description="the empty platform's std is taken this many times for that test (1)"
    )
    dead_s: float = Field(
        1.0, gt=0, description="a channel flat or reading zero this long is dead (and back), s"
    )
    flat_ratio: float = Field(
        0.01, gt=0, description="flat = std below this fraction of the other channels' median (1)"
    )
    zero_n: float = Field(
        0.002, gt=0, description="reads zero: |mean| below this while the others carry 50x more, N"
    )
    publish_rate_hz: float = Field(
        50.0, ge=50, description="tactile results per second of sample time (events: all), Hz"
    )
    use_chart_lock: bool = Field(
        True, description="take the locked flag from the chart's state messages (leaf `locked`)"
    )

    @model_validator(mode="after")
    def _confirm_longer_than_detection(self) -> TactileConfig:
        if self.confirm_s <= self.w_det_s:
            raise ValueError("tactile.confirm_s must be longer than tactile.w_det_s")
        return self


class SelftestConfig(BaseModel):
    """The pre-trial checklist (``cormorant selftest``, the page's *checklist*)."""

    planned_trials: int = Field(
        5, ge=1, description="trials the disk must have room for, unless the operator says"
    )
    trial_bytes: int = Field(
        300 * 1024**2,
        gt=0,
        description="bytes one trial is assumed to take when the trial index has none recorded "
        "yet (else the largest recorded one counts), bytes",
    )
    tare_max_n: float = Field(
        5.0,
        gt=0,
        description="largest plausible empty-platform offset of the aggregate load (tactile "
        "tare_n), newtons",
    )
    listen_s: float = Field(
        2.0, gt=0, description="how long the checklist listens to the streams before judging, s"
    )
    clamp_margin: float = Field(
        2.0,
        ge=1,
        description="the clamp's travel (open to closed and back at its fastest) may take this "
        "many times its nominal duration before the check fails",
    )


class SimConfig(BaseModel):
    """The simulated world."""

    seed: int = 1
    speed: float = Field(1.0, description="1 = real time; larger runs faster than real time")
    profile: Literal["uaav", "auv"] = "uaav"
    scenario: str = "uaav-nominal"
    scenarios_dir: Path | None = Field(None, description="extra folder of scenario YAML files")


class RecordConfig(BaseModel):
    """Trial recording."""

    enabled: bool = Field(True, description="run the recorder in `cormorant demo` / `serve`")
    directory: Path = Field(Path("var/trials"), description="where MCAP files and index.sqlite go")
    image_rate_hz: float = Field(5.0, gt=0, description="stereo frames kept per second in the log")
    jpeg_quality: int = Field(
        80, ge=10, le=100, description="JPEG quality of logged images, 10-100"
    )
    compression: Literal["zstd", "lz4", "none"] = Field(
        "zstd", description="MCAP chunk compression"
    )
    chunk_size_bytes: int = Field(
        768 * 1024, ge=4096, description="an MCAP chunk is closed when it holds this many bytes"
    )
    chunk_max_s: float = Field(
        1.0,
        gt=0,
        description="an open chunk is closed and flushed after this many seconds, so a killed "
        "recorder loses at most this much",
    )
    queue_bytes: int = Field(
        256 * 1024 * 1024,
        ge=1024 * 1024,
        description="bytes the recorder may hold queued before it drops messages (counted)",
    )
    preroll_s: float = Field(
        2.0, ge=0, description="seconds of traffic before a trial start written into its file"
    )
    foxglove: bool = Field(
        True,
        description="write the foxglove.* channels (calibration, frames, cloud, scene, overlay, "
        "log) beside the bus's own",
    )
    max_age_days: float | None = Field(
        None,
        gt=0,
        description="retention: finished trials older than this are removed (None = kept)",
    )
    max_total_bytes: int | None = Field(
        None,
        gt=0,
        description="retention: the oldest finished trials are removed while the folder's trials "
        "hold more than this (None = no limit); never the one recording or one marked keep",
    )
    disk_low_bytes: int = Field(
        2 * 1024**3,
        ge=0,
        description="free space of the trial folder's disk below which the disk is nearly full: "
        "a disk_low fault event and an alarm on the dashboard, bytes",
    )
    status_period_s: float = Field(
        1.0, gt=0, description="the recorder's status (free space, trial) is published this often"
    )


class FoxgloveConfig(BaseModel):
    """The live Foxglove node (``cormorant foxglove``): the trial channels over the Foxglove
    WebSocket protocol, on loopback, reached through the dashboard's ``/foxglove`` proxy."""

    enabled: bool = Field(False, description="run it in `cormorant serve` and proxy it (off)")
    port: int = Field(8765, description="its WebSocket port on 127.0.0.1")
    image_rate_hz: float = Field(5.0, gt=0, description="stereo pairs sent per second")
    calibration_period_s: float = Field(
        1.0, gt=0, description="calibration and camera frames repeated this often for late viewers"
    )


class DashboardConfig(BaseModel):
    """The operator door: REST, live stream, page and 3D scene."""

    host: str = "127.0.0.1"
    port: int = 8000
    operator_token: SecretStr | None = Field(None, description="bearer token of operators")
    viewer_token: SecretStr | None = Field(
        None, description="bearer token of viewers; None = viewing needs no token"
    )
    cors_origins: list[str] = Field(default_factory=list, description="CORS closed by default")
    viser_port: int = Field(8081, description="viser, bound to loopback and proxied by the door")
    viser_enabled: bool = Field(True, description="serve the 3D scene (viser) under /viser/")
    lease_s: float = Field(30.0, description="operator control lease, renewed by each command")
    command_timeout_s: float = Field(
        2.0, gt=0, description="wait this long for the statechart service's reply, seconds"
    )
    stale_s: float = Field(
        2.0,
        gt=0,
        description="a stream without a freshness deadline (state, events) silent this long is "
        "stale, seconds; the inputs are marked by their freshness deadlines",
    )
    offline_s: float = Field(5.0, gt=0, description="a stream silent this long is offline, s")
    live_tick_hz: float = Field(20.0, gt=0, description="WebSocket frames per second per client")
    pressure_hz: float = Field(
        50.0, gt=0, description="pressure and tactile samples per second sent to a client"
    )
    result_hz: float = Field(10.0, gt=0, description="gear, marker, clamp updates per second")
    image_hz: float = Field(4.0, gt=0, description="left JPEG snapshots per second per client")
    image_width_px: int = Field(480, gt=16, description="width of the JPEG snapshot, pixels")
    send_timeout_s: float = Field(
        2.0, gt=0, description="a client whose frame is not taken within this is dropped, seconds"
    )
    scene_hz: float = Field(5.0, gt=0, description="3D scene updates per second")
    latency_probe_s: float = Field(
        1.0,
        gt=0,
        description="the dashboard asks the statechart service for its status this often; the "
        "query's round trip is the bus latency the page shows, seconds",
    )
    replay_sessions: int = Field(
        8, ge=1, description="recorded trials open for replay at once (least recently used goes)"
    )
    tls_certificate: Path | None = Field(
        None,
        description="PEM certificate (chain) to serve HTTPS with; None = plain HTTP (behind a "
        "TLS reverse proxy, or on a network that is yours). With it, the sign-in cookie is Secure",
    )
    tls_private_key: Path | None = Field(
        None, description="PEM private key of tls_certificate (required with it)"
    )

    @model_validator(mode="after")
    def _tls_pair(self) -> DashboardConfig:
        if (self.tls_certificate is None) != (self.tls_private_key is None):
            raise ValueError("dashboard.tls_certificate and dashboard.tls_private_key go together")
        return self

    @model_validator(mode="after")
    def _tokens_from_short_env(self) -> DashboardConfig:
        """Accept ``CORMORANT_OPERATOR_TOKEN`` / ``CORMORANT_VIEWER_TOKEN`` (the names operators
        know) when the nested ``CORMORANT_DASHBOARD__...`` form or the file did not set a token."""
        for field, env in (
            ("operator_token", "CORMORANT_OPERATOR_TOKEN"),
            ("viewer_token", "CORMORANT_VIEWER_TOKEN"),
        ):
            value = os.environ.get(env)
            if getattr(self, field) is None and value:
                setattr(self, field, SecretStr(value))
        return self


class Settings(BaseSettings):
    """All of Cormorant's configuration."""

    model_config = SettingsConfigDict(
        env_prefix="CORMORANT_", env_nested_delimiter="__", extra="ignore"
    )

    dock: str = Field("dock1", description="dock id: the namespace of every key")
    log_level: str = "INFO"
    bus: BusConfig = Field(default_factory=BusConfig)
    drivers: DriversConfig = Field(default_factory=DriversConfig)
    clamp: ClampConfig = Field(default_factory=ClampConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    charts: ChartsConfig = Field(default_factory=ChartsConfig)
    freshness: FreshnessConfig = Field(default_factory=FreshnessConfig)
    gear: GearConfig = Field(default_factory=GearConfig)
    sim: SimConfig = Field(default_factory=SimConfig)
    marker: MarkerConfig = Field(default_factory=MarkerConfig)
    tactile: TactileConfig = Field(default_factory=TactileConfig)
    record: RecordConfig = Field(default_factory=RecordConfig)
    selftest: SelftestConfig = Field(default_factory=SelftestConfig)
    foxglove: FoxgloveConfig = Field(default_factory=FoxgloveConfig)
    dashboard: DashboardConfig = Field(default_factory=DashboardConfig)

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        return (init_settings, env_settings, _YamlFileSource(settings_cls))


class _YamlFileSource(PydanticBaseSettingsSource):
    """Reads the YAML file named by ``CORMORANT_CONFIG`` (lowest precedence above defaults)."""

    def get_field_value(self, field: Any, field_name: str) -> tuple[Any, str, bool]:
        return None, field_name, False

    def __call__(self) -> dict[str, Any]:
        path = os.environ.get("CORMORANT_CONFIG")
        if not path:
            return {}
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file {p} does not exist")
        data = yaml.safe_load(p.read_text()) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"config file {p} must hold a mapping")
        return data


SECRET_WORDS = ("token", "secret", "password", "key")


def redact(value: Any, key: str = "") -> Any:
    """Settings as JSON with every secret-looking value replaced (the dashboard's /api/config,
    the configuration attached to every trial file)."""
    if isinstance(value, dict):
        return {k: redact(v, k) for k, v in value.items()}
    if isinstance(value, list):
        return [redact(v, key) for v in value]
    if any(w in key.lower() for w in SECRET_WORDS) and value not in (None, ""):
        return "**********"
    return value


class ConfigError(ValueError):
    """A configuration that cannot be used; the message says why."""


def load_settings(path: Path | None = None, **overrides: Any) -> Settings:
    """Settings from ``path`` (or ``CORMORANT_CONFIG``), the environment and ``overrides``."""
    if path is not None:
        os.environ["CORMORANT_CONFIG"] = str(path)
    return Settings(**overrides)
