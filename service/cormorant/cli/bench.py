"""``cormorant bench [NAME ...]``: run the benchmarks of a source checkout.

The benchmarks live in the checkout's ``bench/`` folder (not in the installed package: they need
the test fixtures' data and print figures for ``docs/benchmarks.md``). This command finds that
folder — from ``--repo``, the current directory or the package's own source tree — and runs
``python -m bench`` there, so ``make bench`` and ``cormorant bench`` are the same thing.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import typer


def find_checkout(start: Path | None) -> Path | None:
    """The nearest folder at or above ``start`` (or the package source) holding ``bench/``."""
    candidates = []
    if start is not None:
        candidates.append(start.resolve())
    candidates.append(Path.cwd().resolve())
    candidates.append(Path(__file__).resolve())
    for c in candidates:
        for d in (c, *c.parents):
            if (d / "bench" / "__main__.py").is_file() and (d / "pyproject.toml").is_file():
                return d
    return None


def register(app: typer.Typer) -> None:
    @app.command(
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    )
    def bench(
        ctx: typer.Context,
        names: list[str] = typer.Argument(
            None, help="benchmarks to run (bus, perception, marker, tactile, ...); default all"
        ),
        repo: Path = typer.Option(None, "--repo", help="source checkout holding bench/"),
        list_only: bool = typer.Option(False, "--list", help="only list the benchmarks"),
    ) -> None:
        """Run the benchmarks (figures as ratios against a baseline measured in the same run)."""
        from cormorant.cli import fail

        root = find_checkout(repo)
        if root is None:
            fail("no bench/ folder found: run from a source checkout or pass --repo")
        if list_only:
            mods = sorted(p.stem for p in (root / "bench").glob("[!_]*.py"))
            typer.echo("\n".join(mods))
            return
        unknown = [n for n in names or [] if not (root / "bench" / f"{n}.py").is_file()]
        if unknown:
            fail(f"no benchmark named {', '.join(unknown)} in {root / 'bench'}")
        cmd = [sys.executable, "-m", "bench", *(names or []), *ctx.args]
        raise typer.Exit(subprocess.call(cmd, cwd=root))
