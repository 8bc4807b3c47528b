"""The trial index: one SQLite row per recorded trial, next to the MCAP files.

``<record.directory>/index.sqlite`` has one table ``trials``. The recorder inserts a row when a
trial starts and completes it when the trial ends; the dashboard lists and serves it. Every call
opens its own short connection (WAL journal), so the recorder's writer thread, the dashboard's
threads and other processes can use one index at the same time.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

INDEX_NAME = "index.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    id        TEXT PRIMARY KEY,
    start     REAL NOT NULL,
    end       REAL,
    profile   TEXT,
    scenario  TEXT,
    outcome   TEXT,
    timings   TEXT NOT NULL DEFAULT '{}',
    path      TEXT NOT NULL,
    bytes     INTEGER NOT NULL DEFAULT 0,
    counts    TEXT NOT NULL DEFAULT '{}',
    dropped   INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS trials_start ON trials(start);
"""

TIMING_KEYS = ("clamp_time_s", "release_time_s", "docking_time_s")


class TrialInfo(BaseModel):
    """One recorded trial."""

    id: str = Field(description="trial id (the file is <id>.mcap)")
    start: float = Field(description="trial start, seconds (the service's clock)")
    end: float | None = Field(None, description="trial end, seconds; None while it runs")
    profile: str | None = Field(None, description="uaav | auv")
    scenario: str | None = None
    outcome: str | None = Field(
        None,
        description="the service's outcome; 'recording' while it runs, 'interrupted' when the "
        "recorder stopped before the trial ended",
    )
    timings: dict[str, Any] = Field(
        default_factory=dict, description="clamp_time_s, release_time_s, docking_time_s (s)"
    )
    path: str = Field(description="MCAP file, relative to the index's directory")
    bytes: int = Field(0, description="size of the MCAP file, bytes")
    counts: dict[str, int] = Field(default_factory=dict, description="messages per topic")
    dropped: int = Field(0, description="messages the recorder dropped (queue full)")

    @property
    def duration_s(self) -> float | None:
        return None if self.end is None else self.end - self.start


class TrialIndex:
    """Read and write the trial index at ``path`` (a file, or a directory holding one)."""

    def __init__(self, path: Path | str) -> None:
        p = Path(path)
        if p.is_dir() or p.suffix == "":
            p = p / INDEX_NAME
        self.path = p
        self.directory = p.parent

    def _connect(self, create: bool = False) -> sqlite3.Connection:
        if create:
            self.directory.mkdir(parents=True, exist_ok=True)
        elif not self.path.exists():
            raise FileNotFoundError(f"no trial index at {self.path}")
        con = sqlite3.connect(self.path, timeout=5.0)
        con.row_factory = sqlite3.Row
        if create:
            con.execute("PRAGMA journal_mode=WAL")
            con.executescript(_SCHEMA)
        return con

    def ensure(self) -> None:
        """Create the index (folder, file, table) if it is not there yet."""
        self._connect(create=True).close()

    def _query(self, sql: str, args: tuple = ()) -> list[sqlite3.Row]:
        """Rows of a read; an index that is just being created reads as empty."""
        if not self.path.exists():
            return []
        con = self._connect()
        try:
            return con.execute(sql, args).fetchall()
        except sqlite3.OperationalError as exc:
            if "no such table" in str(exc):
                return []
            raise
        finally:
            con.close()

    # -- writing (the recorder) -------------------------------------------------------------
    def begin(
        self,
        trial_id: str,
        start: float,
        path: str,
        profile: str | None = None,
        scenario: str | None = None,
    ) -> None:
        con = self._connect(create=True)
        try:
            with con:
                con.execute(
                    "INSERT OR REPLACE INTO trials (id, start, profile, scenario, outcome, path) "
                    "VALUES (?, ?, ?, ?, 'recording', ?)",
                    (trial_id, start, profile, scenario, path),
                )
        finally:
            con.close()

    def finish(
        self,
        trial_id: str,
        end: float,
        outcome: str | None,
        timings: dict[str, Any],
        nbytes: int,
        counts: dict[str, int],
        dropped: int = 0,
    ) -> None:
        con = self._connect(create=True)
        try:
            with con:
                con.execute(
                    "UPDATE trials SET end=?, outcome=?, timings=?, bytes=?, counts=?, dropped=? "
                    "WHERE id=?",
                    (
                        end,
                        outcome,
                        json.dumps(timings),
                        nbytes,
                        json.dumps(counts, sort_keys=True),
                        dropped,
                        trial_id,
                    ),
                )
        finally:
            con.close()

    def mark_interrupted(self) -> list[str]:
        """Rows left 'recording' by a recorder that died: mark them 'interrupted' with the size
        and message counts of what their file holds (read up to its last complete chunk)."""
        if not self.path.exists():
            return []
        from cormorant.record.reader import LogReadError, count_messages

        con = self._connect(create=True)
        try:
            rows = con.execute("SELECT id, path FROM trials WHERE outcome='recording'").fetchall()
            done = []
            for row in rows:
                f = self.directory / row["path"]
                counts: dict[str, int] = {}
                size = f.stat().st_size if f.exists() else 0
                if size:
                    try:
                        counts = dict(count_messages(f)[0])
                    except LogReadError:
                        counts = {}
                with con:
                    con.execute(
                        "UPDATE trials SET outcome='interrupted', bytes=?, counts=? WHERE id=?",
                        (size, json.dumps(counts, sort_keys=True), row["id"]),
                    )
                done.append(row["id"])
            return done
        finally:
            con.close()

    # -- reading (dashboard, CLI) -----------------------------------------------------------
    @staticmethod
    def _row(row: sqlite3.Row) -> TrialInfo:
        d = dict(row)
        d["timings"] = json.loads(d.get("timings") or "{}")
        d["counts"] = json.loads(d.get("counts") or "{}")
        return TrialInfo.model_validate(d)

    def list(self, limit: int | None = None) -> list[TrialInfo]:
        """Trials, newest first."""
        sql = "SELECT * FROM trials ORDER BY start DESC, id DESC"
        rows = self._query(sql + " LIMIT ?", (limit,)) if limit else self._query(sql)
        return [self._row(r) for r in rows]

    def get(self, trial_id: str) -> TrialInfo | None:
        rows = self._query("SELECT * FROM trials WHERE id=?", (trial_id,))
        return self._row(rows[0]) if rows else None

    def path_of(self, trial_id: str) -> Path | None:
        """The MCAP file of a trial, or None when the trial or its file is unknown."""
        info = self.get(trial_id)
        if info is None:
            return None
        p = (self.directory / info.path).resolve()
        if self.directory.resolve() not in p.parents or not p.is_file():
            return None
        return p
