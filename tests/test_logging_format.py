"""The lean MCAP writer against the mcap package's own Writer (the reference): the same input reads back the same."""

import io

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from quadsitl.log.mcap_writer import LeanWriter
from quadsitl.log.reader import FlightLogs
from quadsitl.log.schema import MESSAGES, schemas


def _write(writer_class, stream, work_every: int = 0, chunk_size: int = 4096):
    """2000 records on two channels; work_every > 0: a lean writer's closing work() done after every that many."""
    w = writer_class(stream, chunk_size=chunk_size)
    w.start(profile="quadsitl", library="test")
    w.add_metadata("quadsitl", {"process": "test", "seed": "7"})
    s = schemas()
    sid = w.register_schema("quadsitl.PlantTruth", "protobuf", s.descriptor_set("quadsitl.PlantTruth"))
    a = w.register_channel("/plant/truth", "protobuf", sid, {})
    b = w.register_channel("/other", "protobuf", sid, {"k": "v"})
    cls = s.message_class("quadsitl.PlantTruth")
    for i in range(2000):
        m = cls(time_us=i * 4000, position_ned=[i * 0.1, 0.0, -1.0], on_ground=i % 2 == 0)
        w.add_message(a if i % 3 else b, i * 4_000_000, m.SerializeToString(), i * 4_000_000, i)
        if work_every and i % work_every == 0:
            w.work()
            if i % 500 == 0:
                w.flush_soon()
    w.finish()
    return stream.getvalue()


def _content(data: bytes):
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    messages = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
    stats = summary.statistics
    counts = {summary.channels[i].topic: n for i, n in stats.channel_message_counts.items()}
    meta = [(m.name, m.metadata) for m in reader.iter_metadata()]
    return messages, counts, (stats.message_count, stats.message_start_time, stats.message_end_time), meta


def test_lean_writer_reads_back_like_the_reference():
    lean, reference = _write(LeanWriter, io.BytesIO()), _write(Writer, io.BytesIO())
    assert _content(lean) == _content(reference)
    summary = make_reader(io.BytesIO(lean)).get_summary()
    assert len(summary.chunk_indexes) > 10  # small chunks: what a kill can take is small
    for index in summary.chunk_indexes:  # the index points at real chunks with their message indexes
        assert index.message_index_offsets and index.compression == "zstd"


@pytest.mark.parametrize("work_every", [1, 7])
def test_chunks_closed_piece_by_piece_read_back_the_same(work_every):
    # chunks big enough for several pieces each; with work_every 7 a chunk fills before the last one is closed
    pieced = _write(LeanWriter, io.BytesIO(), work_every=work_every, chunk_size=40_000)
    assert _content(pieced) == _content(_write(Writer, io.BytesIO(), chunk_size=40_000))
    assert len(make_reader(io.BytesIO(pieced)).get_summary().chunk_indexes) > 3


def test_a_chunk_being_closed_reaches_the_file_when_its_last_piece_is_done():
    stream = io.BytesIO()
    w = LeanWriter(stream, chunk_size=1 << 20)
    w.start()
    sid = w.register_schema("s", "protobuf", b"")
    cid = w.register_channel("/t", "protobuf", sid, {})
    for i in range(3000):
        w.add_message(cid, i, bytes(40), i)
    size = len(stream.getvalue())
    w.flush_soon()
    assert len(stream.getvalue()) == size  # nothing written yet: the closing has not started
    steps = 0
    while w.work():
        steps += 1
    assert steps > 10 and len(stream.getvalue()) > size  # compressed in pieces, then written


def test_reader_recovers_every_whole_chunk_of_a_cut_file(tmp_path):
    data = _write(LeanWriter, io.BytesIO())
    whole = make_reader(io.BytesIO(data)).get_summary().chunk_indexes
    cut_at = whole[5].chunk_start_offset + whole[5].chunk_length + 10  # inside chunk 6's message index
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut_at])
    logs = FlightLogs([path])
    times = [rec.t_us for rec in logs.records()]
    expected = [i * 4000 for i in range(2000) if i * 4_000_000 <= whole[5].message_end_time]
    assert times == expected
    assert logs.metadata()["seed"] == "7"
    assert not logs.files[0].complete and "recovered" in logs.problems()[0]


