"""Progress bars for the long terminal commands: ``sim --until-done``, ``replay``, ``export`` and
``python -m bench``, drawn with rich.

A bar is drawn only on a terminal: when stdout is not a TTY (piped, redirected, a test) or the
command was given ``--json``, nothing is drawn at all, so the output a program reads is byte for
byte what it would be without bars. On a terminal the bar is transient (removed when the work is
done), so the summary printed after it stands alone; lines printed while it runs appear above it.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO

from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


def wanted(as_json: bool = False, stream: IO[str] | None = None) -> bool:
    """Draw bars: not asked for JSON, and ``stream`` (stdout) is a terminal."""
    out = sys.stdout if stream is None else stream
    try:
        return not as_json and out.isatty()
    except (AttributeError, ValueError):  # a replaced or closed stdout
        return False


class _Amount(ProgressColumn):
    """``done/total unit``: seconds of a trial, MiB of a file, benchmarks of a run."""

    def __init__(self, unit: str, scale: float) -> None:
        super().__init__()
        self.unit, self.scale = unit, scale

    def render(self, task: Task) -> Text:
        done = task.completed / self.scale
        if task.total is None:
            return Text(f"{done:.1f} {self.unit}")
        return Text(f"{done:.1f}/{task.total / self.scale:.1f} {self.unit}")


class Bar:
    """One task of a progress display; every method does nothing when bars are off."""

    def __init__(self, progress: Progress | None, task: TaskID | None) -> None:
        self._progress, self._task = progress, task

    @property
    def drawn(self) -> bool:
        return self._progress is not None

    def update(
        self, completed: float, total: float | None = None, description: str | None = None
    ) -> None:
        """Set how much is done (in the bar's own unit), and optionally its total or label."""
        if self._progress is None or self._task is None:
            return
        self._progress.update(
            self._task, completed=completed, total=total, description=description
        )  # rich leaves the total and the label as they were when given None

    def advance(self, amount: float = 1.0) -> None:
        if self._progress is not None and self._task is not None:
            self._progress.advance(self._task, amount)


@contextmanager
def progress(
    description: str,
    total: float | None,
    *,
    enabled: bool,
    unit: str = "",
    scale: float = 1.0,
    stream: IO[str] | None = None,
) -> Iterator[Bar]:
    """A bar for ``total`` (None: not known) of work in ``unit`` (shown divided by ``scale``,
    e.g. bytes as MiB), drawn on ``stream`` (stdout) while the block runs, when ``enabled``."""
    if not enabled:
        yield Bar(None, None)
        return
    console = Console(file=sys.stdout if stream is None else stream)
    columns: list[ProgressColumn] = [
        TextColumn("{task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        _Amount(unit, scale),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=console, transient=True) as p:
        yield Bar(p, p.add_task(description, total=total))
