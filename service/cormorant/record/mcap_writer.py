"""One MCAP file of bus traffic, written so that Foxglove opens it and a crash loses little.

What goes on which channel is :mod:`cormorant.record.channels`'s job; this module writes it:

- attachments (calibration, statecharts, configuration) and metadata records at the head of the
  file, so a file cut short still carries its context (:mod:`cormorant.record.context`);
- ``log_time`` = when the recorder received the message (ns), ``publish_time`` = the message's
  own ``stamp`` (ns) when it has one, else the log time.

Chunks are closed at ``chunk_size_bytes`` and at the latest ``chunk_max_s`` after they were opened,
then flushed to the OS: a recorder killed with SIGKILL leaves a file without a summary whose
complete chunks the streaming reader reads and :func:`cormorant.record.recover.recover` turns
into a complete file. When the disk fills up, :meth:`McapLog.seal` cuts the file back to the end
of its last flushed chunk and closes it there with a footer (no summary): a valid MCAP of
everything up to that chunk, which every ``mcap`` reader reads in full.
"""

from __future__ import annotations

import logging
import os
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer
from mcap.writer import CompressionType, Writer

from cormorant.foxglove.view import FoxgloveView
from cormorant.record.channels import Record, SchemaDef, Translator, to_ns
from cormorant.record.reader import MCAP_MAGIC

log = logging.getLogger("cormorant.record")

PROFILE = "cormorant"
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    data: bytes


class LogWriteError(OSError):
    """The file could not be written (a full disk, an I/O error); the log is no longer usable
    except through :meth:`McapLog.seal`."""


class McapLog:
    """Writes bus samples into one MCAP file; not thread-safe (one writer thread owns it)."""

    def __init__(
        self,
        path: Path | str,
        *,
        jpeg_quality: int = 80,
        compression: str = "zstd",
        chunk_size_bytes: int = 768 * 1024,
        chunk_max_s: float = 1.0,
        metadata: dict[str, str] | None = None,
        extra_metadata: dict[str, dict[str, str]] | None = None,
        attachments: list[Attachment] | None = None,
        view: FoxgloveView | None = None,
        created_s: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.chunk_max_s = chunk_max_s
        self.translator = Translator(jpeg_quality, view)
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(
            self._fh, chunk_size=chunk_size_bytes, compression=_COMPRESSION[compression]
        )
        self._schemas: dict[SchemaDef, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: Counter[str] = Counter()
        self._dirty_since: float | None = None
        self._closed = False
        self.failed: OSError | None = None
        #: end of the last chunk known to be on disk (a record boundary)
        self.good_offset = 0
        try:
            self._writer.start(profile=PROFILE, library="cormorant")
            if metadata:
                self._writer.add_metadata("cormorant", {k: str(v) for k, v in metadata.items()})
            for name, data in (extra_metadata or {}).items():
                self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})
            ns = to_ns(created_s if created_s is not None else time.time())
            for a in attachments or ():
                self._writer.add_attachment(ns, ns, a.name, a.media_type, a.data)
            self.flush()
        except OSError as exc:
            self._fail(exc)

    @property
    def errors(self) -> Counter[str]:
        return self.translator.errors

    # -- channels -----------------------------------------------------------------------------
    def _schema_id(self, sd: SchemaDef | None) -> int:
        if sd is None:
            return 0
        sid = self._schemas.get(sd)
        if sid is None:
            sid = self._writer.register_schema(name=sd.name, encoding=sd.encoding, data=sd.data)
            self._schemas[sd] = sid
        return sid

    def _channel_id(self, rec: Record) -> int:
        cid = self._channels.get(rec.topic)
        if cid is None:
            cid = self._writer.register_channel(
                topic=rec.topic,
                message_encoding=rec.encoding,
                schema_id=self._schema_id(rec.schema),
            )
            self._channels[rec.topic] = cid
        return cid

    # -- writing ------------------------------------------------------------------------------
    def _fail(self, exc: OSError) -> None:
        self.failed = exc
        raise LogWriteError(exc.errno, f"cannot write {self.path}: {exc.strerror or exc}") from exc

    def _add(self, records: list[Record]) -> None:
        if self.failed is not None:
            raise LogWriteError(self.failed.errno, f"{self.path} is no longer writable")
        try:
            for rec in records:
                self._writer.add_message(
                    channel_id=self._channel_id(rec),
                    log_time=rec.log_ns,
                    data=rec.data,
                    publish_time=rec.pub_ns,
                    sequence=rec.seq,
                )
                self.counts[rec.topic] += 1
            if self._fh.tell() != self.good_offset:  # the writer closed a chunk: on disk now
                self._fh.flush()
                self.good_offset = self._fh.tell()
        except OSError as exc:
            self._fail(exc)
        if records and self._dirty_since is None:
            self._dirty_since = time.monotonic()

    def begin(self, dock: str, log_time_s: float) -> None:
        """Write what the log's Foxglove view starts with (calibration, frames, scene)."""
        self._add(self.translator.begin(dock, log_time_s))

    def write(self, key: str, payload: bytes, log_time_s: float) -> None:
        """Write one bus sample received at ``log_time_s``; bad payloads are counted, not raised.
        Raises :class:`LogWriteError` when the file cannot be written."""
        self._add(self.translator.sample(key, payload, log_time_s))

    def write_alive(self, dock: str, driver: str, alive: bool, log_time_s: float) -> None:
        self._add([self.translator.alive(dock, driver, alive, log_time_s)])

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        try:
            self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})
        except OSError as exc:
            self._fail(exc)

    def maybe_flush(self) -> None:
        """Close the open chunk when it has been open ``chunk_max_s`` (bounds loss on a crash)."""
        if self._dirty_since is not None and time.monotonic() - self._dirty_since >= (
            self.chunk_max_s
        ):
            self.flush()

    def flush(self) -> None:
        if self.failed is not None:
            raise LogWriteError(self.failed.errno, f"{self.path} is no longer writable")
        try:
            self._writer.flush()
            self.good_offset = self._fh.tell()
        except OSError as exc:
            self._fail(exc)
        self._dirty_since = None

    @property
    def bytes_written(self) -> int:
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def close(self) -> None:
        """Write the summary (indexes, statistics) and close the file."""
        if self._closed:
            return
        if self.failed is not None:
            self.seal()
            return
        self._closed = True
        try:
            self._writer.finish()
        except OSError as exc:
            self._closed = False
            self.failed = exc
            self.seal()
            raise LogWriteError(exc.errno, f"cannot finish {self.path}: {exc}") from exc
        finally:
            if self._closed:
                self._fh.close()

    def seal(self) -> int:
        """After a failed write: cut the file at the end of its last flushed chunk and end it
        there with a data-end record and a footer without summary, which makes it a valid MCAP
        of everything up to that chunk. Returns the bytes kept."""
        if self._closed:
            return self.good_offset
        self._closed = True
        try:
            self._fh.close()  # its buffer cannot be written; the raw file is closed regardless
        except OSError:
            pass
        tail = RecordBuilder()
        DataEnd(data_section_crc=0).write(tail)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(tail)
        data = tail.end() + MCAP_MAGIC
        fd = os.open(self.path, os.O_WRONLY)
        try:
            os.ftruncate(fd, self.good_offset)
            os.pwrite(fd, data, self.good_offset)
            os.fsync(fd)
        finally:
            os.close(fd)
        log.warning("%s sealed at %d bytes after a write failure", self.path, self.good_offset)
        return self.good_offset + len(data)
