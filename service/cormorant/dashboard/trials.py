"""The trials the dashboard lists and serves: the recorder's index, or the MCAP files of a folder.

The recorder keeps ``<record.directory>/index.sqlite`` (:class:`cormorant.record.index.TrialIndex`,
with ``list()``, ``get(id)`` and ``path_of(id)``) next to one ``<trial_id>.mcap`` per trial. The
dashboard reads that index when it exists; a folder of MCAP files without an index (copied from a
vehicle, say) is still listed, by file, so that logs can always be downloaded. Both give
:class:`~cormorant.record.index.TrialInfo`, the one shape the REST API documents.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Protocol

from cormorant.record.index import TRIAL_ID_RE, TrialIndex, TrialInfo

log = logging.getLogger("cormorant.dashboard")
#: a trial id (the recorder's), as the REST API's schema declares it
TRIAL_ID_PATTERN = TRIAL_ID_RE.pattern


class TrialSource(Protocol):
    def list(self) -> list[TrialInfo]: ...

    def get(self, trial_id: str) -> TrialInfo | None: ...

    def path_of(self, trial_id: str) -> Path | None: ...


class DirectoryTrials:
    """Trials as the ``*.mcap`` files of one folder (no index): id = file stem, start = mtime."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)

    def list(self) -> list[TrialInfo]:
        if not self.directory.is_dir():
            return []
        files = sorted(self.directory.glob("*.mcap"), key=lambda p: p.stat().st_mtime, reverse=True)
        return [self._record(p) for p in files if TRIAL_ID_RE.match(p.stem)]

    def get(self, trial_id: str) -> TrialInfo | None:
        p = self.path_of(trial_id)
        return self._record(p) if p is not None else None

    def path_of(self, trial_id: str) -> Path | None:
        if not TRIAL_ID_RE.match(trial_id):
            return None
        p = self.directory / f"{trial_id}.mcap"
        return p if p.is_file() else None

    @staticmethod
    def _record(p: Path) -> TrialInfo:
        st = p.stat()
        return TrialInfo(id=p.stem, start=st.st_mtime, path=p.name, bytes=st.st_size)


class RecordedTrials:
    """The recorder's index once it exists (the recorder may create it after the dashboard
    starts), the folder's MCAP files before."""

    def __init__(self, directory: Path) -> None:
        self.index = TrialIndex(Path(directory) / "index.sqlite")
        self.files = DirectoryTrials(Path(directory))

    def _source(self) -> TrialSource:
        return self.index if self.index.path.exists() else self.files

    def list(self) -> list[TrialInfo]:
        return self._source().list()

    def get(self, trial_id: str) -> TrialInfo | None:
        return self._source().get(trial_id)

    def path_of(self, trial_id: str) -> Path | None:
        return self._source().path_of(trial_id)


def open_trials(directory: Path) -> TrialSource:
    """The trials recorded under ``directory`` (``record.directory``)."""
    return RecordedTrials(directory)
