"""Scenarios: one YAML file each, chosen by name.

The shipped files live next to this module; ``Settings.sim.scenarios_dir`` (or ``extra_dirs``)
adds folders whose files override shipped ones of the same name. A file is validated against
:class:`Scenario`; a name that does not exist gives an error listing the known ones.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

SCENARIO_DIR = Path(__file__).resolve().parent

Vec3 = tuple[float, float, float]


class ScenarioError(ValueError):
    """A scenario that cannot be found or used; the message says why in one line."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Fault(_Section):
    """A device fault the station runner injects at ``t_s`` (the world itself ignores it)."""

    t_s: float = Field(ge=0, description="when, seconds of simulated time")
    device: Literal["stereo", "pressure", "clamp", "nav", "thrusters"]
    kind: str = Field("stop", description="stop | freeze | noise | stall (runner-defined)")


class WaterConfig(_Section):
    """Optics and flow of the water (what the renderer and the hydrodynamics use)."""

    attenuation_per_m: tuple[float, float, float] = Field(
        (0.20, 0.15, 0.45), description="beam attenuation c per channel B, G, R, 1/m"
    )
    backscatter_bgr: tuple[float, float, float] = Field(
        (95.0, 80.0, 40.0), description="veiling light A (0-255) per channel B, G, R"
    )
    snow_per_m3: float = Field(400.0, ge=0, description="marine-snow particles per cubic metre")
    bubbles_per_s: float = Field(0.0, ge=0, description="bubbles entering the view per second")
    noise_dn: float = Field(2.0, ge=0, description="image sensor noise, std dev in 0-255 units")
    blur_px: float = Field(0.0, ge=0, description="forward-scattering blur, Gaussian sigma, px")
    current_mps: Vec3 = Field((0.0, 0.0, 0.0), description="water current, world frame, m/s")


class CameraConfig(_Section):
    """The stereo rig (pinhole + optional radial/tangential distortion, OpenCV model)."""

    width: int = 640
    height: int = 480
    focal_px: float = 600.0
    baseline_m: float = 0.06
    distortion: tuple[float, float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0), description="k1 k2 p1 p2 k3 of both cameras"
    )
    right_rotation_deg: Vec3 = Field(
        (0.0, 0.0, 0.0), description="right camera's small rotation vs the left (x, y, z), deg"
    )
    right_focal_scale: float = Field(1.0, gt=0, description="right focal length / left focal")
    position_m: Vec3 = Field(
        (0.0, -0.30, 0.34), description="uaav: the left camera in the platform frame, m"
    )
    look_at_m: Vec3 = Field((0.0, 0.03, 0.0), description="uaav: point the camera looks at")


class GearConfig(_Section):
    """The UAAV's landing gear: two parallel skids."""

    spacing_m: float = Field(0.12, gt=0, description="distance between the skid axes, m")
    radius_m: float = Field(0.008, gt=0, description="skid tube radius, m")
    length_m: float = Field(0.24, gt=0, description="skid length, m")


class UaavConfig(_Section):
    """The UAAV landing (seed 000)."""

    object: Literal["gear", "debris", "none"] = Field(
        "gear", description="what comes down: the UAAV gear, a static debris block, or nothing"
    )
    offset_x_m: float = Field(0.03, description="landing offset along the clamp axis, m")
    offset_y_m: float = Field(0.02, description="landing offset along the skids, m")
    angle_deg: float = Field(6.0, description="landing angle theta of the skids vs platform y")
    start_height_m: float = Field(0.22, description="skid-axis height at the start, m")
    start_delay_s: float = Field(1.0, ge=0, description="hover before descending, s")
    descent_speed_mps: float = Field(0.14, gt=0, description="descent rate, m/s")
    approach_wobble_m: float = Field(0.015, ge=0, description="lateral sway while descending, m")
    weight_n: float = Field(9.0, gt=0, description="settled load on the platform, newtons")
    impact_frac: float = Field(0.6, ge=0, description="touchdown overshoot, fraction of weight")
    fluct_frac: float = Field(0.035, ge=0, description="hydrodynamic fluctuation, rms fraction")
    fluct_band_hz: tuple[float, float] = Field((1.0, 5.0), description="fluctuation band, Hz")
    sensor_noise_n: float = Field(0.02, ge=0, description="per-channel white noise, newtons")
    rock_m: float = Field(0.0008, ge=0, description="a live vehicle's rocking on the deck, m")
    rock_deg: float = Field(0.25, ge=0, description="and its rocking in theta, degrees")
    hold_s: float = Field(9.0, ge=0, description="time on the platform before take-off intent")
    press_frac: float = Field(0.45, ge=0, description="take-off press: extra load fraction")
    press_rise_s: float = Field(0.4, gt=0, description="time for the press to build up, s")
    press_timeout_s: float = Field(6.0, gt=0, description="press this long, then give up, s")
    retry_s: float = Field(8.0, gt=0, description="after giving up, rest this long and retry, s")
    liftoff_speed_mps: float = Field(0.2, gt=0, description="ascent rate after release, m/s")
    debris_size_m: Vec3 = Field((0.10, 0.07, 0.05), description="debris block size, m")
    debris_weight_n: float = Field(6.0, gt=0, description="debris load, newtons")
    sensor_half_span_m: tuple[float, float] = Field(
        (0.18, 0.18), description="sensor corners at (+-x, +-y) in the platform frame, m"
    )
    gear: GearConfig = Field(default_factory=GearConfig)


