"""Commands of this pipeline (added to the `perceive` group by cormorant.cli)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this pipeline's commands (to cormorant.cli.perceive.perceive_app)."""
