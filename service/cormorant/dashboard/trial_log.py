"""A trial's MCAP file as a download, complete even while the trial is still being recorded.

A finished trial's file is served as it is (HTTP Range requests resume a download). A file
without its end, the trial being recorded (or one a killed recorder left before the next
recorder recovered it), is read up to its last complete chunk and served as a new, complete copy
with a summary (:func:`cormorant.record.recover.recover`): every MCAP reader opens it, and it
holds everything recorded up to about ``record.chunk_max_s`` before the request. The copy lives
in a temporary file removed once it has been sent.

A trial with bookmarks is served as its copy with them written in
(:func:`cormorant.record.notes.copy_with_bookmarks`): made once per version of the file and of
its bookmarks and kept in ``cache``, so a download resumed with Range gets the same bytes.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from fastapi.responses import FileResponse
from starlette.background import BackgroundTask

from cormorant.record.index import Bookmark
from cormorant.record.notes import copy_with_bookmarks, write_with_bookmarks
from cormorant.record.reader import is_complete
from cormorant.record.recover import recover

MEDIA_TYPE = "application/x-mcap"


def trial_log_response(
    path: Path,
    trial_id: str,
    bookmarks: Sequence[Bookmark] = (),
    cache: Path | None = None,
) -> FileResponse:
    headers = {"Cache-Control": "no-store"}
    if is_complete(path):
        if bookmarks and cache is not None:
            headers["X-Cormorant-Bookmarks"] = str(len(bookmarks))
            path = copy_with_bookmarks(path, trial_id, bookmarks, cache)
        return FileResponse(
            path, media_type=MEDIA_TYPE, filename=f"{trial_id}.mcap", headers=headers
        )
    fd, tmp = tempfile.mkstemp(prefix=f"{trial_id}-", suffix=".mcap")
    os.close(fd)
    try:
        recover(path, tmp)
        if bookmarks:
            headers["X-Cormorant-Bookmarks"] = str(len(bookmarks))
            marked = Path(tmp).with_suffix(".bookmarks.mcap")
            write_with_bookmarks(Path(tmp), marked, bookmarks)
            os.replace(marked, tmp)
    except BaseException:
        os.unlink(tmp)
        raise
    headers["X-Cormorant-Partial"] = "recording"  # a copy of the file so far, not the file
    return FileResponse(
        tmp,
        media_type=MEDIA_TYPE,
        filename=f"{trial_id}-partial.mcap",
        headers=headers,
        background=BackgroundTask(os.unlink, tmp),
    )
