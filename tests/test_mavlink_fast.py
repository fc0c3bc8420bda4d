"""The fast MAVLink path gives pymavlink's bytes and pymavlink's decoded messages, and hands it everything unusual."""

import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsitl import mavlink_fast
from quadsitl.mavlink import UdpLink, codec

INT_RANGES = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1), "uint16_t": (0, 2**16 - 1),
              "int16_t": (-2**15, 2**15 - 1), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
              "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}


def _value(rng: random.Random, ctype: str, zero: bool):
    if zero:
        return 0.0 if ctype in ("float", "double") else 0
    if ctype == "float":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]  # exactly representable
    if ctype == "double":
        return rng.uniform(-1e6, 1e6)
    return rng.randint(*INT_RANGES[ctype])


def _random_args(cls, rng: random.Random, zero_share: float) -> list:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        if n:
            args.append([_value(rng, ctype, rng.random() < zero_share) for _ in range(n)])
        else:
            args.append(_value(rng, ctype, rng.random() < zero_share))
    return args


def _cases():
    rng = random.Random(5)
    for cls in mavlink_fast.CODECS:
        for k in range(15):
            # plain, many zeros (trailing-zero truncation, all-zero payloads), then the extensions left at zero
            share = (0.0, 0.5, 1.0)[k % 3]
            yield cls, _random_args(cls, rng, share)


CASES = list(_cases())


@pytest.mark.parametrize("cls,args", CASES, ids=[f"{c.msgname}-{i}" for i, (c, _) in enumerate(CASES)])
def test_pack_gives_pymavlink_bytes_and_message_state(cls, args):
    mav_ref, mav_fast = codec(7, 51), codec(7, 51)
    mav_ref.seq = mav_fast.seq = 200
    ref, fast = cls(*args), cls(*args)
    expected = ref.pack(mav_ref)
    assert mavlink_fast.pack(fast, mav_fast) == expected
    assert bytes(fast.get_msgbuf()) == bytes(ref.get_msgbuf()) and fast.get_crc() == ref.get_crc()
    assert bytes(fast.get_payload()) == bytes(ref.get_payload())
    assert vars(fast.get_header()) == vars(ref.get_header())


@pytest.mark.parametrize("cls,args", CASES, ids=[f"{c.msgname}-{i}" for i, (c, _) in enumerate(CASES)])
def test_send_values_sends_what_send_sends_numbered_and_taps_the_bytes(cls, args):
    receiver = UdpLink("rx", 1, 1)
    sent = []
    by_message = UdpLink("a", 7, 51, remote=receiver.local, tap=lambda *a: sent.append(a))
    by_values = UdpLink("b", 7, 51, remote=receiver.local, tap=lambda *a: sent.append(a))
    try:
        by_message.mav.seq = by_values.mav.seq = 255
        values = mavlink_fast.CODECS[cls].wire_values(cls(*args))
        for _ in range(2):  # the second frame carries the next sequence number, wrapped to 0
            expected = by_message.send(cls(*args))
            assert by_values.send_values(cls, values) == expected
        assert by_message.mav.seq == by_values.mav.seq == 1 and expected[4] == 0
        (_, _, raw, msg), (_, _, raw_v, msg_v) = sent[-2:]
        assert raw_v == raw and msg_v is None and mavlink_fast.decode(raw_v) == msg
    finally:
        for link in (receiver, by_message, by_values):
            link.close()


def test_a_frame_packed_again_by_another_link_is_what_that_link_would_pack():
    rng = random.Random(8)
    first, second = UdpLink("a", 1, 1), UdpLink("b", 1, 1)
    try:
        second.mav.seq = 77
        for cls in (mavlink.MAVLink_attitude_message, mavlink.MAVLink_global_position_int_message,
                    mavlink.MAVLink_sys_status_message, mavlink.MAVLink_hil_sensor_message):
            args = _random_args(cls, rng, 0.3)
            frame = first.pack(cls(*args))
            expected = cls(*args).pack(_seq_codec(second.mav.seq))
            assert second.pack_again(frame, cls(*args)) == expected
        assert second.mav.seq == 81
    finally:
        first.close()
        second.close()


def _seq_codec(seq):
    mav = codec(1, 1)
    mav.seq = seq
    return mav


@pytest.mark.parametrize("cls,args", CASES, ids=[f"{c.msgname}-{i}" for i, (c, _) in enumerate(CASES)])
def test_decode_gives_pymavlink_message(cls, args):
    data = cls(*args).pack(codec(3, 1))
    ref = codec(1, 1).parse_buffer(data)[0]
    fast = mavlink_fast.decode(data)
    assert type(fast) is type(ref) and fast == ref
    assert fast.to_dict() == ref.to_dict() == {"mavpackettype": cls.msgname, **dict(zip(cls.fieldnames, args))}
    assert [type(getattr(fast, n)) for n in cls.fieldnames] == [type(getattr(ref, n)) for n in cls.fieldnames]
    assert fast.get_msgbuf() == ref.get_msgbuf() and fast.get_payload() == ref.get_payload()
    assert vars(fast.get_header()) == vars(ref.get_header())
    assert (fast.get_signed(), fast.get_link_id()) == (ref.get_signed(), ref.get_link_id())


def test_everything_else_is_left_to_pymavlink():
    mav = codec(1, 1)
    sensor = mavlink.MAVLink_hil_sensor_message(1, *[0.5] * 13, 7, 0).pack(mav)
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)
    assert mavlink_fast.decode(heartbeat) is None  # not a HOT message
    assert mavlink_fast.decode(sensor + heartbeat) is None  # two frames in one datagram
    assert mavlink_fast.decode(sensor[:-1]) is None  # truncated
    corrupt = bytearray(sensor)
    corrupt[12] ^= 0xFF
    assert mavlink_fast.decode(bytes(corrupt)) is None  # bad CRC: pymavlink reports it
    signed = bytearray(sensor)
    signed[2] = mavlink.MAVLINK_IFLAG_SIGNED
    assert mavlink_fast.decode(bytes(signed)) is None
    # a non-HOT message is packed by pymavlink itself
    msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    assert mavlink_fast.pack(msg, mav) == heartbeat


def test_udp_link_decodes_hot_and_other_messages_and_counts_garbage():
    a, b = UdpLink("a", 1, 51), UdpLink("b", 1, 1, remote=None)
    try:
        a.remote = b.local
        sensor = mavlink.MAVLink_hil_sensor_message(4000, *[0.25] * 13, 0x1FFF, 0)
        a.send(sensor)
        a.send_bytes(b"\xfd\x05garbage")  # a partial frame left in b's parser for a's address ...
        a.send(sensor)  # ... so this one must go through pymavlink, which reports the garbage
        a.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        corrupt = bytearray(mavlink_fast.pack(sensor, a.mav))
        corrupt[15] ^= 0x01
        a.send_bytes(bytes(corrupt))
        import time

        deadline = time.monotonic() + 2.0
        got = []
        while time.monotonic() < deadline and len(got) < 2:
            b.wait(0.1)
            got += [m.get_type() for m, _ in b.receive()]
        assert got[0] == "HIL_SENSOR" and "HEARTBEAT" in got
        assert b.bad >= 1
    finally:
        a.close()
        b.close()
