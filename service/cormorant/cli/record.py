"""``cormorant record``, ``cormorant replay``, ``cormorant trials``: logs on demand and back.

``trials`` lists the index, and its subcommands apply the retention policy (``prune``), mark a
trial to keep (``keep``) and copy a station's trials over its REST API (``pull``). ``record``
writes everything under a key expression (default: the dock's ``cormorant/{dock}/**``)
into one MCAP file, for ``--duration`` seconds or until Ctrl-C / SIGTERM. ``replay`` republishes a
file onto the bus at ``--speed``. Both connect to ``--connect`` (default: the demo endpoint) and
stop with a one-line error when no Zenoh peer or router answers there.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import typer

from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.record.index import TrialIndex


def wait_for_peer(bus: Bus, timeout_s: float) -> bool:
    """True when the session has met at least one peer or router within ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while True:
        links = bus.links()
        if links.peers or links.routers:
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)


def _connected_bus(connect: list[str] | None, dock: str | None, wait_s: float) -> Bus:
    from cormorant.cli import fail
    from cormorant.cli.bus_tools import _settings, open_bus

    bus = open_bus(connect, dock)
    if not wait_for_peer(bus, wait_s):
        where = ", ".join(_settings(connect, dock).bus.connect) or "(no endpoint)"
        bus.close()
        fail(f"no Zenoh peer or router reachable at {where} within {wait_s:g} s")
    return bus


def _fmt_time(t: float | None) -> str:
    if t is None:
        return "-"
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t))


