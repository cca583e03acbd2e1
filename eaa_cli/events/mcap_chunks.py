"""An MCAP writer for many small messages: the bytes of ``mcap.writer.Writer``, a cheaper message.

The event log writes tens of thousands of small JSON messages per run, and ``mcap``'s writer
spends about 4 µs of Python on each (a ``Message`` record object, a record builder that seeks
back to patch the length, the statistics and the index). :class:`ChunkWriter` writes the same
file, byte for byte, for the subset of the format the log uses (zstd chunks, schemas and channels
inside the chunks and repeated in the summary, message/chunk/metadata indexes, statistics, summary
offsets, summary CRC; no attachments, no data-section CRC), with one ``struct.pack`` per message.
Every record other than a message is still built by ``mcap.records``; the tests check the bytes
against ``mcap.writer.Writer`` for random sequences of calls.

Reads nothing; writes to the stream it is given.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import LIBRARY_IDENTIFIER

__all__ = ["ChunkWriter"]

MAGIC = b"\x89MCAP0\r\n"
_SummaryRecord = Schema | Channel | Statistics | ChunkIndex | MetadataIndex
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, two times
_MESSAGE_FIXED = 2 + 4 + 8 + 8  # the record's bytes before the data


def _record(record: Header | Metadata | Schema | Channel | Chunk | DataEnd) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    out: bytes = builder.end()
    return out


def _message_index(channel_id: int, flat: list[int]) -> bytes:
    """A message index record (``MessageIndex.write``'s bytes) from ``[log_time, offset, ...]``."""
    n = len(flat)
    return struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, channel_id, 8 * n, *flat)


class ChunkWriter:
    """Write an MCAP file of zstd chunks to ``stream``, as ``mcap.writer.Writer(stream,
    chunk_size=chunk_size, compression=ZSTD)`` with its other defaults would.

    Call :meth:`start` first and :meth:`finish` last (it does not close ``stream``). A chunk is
    closed when its uncompressed size exceeds ``chunk_size``, and at :meth:`flush`.
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1024 * 1024) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._chunk = bytearray()  # the open chunk's uncompressed records
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_index: dict[int, list[int]] = {}  # channel -> [log_time, offset, ...]
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._n_messages = 0
        self._channel_counts: dict[int, int] = {}  # channel -> messages, in order of first message
        self._start_time = 0
        self._end_time = 0
        self._n_metadata = 0

    # --- records outside the chunks

    def start(self, *, profile: str = "", library: str = LIBRARY_IDENTIFIER) -> None:
        """Write the magic and the header record."""
        self._stream.write(MAGIC)
        self._stream.write(_record(Header(profile, library)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (outside any chunk) and index it."""
        offset = self._stream.tell()
        record = _record(Metadata(name=name, metadata=data))
        self._stream.write(record)
        self._n_metadata += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    # --- records inside the chunks

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema (written into the open chunk); returns its id, 1, 2, ..."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._chunk += _record(schema)
        self._maybe_finish_chunk()
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """Add a channel (written into the open chunk); returns its id, 1, 2, ..."""
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=metadata,
        )
        self._channels.append(channel)
        self._chunk += _record(channel)
        self._maybe_finish_chunk()
        return channel.id

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        """Append one message record to the open chunk."""
        if self._n_messages == 0:
            self._start_time = log_time
        elif log_time < self._start_time:
            self._start_time = log_time
        if log_time > self._end_time:
            self._end_time = log_time
        self._n_messages += 1
        self._channel_counts[channel_id] = self._channel_counts.get(channel_id, 0) + 1
        if self._chunk_messages == 0:
            self._chunk_start = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        chunk = self._chunk
        index = self._chunk_index.get(channel_id)
        if index is None:
            index = self._chunk_index[channel_id] = []
        index += (log_time, len(chunk))
        self._chunk_messages += 1
        chunk += _MESSAGE_HEAD.pack(
            Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, publish_time
        )
        chunk += data
        if len(chunk) > self._chunk_size:
            self._finish_chunk()

    # --- chunks, and the end of the file

    def flush(self) -> None:
        """Close the open chunk (if it has a message) and flush ``stream`` (no fsync)."""
        self._finish_chunk()
        self._stream.flush()

    def _maybe_finish_chunk(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        data = bytes(self._chunk)
        compressed = zstandard.compress(data)
        chunk = Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=self._chunk_start,
            message_end_time=self._chunk_end,
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        )
        stream = self._stream
        chunk_offset = stream.tell()
        record = _record(chunk)
        stream.write(record)
        index_start = stream.tell()
        offsets: dict[int, int] = {}
        indexes = bytearray()
        for channel_id, records in self._chunk_index.items():
            offsets[channel_id] = index_start + len(indexes)
            indexes += _message_index(channel_id, records)
        stream.write(indexes)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                chunk_start_offset=chunk_offset,
                chunk_length=len(record),
                message_index_offsets=offsets,
                message_index_length=len(indexes),
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._chunk_index = {}

    def finish(self) -> None:
        """Close the open chunk and write the data end, the summary, the footer and the magic."""
        self._finish_chunk()
        stream = self._stream
        stream.write(_record(DataEnd(0)))
        summary_start = stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: Sequence[_SummaryRecord]) -> None:
            start = summary.count
            for r in records:
                r.write(summary)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + start,
                    group_length=summary.count - start,
                )
            )

        statistics = Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=dict(self._channel_counts),  # in order of first message
            chunk_count=len(self._chunk_indexes),
            message_count=self._n_messages,
            metadata_count=self._n_metadata,
            message_start_time=self._start_time,
            message_end_time=self._end_time,
            schema_count=len(self._schemas),
        )
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])  # none, but the group's offset is written
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(data)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start), crc
        )
        stream.write(data)
        footer = RecordBuilder()
        Footer(
            summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc
        ).write(footer)
        stream.write(footer.end())
        stream.write(MAGIC)