class NetConfig(_Section):
    """A drifting fishing net in view (clutter that perception must reject)."""

    enabled: bool = False
    height_m: float = Field(0.14, description="mean height above the platform, m")
    mesh_m: float = Field(0.035, gt=0, description="mesh size, m")
    size_m: tuple[float, float] = Field((0.45, 0.40), description="net extent, m")
    drift_mps: tuple[float, float] = Field((0.012, 0.006), description="drift in x, y, m/s")
    wave_m: float = Field(0.02, ge=0, description="amplitude of the net's undulation, m")
    start_m: tuple[float, float] = Field((-0.15, -0.05), description="net centre at t=0, m")
    strand_radius_m: float = Field(0.0009, gt=0, description="radius of the net's twine, m")
    drape: bool = Field(
        False,
        description="the net sinks onto what is beneath it: where its free surface would pass "
        "through the skids, the jaws, a pebble or the deck, its strands lie on them",
    )


class ClutterConfig(_Section):
    """Pebbles and shells lying on the deck from the start, around where the gear will land.

    They are there before the landing, so their weight is part of the empty platform's tare.
    Each is placed in one of three zones: between the skids, beyond the skids' ends (both outside
    the jaws' sweep), or between a jaw and a skid (inside it: ``in_sweep`` of them).
    """

    count: tuple[int, int] = Field((0, 0), description="how many, drawn per seed in this range")
    in_sweep: tuple[int, int] = Field(
        (0, 0), description="of them, how many lie between a jaw and a skid (drawn per seed)"
    )
    shell_share: float = Field(0.4, ge=0, le=1, description="share of shells among them")
    pebble_radius_m: tuple[float, float] = Field((0.004, 0.009), description="pebble radius, m")
    shell_length_m: tuple[float, float] = Field((0.014, 0.028), description="shell length, m")
    shell_height_m: tuple[float, float] = Field((0.005, 0.009), description="shell height, m")
    near_m: float = Field(0.05, gt=0, description="how far beyond the skids' ends they lie, m")
    density_kg_m3: float = Field(2650.0, gt=1025, description="pebble density (shells: 0.3 of it)")


class PushConfig(_Section):
    """An external force pulse on the AUV (seed 001 section 4.2: a pole pushes it)."""

    t_s: float = Field(ge=0, description="start of the push, s")
    duration_s: float = Field(1.5, gt=0)
    force_n: Vec3 = Field((0.0, 60.0, 0.0), description="force, world frame, newtons")
    torque_nm: float = Field(12.0, description="yaw torque, N m")


class AuvConfig(_Section):
    """The AUV docking (seeds 001/002): 4-DOF vehicle, thrusters, INS drift, poles and holes."""

    marker: str = Field("seed001", description="marker model name or file")
    start_distance_m: float = Field(0.95, gt=0, description="camera-to-marker distance, m")
    start_lateral_m: float = Field(0.03, description="start sway offset, m")
    start_vertical_m: float = Field(-0.02, description="start heave offset, m")
    start_yaw_deg: float = Field(3.0, description="start heading error, degrees")
    mass_kg: float = Field(270.0, gt=0, description="dry mass (Hobalin: 270 kg)")
    added_mass_frac: tuple[float, float, float, float] = Field(
        (0.3, 0.8, 0.8, 0.5), description="added mass fraction surge, sway, heave, yaw"
    )
    inertia_z_kgm2: float = Field(60.0, gt=0, description="yaw inertia, kg m^2")
    damping_lin: tuple[float, float, float, float] = Field(
        (80.0, 150.0, 150.0, 40.0), description="linear damping, N/(m/s) | N m/(rad/s)"
    )
    damping_quad: tuple[float, float, float, float] = Field(
        (250.0, 500.0, 500.0, 80.0), description="quadratic damping, N/(m/s)^2 | N m/(rad/s)^2"
    )
    force_max: tuple[float, float, float, float] = Field(
        (80.0, 60.0, 60.0, 25.0), description="thruster limits surge, sway, heave N; yaw N m"
    )
    velocity_gain_per_s: float = Field(1.5, gt=0, description="thrusters' velocity loop gain")
    sway_yaw_coupling_m: float = Field(
        0.05,
        description="yaw torque per newton of sway thrust (seed 001: they disturb each other), m",
    )
    thruster_tau_s: float = Field(0.25, gt=0, description="thruster first-order lag, s")
    push: PushConfig | None = None
    ins_bias_mps: Vec3 = Field((0.004, -0.003, 0.0), description="initial DVL bias, body, m/s")
    ins_bias_walk: float = Field(0.0005, ge=0, description="bias random walk, m/s per sqrt(s)")
    ins_yaw_drift_radps: float = Field(0.0002, description="heading drift, rad/s")
    dvl_noise_mps: float = Field(0.003, ge=0, description="DVL velocity noise, m/s")
    d_f_m: float = Field(0.22, gt=0, description="camera-to-marker distance when docked, m")
    tolerance_m: float = Field(0.04, gt=0, description="pole-in-hole lateral tolerance, m")
    tolerance_yaw_deg: float = Field(5.0, gt=0, description="pole-in-hole yaw tolerance, deg")
    dockings: int = Field(10, ge=1, description="the scenario ends after this many dockings")


