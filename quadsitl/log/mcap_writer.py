"""A lean MCAP writer for the 250 Hz hot path, with the same interface as `mcap.writer.Writer` (the reference).

`mcap.writer.Writer.add_message` costs about 3.5 µs (a record object, a BytesIO per field); a frame of our logs has
a dozen messages, so that alone would be a tenth of a lockstep frame. Here a message is one struct.pack appended to
the open chunk's bytearray (≈0.6 µs). Message indexes and the chunk record are packed here too (the chunk in pieces,
see _closing_steps), in mcap's own layout; every other record (header, schemas, channels, chunk indexes, summary,
footer) is built and serialized by the `mcap` package's record classes.

Layout: header; metadata, schemas and channels as they are registered, outside chunks (written at once, so a
file cut short still has them); zstd chunks, each followed by its message indexes (a full chunk is closed by work(),
a piece at a time, while new messages go into the next); at finish() the data end, a summary
(schemas, channels, statistics, chunk indexes, metadata indexes), the summary offsets and the footer.
tests/test_logging_format.py holds this writer and `mcap.writer.Writer` to files that read back the same.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

from quadsitl.stopping import STOP

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_MESSAGE_OPCODE = int(Opcode.MESSAGE)
CLOSE_PIECE = 8 * 1024  # uncompressed bytes compressed per step of closing a chunk (~15 µs; files ~3 % bigger)
# zstd's fast level -1: 8 KiB of our records in ~15 µs against ~35 µs at the default 3, for a 2.0 ratio against
# 2.1 (measured on both processes' logs; lz4, streamed in pieces, took ~35 µs for 1.8). A piece is idle work that a
# lockstep peer's message can arrive in the middle of, so its length is what it costs.
COMPRESSION_LEVEL = -1
COMPRESSION = "zstd"


def _message_index(channel_id: int, entries: list[tuple[int, int]]) -> bytes:
    """A MessageIndex record in one pack (mcap's MessageIndex.write packs entry by entry; same bytes)."""
    flat = [v for entry in entries for v in entry]
    body = struct.pack(f"<HI{len(flat)}Q", channel_id, 8 * len(flat), *flat)
    return struct.pack("<BQ", Opcode.MESSAGE_INDEX, len(body)) + body


class LeanWriter:
    def __init__(self, stream: IO[bytes], chunk_size: int = 256 * 1024, compression_level: int = COMPRESSION_LEVEL):
        self.stream = stream
        self.chunk_size = chunk_size
        self._zstd = zstandard.ZstdCompressor(level=compression_level)
        self._offset = 0
        self._chunk = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = defaultdict(list)
        self._chunk_indexes: list[ChunkIndex] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._first = self._last = None
        self._chunks = 0
        self._closing = None  # the job closing the last full chunk (a generator), if any
        self._flush_when_closed = False

    # --- records outside chunks -------------------------------------------------------------------------------
    def _write_record(self, record) -> tuple[int, int]:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        start = self._offset
        self.stream.write(data)
        self._offset += len(data)
        return start, len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        self.stream.write(MCAP0_MAGIC)
        self._offset = len(MCAP0_MAGIC)
        self._write_record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._write_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[channel.id] = channel
        self._write_record(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        start, length = self._write_record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=start, length=length, name=name))

    # --- the hot path -----------------------------------------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        chunk = self._chunk
        self._index[channel_id].append((log_time, len(chunk)))  # counts and the chunk's time range: at its end
        chunk += _MESSAGE.pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                               publish_time)
        chunk += data
        if len(chunk) >= self.chunk_size:
            self._close_chunk()

    # --- closing chunks, piece by piece ---------------------------------------------------------------------
    def _close_chunk(self) -> None:
        """Hand the open chunk to a closing job (see work()) and open a new one. A job still running when the next
        chunk fills is finished first, so chunks reach the file in order."""
        if not self._chunk:
            return
        self.finish_closing()
        self._closing = self._closing_steps(self._chunk, self._index)
        self._chunk = bytearray()
        self._index = defaultdict(list)

    def work(self) -> bool:
        """One piece (≤ CLOSE_PIECE bytes compressed, or one index) of closing the last full chunk; False if there
        is none. Compressing a whole chunk at once takes 1–2 ms, which a process in lockstep would make its peer wait
        for; its pieces fit the time the peer computes."""
        if self._closing is None:
            return False
        try:
            next(self._closing)
        except StopIteration:
            self._closing = None
            if self._flush_when_closed:
                self._flush_when_closed = False
                self.stream.flush()
        return True

    def finish_closing(self) -> None:
        with STOP.held():  # a chunk half written would end the readable file there (quadsitl.stopping)
            while self.work():
                pass

    def _closing_steps(self, raw: bytearray, index: dict[int, list[tuple[int, int]]]):
        """The closing job of one chunk: a generator that does a piece of it per next(), none much over ~20 µs (a
        lockstep peer's message arriving during one waits for its end)."""
        compressor = self._zstd.compressobj(size=len(raw))  # one zstd frame that states its size, as compress() makes
        view, crc, parts = memoryview(raw), 0, []
        yield
        for at in range(0, len(raw), CLOSE_PIECE):
            piece = view[at:at + CLOSE_PIECE]
            crc = zlib.crc32(piece, crc)
            parts.append(compressor.compress(piece))
            # compressed now, as a block of its own: zstd would otherwise gather 128 KiB and compress it in one go
            parts.append(compressor.flush(zstandard.COMPRESSOBJ_FLUSH_BLOCK))
            yield
        parts.append(compressor.flush())
        view.release()
        start, end = None, None
        for channel_id, entries in index.items():  # (time, offset) pairs: the chunk's time range, a channel a piece
            times = [t for t, _ in entries]
            low, high = min(times), max(times)
            start = low if start is None else min(start, low)
            end = high if end is None else max(end, high)
            self._counts[channel_id] += len(entries)
            yield
        # the Chunk record as mcap.records.Chunk.write lays it out (header, then the compressed parts in pieces)
        size = sum(map(len, parts))
        name = COMPRESSION.encode()
        fields = struct.pack(f"<QQQII{len(name)}sQ", start, end, len(raw), crc, len(name), name, size)
        header = struct.pack("<BQ", Opcode.CHUNK, len(fields) + size) + fields
        chunk_start, chunk_length = self._offset, len(header) + size
        self.stream.write(header)
        written = 0
        for part in parts:
            self.stream.write(part)
            written += len(part)
            if written >= CLOSE_PIECE * 4:
                written = 0
                yield
        self._offset += chunk_length
        offsets, index_start = {}, self._offset
        for channel_id, entries in index.items():
            yield
            offsets[channel_id] = self._offset
            data = _message_index(channel_id, entries)
            self.stream.write(data)
            self._offset += len(data)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=self._offset - index_start,
            compression=COMPRESSION, compressed_size=size, uncompressed_size=len(raw)))
        self._first = start if self._first is None else min(self._first, start)
        self._last = end if self._last is None else max(self._last, end)
        self._chunks += 1

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (not fsync)."""
        self._close_chunk()
        self.finish_closing()
        self.stream.flush()

    def flush_soon(self) -> None:
        """flush(), with the open chunk closed by work() pieces: the file is flushed when the last one is done (at
        once if there is nothing to close)."""
        self._close_chunk()
        if self._closing is None:
            self.stream.flush()
        else:
            self._flush_when_closed = True

    # --- the end ----------------------------------------------------------------------------------------------
    def finish(self) -> None:
        self._close_chunk()
        self.finish_closing()
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._offset
        offsets = []

        def group(opcode, records):
            if records:
                start = self._offset
                for record in records:
                    self._write_record(record)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=start, group_length=self._offset - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=sum(self._counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=len(self._metadata_indexes),
            chunk_count=self._chunks, message_start_time=self._first or 0, message_end_time=self._last or 0,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = self._offset
        for offset in offsets:
            self._write_record(offset)
        self._write_record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                  summary_crc=0))
        self.stream.write(MCAP0_MAGIC)
        self.stream.flush()
