"""A trial file as CSV: one file per topic, flat columns, for pandas and spreadsheets.

``<out>/<suffix with / as __>.csv`` for every JSON channel of the file (images, the derived
``foxglove/*`` channels and binary payloads have no table and are skipped). Columns:

- ``sensor__pressure.csv`` is exactly ``t,p1,p2,p3,p4`` (stamp s, forces N, in stamp order), the
  file ``cormorant perceive tactile --csv`` reads;
- every other file starts with ``log_time_s`` (when the recorder received it) and then the
  message's fields: a known type's fields from its definition (``docs/bus.md``), a fixed-length
  vector split into ``name.0``, ``name.1``..., a nested object into ``name.key``; a list of varying
  length (events, active states, points) stays one cell of JSON; an absent value is empty;
- a channel without a known type takes its columns from its first message, and a last column
  ``extra`` holds (as JSON) what later messages have beyond them.
"""

from __future__ import annotations

import csv
import json
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from cormorant.bus.codec import CodecError, parse_json
from cormorant.bus.keys import PRESSURE
from cormorant.foxglove.view import PREFIX as FOXGLOVE_PREFIX
from cormorant.msgs.types import MESSAGE_TYPES
from cormorant.record.channels import split_key
from cormorant.record.reader import ReadStatus, iter_messages

PRESSURE_COLUMNS = ["t", "p1", "p2", "p3", "p4"]


def _fixed_len(ann: Any) -> int | None:
    """n for ``tuple[X, X, ...]`` of n items (optionally ``| None``), else None."""
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        return _fixed_len(args[0]) if len(args) == 1 else None
    if typing.get_origin(ann) is tuple:
        args = typing.get_args(ann)
        if args and args[-1] is not Ellipsis:
            return len(args)
    return None


def type_columns(mtype: Any) -> list[str]:
    cols = []
    for name, field in mtype.model_fields.items():
        n = _fixed_len(field.annotation)
        cols += [f"{name}.{i}" for i in range(n)] if n else [name]
    return cols


def flatten(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, name + "."))
        elif isinstance(v, list) and v and all(not isinstance(x, dict | list) for x in v):
            out.update({f"{name}.{i}": x for i, x in enumerate(v)})
            out[name] = json.dumps(v)
        elif isinstance(v, list | dict):
            out[name] = json.dumps(v)
        else:
            out[name] = v
    return out


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


class _Table:
    def __init__(self, fh: IO[str], columns: list[str], extra: bool) -> None:
        self.fh = fh
        self.columns = columns
        self.extra = extra
        self.writer = csv.writer(fh)
        self.writer.writerow(columns + (["extra"] if extra else []))
        self.rows = 0
        self.path = Path(fh.name)

    def close(self) -> None:
        self.fh.close()

    def add(self, log_time_s: float, obj: dict[str, Any]) -> None:
        flat = flatten(obj)
        flat["log_time_s"] = log_time_s
        row = [_cell(flat.get(c)) for c in self.columns]
        if self.extra:
            rest = {
                k: v
                for k, v in flat.items()
                if k not in self.columns and k.split(".")[0] not in self.columns
            }
            row.append(json.dumps(rest) if rest else "")
        self.writer.writerow(row)
        self.rows += 1


class _Pressure:
    """The pressure file, streamed; re-sorted at the end if stamps ever went backwards."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh = open(path, "w", newline="")  # noqa: SIM115 (closed in close())
        self.writer = csv.writer(self.fh)
        self.writer.writerow(PRESSURE_COLUMNS)
        self.rows = 0
        self._last = float("-inf")
        self._sorted = True

    def add(self, obj: dict[str, Any]) -> None:
        try:
            t = float(obj["stamp"])
            f = [float(v) for v in obj["forces_n"]]
        except (KeyError, TypeError, ValueError):
            return
        if len(f) != 4:
            return
        self._sorted &= t >= self._last
        self._last = t
        self.writer.writerow([repr(t), *(repr(v) for v in f)])
        self.rows += 1

    def close(self) -> None:
        self.fh.close()
        if not self._sorted:
            with open(self.path, newline="") as fh:
                rows = list(csv.reader(fh))[1:]
            rows.sort(key=lambda r: float(r[0]))
            with open(self.path, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(PRESSURE_COLUMNS)
                w.writerows(rows)


def export_csv(
    src: Path, out: Path, on_bytes: Callable[[int], None] | None = None
) -> tuple[dict[str, int], ReadStatus]:
    """Write one CSV per topic of ``src`` into the folder ``out``; returns rows per file."""
    out.mkdir(parents=True, exist_ok=True)
    tables: dict[str, _Table | _Pressure] = {}
    used: set[str] = set()
    status = ReadStatus()
    try:
        for m in iter_messages(src, status, on_bytes):
            parsed = split_key(m.topic)
            if parsed is None or m.encoding != "json" or parsed[1].startswith(FOXGLOVE_PREFIX):
                continue
            try:
                obj = parse_json(m.data)
            except CodecError:
                continue
            if not isinstance(obj, dict):
                continue
            table = tables.get(m.topic)
            if table is None:
                table = tables[m.topic] = _open_table(out, *parsed, obj, used)
            if isinstance(table, _Pressure):
                table.add(obj)
            else:
                table.add(m.log_time_ns * 1e-9, obj)
    finally:
        for t in tables.values():
            t.close()
    return {t.path.name: t.rows for t in tables.values()}, status


def _open_table(
    out: Path, dock: str, suffix: str, first: dict[str, Any], used: set[str]
) -> _Table | _Pressure:
    """The file of a topic: ``sensor__nav.csv``, or ``<dock>__sensor__nav.csv`` when another
    dock's topic of that name came first (a capture of several docks)."""
    name = suffix.replace("/", "__") + ".csv"
    if name in used:
        name = f"{dock}__{name}"
    used.add(name)
    if suffix == PRESSURE:
        return _Pressure(out / name)
    mtype = MESSAGE_TYPES.get(suffix)
    if mtype is not None:
        cols, extra = ["log_time_s", *type_columns(mtype)], False
    else:
        cols, extra = ["log_time_s", *flatten(first)], True
    fh = open(out / name, "w", newline="")  # noqa: SIM115 (closed by export_csv)
    return _Table(fh, cols, extra)