class Scenario(_Section):
    """One scenario file."""

    name: str
    profile: Literal["uaav", "auv"]
    description: str = ""
    duration_s: float = Field(60.0, gt=0, description="scenario time limit, seconds")
    water: WaterConfig = Field(default_factory=WaterConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    uaav: UaavConfig = Field(default_factory=UaavConfig)
    net: NetConfig = Field(default_factory=NetConfig)
    clutter: ClutterConfig = Field(default_factory=ClutterConfig)
    auv: AuvConfig = Field(default_factory=AuvConfig)
    faults: list[Fault] = Field(default_factory=list)
    expect: dict[str, Any] = Field(
        default_factory=dict, description="free-form hints for pass criteria (outcome etc.)"
    )

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy with fields replaced: ``section__field=value`` or a unique ``field=value``
        (e.g. ``offset_x_m=0.12``). Unknown or ambiguous names raise :class:`ScenarioError`."""
        data = self.model_dump()
        for key, value in overrides.items():
            path = _resolve(data, key)
            node = data
            for part in path[:-1]:
                node = node[part]
            node[path[-1]] = value
        try:
            return Scenario.model_validate(data)
        except ValidationError as exc:
            raise ScenarioError(f"scenario {self.name}: bad override: {_one_line(exc)}") from exc


def _resolve(data: dict[str, Any], key: str) -> list[str]:
    """The path of ``key`` in the scenario: ``a__b__c`` from the top or as a unique path
    ending (``push__t_s`` = ``auv__push__t_s``), or a unique leaf name."""
    want = key.split("__")
    hits: list[list[str]] = []

    def walk(node: dict[str, Any], prefix: list[str]) -> None:
        for k, v in node.items():
            path = prefix + [k]
            if path[-len(want) :] == want:
                hits.append(path)
            if isinstance(v, dict):
                walk(v, path)

    walk(data, [])
    exact = [h for h in hits if h == want]
    if exact:
        return exact[0]
    if not hits:
        raise ScenarioError(f"unknown scenario parameter {key!r}")
    if len(hits) > 1:
        names = ", ".join("__".join(h) for h in hits)
        raise ScenarioError(f"scenario parameter {key!r} is ambiguous: use one of {names}")
    return hits[0]


def _one_line(exc: ValidationError) -> str:
    errs = exc.errors()
    parts = [f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in errs[:3]]
    return "; ".join(parts)


def _dirs(extra_dirs: Iterable[Path | str | None] | None) -> list[Path]:
    dirs = [SCENARIO_DIR]
    for d in extra_dirs or ():
        if d is not None:
            dirs.append(Path(d))
    return dirs


def _files(extra_dirs: Iterable[Path | str | None] | None) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for d in _dirs(extra_dirs):
        if not d.is_dir():
            continue
        for p in sorted(d.glob("*.yaml")):
            found[p.stem] = p  # later folders override shipped files
    return found


def list_scenarios(extra_dirs: Iterable[Path | str | None] | None = None) -> list[str]:
    """Names of every scenario file (shipped and in ``extra_dirs``), sorted."""
    return sorted(_files(extra_dirs))


def load_scenario(
    name: str, extra_dirs: Iterable[Path | str | None] | None = None, **overrides: Any
) -> Scenario:
    """The scenario called ``name`` (or a path to a YAML file), with ``overrides`` applied."""
    p = Path(name)
    files = _files(extra_dirs)
    if name.endswith((".yaml", ".yml")) and p.is_file():
        path = p
    elif name in files:
        path = files[name]
    else:
        known = ", ".join(sorted(files))
        raise ScenarioError(f"unknown scenario {name!r}; known: {known}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"scenario file {path.name} is not YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario file {path.name} must hold a mapping")
    data.setdefault("name", path.stem)
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"scenario file {path.name}: {_one_line(exc)}") from exc
    return sc.with_overrides(**overrides) if overrides else sc
