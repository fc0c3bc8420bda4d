"""The logger process and the file it writes: what a pipe declares and sends comes out of the MCAP file as protobuf
messages `mcap`'s own reader decodes; MAVLink records hold what their frames carry; a file cut short reads back up to
its last whole chunk; the logger outlives its parent, ignores Ctrl-C, and waits or drops as its parent asks."""

import io
import math
import os
import random
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from pymavlink.dialects.v20 import common as mavlink

from quadsitl.log.logger import MavlinkRecords
from quadsitl.log.pipe import HEADER, LogPipe
from quadsitl.log.reader import FlightLogs
from quadsitl.log.schema import MESSAGES, mavlink_fields, schemas
from quadsitl.log.writer import FlightLog
from quadsitl.mavlink import codec


def read(path):
    """(summary, metadata {name: dict}, {topic: [(log_time_us, decoded)]}) with mcap's reader and the file's schemas."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        out = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time // 1000, decoded))
    return summary, metadata, out


def test_records_declared_on_the_pipe_come_out_as_protobuf(tmp_path):
    path = tmp_path / "test.mcap"
    pipe = LogPipe("test", path, {"process": "test", "seed": "7"})
    t = "@t"
    kind = pipe.doubles_record(12, [
        {"topic": "/truth", "schema": "quadsitl.PlantTruth", "when": 1, "fields": {
            "time_us": t, "position_ned": [0, 1, 2], "attitude_q": [3, 4, 5, 6], "on_ground": 7}},
        {"topic": "/tf", "schema": "foxglove.FrameTransform", "when": 2, "fields": {
            "timestamp": t, "parent_frame_id": "ned", "translation": {"x": 0, "y": 1, "z": 2},
            "rotation": {"w": 3, "x": 4, "y": 5, "z": 6}}},
        {"topic": "/battery", "schema": "quadsitl.Battery", "fields": {"time_us": t, "consumed_Ah": {"@": 8,
                                                                                                     "scale": 0.5}}},
        {"topic": "/pid", "schema": "quadsitl.PidTerms", "fields": {"time_us": t, "terms": [
            {"name": "a", "p": 9, "i": 10, "d": 11}]}}], flags=11)
    status = pipe.bytes_channel("/status", "quadsitl.Status")
    hil = pipe.mavlink_link("hil", "out")
    mav = codec(1, 51)
    for k in range(200):
        t_us = 1_000_000 + k * 4000
        values = [k, 0.5, -1.0, 1.0, 0.0, 0.0, 0.0, float(k % 2), 10.0 * k, 1.5, 2.5, float(k % 4)]
        pipe.add(HEADER.pack(96, kind, t_us) + struct.pack("<12d", *values))
        data = schemas().message_class("quadsitl.Status")(time_us=t_us, mode="HOLD", armed=True).SerializeToString()
        pipe.add(HEADER.pack(len(data), status, t_us) + data)
        raw = bytes(mav.heartbeat_encode(2, 12, 0, k, 4).pack(mav))
        pipe.add(HEADER.pack(len(raw), hil, t_us) + raw)
        pipe.send()
    pipe.close(quiet=True)
    assert pipe.logger.returncode == 0
    summary, metadata, topics = read(path)
    assert metadata["quadsitl"] == {"process": "test", "seed": "7"}
    assert metadata["quadsitl_log"]["records"] == "600" and metadata["quadsitl_log"]["undecodable_records"] == "0"
    assert summary.statistics.message_count == sum(len(v) for v in topics.values())
    truth = topics["/truth"]  # flags bit 1: odd k (k % 4 in 1, 3)
    assert [t for t, _ in truth] == [1_000_000 + k * 4000 for k in range(200) if k % 4 in (1, 3)]
    t_us, m = truth[0]
    assert m.time_us == t_us and list(m.position_ned) == [1.0, 0.5, -1.0] and m.on_ground is True
    assert list(m.attitude_q) == [1.0, 0.0, 0.0, 0.0] and list(m.velocity_ned) == []
    tf = topics["/tf"]  # bit 2: k % 4 in 2, 3
    assert len(tf) == 100 and tf[0][1].parent_frame_id == "ned"
    assert tf[0][1].timestamp.seconds == 1 and tf[0][1].timestamp.nanos == 8000 * 1000
    assert (tf[0][1].translation.x, tf[0][1].rotation.w) == (2.0, 1.0)
    assert [m.consumed_Ah for _, m in topics["/battery"]][:3] == [0.0, 5.0, 10.0]
    term = topics["/pid"][5][1].terms[0]
    assert (term.name, term.p, term.i, term.d) == ("a", 1.5, 2.5, 1.0)
    assert [m.mode for _, m in topics["/status"]] == ["HOLD"] * 200
    beats = topics["/mavlink/hil/out/HEARTBEAT"]
    assert [m.custom_mode for _, m in beats] == list(range(200)) and beats[3][1].src_component == 51


def _random_message(cls, rng):
    """A pymavlink message of cls with random field values of every type (zeros, negatives, ±0.0, NaN, text)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    ranges = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
              "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-2**63, 2**63 - 1)}

    def value(ctype):
        pick = rng.random()
        if ctype in ("float", "double"):
            special = (0.0, -0.0, math.nan, math.inf, 1.5)
            v = special[int(pick * 10)] if pick < 0.5 else rng.uniform(-1e6, 1e6)
            return struct.unpack("<f", struct.pack("<f", v))[0] if ctype == "float" else v
        lo, hi = ranges[ctype]
        return 0 if pick < 0.3 else rng.randint(lo, hi)

    args = []
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        if ctype == "char":
            args.append("".join(rng.choice("abc xyz_") for _ in range(rng.randint(0, n))).encode())
        elif n:
            args.append([value(ctype) for _ in range(n)])
        else:
            args.append(value(ctype))
    return cls(*args)


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_mavlink_records_hold_what_the_frame_carries_for_every_message_type():
    """The logger's record of a frame (the fast path's struct for the busiest messages, pymavlink for the rest) has
    the frame itself, its header, and every field as pymavlink decodes that frame: MAVLink 2, 1 and signed frames."""
    rng = random.Random(3)
    records = MavlinkRecords()
    mav, signed = codec(7, 191), codec(9, 1)
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(range(32)), True
    checked = 0
    for cls in sorted(set(mavlink.mavlink_map.values()), key=lambda c: c.id):
        for k, sender in enumerate((mav, mav, signed, mav)):
            sender.seq = 50 + k
            v1 = k == 3
            if v1 and cls.id > 255:
                continue
            raw = bytes(_random_message(cls, rng).pack(sender, force_mavlink1=v1))
            _, pb_class, build = records.builder(raw)
            record = pb_class.FromString(build(raw).SerializeToString())
            expected = codec(1, 1).parse_buffer(raw)[0]
            header = expected.get_header()
            assert record.raw_frame == raw and (record.src_system, record.src_component, record.packet_seq) == \
                (header.srcSystem, header.srcComponent, header.seq), cls.msgname
            for name, kind, _ in mavlink_fields(cls):
                logged, value = getattr(record, name), getattr(expected, name)
                logged = list(logged) if kind == "array" else logged
                assert _same(logged, value), (cls.msgname, name, logged, value)
            checked += 1
    assert checked > 600
    assert records.builder(b"\x00not a frame") is None


