"""A complete MCAP file from an incomplete one: what ``mcap recover`` does, in Python.

Two cases leave a trial file without its summary: the recorder was killed (SIGKILL, power cut)
and the file ends inside a record, or the trial is still being recorded and its end has not been
written yet. :func:`recover` reads such a file from the start with the streaming reader, stops
at the first record that is not complete, and writes every schema, channel, message, attachment
and metadata record it read into a new file with a summary (chunk indexes, statistics), which
every ``mcap`` reader, seeking or not, reads in full.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from cormorant.record.reader import LogReadError

log = logging.getLogger("cormorant.record")


@dataclass
class Recovered:
    messages: int = 0
    attachments: int = 0
    metadata: int = 0
    #: the source ended inside a record (what a killed writer leaves)
    truncated: bool = False
    #: the source already had its footer
    complete: bool = False


def recover_stream(src: IO[bytes], dst: IO[bytes], chunk_size: int = 768 * 1024) -> Recovered:
    """Copy every complete record of ``src`` into ``dst`` as a complete MCAP file."""
    out = Recovered()
    writer = Writer(dst, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    started = False
    records = StreamReader(src).records
    while True:
        try:
            rec = next(records)
        except StopIteration:
            break
        except Exception as exc:  # EndOfFile, struct, zstd/lz4 errors at a torn end
            if not started:
                raise LogReadError(f"not an MCAP file: {exc}") from exc
            out.truncated = True
            break
        if isinstance(rec, Header):
            writer.start(profile=rec.profile, library=rec.library or "cormorant")
            started = True
            continue
        if not started:
            writer.start(profile="", library="cormorant")
            started = True
        if isinstance(rec, Schema):
            if rec.id not in schema_ids:
                schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in channel_ids:
                channel_ids[rec.id] = writer.register_channel(
                    rec.topic,
                    rec.message_encoding,
                    schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata),
                )
        elif isinstance(rec, Message):
            cid = channel_ids.get(rec.channel_id)
            if cid is None:
                continue  # a message whose channel was lost cannot be named
            writer.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
            out.messages += 1
        elif isinstance(rec, Attachment):
            writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
            out.attachments += 1
        elif isinstance(rec, Metadata):
            writer.add_metadata(rec.name, dict(rec.metadata))
            out.metadata += 1
        elif isinstance(rec, Footer):
            out.complete = True
            break
    if not started:
        raise LogReadError("not an MCAP file: empty")
    writer.finish()
    return out


def recover(src: Path | str, dst: Path | str) -> Recovered:
    """:func:`recover_stream` from file ``src`` to a new file ``dst`` (fsynced)."""
    with open(src, "rb") as fi, open(dst, "wb") as fo:
        got = recover_stream(fi, fo)
        fo.flush()
        os.fsync(fo.fileno())
    return got


def recover_in_place(path: Path | str) -> Recovered:
    """Replace ``path`` by its recovered copy (written beside it, then renamed over it, so a
    crash during recovery leaves the original)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".recovering")
    try:
        got = recover(p, tmp)
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)
    log.info("%s recovered: %d messages%s", p, got.messages, " (torn end)" if got.truncated else "")
    return got
