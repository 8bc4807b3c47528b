"""The trials the door lists and serves: the recorder's index, or the MCAP files of a folder.

The recorder keeps ``<record.directory>/index.sqlite`` (:class:`cormorant.record.index.TrialIndex`,
with ``list()``, ``get(id)`` and ``path_of(id)``) next to one ``<trial_id>.mcap`` per trial. The
door reads that index when it exists; a folder of MCAP files without an index (copied from a
vehicle, say) is still listed, by file, so that logs can always be downloaded.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any, Protocol

from cormorant.record.index import TRIAL_ID_RE

log = logging.getLogger("cormorant.dashboard")


class TrialSource(Protocol):
    def list(self) -> list[Any]: ...

    def get(self, trial_id: str) -> Any: ...

    def path_of(self, trial_id: str) -> Path | None: ...


def as_dict(record: Any) -> dict[str, Any]:
    """A trial record of any reasonable shape (dict, dataclass, pydantic) as a JSON-able dict."""
    if record is None:
        return {}
    if isinstance(record, dict):
        d = dict(record)
    elif dataclasses.is_dataclass(record) and not isinstance(record, type):
        d = dataclasses.asdict(record)
    elif hasattr(record, "model_dump"):
        d = record.model_dump(mode="json")
    elif hasattr(record, "_asdict"):
        d = record._asdict()
    else:
        d = {k: v for k, v in vars(record).items() if not k.startswith("_")}
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}


class DirectoryTrials:
    """Trials as the ``*.mcap`` files of one folder (no index): id = file stem."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)

    def list(self) -> list[dict[str, Any]]:
        if not self.directory.is_dir():
            return []
        files = sorted(self.directory.glob("*.mcap"), key=lambda p: p.stat().st_mtime)
        return [self._record(p) for p in files if TRIAL_ID_RE.match(p.stem)]

    def get(self, trial_id: str) -> dict[str, Any] | None:
        p = self.path_of(trial_id)
        return self._record(p) if p is not None else None

    def path_of(self, trial_id: str) -> Path | None:
        if not TRIAL_ID_RE.match(trial_id):
            return None
        p = self.directory / f"{trial_id}.mcap"
        return p if p.is_file() else None

    @staticmethod
    def _record(p: Path) -> dict[str, Any]:
        st = p.stat()
        return {"trial_id": p.stem, "file": p.name, "bytes": st.st_size, "mtime": st.st_mtime}


def open_trials(directory: Path) -> TrialSource:
    """The recorder's index over ``directory`` when it is there, else the folder's MCAP files."""
    directory = Path(directory)
    try:
        from cormorant.record.index import TrialIndex  # type: ignore[import-not-found]
    except ImportError:
        return DirectoryTrials(directory)
    try:
        return TrialIndex(directory / "index.sqlite")  # type: ignore[no-any-return]
    except Exception as exc:  # an unreadable index must not take the door down
        log.warning("trial index in %s unusable (%s); listing MCAP files", directory, exc)
        return DirectoryTrials(directory)


def trial_id_of(record: dict[str, Any]) -> str | None:
    for k in ("trial_id", "id"):
        v = record.get(k)
        if isinstance(v, str):
            return v
    return None
