"""Reading flight logs back: one or several MCAP files (a run's plant and autopilot logs) as one time-ordered stream.

A log is read chunk by chunk, each chunk's CRC checked (`mcap`'s own record classes and `breakup_chunk` do the
parsing), and a chunk that does not decompress or check is skipped, not the end of the file:
- a finished file (footer and summary intact, the summary's CRC checked) is read from the summary's chunk index:
  each indexed chunk is read where the index says, so damage to one chunk costs only that chunk;
- a file without a usable summary (a run killed by SIGKILL, or a damaged summary) is walked record by record from the
  start; where a record is damaged the walk looks ahead for the next byte offset where a valid record begins (a chunk
  that decompresses and checks, or a schema, channel or metadata record that parses to its exact length) and goes on
  from there. A file cut short ends at its last complete chunk (the writer flushes at least every 0.5 s).
What could not be read is reported on `LogFile.problem` and its counters ("skipped N bytes in K damaged chunks"),
never raised as a traceback; a file that is not MCAP at all, or from which not one message could be read, is a
UserError.
"""

from __future__ import annotations

import heapq
import io
import json
import mmap
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Message, Metadata, MetadataIndex, Schema,
                          SummaryOffset)
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory

from quadsitl.errors import UserError

MAGIC = b"\x89MCAP0\r\n"
REORDER_WINDOW = 4096  # messages: a writer's output is time-ordered to within a frame or two
MAX_CHUNK_BYTES = 1 << 30  # a chunk that says it inflates to more than this is damaged, not read
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, summary CRC
_HEADER = struct.Struct("<BQ")  # a record's opcode and length
# records a damaged region may be followed by: what the walk accepts as a place to go on from
_RESYNC_OPCODES = (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA, Opcode.DATA_END)
_RESYNC = re.compile(b"[" + re.escape(bytes(_RESYNC_OPCODES)) + b"]")
_READ = {Opcode.CHUNK: Chunk.read, Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
         Opcode.METADATA: Metadata.read, Opcode.DATA_END: DataEnd.read, Opcode.FOOTER: Footer.read,
         Opcode.CHUNK_INDEX: ChunkIndex.read, Opcode.METADATA_INDEX: MetadataIndex.read,
         Opcode.SUMMARY_OFFSET: SummaryOffset.read}
_KNOWN = frozenset(int(op) for op in Opcode)
_COMPRESSIONS = ("", "zstd", "lz4")


@dataclass
class LogFile:
    path: Path
    size: int
    metadata: dict[str, str] = field(default_factory=dict)
    messages: int = 0  # read so far
    last_us: int | None = None
    complete: bool = False  # footer reached: the file was finished (summary and index written)
    problem: str = ""  # why reading stopped early, if it did
    bytes_read: int = 0
    skipped_bytes: int = 0  # in damaged chunks or regions, not read
    damaged_chunks: int = 0
    orphans: int = 0  # messages on a channel whose definition was lost with a damaged region

    @property
    def process(self) -> str:
        return self.metadata.get("process", "")

    def reset(self) -> None:
        self.messages, self.last_us, self.complete, self.problem = 0, None, False, ""
        self.bytes_read = self.skipped_bytes = self.damaged_chunks = self.orphans = 0

    def describe_problem(self) -> str:
        """One line on a file that was damaged or did not end properly (e.g. after a kill), or '' if neither."""
        if self.complete and not self.damaged_chunks and not self.orphans:
            return ""
        what = []
        if self.damaged_chunks:
            plural = "" if self.damaged_chunks == 1 else "s"
            what.append(f"skipped {self.skipped_bytes} bytes in {self.damaged_chunks} damaged chunk{plural}")
        if self.orphans:
            what.append(f"{self.orphans} messages on channels whose definition was in a damaged chunk")
        if not self.complete:
            what.append(self.problem or "truncated")
        upto = f" up to t={self.last_us / 1e6:.2f} s" if self.last_us is not None else ""
        return (f"{self.path}: {'; '.join(what)}; recovered {self.messages} messages{upto} "
                f"({self.bytes_read} of {self.size} bytes)")


