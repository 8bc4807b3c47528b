"""The ``perceive`` group (one pipeline on files, JSON out) and the ``marker`` group.

The commands themselves live beside their pipelines' CLI modules (``perceive_gear``,
``perceive_marker``, ``perceive_tactile``), which add them to these groups.
"""

from __future__ import annotations

import typer

perceive_app = typer.Typer(
    help="Run one perception pipeline on files and print JSON.", no_args_is_help=True
)
marker_app = typer.Typer(help="Marker tools (hue calibration).", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    app.add_typer(perceive_app, name="perceive")
    app.add_typer(marker_app, name="marker")
