"""``cormorant export TRIAL_OR_FILE --format ros2|csv --out DIR``: a trial for other tools.

``TRIAL_OR_FILE`` is an MCAP file, or the id of a trial in the trial index (``--dir``, default
``record.directory``). ``ros2`` writes a rosbag2 directory at ``DIR`` (which must not exist yet);
``csv`` writes one CSV per topic into ``DIR``. A progress bar (bytes of the file read) is shown
on a terminal, not with ``--json``; the summary is one JSON line on stdout.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer


def _source(trial_or_file: str, directory: Path | None) -> Path:
    from cormorant.cli import fail
    from cormorant.cli.bus_tools import _settings
    from cormorant.record.index import TrialIndex

    p = Path(trial_or_file)
    if p.is_file():
        return p
    folder = directory or _settings(None, None).record.directory
    try:
        found = TrialIndex(folder).path_of(trial_or_file)
    except Exception as exc:  # an unreadable index: one line
        fail(f"cannot read the trial index in {folder}: {exc}")
    if found is None:
        fail(f"{trial_or_file} is neither a file nor a trial in {folder}")
    return found


def register(app: typer.Typer) -> None:
    @app.command()
    def export(
        trial_or_file: str = typer.Argument(..., help="MCAP file, or a trial id of the index"),
        fmt: str = typer.Option(..., "--format", "-f", help="ros2 (rosbag2 directory) or csv"),
        out: Path = typer.Option(..., "--out", "-o", help="output directory"),
        directory: Path = typer.Option(None, "--dir", help="trial folder (default from config)"),
        as_json: bool = typer.Option(
            False, "--json", help="no progress bar, only the JSON summary (JSON either way)"
        ),
    ) -> None:
        """Export a trial as a ROS 2 bag or as CSV files (one per topic)."""
        from cormorant.cli import fail
        from cormorant.record.reader import LogReadError

        if fmt not in ("ros2", "csv"):
            fail("--format must be ros2 or csv")
        src = _source(trial_or_file, directory)
        if fmt == "ros2" and out.exists():
            fail(f"{out} exists already (a rosbag2 directory is always written new)")
        if fmt == "csv" and out.exists() and not out.is_dir():
            fail(f"{out} is not a directory")
        if not out.parent.is_dir():
            fail(f"folder {out.parent} does not exist")
        if fmt == "ros2":
            from cormorant.record.export_ros2 import export_ros2 as run
        else:
            from cormorant.record.export_csv import export_csv as run
        size = src.stat().st_size
        t0 = time.perf_counter()
        from cormorant.cli.progress import progress, wanted

        label = f"{src.name} -> {fmt}"
        with progress(label, size, enabled=wanted(as_json), unit="MiB", scale=1024**2) as bar:
            try:
                counts, status = run(src, out, bar.update)
            except LogReadError as exc:
                fail(str(exc))
            except OSError as exc:
                fail(f"cannot write {out}: {exc.strerror or exc}")
            bar.update(size)
        dt = time.perf_counter() - t0
        typer.echo(
            json.dumps(
                {
                    "source": str(src),
                    "format": fmt,
                    "out": str(out),
                    "messages": sum(counts.values()),
                    "seconds": round(dt, 3),
                    "truncated": status.truncated,
                    "per_topic": dict(sorted(counts.items())),
                }
            )
        )
