"""The profiles by name: each declared in its own module (:mod:`cormorant.charts.uaav`,
:mod:`cormorant.charts.auv`), found here by the ``profile`` a station is configured with."""

from __future__ import annotations

from typing import Any

from cormorant.charts.auv import AUV
from cormorant.charts.profile import Profile
from cormorant.charts.uaav import UAAV

PROFILES: dict[str, Profile[Any]] = {p.name: p for p in (UAAV, AUV)}


def profile_or(name: str | None, fallback: str) -> Profile[Any]:
    """The declaration of ``name`` when it is a known profile, else of ``fallback`` (the
    station's own): a recorded trial's profile may be missing, or of another version."""
    return PROFILES.get(name or "") or profile_of(fallback)


def profile_of(name: str) -> Profile[Any]:
    """The declaration of profile ``name`` (ValueError, naming the known ones, if none)."""
    try:
        return PROFILES[name]
    except KeyError:
        known = ", ".join(PROFILES)
        raise ValueError(f"unknown profile {name!r} (choose from {known})") from None
