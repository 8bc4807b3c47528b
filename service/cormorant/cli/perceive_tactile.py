"""``cormorant perceive tactile --csv FILE``: tactile events of a pressure recording, as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add this pipeline's commands (to cormorant.cli.perceive.perceive_app)."""
    from cormorant.cli.perceive import perceive_app

    @perceive_app.command("tactile")
    def tactile(
        csv: Path = typer.Option(..., "--csv", help="pressure CSV: t,p1,p2,p3,p4 (s, N)"),
        detail: bool = typer.Option(False, "--detail", help="add each event's detail"),
        locked_at: float | None = typer.Option(
            None, "--locked-at", help="clamp locked from this time, s (as the chart tells the node)"
        ),
        unlocked_at: float | None = typer.Option(
            None, "--unlocked-at", help="clamp opened at this time, s (needs --locked-at)"
        ),
    ) -> None:
        """Print {"events": [{t, type}], "baseline_n": B, "channels_ok": [...]}."""
        from cormorant.cli import fail
        from cormorant.config import ConfigError, load_settings
        from cormorant.perception.tactile.csvio import CsvError, read_pressure_csv
        from cormorant.perception.tactile.offline import analyse

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        try:
            t, forces = read_pressure_csv(csv)
        except CsvError as exc:
            fail(f"{csv}: {exc}" if not str(exc).startswith(str(csv)) else str(exc))
        if unlocked_at is not None and (locked_at is None or unlocked_at < locked_at):
            fail("--unlocked-at needs an earlier --locked-at")
        locks = []
        if locked_at is not None:
            locks.append((locked_at, True))
        if unlocked_at is not None:
            locks.append((unlocked_at, False))
        events, det = analyse(t, forces, settings.tactile, locks=locks)
        out = {
            "events": [
                {"t": e.t, "type": e.type, **({"detail": e.detail} if detail else {})}
                for e in events
            ],
            "baseline_n": det.baseline_n,
            "channels_ok": list(det.channels_ok),
        }
        typer.echo(json.dumps(out))
