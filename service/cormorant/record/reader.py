"""Reading Cormorant MCAP files, including the truncated file a killed recorder leaves.

A file that was closed properly has a summary and any ``mcap`` reader works. A file whose writer
was killed has no summary and ends inside a record: ``mcap.reader.make_reader`` (the seeking
reader) needs the footer and fails on it, while ``mcap.stream_reader.StreamReader`` reads record by
record from the start and only fails at the torn end. :func:`iter_messages` therefore reads with
``StreamReader`` and stops quietly at the first incomplete record, so every complete chunk is read.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


class LogReadError(ValueError):
    """A file that is not a readable MCAP log; the message says why in one line."""


@dataclass
class LoggedMessage:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    encoding: str
    schema_name: str
    schema: Schema | None = None


@dataclass
class ReadStatus:
    """Filled while iterating: was the file complete, and its metadata."""

    complete: bool = False
    truncated: bool = False
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


def iter_messages(
    path: Path | str,
    status: ReadStatus | None = None,
    on_bytes: Callable[[int], None] | None = None,
) -> Iterator[LoggedMessage]:
    """Every message of ``path`` in file order (= the order the recorder received them);
    ``on_bytes(offset)`` hears how far into the file the reader is (for a progress bar)."""
    st = status if status is not None else ReadStatus()
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise LogReadError(f"cannot open {path}: {exc.strerror or exc}") from exc
    with fh:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        reader = StreamReader(fh)
        records = reader.records
        first = True
        while True:
            try:
                rec = next(records)
            except StopIteration:
                break
            except Exception as exc:  # EndOfFile, struct, zstd/lz4 errors on a torn record
                if first:
                    raise LogReadError(f"{path} is not an MCAP file: {_why(exc)}") from exc
                st.truncated = True  # the torn end of a killed recorder's file
                break
            first = False
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Metadata):
                st.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Footer):
                st.complete = True
            elif isinstance(rec, Message):
                if on_bytes is not None:
                    on_bytes(fh.tell())
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                sc = schemas.get(ch.schema_id)
                yield LoggedMessage(
                    topic=ch.topic,
                    log_time_ns=rec.log_time,
                    publish_time_ns=rec.publish_time,
                    sequence=rec.sequence,
                    data=rec.data,
                    encoding=ch.message_encoding,
                    schema_name=sc.name if sc else "",
                    schema=sc,
                )


class ProtobufDecoder:
    """Decodes the protobuf messages of one file with the schemas the file carries (the
    ``foxglove.*`` channels); one per file, since schema ids are a file's own."""

    def __init__(self) -> None:
        from mcap_protobuf.decoder import DecoderFactory

        self._factory = DecoderFactory()
        self._decoders: dict[int, Callable[[bytes], Any] | None] = {}

    def decoder_for(self, m: LoggedMessage) -> Callable[[bytes], Any] | None:
        if m.schema is None:
            return None
        if m.schema.id not in self._decoders:
            self._decoders[m.schema.id] = self._factory.decoder_for(m.encoding, m.schema)
        return self._decoders[m.schema.id]

    def __call__(self, m: LoggedMessage) -> Any:
        dec = self.decoder_for(m)
        if dec is None:
            raise LogReadError(f"no protobuf schema for {m.topic}")
        return dec(m.data)


MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_complete(path: Path | str) -> bool:
    """True when the file ends with MCAP's closing magic (its writer finished it)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            if f.tell() < 2 * len(MCAP_MAGIC):
                return False
            f.seek(-len(MCAP_MAGIC), 2)
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


def _why(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def count_messages(path: Path | str) -> tuple[Counter[str], ReadStatus]:
    """Messages per topic, and whether the file was complete."""
    st = ReadStatus()
    counts: Counter[str] = Counter(m.topic for m in iter_messages(path, st))
    return counts, st
