"""``ChunkWriter``: an MCAP file from messages encoded in bulk, chunk by chunk.

The ``mcap`` package's ``Writer`` builds every message as a record object and writes its fields
one ``struct.pack`` at a time: for a recording's three small messages per control period that
cost more than the encoding itself. Here a chunk's messages arrive together, already encoded,
and each becomes its record with one ``struct.pack`` of its header; the records around them
(header, schemas, channels, chunk, indexes, statistics, summary, footer) are the ``mcap``
package's own record types, written by its ``RecordBuilder``, and laid out as its ``Writer``
lays them out (``tests/test_recording_file.py`` checks byte for byte that both give the same
file for the same messages). Compression is zstd at a fast level (``ZSTD_LEVEL``).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from typing import IO

import numpy as np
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
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

Array = np.ndarray

ZSTD_LEVEL = 1
"""zstd's fastest regular level: compressing a chunk at the default level 3 took as long as
encoding its messages, for files about 10 % smaller."""
_MESSAGE = struct.Struct("<BQHIQQ")
"""A Message record's header: opcode, record length, channel id, sequence, log and publish
time (ns); the data follows."""
_INDEX = struct.Struct("<BQHI")
"""A MessageIndex record's header: opcode, record length, channel id, entries' byte length."""


class ChunkWriter:
    """Writes an MCAP file to ``stream``: :meth:`start` with the schemas and channels, then
    in time order :meth:`message` and :meth:`records` into the open chunk and
    :meth:`end_chunk` to write it, and :meth:`finish` once.
    ``compression`` is ``"zstd"`` or ``""`` (none)."""

    def __init__(self, stream: IO[bytes], compression: str = "zstd") -> None:
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"compression: 'zstd', 'lz4' or '' (none), not {compression!r}")
        self._stream = stream
        self._compression = compression
        if compression == "lz4":
            import lz4.frame
            self._compress = lz4.frame.compress
        elif compression:
            self._compress = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
        else:
            self._compress = None
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._pending = b""  # schema and channel records: the first chunk starts with them
        self._parts: list[bytes | memoryview] = []
        self._at: list[Array] = []
        self._channel_of: list[Array] = []
        self._time_of: list[Array] = []
        self._size = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._messages = 0
        self._start_time = self._end_time = 0
        self._seq = 0

    def start(self, profile: str, library: str,
              topics: Sequence[tuple[str, str, str, bytes]]) -> dict[str, int]:
        """The header, then per ``(topic, message encoding, schema name, schema JSON)`` a
        schema of encoding ``jsonschema`` and a channel; returns topic -> channel id."""
        self._stream.write(MCAP0_MAGIC)
        builder = RecordBuilder()
        Header(profile, library).write(builder)
        self._stream.write(builder.end())
        ids: dict[str, int] = {}
        for topic, encoding, name, data in topics:  # as mcap's Writer: schema, its channel
            schema = Schema(id=len(self._schemas) + 1, data=data, encoding="jsonschema",
                            name=name)
            channel = Channel(id=len(self._channels) + 1, topic=topic,
                              message_encoding=encoding, schema_id=schema.id, metadata={})
            schema.write(builder)
            channel.write(builder)
            self._schemas.append(schema)
            self._channels.append(channel)
            ids[topic] = channel.id
        self._pending = builder.end()
        return ids

    @property
    def sequence(self) -> int:
        """The sequence number of the next message (the file's count so far)."""
        return self._seq

    def message(self, channel: int, time: int, data: bytes) -> None:
        """One message (log time ``time`` ns, also its publish time) into the open chunk."""
        record = _MESSAGE.pack(5, 22 + len(data), channel, self._seq, time, time) + data
        self.records(record, np.zeros(1, dtype=np.int64), np.array([channel]),
                     np.array([time]))

    def records(self, body: bytes | memoryview, at: Array, channels: Array, times: Array
                ) -> None:
        """Message records already made (``assemble``): their bytes, each one's offset in
        them, channel id and log time (ns); their sequence numbers must continue the file's
        count (``sequence``). Into the open chunk."""
        if not len(at):
            return
        self._parts.append(body)
        self._at.append(at + self._size)
        self._channel_of.append(np.asarray(channels, dtype=np.int64))
        self._time_of.append(np.asarray(times, dtype=np.int64))
        self._size += len(body)
        self._seq += len(at)

    def end_chunk(self) -> None:
        """Write the open chunk (if it holds a message) and its message indexes."""
        if not self._parts:
            return
        body = b"".join([self._pending, *self._parts])
        base = len(self._pending)
        at = np.concatenate(self._at) + base
        channels, times = np.concatenate(self._channel_of), np.concatenate(self._time_of)
        self._pending, self._parts, self._at, self._size = b"", [], [], 0
        self._channel_of, self._time_of = [], []
        start, end = int(times.min()), int(times.max())
        data = self._compress(body) if self._compress is not None else body
        builder = RecordBuilder()
        Chunk(compression=self._compression, data=data, message_start_time=start,
              message_end_time=end, uncompressed_crc=zlib.crc32(body),
              uncompressed_size=len(body)).write(builder)
        record = builder.end()
        chunk_offset = self._stream.tell()
        self._stream.write(record)
        offsets, indexes, length = {}, [], 0
        ids, first = np.unique(channels, return_index=True)
        for ch in ids[np.argsort(first)].tolist():  # in the order of their first message
            mine = channels == ch
            entries = np.column_stack([times[mine], at[mine]]).astype("<u8").tobytes()
            offsets[ch] = chunk_offset + len(record) + length
            index = _INDEX.pack(Opcode.MESSAGE_INDEX, 6 + len(entries), ch, len(entries))
            indexes += (index, entries)
            length += len(index) + len(entries)
            self._counts[ch] = self._counts.get(ch, 0) + len(entries) // 16
        self._stream.write(b"".join(indexes))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=len(record), message_index_offsets=offsets,
            message_index_length=length, compression=self._compression,
            compressed_size=len(data), uncompressed_size=len(body)))
        self._start_time = start if self._messages == 0 else min(self._start_time, start)
        self._end_time = max(self._end_time, end)
        self._messages += len(at)

    def finish(self) -> None:
        """The open chunk, then the data end, the summary (schemas, channels, statistics,
        chunk indexes, and the empty attachment and metadata index groups), the summary
        offsets and the footer."""
        self.end_chunk()
        builder = RecordBuilder()
        DataEnd(0).write(builder)
        self._stream.write(builder.end())
        summary_start = self._stream.tell()
        groups: list[tuple[Opcode, list]] = [
            (Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [Statistics(
                attachment_count=0, channel_count=len(self._channels),
                channel_message_counts=self._counts, chunk_count=len(self._chunk_indexes),
                message_count=self._messages, message_end_time=self._end_time,
                message_start_time=self._start_time, metadata_count=0,
                schema_count=len(self._schemas))]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes), (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, [])]
        offsets = []
        for opcode, records in groups:
            group_start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=builder.count - group_start))
        offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start),
                         zlib.crc32(summary))
        self._stream.write(summary)
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(builder)
        self._stream.write(builder.end())
        self._stream.write(MCAP0_MAGIC)
