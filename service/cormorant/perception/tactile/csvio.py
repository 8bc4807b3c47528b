"""Pressure CSV files (``t,p1,p2,p3,p4``: seconds and newtons) for the offline tool.

A bad file is refused with the line number and the reason (missing column, not a number, time
going backwards), never a traceback. A header row naming the columns is expected (any order, any
case, extra columns ignored); a file whose first row is five numbers is read as t,p1..p4.
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np

COLUMNS = ("t", "p1", "p2", "p3", "p4")


class CsvError(ValueError):
    """The file cannot be used; the message names the line."""


def _number(text: str, line: int, col: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise CsvError(f"line {line}: column {col} is not a number: {text.strip()!r}") from None
    if not math.isfinite(v):
        raise CsvError(f"line {line}: column {col} is not a finite number: {text.strip()!r}")
    return v


def read_pressure_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (N,) and forces (N, 4) from ``path``; raises :class:`CsvError`.

    A well-formed file is parsed by numpy in one go; anything unusual (or wrong) goes through
    the line-by-line reader, which names the offending line.
    """
    p = Path(path)
    if not p.is_file():
        raise CsvError(f"{p}: no such file")
    fast = _read_fast(p)
    if fast is not None:
        return fast
    return _read_careful(p)


def _read_fast(p: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """numpy's parser for the plain case (header, then rows of numbers); None if unsure."""
    try:
        with p.open(encoding="utf-8-sig") as fh:
            header = fh.readline()
            names = [c.strip().lower() for c in header.strip().split(",")]
            if any(c not in names for c in COLUMNS):
                return None
            cols = [names.index(c) for c in COLUMNS]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "no data": the careful reader says it better
                data = np.loadtxt(fh, delimiter=",", usecols=cols, ndmin=2, dtype=float)
    except (ValueError, UnicodeDecodeError, OSError):
        return None
    if data.shape[0] == 0 or not np.isfinite(data).all():
        return None
    t = np.ascontiguousarray(data[:, 0])
    if t.size > 1 and bool(np.any(np.diff(t) < 0)):
        return None
    return t, np.ascontiguousarray(data[:, 1:5])


def _read_careful(p: Path) -> tuple[np.ndarray, np.ndarray]:
    ts: list[float] = []
    fs: list[tuple[float, float, float, float]] = []
    cols: list[int] | None = None
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            for lineno, row in enumerate(csv.reader(fh), start=1):
                if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                    continue
                if cols is None:
                    names = [c.strip().lower() for c in row]
                    if all(_is_number(c) for c in row) and len(row) >= 5:
                        cols = [0, 1, 2, 3, 4]
                    else:
                        missing = [c for c in COLUMNS if c not in names]
                        if missing:
                            raise CsvError(
                                f"line {lineno}: missing column {', '.join(missing)} "
                                f"(header must name {','.join(COLUMNS)})"
                            )
                        cols = [names.index(c) for c in COLUMNS]
                        continue
                need = max(cols) + 1
                if len(row) < need:
                    raise CsvError(f"line {lineno}: expected {need} fields, got {len(row)}")
                pairs = zip(cols, COLUMNS, strict=True)
                vals = [_number(row[i], lineno, name) for i, name in pairs]
                if ts and vals[0] < ts[-1]:
                    raise CsvError(
                        f"line {lineno}: time goes backwards ({vals[0]:g} s after {ts[-1]:g} s)"
                    )
                ts.append(vals[0])
                fs.append((vals[1], vals[2], vals[3], vals[4]))
    except UnicodeDecodeError as exc:
        raise CsvError(f"{p}: not a text file ({exc.reason})") from None
    except csv.Error as exc:
        raise CsvError(f"{p}: not a CSV file ({exc})") from None
    if not ts:
        raise CsvError(f"{p}: no samples")
    return np.asarray(ts, float), np.asarray(fs, float).reshape(-1, 4)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
