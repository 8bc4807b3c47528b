"""The simulated world: vehicles, hydrodynamics, the stereo renderer and the scenarios.

``make_world(scenario, seed)`` builds a seeded, deterministic world implementing
:class:`cormorant.sim.interface.SimWorld`; ``cormorant.sim.scenarios`` lists and loads the
scenario files. See ``docs/simulator.md``.
"""

from __future__ import annotations

from cormorant.sim.world import make_world

__all__ = ["make_world"]
