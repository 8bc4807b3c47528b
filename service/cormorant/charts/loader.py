"""Finding and loading the chart files of ``statecharts/``."""

from __future__ import annotations

from pathlib import Path

from sismic.io import import_from_yaml
from sismic.model import Statechart

PROFILES = ("uaav", "auv")
#: the shipped charts: ``statecharts/`` at the top of the source tree
DEFAULT_DIR = Path(__file__).resolve().parents[3] / "statecharts"


class ChartError(ValueError):
    """A chart that cannot be found or loaded; the message says why in one line."""


def chart_path(profile: str, charts_dir: Path | None = None) -> Path:
    if profile not in PROFILES:
        raise ChartError(f"unknown profile {profile!r} (choose from {', '.join(PROFILES)})")
    d = Path(charts_dir) if charts_dir is not None else DEFAULT_DIR
    p = d / f"{profile}.yaml"
    if not p.is_file():
        raise ChartError(f"chart file {p} does not exist")
    return p


_CACHE: dict[tuple[str, float], Statechart] = {}


def load_chart(profile: str, charts_dir: Path | None = None) -> Statechart:
    """The statechart of ``profile``, validated by sismic (parsed once per file version; the
    interpreters never modify it, so one parsed chart serves them all)."""
    p = chart_path(profile, charts_dir)
    key = (str(p.resolve()), p.stat().st_mtime)
    if key in _CACHE:
        return _CACHE[key]
    try:
        _CACHE[key] = sc = import_from_yaml(filepath=str(p))
        return sc
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ChartError(f"chart {p.name} cannot be loaded: {first}") from exc