def test_reader_recovers_every_whole_chunk_of_a_cut_file(tmp_path):
    stream = io.BytesIO()
    stream.close = lambda: None  # keep the bytes readable after FlightLog.close
    log = FlightLog(stream, {"process": "test", "seed": "7"})
    cid = log.channel("/plant/truth", schemas().message_class("quadsitl.PlantTruth"))
    cls = schemas().message_class("quadsitl.PlantTruth")
    for i in range(2000):
        log.write(cid, i * 4000, cls(time_us=i * 4000, position_ned=[i * 0.1, 0.0, -1.0]).SerializeToString())
        if i % 100 == 99:
            log.flush()  # a chunk every 0.4 s of sim time
    log.close()
    data = stream.getvalue()
    whole = make_reader(io.BytesIO(data)).get_summary().chunk_indexes
    assert len(whole) == 20 and all(c.compression == "zstd" for c in whole)
    cut_at = whole[5].chunk_start_offset + whole[5].chunk_length + 10  # inside chunk 6's message index
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut_at])
    logs = FlightLogs([path])
    times = [rec.t_us for rec in logs.records()]
    assert times == [i * 4000 for i in range(600)]
    assert logs.metadata()["seed"] == "7"
    assert not logs.files[0].complete and "recovered" in logs.problems()[0]


