"""The operator dashboard: REST API, live WebSocket, the page from ``data/web/`` and the 3D scene.

``create_app(bus, settings, clock, trial_index=...)`` is the FastAPI app on its own (tests serve
it with uvicorn); ``DashboardNode(bus, settings, clock)`` runs it (and viser) as a bus node.
"""

from cormorant.dashboard.app import create_app
from cormorant.dashboard.node import DashboardNode

__all__ = ["DashboardNode", "create_app"]
