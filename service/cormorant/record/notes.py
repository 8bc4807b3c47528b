"""A trial's MCAP file with its operators' bookmarks and notes written in, as a new copy.

A finished trial file is never rewritten: bookmarks live in the trial index
(:meth:`cormorant.record.index.TrialIndex.add_bookmark`). A download of a trial that has some is
this copy instead: the original's header and data section byte for byte, then one metadata
record ``cormorant.bookmarks`` (its own data section grows by that record), then the original's
summary with that record indexed and counted. Nothing is decompressed or re-chunked, so making
the copy costs one sequential file copy, and every offset of the original's chunk indexes still
holds. Any MCAP reader (Foxglove's "Metadata" panel, ``mcap info``, ``make_reader``) shows it.

The metadata record holds one entry per bookmark, keyed ``<id> t=<seconds>`` with the value
``<author>: <note>``, and ``json`` with the whole list (``id``, ``t``, ``note``, ``author``,
``created``), for programs.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import DataEnd, Footer, Metadata, MetadataIndex, SummaryOffset
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from cormorant.record.index import Bookmark
from cormorant.record.reader import MCAP_MAGIC, LogReadError

METADATA_NAME = "cormorant.bookmarks"
#: opcode + length + data_section_crc
_DATA_END_SIZE = 1 + 8 + 4
#: opcode + length + summary_start + summary_offset_start + summary_crc
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
#: copies kept in the cache folder (the newest; older ones are removed when one is made)
CACHE_COPIES = 4


def bookmarks_metadata(bookmarks: Sequence[Bookmark]) -> dict[str, str]:
    """The ``cormorant.bookmarks`` metadata of a list of bookmarks."""
    out = {f"{b.id:04d} t={b.t:.3f}": f"{b.author}: {b.note}" for b in bookmarks}
    out["json"] = json.dumps([b.model_dump() for b in bookmarks], sort_keys=True)
    return out


def _summary_and_footer(path: Path) -> tuple[Summary, Footer]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        f.seek(-(_FOOTER_SIZE + len(MCAP_MAGIC)), os.SEEK_END)
        footer = next(StreamReader(f, skip_magic=True).records)
    if summary is None or not isinstance(footer, Footer) or footer.summary_start == 0:
        raise LogReadError(f"{path.name} has no summary (recover it first)")
    return summary, footer


def write_with_bookmarks(src: Path, dst: Path, bookmarks: Sequence[Bookmark]) -> None:
    """``src`` (a complete MCAP file with a summary) copied to ``dst`` with the bookmarks."""
    summary, footer = _summary_and_footer(src)
    data_end = footer.summary_start - _DATA_END_SIZE
    with open(src, "rb") as fi:
        fi.seek(data_end)
        if fi.read(1) != bytes([Opcode.DATA_END]):
            raise LogReadError(f"{src.name}: no data-end record before the summary")
    meta = RecordBuilder()
    Metadata(name=METADATA_NAME, metadata=bookmarks_metadata(bookmarks)).write(meta)
    meta_bytes = meta.end()
    end = RecordBuilder()
    DataEnd(data_section_crc=0).write(end)
    end_bytes = end.end()
    summary_start = data_end + len(meta_bytes) + len(end_bytes)
    summ = RecordBuilder()  # the summary section, written at summary_start
    groups: list[tuple[int, int, int]] = []  # opcode, start, length

    def group(opcode: int, records: Sequence[Any]) -> None:
        if records:
            start = summ.count
            for r in records:
                r.write(summ)
            groups.append((opcode, summary_start + start, summ.count - start))

    stats = summary.statistics
    if stats is not None:
        stats.metadata_count += 1
    group(Opcode.SCHEMA, list(summary.schemas.values()))
    group(Opcode.CHANNEL, list(summary.channels.values()))
    group(Opcode.STATISTICS, [stats] if stats is not None else [])
    group(Opcode.CHUNK_INDEX, summary.chunk_indexes)
    group(Opcode.ATTACHMENT_INDEX, summary.attachment_indexes)
    indexes = [*summary.metadata_indexes, MetadataIndex(data_end, len(meta_bytes), METADATA_NAME)]
    group(Opcode.METADATA_INDEX, indexes)
    offsets_start = summary_start + summ.count
    for opcode, start, length in groups:
        SummaryOffset(group_opcode=opcode, group_start=start, group_length=length).write(summ)
    Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=0).write(
        summ
    )
    tmp = dst.with_name(dst.name + ".writing")
    try:
        with open(src, "rb") as fi, open(tmp, "wb") as fo:
            left = data_end
            while left > 0:
                block = fi.read(min(left, 1 << 20))
                if not block:
                    raise LogReadError(f"{src.name} ended early")
                fo.write(block)
                left -= len(block)
            fo.write(meta_bytes)
            fo.write(end_bytes)
            fo.write(summ.end())
            fo.write(MCAP_MAGIC)
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)


def copy_with_bookmarks(
    src: Path, trial_id: str, bookmarks: Sequence[Bookmark], cache: Path
) -> Path:
    """The copy of ``src`` with ``bookmarks`` in ``cache``, made once per version of the file
    and of its bookmarks (so a download resumed with Range gets the same bytes)."""
    st = src.stat()
    key = json.dumps([st.st_size, st.st_mtime_ns, [b.model_dump() for b in bookmarks]])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    cache.mkdir(parents=True, exist_ok=True)
    dst = cache / f"{trial_id}-{digest}.mcap"
    if not dst.is_file():
        write_with_bookmarks(src, dst, bookmarks)
        for old in cache.glob(f"{trial_id}-*.mcap"):
            if old != dst:
                old.unlink(missing_ok=True)
        copies = sorted(cache.glob("*.mcap"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in copies[CACHE_COPIES:]:
            old.unlink(missing_ok=True)
    return dst


def remove_copies(cache: Path) -> None:
    """Forget every cached copy (the folder is the dashboard's, never a trial's file)."""
    shutil.rmtree(cache, ignore_errors=True)