PARENT = textwrap.dedent("""
    import os, signal, struct, sys, time
    from quadsitl.log.pipe import HEADER, LogPipe
    pipe = LogPipe("test", sys.argv[1], {"process": "test"}, lossless=sys.argv[2] == "lossless")
    kind = pipe.doubles_record(1, [{"topic": "/n", "schema": "quadsitl.Wind", "fields": {"time_us": "@t",
                                                                                        "wind_ned": [0]}}])
    pipe.send()
    print(pipe.logger.pid, flush=True)
    sys.stdin.readline()  # the test has done what it wanted to the logger
    for k in range(int(sys.argv[3])):
        pipe.add(HEADER.pack(8, kind, k * 4000) + struct.pack("<d", k))
        pipe.send()
    if sys.argv[4] != "close":
        print("sent", flush=True)
    if sys.argv[4] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if sys.argv[4] == "hold":
        sys.stdin.readline()
    pipe.close(quiet=True)
    print(pipe.dropped_batches, pipe.dropped_records, flush=True)
""")


def _parent(tmp_path, mode: str, records: int, end: str):
    path = tmp_path / "log.mcap"
    proc = subprocess.Popen([sys.executable, "-c", PARENT, str(path), mode, str(records), end], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    logger_pid = int(proc.stdout.readline())
    return path, proc, logger_pid


def _wait_gone(pid: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while os.path.exists(f"/proc/{pid}") and open(f"/proc/{pid}/stat").read().split()[2] != "Z":
        assert time.monotonic() < deadline, "the logger did not finish"
        time.sleep(0.05)


def test_the_logger_finishes_the_file_of_a_parent_killed_with_sigkill_and_ignores_ctrl_c(tmp_path):
    path, proc, logger = _parent(tmp_path, "lossless", 5000, "kill")
    os.kill(logger, signal.SIGINT)  # a terminal's Ctrl-C reaches it too: the parent decides
    proc.stdin.write("go\n")
    proc.stdin.flush()
    assert proc.stdout.readline() == "sent\n"
    assert proc.wait(30) == -signal.SIGKILL
    _wait_gone(logger)
    _, metadata, topics = read(path)  # complete: summary and index
    assert [m.wind_ned[0] for _, m in topics["/n"]] == [float(k) for k in range(5000)]
    assert metadata["quadsitl_log"]["dropped_batches"] == "0"


def test_a_lockstep_parent_waits_for_a_stalled_logger_and_a_free_running_one_drops(tmp_path):
    for mode in ("lossless", "lossy"):
        path, proc, logger = _parent(tmp_path, mode, 100_000, "close")  # 2.2 MB: more than the pipe holds
        os.kill(logger, signal.SIGSTOP)
        threading.Timer(1.0, os.kill, (logger, signal.SIGCONT)).start()
        proc.stdin.write("go\n")
        proc.stdin.flush()
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        _, metadata, topics = read(path)
        values = [m.wind_ned[0] for _, m in topics["/n"]]
        batches, dropped = map(int, out.split()[-2:])
        if mode == "lossless":
            assert values == [float(k) for k in range(100_000)] and dropped == 0
        else:  # the batches that found the pipe full are missing, counted, said, and in the metadata
            assert dropped > 1000 and len(values) == 100_000 - dropped and values == sorted(values)
            assert metadata["quadsitl_log"]["dropped_batches"] == str(batches) and "dropped" in err
            assert metadata["quadsitl_log"]["dropped_records"] == str(dropped)


def test_a_sigterm_to_the_logger_finishes_the_file_after_what_is_in_the_pipe(tmp_path):
    path, proc, logger = _parent(tmp_path, "lossless", 2000, "hold")
    deadline = time.monotonic() + 30
    while not (path.exists() and path.stat().st_size):  # the logger is running (its SIGTERM handler in place)
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(logger, signal.SIGSTOP)  # the records wait in the pipe
    proc.stdin.write("go\n")
    proc.stdin.flush()
    assert proc.stdout.readline() == "sent\n"
    os.kill(logger, signal.SIGTERM)  # the parent is still there, its pipe open
    os.kill(logger, signal.SIGCONT)
    _wait_gone(logger, timeout=10)
    _, _, topics = read(path)
    assert len(topics["/n"]) == 2000
    proc.stdin.write("go\n")
    proc.stdin.flush()
    assert proc.wait(30) == 0


def test_schema_table_names_every_field():
    for m in MESSAGES:
        assert m.doc and all(f.doc for f in m.fields), m.name
        schemas().message_class(f"quadsitl.{m.name}")  # builds
    with pytest.raises(KeyError):
        schemas().descriptor_set("nope.Message")


def test_the_log_format_doc_holds_the_generated_channel_tables():
    """docs/log-format.md's tables are `python -m quadsitl.log.schema --markdown`: regenerate them when the table changes."""
    from pathlib import Path

    from quadsitl.log.schema import markdown

    doc = (Path(__file__).resolve().parents[1] / "docs" / "log-format.md").read_text()
    assert markdown() in doc
