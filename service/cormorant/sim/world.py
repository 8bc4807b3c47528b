"""``make_world``: the one entry point that turns a scenario name into a running world."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cormorant.config import Settings
from cormorant.sim.interface import SimWorld
from cormorant.sim.scenarios import Scenario, load_scenario


def make_world(
    scenario: str | Scenario,
    seed: int = 1,
    settings: Settings | None = None,
    extra_dirs: Iterable[Path | str | None] | None = None,
    **overrides: Any,
) -> SimWorld:
    """A ``UaavWorld`` or ``AuvWorld`` for the scenario (a name, a YAML path or a Scenario).

    ``overrides`` replace scenario parameters (``offset_x_m=0.12``, ``water__noise_dn=0``);
    ``Settings.sim.scenarios_dir`` is searched besides the shipped scenarios.
    """
    settings = settings or Settings()
    if isinstance(scenario, Scenario):
        sc = scenario.with_overrides(**overrides) if overrides else scenario
    else:
        dirs = list(extra_dirs or []) + [settings.sim.scenarios_dir]
        sc = load_scenario(scenario, dirs, **overrides)
    if sc.profile == "uaav":
        from cormorant.sim.uaav import UaavWorld

        return UaavWorld(sc, seed, settings)
    from cormorant.sim.auv import AuvWorld

    return AuvWorld(sc, seed, settings)
