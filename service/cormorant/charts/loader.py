"""Finding and loading the chart files: the shipped ones in the package, or a folder of one's own.

The shipped charts are package data (``cormorant/data/statecharts/``), read through
:mod:`importlib.resources` so that an installed wheel finds them as a source checkout does.
"""

from __future__ import annotations

from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import get_args

from sismic.io import import_from_yaml
from sismic.model import Statechart

from cormorant.msgs.types import ProfileName

#: the profiles that have a chart file, ``{profile}.yaml``
PROFILES: tuple[str, ...] = get_args(ProfileName)


def shipped_charts() -> Traversable:
    """The folder of the charts that ship with the package."""
    return resources.files("cormorant") / "data" / "statecharts"


class ChartError(ValueError):
    """A chart that cannot be found or loaded; the message says why in one line."""


def chart_path(profile: str, charts_dir: Path | None = None) -> Traversable:
    """The chart file of ``profile``: in ``charts_dir`` when given, else the shipped one."""
    if profile not in PROFILES:
        raise ChartError(f"unknown profile {profile!r} (choose from {', '.join(PROFILES)})")
    d: Traversable = Path(charts_dir) if charts_dir is not None else shipped_charts()
    p = d / f"{profile}.yaml"
    if not p.is_file():
        raise ChartError(f"chart file {p} does not exist")
    return p


_CACHE: dict[tuple[str, bytes], Statechart] = {}


def load_chart(profile: str, charts_dir: Path | None = None) -> Statechart:
    """The statechart of ``profile``, validated by sismic (parsed once per file content; the
    interpreters never modify it, so one parsed chart serves them all)."""
    p = chart_path(profile, charts_dir)
    text = p.read_bytes()
    key = (str(p), text)
    if key in _CACHE:
        return _CACHE[key]
    try:
        _CACHE[key] = sc = import_from_yaml(text=text.decode())
        return sc
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ChartError(f"chart {p.name} cannot be loaded: {first}") from exc
