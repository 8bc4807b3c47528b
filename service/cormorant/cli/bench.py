"""Commands of this room (registered by cormorant.cli)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this room's commands to the cormorant app."""
