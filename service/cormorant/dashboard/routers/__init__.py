"""The REST API by audience: status (what the station does), access (who is looking, who holds
control), control (commands through the statechart) and trials (recorded logs).

Each module has one ``router(dash)`` factory that returns a FastAPI ``APIRouter`` bound to the
:class:`~cormorant.dashboard.context.Dashboard`; ``create_app`` includes them in that order.
"""
