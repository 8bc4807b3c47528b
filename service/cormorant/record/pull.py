"""Copy a station's finished trials to this machine over the dashboard's REST API, resumably.

For each trial of ``GET /api/trials`` that is finished (not ``recording``) and not here yet,
``GET /api/trials/{id}/log`` goes into ``<folder>/<id>.mcap.part``; a ``.part`` left by an
interrupted pull is continued with ``Range: bytes=<size>-`` (and ``If-Range`` with the validator
the server gave), so only the missing bytes travel. A complete copy (the size the station lists,
the MCAP's closing magic) is renamed to ``<id>.mcap`` and added to the local trial index with the
station's row. A server that ignores the range (200 instead of 206) is read from the start.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from cormorant.record.index import TRIAL_ID_RE, TrialIndex, TrialInfo
from cormorant.record.reader import is_complete

log = logging.getLogger("cormorant.record")
CHUNK = 256 * 1024


class PullError(RuntimeError):
    """The station cannot be reached or answers wrongly; the message says why in one line."""


@dataclass
class PullReport:
    pulled: list[str] = field(default_factory=list)
    resumed: dict[str, int] = field(default_factory=dict)  # id -> bytes already here
    skipped: list[str] = field(default_factory=list)  # already here, or still recording
    bytes: int = 0


def _etag_file(part: Path) -> Path:
    return part.with_name(part.name + ".etag")


def pull(
    url: str,
    folder: Path,
    token: str | None = None,
    client: httpx.Client | None = None,
    on_bytes: Callable[[str, int, int], None] | None = None,
) -> PullReport:
    """Copy every finished trial of the station at ``url`` into ``folder``."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    own = client is None
    c = client or httpx.Client(base_url=url.rstrip("/"), timeout=30.0, headers=headers)
    index = TrialIndex(folder)
    index.ensure()
    report = PullReport()
    try:
        try:
            r = c.get("/api/trials")
        except httpx.HTTPError as exc:
            raise PullError(f"cannot reach {url}: {exc}") from exc
        if r.status_code != 200:
            raise PullError(f"{url}/api/trials answered {r.status_code}: {r.text[:200]}")
        for row in r.json():
            info = TrialInfo.model_validate(row)
            if not TRIAL_ID_RE.match(info.id) or info.outcome == "recording" or info.end is None:
                report.skipped.append(info.id)
                continue
            dest = folder / f"{info.id}.mcap"
            if dest.is_file() and dest.stat().st_size == info.bytes and index.get(info.id):
                report.skipped.append(info.id)
                continue
            _pull_one(c, info, dest, report, on_bytes)
            index.put(info.model_copy(update={"path": dest.name, "bytes": dest.stat().st_size}))
            report.pulled.append(info.id)
    finally:
        if own:
            c.close()
    return report


def _pull_one(
    c: httpx.Client,
    info: TrialInfo,
    dest: Path,
    report: PullReport,
    on_bytes: Callable[[str, int, int], None] | None,
) -> None:
    part = dest.with_name(dest.name + ".part")
    tag_file = _etag_file(part)
    have = part.stat().st_size if part.is_file() else 0
    req: dict[str, str] = {}
    if have:
        req["Range"] = f"bytes={have}-"
        if tag_file.is_file():
            req["If-Range"] = tag_file.read_text().strip()
        report.resumed[info.id] = have
    path = f"/api/trials/{info.id}/log"
    try:
        with c.stream("GET", path, headers=req) as r:
            if r.status_code == 416:  # the part is already whole (or longer: start over)
                have = have if have == info.bytes else 0
                if not have:
                    part.unlink(missing_ok=True)
                    return _pull_one(c, info, dest, report, on_bytes)
            elif r.status_code == 200:
                have = 0  # a full body: the server ignored the range, or the file changed
            elif r.status_code != 206:
                raise PullError(f"{path} answered {r.status_code}")
            if r.status_code in (200, 206):
                if r.headers.get("etag"):
                    tag_file.write_text(r.headers["etag"])
                with open(part, "ab" if have else "wb") as f:
                    for chunk in r.iter_bytes(CHUNK):
                        f.write(chunk)
                        have += len(chunk)
                        report.bytes += len(chunk)
                        if on_bytes is not None:
                            on_bytes(info.id, have, info.bytes)
    except httpx.HTTPError as exc:
        raise PullError(f"{path}: {exc} ({have} of {info.bytes} bytes here; run again)") from exc
    if have != info.bytes or not is_complete(part):
        raise PullError(f"{path}: {have} of {info.bytes} bytes, not a complete MCAP; run again")
    part.replace(dest)
    tag_file.unlink(missing_ok=True)
