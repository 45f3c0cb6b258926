# Copyright 2026 sma_nodes developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""An MCAP writer whose output is, byte for byte, what ``mcap.writer.Writer`` writes (zstd
chunks, message indexes, statistics, summary and summary offsets, CRCs; tested on random
sequences of calls), for the calls a bag makes: ``start``, ``register_schema``,
``register_channel``, ``add_message``, ``add_metadata``, ``finish``.

Why not the ``mcap`` library itself: its ``add_message`` builds a record object and writes it
field by field (~3 us a message), and finishing a chunk writes its message index one entry at
a time - 2-2.6 ms for a 64 KiB chunk of ~1,500 messages, every ~0.2 s at 1 kHz. In a composed
real-time rig that is a 2.5 ms hold of the one GIL the controller's answers wait on (measured:
the periodic unanswered samples). Here a message is one ``struct`` pack into the chunk and two
array appends, and a chunk's indexes are one ``tobytes`` per channel. Every other record is
the library's own (``mcap.records``), written by its ``RecordBuilder``."""

from __future__ import annotations

import struct
import sys
import zlib
from array import array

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

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log and publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_INDEX = struct.Struct("<BQHI")  # opcode, length, channel, entries' bytes
_LITTLE = sys.byteorder == "little"


class LeanWriter:
    """Writes MCAP to ``stream`` (``write`` and ``tell``) in zstd chunks of about
    ``chunk_size`` bytes, as ``mcap.writer.Writer(stream, chunk_size)`` does."""

    def __init__(self, stream, chunk_size: int = 1024 * 1024) -> None:
        self.stream = stream
        self.chunk_size = chunk_size
        self.builder = RecordBuilder()  # records outside chunks, flushed to the stream
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata_indexes: list[MetadataIndex] = []
        self.chunk_indexes: list[ChunkIndex] = []
        self.channel_counts: dict[int, int] = {}
        self.message_count = self.metadata_count = self.chunk_count = 0
        self.message_start = self.message_end = 0
        self.chunk = bytearray()
        self.index: dict[int, array] = {}  # per channel in the chunk: time, offset, ...
        self.chunk_messages = self.chunk_start = self.chunk_end = 0
        # ``zstandard.compress`` (what the library calls) with its context kept: a new one
        # per chunk was 0.6 of the 1 ms a chunk took to compress
        self.compressor = zstandard.ZstdCompressor(level=3)
        self.broken: OSError | None = None  # a write failed: the file ends there

    # -- records outside the chunks

    def _write(self, data: bytes) -> None:
        """Every byte goes through here. After a failed write (disk full) the file is torn
        where it failed, and every later call raises the same error: nothing is written
        after a torn record (``sma-rig bag recover`` rebuilds what was written)."""
        if self.broken is not None:
            raise self.broken
        try:
            self.stream.write(data)
        except OSError as error:
            self.broken = error
            raise

    def _flush(self) -> None:
        self._write(self.builder.end())

    def start(self, profile: str = "", library: str = "") -> None:
        self._write(MAGIC)
        Header(profile, library).write(self.builder)
        self._flush()

    def _add_to_chunk(self, record) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self.chunk += builder.end()
        if len(self.chunk) > self.chunk_size:
            self._finish_chunk()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self.schemas) + 1, data=data, encoding=encoding, name=name)
        self.schemas[schema.id] = schema
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        channel = Channel(id=len(self.channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self.channels[channel.id] = channel
        self._add_to_chunk(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._flush()
        offset = self.stream.tell()
        self.metadata_count += 1
        Metadata(name=name, metadata=data).write(self.builder)
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=self.builder.count,
                                                   name=name))
        self._flush()

    # -- messages

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        if self.broken is not None:
            raise self.broken
        if self.message_count == 0 or log_time < self.message_start:
            self.message_start = log_time
        if log_time > self.message_end:
            self.message_end = log_time
        self.channel_counts[channel_id] = self.channel_counts.get(channel_id, 0) + 1
        self.message_count += 1
        chunk = self.chunk
        if self.chunk_messages == 0 or log_time < self.chunk_start:
            self.chunk_start = log_time
        if log_time > self.chunk_end:
            self.chunk_end = log_time
        entries = self.index.get(channel_id)
        if entries is None:
            entries = self.index[channel_id] = array("Q")
        entries.append(log_time)
        entries.append(len(chunk))
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                               sequence, log_time, publish_time)
        chunk += data
        self.chunk_messages += 1
        if len(chunk) > self.chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if self.chunk_messages == 0:
            return
        self.chunk_count += 1
        data = bytes(self.chunk)
        compressed = self.compressor.compress(data)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=self.chunk_start,
                      message_end_time=self.chunk_end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        self._flush()
        chunk_offset = self.stream.tell()
        chunk.write(self.builder)
        chunk_length = self.builder.count
        self._flush()
        index_offset = self.stream.tell()
        offsets, parts, position = {}, [], 0
        for channel_id, entries in self.index.items():
            if not _LITTLE:
                entries = array("Q", entries)
                entries.byteswap()
            body = entries.tobytes()
            offsets[channel_id] = index_offset + position
            parts += [_INDEX.pack(Opcode.MESSAGE_INDEX, 6 + len(body), channel_id, len(body)),
                      body]
            position += _INDEX.size + len(body)
        self._write(b"".join(parts))
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=position, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(data)))
        self.chunk = bytearray()
        self.index = {}
        self.chunk_messages = self.chunk_start = self.chunk_end = 0

    # -- the end

    def finish(self) -> None:
        """The last chunk, the data end, the summary (schemas, channels, statistics, chunk,
        attachment and metadata indexes, their offsets) and the footer."""
        self._finish_chunk()
        DataEnd(0).write(self.builder)
        self._flush()
        summary_start = self.stream.tell()
        summary = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records) -> None:
            begin = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=summary.count - begin))

        group(Opcode.SCHEMA, self.schemas.values())
        group(Opcode.CHANNEL, self.channels.values())
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self.channels),
            channel_message_counts=self.channel_counts, chunk_count=self.chunk_count,
            message_count=self.message_count, metadata_count=self.metadata_count,
            message_start_time=self.message_start, message_end_time=self.message_end,
            schema_count=len(self.schemas))])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self.metadata_indexes)
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4,
                                     summary_start if data else 0, offset_start),
                         zlib.crc32(data))
        self._write(data)
        Footer(summary_start=summary_start if data else 0, summary_offset_start=offset_start,
               summary_crc=crc).write(self.builder)
        self._flush()
        self._write(MAGIC)
