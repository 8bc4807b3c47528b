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
from pydantic import BaseModel, Field, SecretStr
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


class DriversConfig(BaseModel):
    """Which device is real and which is simulated, and where the real ones are."""

    stereo: Literal["sim", "hardware"] = "sim"
    pressure: Literal["sim", "hardware"] = "sim"
    clamp: Literal["sim", "hardware"] = "sim"
    nav: Literal["sim", "hardware"] = "sim"
    thrusters: Literal["sim", "hardware"] = "sim"
    camera_left: str = Field("0", description="cv2.VideoCapture source of the left (or SBS) camera")
    camera_right: str | None = Field(None, description="right camera; None = side-by-side frame")
    calibration: Path | None = Field(None, description="stereo calibration FileStorage YAML")
    serial_port: str = Field("/dev/ttyUSB0", description="ESP32 serial device (pressure + clamp)")
    serial_baud: int = 921600
    stereo_rate_hz: float = 30.0
    pressure_rate_hz: float = 200.0
    nav_rate_hz: float = 20.0
    clamp_status_rate_hz: float = 50.0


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
    jpeg_quality: int = Field(80, ge=10, le=100, description="JPEG quality of logged images, 10-100")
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
    lease_s: float = Field(30.0, description="operator control lease, renewed by each command")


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
    sim: SimConfig = Field(default_factory=SimConfig)
    record: RecordConfig = Field(default_factory=RecordConfig)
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


class ConfigError(ValueError):
    """A configuration that cannot be used; the message says why."""


def load_settings(path: Path | None = None, **overrides: Any) -> Settings:
    """Settings from ``path`` (or ``CORMORANT_CONFIG``), the environment and ``overrides``."""
    if path is not None:
        os.environ["CORMORANT_CONFIG"] = str(path)
    return Settings(**overrides)


def settings_markdown() -> str:
    """The configuration reference as Markdown (what docs/configuration.md holds)."""
    lines = [
        "# Configuration",
        "",
        "Generated by `cormorant config --markdown` from `service/cormorant/config.py`.",
        "Set a value in the YAML file named by `CORMORANT_CONFIG` (or `--config`), or in the",
        "environment as `CORMORANT_<SECTION>__<FIELD>` (JSON for lists).",
        "",
    ]

    def walk(model: type[BaseModel], prefix: str) -> None:
        rows = []
        subs = []
        for name, f in model.model_fields.items():
            ann = f.annotation
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                subs.append((name, ann))
                continue
            default = f.default_factory() if f.default_factory else f.default  # type: ignore[call-arg]
            if isinstance(default, SecretStr):
                default = "(secret)"
            env = "CORMORANT_" + "__".join(prefix + [name]).upper()
            desc = (f.description or "").replace("|", "\\|")
            rows.append(f"| `{'.'.join(prefix + [name])}` | `{default!r}` | `{env}` | {desc} |")
        if rows:
            title = ".".join(prefix) or "top level"
            doc = (model.__doc__ or "").strip().splitlines()[0] if model.__doc__ else ""
            lines.extend([f"## {title}", "", doc, "", "| key | default | env | meaning |"])
            lines.append("| --- | --- | --- | --- |")
            lines.extend(rows)
            lines.append("")
        for name, sub in subs:
            walk(sub, prefix + [name])

    walk(Settings, [])
    return "\n".join(lines)