def register(app: typer.Typer) -> None:
    @app.command()
    def record(
        out: Path = typer.Option(..., "--out", "-o", help="MCAP file to write"),
        duration: float = typer.Option(0.0, "--duration", help="stop after S seconds (0 = never)"),
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock", help="dock id (default from config)"),
        key: str = typer.Option(
            None, "--key", help="key expression to record (default cormorant/{dock}/**)"
        ),
        wait: float = typer.Option(5.0, "--wait", help="seconds to wait for the bus to answer"),
    ) -> None:
        """Record the bus to one MCAP file (images decimated and JPEG-compressed)."""
        from cormorant.cli import fail, run_until_stopped, stop_on_sigterm
        from cormorant.cli.bus_tools import _settings
        from cormorant.record.recorder import Capture

        if duration < 0:
            fail("--duration must be >= 0")
        if out.exists() and out.is_dir():
            fail(f"{out} is a directory")
        if not out.parent.exists():
            fail(f"folder {out.parent} does not exist")
        settings = _settings(connect, dock)
        bus = _connected_bus(connect, dock, wait)
        try:
            cap = Capture(bus, out, settings.record, WallClock(), key_expr=key)
        except OSError as exc:
            bus.close()
            fail(f"cannot write {out}: {exc.strerror or exc}")
        done = stop_on_sigterm()
        cap.start()
        run_until_stopped(done, duration)
        cap.close()
        bus.close()
        total = sum(cap.counts.values())
        dropped = cap.tap.dropped_total
        typer.echo(
            json.dumps(
                {
                    "file": str(out),
                    "messages": total,
                    "bytes": out.stat().st_size,
                    "dropped": dropped,
                    "per_topic": dict(sorted(cap.counts.items())),
                }
            )
        )

    @app.command()
    def replay(
        file: Path = typer.Argument(..., help="MCAP file recorded by Cormorant"),
        speed: float = typer.Option(1.0, "--speed", help="1 = as recorded; 0 = flat out"),
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock", help="republish under this dock id"),
        include: list[str] = typer.Option(
            None, "--only", help="key suffix pattern to replay, e.g. 'sensor/*' (repeatable)"
        ),
        exclude: list[str] = typer.Option(
            None, "--exclude", help="key suffix pattern not to replay (repeatable)"
        ),
        sensors_only: bool = typer.Option(
            False, "--sensors-only", help="only sensor/* and sim/truth: re-run the station's code"
        ),
        wait: float = typer.Option(5.0, "--wait", help="seconds to wait for the bus to answer"),
        as_json: bool = typer.Option(
            False, "--json", help="no progress bar, only the JSON summary (JSON either way)"
        ),
    ) -> None:
        """Republish a recorded trial onto the bus, preserving its timing (a progress bar on a
        terminal; the summary is one JSON line)."""
        from cormorant.bus.keys import Keys
        from cormorant.cli import fail
        from cormorant.record.reader import LogReadError, iter_messages
        from cormorant.record.replay import Replayer

        if speed < 0:
            fail("--speed must be >= 0")
        if not file.is_file():
            fail(f"{file} does not exist")
        try:
            next(iter(iter_messages(file)), None)
        except LogReadError as exc:
            fail(str(exc))
        only = list(include or [])
        if sensors_only:
            only += ["sensor/**", "sim/truth"]
        if dock:
            try:
                Keys(dock)
            except ValueError as exc:
                fail(str(exc))
        bus = _connected_bus(connect, None, wait)
        time.sleep(0.3)  # let the subscribers' declarations reach us before the first put
        from cormorant.cli.progress import progress, wanted

        size = file.stat().st_size
        with progress(file.name, size, enabled=wanted(as_json), unit="MiB", scale=1024**2) as bar:
            rep = Replayer(
                bus,
                file,
                speed=speed,
                dock=dock,
                include=only,
                exclude=exclude,
                on_bytes=bar.update,
            )
            signal.signal(signal.SIGTERM, lambda *_: rep.stop())
            rep.start()
            try:
                while not rep.wait(0.2):
                    pass
            except KeyboardInterrupt:
                rep.stop()
                rep.wait(2.0)
        time.sleep(0.2)  # let the last samples leave
        bus.close()
        s = rep.stats
        typer.echo(
            json.dumps(
                {
                    "file": str(file),
                    "published": s.published,
                    "skipped": s.skipped,
                    "errors": s.errors,
                    "truncated": s.truncated,
                    "seconds": round(s.duration_s, 3),
                    "per_key": dict(sorted(s.per_key.items())),
                }
            )
        )

    @app.command()
    def recorder(
        directory: Path = typer.Option(None, "--dir", help="trial folder (default from config)"),
        connect: list[str] = typer.Option(None, "--connect", "-e", help="Zenoh endpoint(s)"),
        dock: str = typer.Option(None, "--dock", help="dock id (default from config)"),
        duration: float = typer.Option(0.0, "--duration", help="stop after S seconds (0 = never)"),
    ) -> None:
        """Run the trial recorder (one MCAP file per trial + index) until interrupted."""
        from cormorant.cli import fail, run_until_stopped, stop_on_sigterm
        from cormorant.cli.bus_tools import _settings, open_bus
        from cormorant.record.recorder import RecorderNode

        settings = _settings(connect, dock)
        folder = directory or settings.record.directory
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            fail(f"cannot use {folder}: {exc.strerror or exc}")
        bus = open_bus(connect, dock)
        node = RecorderNode(bus, settings, WallClock(), directory=folder)
        try:
            node.start()
        except Exception as exc:  # an unreadable index, a full disk: one line, not a traceback
            bus.close()
            fail(f"cannot start the recorder: {exc}")
        typer.echo(json.dumps({"recorder": str(folder), "dock": bus.keys.dock}))
        done = stop_on_sigterm()
        run_until_stopped(done, duration)
        node.close()
        bus.close()
        typer.echo(json.dumps({"trials_recorded": node.trials_recorded, **node.stats()}))

    trials_app = typer.Typer(
        help="The recorded trials: list (no subcommand), prune, keep, pull.",
        invoke_without_command=True,
        no_args_is_help=False,
    )
    app.add_typer(trials_app, name="trials")

    def _index(directory: Path | None) -> TrialIndex:
        from cormorant.cli import fail
        from cormorant.cli.bus_tools import _settings

        folder = directory or _settings(None, None).record.directory
        if directory is not None and not directory.is_dir():
            fail(f"{directory} is not a folder")
        return TrialIndex(folder)

    @trials_app.callback()
    def trials(
        ctx: typer.Context,
        directory: Path = typer.Option(None, "--dir", help="trial folder (default from config)"),
        as_json: bool = typer.Option(False, "--json", help="one JSON object per line"),
        limit: int = typer.Option(50, "--limit", help="newest N trials (0 = all)"),
    ) -> None:
        """List the recorded trials (newest first) from the trial index."""
        from cormorant.cli import fail

        if ctx.invoked_subcommand is not None:
            return
        index = _index(directory)
        try:
            rows = index.list(limit or None)
        except Exception as exc:  # sqlite3.DatabaseError on a file that is not an index
            fail(f"cannot read the trial index {index.path}: {exc}")
        if as_json:
            for r in rows:
                typer.echo(r.model_dump_json())
            return
        if not rows:
            typer.echo(f"no trials in {index.path}")
            return
        typer.echo(
            f"{'id':<28} {'start':<19} {'dur s':>7} {'profile':<7} {'scenario':<22} "
            f"{'outcome':<12} {'MB':>7} {'msgs':>7}"
        )
        for r in rows:
            dur = f"{r.duration_s:.1f}" if r.duration_s is not None else "-"
            keep = " keep" if r.keep else ""
            typer.echo(
                f"{r.id:<28} {_fmt_time(r.start):<19} {dur:>7} {r.profile or '-':<7} "
                f"{r.scenario or '-':<22} {r.outcome or '-':<12} {r.bytes / 1e6:>7.2f} "
                f"{sum(r.counts.values()):>7}{keep}"
            )

    @trials_app.command("prune")
    def trials_prune(
        directory: Path = typer.Option(None, "--dir", help="trial folder (default from config)"),
        dry_run: bool = typer.Option(False, "--dry-run", help="only show what would go"),
        max_age_days: float = typer.Option(
            None, "--max-age-days", help="instead of record.max_age_days"
        ),
        max_total_bytes: int = typer.Option(
            None, "--max-total-bytes", help="instead of record.max_total_bytes"
        ),
    ) -> None:
        """Apply the retention policy: the oldest finished trials beyond its limits go."""
        from cormorant.cli import fail
        from cormorant.cli.bus_tools import _settings
        from cormorant.record.retention import apply_policy, plan

        cfg = _settings(None, None).record.model_copy()
        if max_age_days is not None:
            cfg.max_age_days = max_age_days
        if max_total_bytes is not None:
            cfg.max_total_bytes = max_total_bytes
        index = _index(directory)
        try:
            p = plan(index, cfg, time.time())
        except Exception as exc:
            fail(f"cannot read the trial index {index.path}: {exc}")
        for t in p.remove:
            typer.echo(
                json.dumps({"remove": t.id, "why": p.why[t.id], "start": t.start, "bytes": t.bytes})
            )
        removed = [] if dry_run else apply_policy(index, cfg, time.time())
        typer.echo(
            json.dumps(
                {
                    "dry_run": dry_run,
                    "remove": [t.id for t in p.remove],
                    "removed": removed,
                    "bytes_before": p.total_bytes,
                    "bytes_after": p.bytes_after,
                    "max_age_days": cfg.max_age_days,
                    "max_total_bytes": cfg.max_total_bytes,
                }
            )
        )

    @trials_app.command("keep")
    def trials_keep(
        trial_id: str = typer.Argument(..., help="trial id"),
        off: bool = typer.Option(False, "--off", help="no longer keep it"),
        directory: Path = typer.Option(None, "--dir", help="trial folder (default from config)"),
    ) -> None:
        """Mark a trial to keep: the retention policy never removes it."""
        from cormorant.cli import fail

        if not _index(directory).set_keep(trial_id, not off):
            fail(f"no trial {trial_id}")
        typer.echo(json.dumps({"trial": trial_id, "keep": not off}))

    @trials_app.command("pull")
    def trials_pull(
        source: str = typer.Option(..., "--from", help="the station's dashboard URL"),
        directory: Path = typer.Option(None, "--dir", help="local trial folder (default config)"),
        token: str = typer.Option(
            None, "--token", envvar="CORMORANT_VIEWER_TOKEN", help="viewer or operator token"
        ),
    ) -> None:
        """Copy a station's finished trials here over its REST API (resumes where it stopped)."""
        from cormorant.cli import fail
        from cormorant.cli.bus_tools import _settings
        from cormorant.record.pull import PullError, pull

        folder = directory or _settings(None, None).record.directory
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            fail(f"cannot use {folder}: {exc.strerror or exc}")
        shown: dict[str, int] = {}

        def progress(trial_id: str, have: int, total: int) -> None:
            pct = int(100 * have / total) if total else 100
            if sys.stderr.isatty() and shown.get(trial_id) != pct:
                shown[trial_id] = pct
                sys.stderr.write(f"\r{trial_id}: {pct:3d} % of {total / 1e6:.1f} MB")
                sys.stderr.flush()

        try:
            report = pull(source, folder, token, on_bytes=progress)
        except PullError as exc:
            fail(str(exc))
        if shown:
            sys.stderr.write("\n")
        typer.echo(
            json.dumps(
                {
                    "from": source,
                    "dir": str(folder),
                    "pulled": report.pulled,
                    "resumed": report.resumed,
                    "skipped": report.skipped,
                    "bytes": report.bytes,
                }
            )
        )