@dataclass(frozen=True)
class Record:
    topic: str
    t_us: int  # log time (simulation time), µs
    data: bytes
    channel: Channel
    schema: Schema | None
    file: LogFile
    decode_fn: object

    def decode(self):
        return self.decode_fn(self.data)


def check_mcap(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a directory, expected an .mcap flight log") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read it ({exc.strerror})") from None
    if len(head) < len(MAGIC):
        raise UserError(f"{path}: empty or shorter than an MCAP header ({len(head)} bytes); not a flight log")
    if head != MAGIC:
        raise UserError(f"{path}: not an MCAP file (it does not start with the MCAP magic); expected a quadsitl "
                        "flight log .mcap")


class _Damaged(Exception):
    """No valid record at this offset."""

    def __init__(self, why: str, past_end: bool = False):
        super().__init__(why)
        self.past_end = past_end  # it says it goes on past the end of the file: a cut-off end, if nothing follows


class _Walk:
    """The records of one mapped file, chunks opened: from the summary's chunk index, or walked and resynchronised."""

    def __init__(self, data, lf: LogFile):
        self.data, self.lf, self.size = data, lf, len(data)

    def records(self) -> Iterator:
        """Schemas, channels, metadata, messages and (last, if reached) the footer, in file order."""
        summary = self._summary()
        if summary is not None and summary.chunk_indexes:
            yield from self._indexed(summary)
        else:
            yield from self._walk(len(MAGIC))

    # --- a finished file: the summary ------------------------------------------------------------------------------
    def _summary(self):
        """The summary if the footer, the summary's CRC and the summary itself are intact, else None."""
        if self.size < len(MAGIC) + FOOTER_BYTES + len(MAGIC) or self.data[-len(MAGIC):] != MAGIC:
            return None
        footer_at = self.size - len(MAGIC) - FOOTER_BYTES
        try:
            footer, _ = self._record(footer_at)
        except _Damaged:
            return None
        if not isinstance(footer, Footer) or not len(MAGIC) <= footer.summary_start < footer_at:
            return None
        if footer.summary_crc and zlib.crc32(self.data[footer.summary_start:self.size - len(MAGIC) - 4]) \
                != footer.summary_crc:
            return None
        summary, at = Summary(), footer.summary_start
        try:
            while at < footer_at:
                record, at = self._record(at)
                if isinstance(record, ChunkIndex):
                    summary.chunk_indexes.append(record)
                elif isinstance(record, MetadataIndex):
                    summary.metadata_indexes.append(record)
                elif isinstance(record, Schema):
                    summary.schemas[record.id] = record
                elif isinstance(record, Channel):
                    summary.channels[record.id] = record
        except _Damaged:  # a summary that does not parse: walk the file instead
            return None
        if at != footer_at or any(not len(MAGIC) <= c.chunk_start_offset < footer.summary_start
                                  for c in summary.chunk_indexes):
            return None
        return summary

    def _indexed(self, summary) -> Iterator:
        lf = self.lf
        yield from summary.schemas.values()
        yield from summary.channels.values()
        for index in summary.metadata_indexes:
            try:
                record, _ = self._record(index.offset)
            except _Damaged:
                continue
            if isinstance(record, Metadata):
                yield record
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            try:
                chunk, _ = self._record(index.chunk_start_offset)
                if not isinstance(chunk, Chunk):
                    raise _Damaged("the chunk index points at something else")
                records = self._chunk_records(chunk)
            except _Damaged:
                lf.skipped_bytes += index.chunk_length
                lf.damaged_chunks += 1
            else:
                yield from records
            lf.bytes_read = index.chunk_start_offset + index.chunk_length
        lf.bytes_read = self.size
        lf.complete = True

    # --- any file: record by record --------------------------------------------------------------------------------
    def _walk(self, at: int) -> Iterator:
        lf = self.lf
        while at < self.size:
            try:
                record, end = self._record(at)
                inner = self._chunk_records(record) if isinstance(record, Chunk) else None
            except _Damaged as damage:
                found = self._resync(at + 1)
                if found is None:
                    lf.bytes_read = at
                    if damage.past_end:
                        lf.problem = "truncated (no footer: the writer was killed or the file cut)"
                    else:
                        lf.skipped_bytes += self.size - at
                        lf.damaged_chunks += 1
                        lf.problem = f"no valid record after byte {at} ({damage})"
                    return
                lf.skipped_bytes += found - at
                lf.damaged_chunks += 1
                at = found
                continue
            at = end
            lf.bytes_read = end
            if inner is not None:
                yield from inner
            elif isinstance(record, (Schema, Channel, Metadata, Message)):
                yield record
            elif isinstance(record, Footer):
                lf.complete = True
                yield record
                return
        lf.problem = "truncated (no footer: the writer was killed or the file cut)"

    def _resync(self, start: int) -> int | None:
        """The first offset from `start` where a valid record (chunk, schema, channel, metadata, data end) begins."""
        for match in _RESYNC.finditer(self.data, start):
            at = match.start()
            try:
                record, _ = self._record(at, exact=True)
                if isinstance(record, Chunk):
                    self._chunk_records(record)
                return at
            except _Damaged:
                continue
        return None

    def _record(self, at: int, exact: bool = False):
        """(record, offset after it) of the record at `at`, parsed by mcap's record classes; `exact`: only if it fills
        its stated length (a place to resume after damage), else fields a newer writer appended may follow."""
        if at + _HEADER.size > self.size:
            raise _Damaged("a record header cut off by the end of the file", past_end=True)
        opcode, length = _HEADER.unpack_from(self.data, at)
        if opcode not in _KNOWN:
            raise _Damaged(f"unknown record opcode {opcode:#04x}")
        end = at + _HEADER.size + length
        if end > self.size:
            raise _Damaged(f"a record of {length} bytes going past the end of the file", past_end=True)
        stream = ReadDataStream(io.BytesIO(self.data[at + _HEADER.size:end]))
        try:
            if opcode == Opcode.MESSAGE:
                record = Message.read(stream, length)
            elif opcode in _READ:
                record = _READ[opcode](stream)
            else:  # indexes, statistics, attachments: not needed here, skipped whole
                return None, end
        except Exception as exc:  # mcap raises EndOfFile, struct and Unicode errors on bytes that are not a record
            raise _Damaged(f"{Opcode(opcode).name.lower()} record does not parse ({type(exc).__name__})") from None
        if exact and stream.count != length:
            raise _Damaged(f"{Opcode(opcode).name.lower()} record shorter than its length")
        return record, end

    @staticmethod
    def _chunk_records(chunk: Chunk) -> list:
        """The chunk's records (schemas, channels, messages), its CRC checked."""
        if chunk.compression not in _COMPRESSIONS or chunk.uncompressed_size > MAX_CHUNK_BYTES \
                or chunk.message_end_time < chunk.message_start_time:
            raise _Damaged("chunk header is not valid")
        try:
            return breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:  # a bad CRC, a decompression error, or records cut inside the chunk
            raise _Damaged(f"chunk does not decompress or check ({type(exc).__name__})") from None


