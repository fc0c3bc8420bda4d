"""Damaged logs: the reader skips a bad chunk and goes on (from the summary's chunk index, or by walking to the next
valid record where there is no summary), says what it skipped, and the tools exit 2 when nothing could be read.

The logs here are written by the `mcap` package's own Writer (zstd chunks, CRCs, a summary), the writer the logger
process uses; tests/test_logging_recovery.py does the same to a real lockstep run's log.
"""

import io
import os
import random
import subprocess
import sys

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.stream_reader import breakup_chunk
from mcap.records import Chunk, Message
from mcap.writer import CompressionType, Writer

from quadsitl.errors import UserError
from quadsitl.log.reader import MAGIC, FlightLogs
from quadsitl.log.schema import schemas

COUNT = 20_000


def _stock_log(chunk_size: int = 8192) -> bytes:
    """COUNT PlantTruth messages on two channels in zstd chunks of `chunk_size`, with metadata and a summary."""
    stream = io.BytesIO()
    w = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="quadsitl", library="test")
    w.add_metadata("quadsitl", {"process": "plant", "seed": "3"})
    s = schemas()
    sid = w.register_schema("quadsitl.PlantTruth", "protobuf", s.descriptor_set("quadsitl.PlantTruth"))
    channels = [w.register_channel("/plant/truth", "protobuf", sid), w.register_channel("/other", "protobuf", sid)]
    cls = s.message_class("quadsitl.PlantTruth")
    for i in range(COUNT):
        m = cls(time_us=i * 4000, position_ned=[i * 0.01, 0.0, -1.0])
        w.add_message(channels[i % 2], i * 4_000_000, m.SerializeToString(), i * 4_000_000, i)
    w.finish()
    return stream.getvalue()


@pytest.fixture(scope="module")
def stock():
    data = _stock_log()
    chunks = sorted(make_reader(io.BytesIO(data)).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 20
    return data, chunks


def _messages_in(data: bytes, index) -> int:
    """How many messages the intact file holds in this chunk, by mcap's own chunk reader."""
    raw = data[index.chunk_start_offset + 9:index.chunk_start_offset + index.chunk_length]
    chunk = Chunk.read(ReadDataStream(io.BytesIO(raw)))
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))


def _damaged(data: bytes, at: int, n: int = 2048, seed: int = 1) -> bytes:
    garbage = random.Random(seed).randbytes(n)
    return data[:at] + garbage + data[at + n:]


def _read(tmp_path, data: bytes, name: str = "log.mcap"):
    path = tmp_path / name
    path.write_bytes(data)
    logs = FlightLogs([path])
    times = [rec.t_us for rec in logs.records()]
    return logs, times


def _data_end(chunks) -> int:
    """Where the data section's last chunk (and so a file cut by a kill before the summary) ends."""
    last = chunks[-1]
    return last.chunk_start_offset + last.chunk_length + last.message_index_length


def test_an_intact_stock_writer_log_reads_whole(stock, tmp_path):
    data, _ = stock
    logs, times = _read(tmp_path, data)
    assert times == [i * 4000 for i in range(COUNT)]
    assert logs.problems() == [] and logs.files[0].complete
    assert logs.metadata()["seed"] == "3"


@pytest.mark.parametrize("where", ["middle", "header"])
@pytest.mark.parametrize("summary", [True, False], ids=["summary", "no-summary"])
def test_garbage_over_one_chunk_costs_that_chunk_only(stock, tmp_path, where, summary):
    data, chunks = stock
    victim = chunks[len(chunks) // 2]
    at = victim.chunk_start_offset + (victim.chunk_length // 2 - 1024 if where == "middle" else 3)
    assert victim.chunk_length > 2048 + 3
    damaged = _damaged(data, at)
    if not summary:  # as a SIGKILL leaves it: no summary, no footer
        damaged = damaged[:_data_end(chunks)]
    logs, times = _read(tmp_path, damaged)
    lost = _messages_in(data, victim)
    assert len(times) == COUNT - lost >= 0.9 * COUNT
    lost_times = set(range(victim.message_start_time // 1000, victim.message_end_time // 1000 + 1, 4000))
    assert times == [i * 4000 for i in range(COUNT) if i * 4000 not in lost_times]
    lf = logs.files[0]
    assert lf.damaged_chunks == 1 and lf.skipped_bytes >= victim.chunk_length
    problem = logs.problems()[0]
    assert f"skipped {lf.skipped_bytes} bytes in 1 damaged chunk" in problem and "\n" not in problem
    assert lf.complete == summary


def test_a_damaged_summary_is_walked_past(stock, tmp_path):
    data, chunks = stock
    end = _data_end(chunks)
    logs, times = _read(tmp_path, _damaged(data, end + 40, n=64))  # inside the summary: its CRC no longer checks
    assert times == [i * 4000 for i in range(COUNT)]
    assert logs.files[0].damaged_chunks == 1 and "skipped" in logs.problems()[0]  # the damaged summary records


def test_garbage_over_several_chunks_and_a_cut_end(stock, tmp_path):
    data, chunks = stock
    a, b = chunks[3], chunks[10]
    damaged = _damaged(_damaged(data, a.chunk_start_offset + 100, seed=2), b.chunk_start_offset + 50, seed=3)
    cut = chunks[-3].chunk_start_offset + chunks[-3].chunk_length // 2
    logs, times = _read(tmp_path, damaged[:cut])
    expected = COUNT - _messages_in(data, a) - _messages_in(data, b) - sum(_messages_in(data, c) for c in chunks[-3:])
    assert len(times) == expected
    lf = logs.files[0]
    assert lf.damaged_chunks == 2 and "truncated" in logs.problems()[0]


def test_a_log_with_nothing_readable_is_an_error(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(MAGIC + os.urandom(92))
    logs = FlightLogs([path])
    with pytest.raises(UserError, match="no messages could be read"):
        logs.require_messages()


def quadsitl(*args):
    return subprocess.run([sys.executable, "-m", "tools", *map(str, args)], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("head", [b"", MAGIC], ids=["random", "mcap-magic-then-random"])
def test_the_tools_exit_2_on_a_100_byte_garbage_file(tmp_path, head):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(head + random.Random(5).randbytes(100 - len(head)))
    rrd = tmp_path / "out.rrd"
    for args in (["log", "info", path], ["log", "export", path, "--csv", tmp_path / "csv"],
                 ["log", "export", path, "--tlog", tmp_path / "out.tlog"], ["replay", path, "--rerun-save", rrd]):
        done = quadsitl(*args)
        assert done.returncode == 2, (args, done.stdout, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr, done.stderr
        assert str(path) in done.stderr
    assert not rrd.exists() and not (tmp_path / "out.tlog").exists() and not (tmp_path / "csv").exists()


def test_log_info_reads_a_damaged_log_and_says_what_it_skipped(stock, tmp_path):
    data, chunks = stock
    victim = chunks[5]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(_damaged(data, victim.chunk_start_offset + 200))
    done = quadsitl("log", "info", path)
    assert done.returncode == 0, done.stderr
    assert f"{COUNT - _messages_in(data, victim)} messages, complete, DAMAGED: " in done.stdout
    warning = done.stderr.strip().splitlines()
    assert len(warning) == 1 and "skipped" in warning[0] and "in 1 damaged chunk" in warning[0]
