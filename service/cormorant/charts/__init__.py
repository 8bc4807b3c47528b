"""The statechart runtime: loads ``statecharts/*.yaml`` with sismic, binds the profile's guards and
actions (plain Python in :mod:`cormorant.charts.uaav` / :mod:`cormorant.charts.auv`), fires the
named timeouts on the clock it is given, and runs on the bus as :class:`ServiceNode`.
"""

from __future__ import annotations

from typing import Any

from cormorant.charts.loader import PROFILES, ChartError, load_chart


def describe(profile: str) -> dict[str, Any]:
    """The chart of ``profile`` as JSON-able data: states with parent/children/initial,
    transitions with event/guard/target (what the dashboard draws)."""
    from cormorant.charts.diagram import describe as _describe

    return _describe(profile)


__all__ = ["PROFILES", "ChartError", "describe", "load_chart"]