def test_schema_table_names_every_field():
    for m in MESSAGES:
        assert m.doc and all(f.doc for f in m.fields), m.name
        schemas().message_class(f"quadsitl.{m.name}")  # builds
    with pytest.raises(KeyError):
        schemas().descriptor_set("nope.Message")


def test_message_index_packing_matches_mcap():
    from mcap.data_stream import RecordBuilder
    from mcap.records import MessageIndex

    from quadsitl.log.mcap_writer import _message_index

    entries = [(i * 4_000_000, i * 97) for i in range(300)]
    builder = RecordBuilder()
    MessageIndex(channel_id=7, records=entries).write(builder)
    assert _message_index(7, entries) == builder.end()


def _random_message(cls, rng):
    """A pymavlink message of cls with random field values of every type (zeros, negatives, ±0.0, NaN, text)."""
    import math
    import struct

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


def test_mavlink_records_encode_as_protobuf_would_for_every_message_type():
    """RecordEncoder's bytes decode to the protobuf record reference_record builds, field for field."""
    import random

    from pymavlink.dialects.v20 import common as mavlink

    from quadsitl.log.mavlink_record import RecordEncoder, reference_record
    from quadsitl.mavlink import codec

    rng = random.Random(3)
    s = schemas()
    mav = codec(7, 191)
    for cls in sorted(set(mavlink.mavlink_map.values()), key=lambda c: c.id):
        pb_class, encoder = s.mavlink_class(cls), RecordEncoder(cls)
        for k in range(4):  # the last one as a MAVLink 1 frame, where the message id fits one
            msg = _random_message(cls, rng)
            mav.seq = k * 60
            if k == 3 and cls.id > 255:
                continue
            raw = msg.pack(mav, force_mavlink1=k == 3)
            expected = reference_record(pb_class, cls, raw, msg).SerializeToString()
            decoded = pb_class.FromString(encoder.encode(raw, msg))
            assert decoded.SerializeToString() == expected, cls.msgname
            assert encoder.encode_with_fields(raw, encoder.encode_fields(msg)) == encoder.encode(raw, msg)


def test_mavlink_records_from_the_frame_bytes_equal_those_from_the_decoded_message():
    """encode_frame (the 250 Hz messages, from the frame alone) gives the record of the message pymavlink decodes from
    the same frame; every message type without char fields has it, signed frames and dropped zeros included."""
    import random

    from pymavlink.dialects.v20 import common as mavlink

    from quadsitl.log.mavlink_record import RecordEncoder, reference_record
    from quadsitl.mavlink import codec

    rng = random.Random(4)
    s = schemas()
    mav = codec(7, 191)
    signed = codec(9, 1)
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(range(32)), True
    checked = 0
    for cls in sorted(set(mavlink.mavlink_map.values()), key=lambda c: c.id):
        if "char" in cls.fieldtypes:
            continue
        pb_class, encoder = s.mavlink_class(cls), RecordEncoder(cls)
        for k, sender in enumerate((mav, mav, signed)):
            sender.seq = 50 + k
            raw = bytes(_random_message(cls, rng).pack(sender))
            received = codec(1, 1).parse_buffer(raw)[0]
            expected = reference_record(pb_class, cls, raw, received).SerializeToString()
            decoded = pb_class.FromString(encoder.encode_frame(raw))
            assert decoded.SerializeToString() == expected, cls.msgname
            checked += 1
    assert checked > 300


def test_the_log_format_doc_holds_the_generated_channel_tables():
    """docs/log-format.md's tables are `python -m quadsitl.log.schema --markdown`: regenerate them when the table changes."""
    from pathlib import Path

    from quadsitl.log.schema import markdown

    doc = (Path(__file__).resolve().parents[1] / "docs" / "log-format.md").read_text()
    assert markdown() in doc