class FlightLogs:
    """One or more log files read as one stream of records in simulation-time order."""

    def __init__(self, paths: list[str | Path]):
        if not paths:
            raise UserError("no log files given (expected one or more .mcap flight logs)")
        self.files: list[LogFile] = []
        for p in paths:
            path = Path(p)
            check_mcap(path)
            self.files.append(LogFile(path, path.stat().st_size))
        self._metadata_read = False

    # --- metadata -------------------------------------------------------------------------------------------------
    def read_metadata(self) -> None:
        """Read each file's metadata record (written before the first chunk, so this stops early)."""
        if self._metadata_read:
            return
        for lf in self.files:
            with _mapped(lf.path) as data:
                for record in _Walk(data, LogFile(lf.path, lf.size)).records():
                    if isinstance(record, Metadata) and record.name == "quadsitl":
                        lf.metadata = dict(record.metadata)
                        break
                    if isinstance(record, Message):
                        break
        self._metadata_read = True

    def metadata(self, process: str | None = None) -> dict[str, str]:
        """The metadata of the file written by `process` (or of the first file that has any)."""
        self.read_metadata()
        for lf in self.files:
            if lf.metadata and (process is None or lf.process == process):
                return lf.metadata
        return {}

    def rotor_geometry(self) -> tuple[list, float]:
        """Rotor positions and top speed, from the plant's log when given (the autopilot knows no top speed)."""
        meta = self.metadata("plant") or self.metadata()
        try:
            positions = json.loads(meta.get("rotor_positions_m", "[]"))
        except ValueError:
            positions = []
        return positions, float(meta.get("rotor_max_speed_rad_s", 0) or 0)

    # --- messages -------------------------------------------------------------------------------------------------
    def _records(self, lf: LogFile, topics) -> Iterator[Record]:
        factory = DecoderFactory()
        schemas: dict[int, Schema] = {}
        channels: dict[int, tuple[Channel, object]] = {}
        lf.reset()
        with _mapped(lf.path) as data:
            for record in _Walk(data, lf).records():
                if isinstance(record, Message):
                    entry = channels.get(record.channel_id)
                    if entry is None:  # its channel record was lost with a damaged region
                        lf.orphans += 1
                        continue
                    channel, decode = entry
                    lf.messages += 1
                    t_us = record.log_time // 1000
                    lf.last_us = t_us if lf.last_us is None else max(lf.last_us, t_us)
                    if topics is None or channel.topic in topics:
                        yield Record(channel.topic, t_us, record.data, channel,
                                     schemas.get(channel.schema_id), lf, decode)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    if record.id not in channels:
                        schema = schemas.get(record.schema_id)
                        decode = factory.decoder_for(record.message_encoding, schema) or _undecodable(record)
                        channels[record.id] = (record, decode)
                elif isinstance(record, Metadata) and record.name == "quadsitl":
                    lf.metadata = dict(record.metadata)

    def records(self, topics: set[str] | None = None, start_us: int | None = None,
                end_us: int | None = None) -> Iterator[Record]:
        """Every record of every file (optionally only these topics and times), in simulation-time order."""
        self._metadata_read = True
        streams = [_reordered(self._records(lf, topics)) for lf in self.files]
        for rec in heapq.merge(*streams, key=lambda r: r.t_us):
            if start_us is not None and rec.t_us < start_us:
                continue
            if end_us is not None and rec.t_us > end_us:
                continue
            yield rec

    def require_messages(self) -> None:
        """A UserError (exit 2) if not one message can be read from any of the files."""
        for lf in self.files:
            for _ in self._records(lf, None):
                return
        raise UserError(f"{', '.join(str(f.path) for f in self.files)}: no messages could be read"
                        + (f" ({self.problems()[0]})" if self.problems() else ""))

    def problems(self) -> list[str]:
        return [p for p in (lf.describe_problem() for lf in self.files) if p]


def _reordered(records: Iterator[Record]) -> Iterator[Record]:
    """Sort a nearly sorted stream with a bounded heap."""
    heap: list = []
    counter = 0
    for rec in records:
        heapq.heappush(heap, (rec.t_us, counter, rec))
        counter += 1
        if len(heap) > REORDER_WINDOW:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def _undecodable(channel: Channel):
    def fail(data: bytes):
        raise UserError(f"channel {channel.topic}: no schema to decode it with (encoding {channel.message_encoding})")
    return fail


class _mapped:
    """A file mapped read-only (an empty one as b'')."""

    def __init__(self, path: Path):
        self.path = path

    def __enter__(self):
        self.f = open(self.path, "rb")
        try:
            self.map = mmap.mmap(self.f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # empty
            self.map = None
        return self.map if self.map is not None else b""

    def __exit__(self, *exc):
        if self.map is not None:
            self.map.close()
        self.f.close()
