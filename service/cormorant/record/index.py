"""The trial index: one SQLite row per recorded trial, next to the MCAP files.

``<record.directory>/index.sqlite`` has a table ``trials``. The recorder inserts a row when a
trial starts and completes it when the trial ends; the dashboard lists and serves it. Every call
opens its own short connection (WAL journal), so the recorder's writer thread, the dashboard's
threads and other processes can use one index at the same time.

Operators' bookmarks and notes live in a second table, ``bookmarks`` (trial, time, note, who,
when), never in the trial's file: a finished file is never rewritten. The dashboard writes them
into the copy of the file that a download serves (:mod:`cormorant.record.notes`). A trial's row
also keeps the result of the pre-trial checklist that preceded it (``selftest``).
"""

from __future__ import annotations

import json
import re
import sqlite3
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

INDEX_NAME = "index.sqlite"
#: what a trial id may be (it names the file, and travels in URLs)
TRIAL_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")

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
    dropped   INTEGER NOT NULL DEFAULT 0,
    keep      INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS trials_start ON trials(start);
CREATE TABLE IF NOT EXISTS bookmarks (
    id        INTEGER PRIMARY KEY AUTOINCREMENT,
    trial_id  TEXT NOT NULL,
    t         REAL NOT NULL,
    note      TEXT NOT NULL DEFAULT '',
    author    TEXT NOT NULL DEFAULT '',
    created   REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS bookmarks_trial ON bookmarks(trial_id, t);
"""
#: columns added since the first index version, added to an older index when it is opened
_ADDED_COLUMNS = {"keep": "INTEGER NOT NULL DEFAULT 0", "selftest": "TEXT"}

TIMING_KEYS = ("clamp_time_s", "release_time_s", "docking_time_s")


class Bookmark(BaseModel):
    """A moment of a trial an operator marked, with a note."""

    id: int = Field(description="bookmark id, unique in the index")
    trial_id: str
    t: float = Field(description="the moment marked, seconds (the trial's log time)")
    note: str = Field("", description="what the operator wrote")
    author: str = Field("", description="who marked it (the operator's name)")
    created: float = Field(description="when it was written, seconds (wall time)")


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
    keep: bool = Field(False, description="marked by an operator: never removed by retention")
    bookmarks: list[Bookmark] = Field(
        default_factory=list, description="operators' bookmarks and notes, by time"
    )
    selftest: dict[str, Any] | None = Field(
        None, description="the pre-trial checklist's result that preceded this trial"
    )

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
            have = {r["name"] for r in con.execute("PRAGMA table_info(trials)")}
            for name, decl in _ADDED_COLUMNS.items():
                if name not in have:
                    con.execute(f"ALTER TABLE trials ADD COLUMN {name} {decl}")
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

    def _update(self, sql: str, args: tuple) -> int:
        con = self._connect(create=True)
        try:
            with con:
                return con.execute(sql, args).rowcount
        finally:
            con.close()

    def set_keep(self, trial_id: str, keep: bool = True) -> bool:
        """Mark a trial to keep (or not); False when there is no such trial."""
        return self._update("UPDATE trials SET keep=? WHERE id=?", (int(keep), trial_id)) > 0

    def set_outcome(self, trial_id: str, outcome: str, nbytes: int, counts: dict[str, int]) -> None:
        self._update(
            "UPDATE trials SET outcome=?, bytes=?, counts=? WHERE id=?",
            (outcome, nbytes, json.dumps(counts, sort_keys=True), trial_id),
        )

    def remove(self, trial_id: str) -> None:
        self._update("DELETE FROM trials WHERE id=?", (trial_id,))
        self._update("DELETE FROM bookmarks WHERE trial_id=?", (trial_id,))

    def set_selftest(self, trial_id: str, result: dict[str, Any]) -> bool:
        """Keep the checklist's result with a trial; False when there is no such trial."""
        sql = "UPDATE trials SET selftest=? WHERE id=?"
        return self._update(sql, (json.dumps(result, sort_keys=True), trial_id)) > 0

    # -- bookmarks (the dashboard) ------------------------------------------------------------
    def add_bookmark(self, trial_id: str, t: float, note: str, author: str, created: float) -> int:
        """A new bookmark of a trial; returns its id."""
        con = self._connect(create=True)
        try:
            with con:
                cur = con.execute(
                    "INSERT INTO bookmarks (trial_id, t, note, author, created) "
                    "VALUES (?, ?, ?, ?, ?)",
                    (trial_id, t, note, author, created),
                )
                return int(cur.lastrowid or 0)
        finally:
            con.close()

    def remove_bookmark(self, trial_id: str, bookmark_id: int) -> bool:
        sql = "DELETE FROM bookmarks WHERE trial_id=? AND id=?"
        return self._update(sql, (trial_id, bookmark_id)) > 0

    def bookmarks(self, trial_id: str) -> list[Bookmark]:
        rows = self._query("SELECT * FROM bookmarks WHERE trial_id=? ORDER BY t, id", (trial_id,))
        return [Bookmark.model_validate(dict(r)) for r in rows]

    def put(self, info: TrialInfo) -> None:
        """Insert or replace a whole row (a trial copied from another station)."""
        con = self._connect(create=True)
        try:
            with con:
                con.execute(
                    "INSERT OR REPLACE INTO trials (id, start, end, profile, scenario, outcome, "
                    "timings, path, bytes, counts, dropped, keep) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        info.id,
                        info.start,
                        info.end,
                        info.profile,
                        info.scenario,
                        info.outcome,
                        json.dumps(info.timings),
                        info.path,
                        info.bytes,
                        json.dumps(info.counts, sort_keys=True),
                        info.dropped,
                        int(info.keep),
                    ),
                )
        finally:
            con.close()

    def open_rows(self) -> list[TrialInfo]:
        """Rows still marked 'recording' (only a recorder that died leaves them)."""
        return [self._row(r) for r in self._query("SELECT * FROM trials WHERE outcome='recording'")]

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
    def _row(row: sqlite3.Row, bookmarks: list[Bookmark] | None = None) -> TrialInfo:
        d = dict(row)
        d["timings"] = json.loads(d.get("timings") or "{}")
        d["counts"] = json.loads(d.get("counts") or "{}")
        d["keep"] = bool(d.get("keep") or 0)
        d["selftest"] = json.loads(d["selftest"]) if d.get("selftest") else None
        d["bookmarks"] = bookmarks or []
        return TrialInfo.model_validate(d)

    def _all_bookmarks(self) -> dict[str, list[Bookmark]]:
        out: dict[str, list[Bookmark]] = {}
        for r in self._query("SELECT * FROM bookmarks ORDER BY t, id"):
            b = Bookmark.model_validate(dict(r))
            out.setdefault(b.trial_id, []).append(b)
        return out

    def list(self, limit: int | None = None) -> list[TrialInfo]:
        """Trials, newest first, each with its bookmarks."""
        sql = "SELECT * FROM trials ORDER BY start DESC, id DESC"
        rows = self._query(sql + " LIMIT ?", (limit,)) if limit else self._query(sql)
        marks = self._all_bookmarks() if rows else {}
        return [self._row(r, marks.get(r["id"])) for r in rows]

    def get(self, trial_id: str) -> TrialInfo | None:
        rows = self._query("SELECT * FROM trials WHERE id=?", (trial_id,))
        return self._row(rows[0], self.bookmarks(trial_id)) if rows else None

    def path_of(self, trial_id: str) -> Path | None:
        """The MCAP file of a trial, or None when the trial or its file is unknown."""
        info = self.get(trial_id)
        if info is None:
            return None
        p = (self.directory / info.path).resolve()
        if self.directory.resolve() not in p.parents or not p.is_file():
            return None
        return p
