"""MAVLink 2 framing for the 250 Hz simulator messages, with precompiled structs; pymavlink does everything else.

pymavlink is the reference: `pack` gives the bytes pymavlink's `msg.pack(mav)` gives (and leaves the message's header,
payload, buffer and CRC as pymavlink would), and `decode` gives the message pymavlink's parser gives. They only skip
pymavlink's general machinery (a byte-stream parser, header objects built twice, per-message bookkeeping), which costs
~10 µs per message against ~2 µs here. Only the `HOT` messages, sent and received once per HIL frame or so, and the
most frequent `TELEMETRY` take this path; anything unusual (signed frames, a datagram that is not exactly one frame,
a bad CRC, a parser holding a partial frame) goes to pymavlink, so errors are reported exactly as before.
tests/test_mavlink_fast.py holds both to the same bytes and the same decoded messages.
"""

from __future__ import annotations

import struct
from operator import attrgetter, itemgetter

from pymavlink.dialects.v20 import common as mavlink

HOT = (mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_hil_actuator_controls_message,
       mavlink.MAVLink_hil_gps_message, mavlink.MAVLink_hil_state_quaternion_message)
# the telemetry streams a ground link carries at 10 Hz and more, twice (GCS and API): packed the same way
TELEMETRY = (mavlink.MAVLink_attitude_message, mavlink.MAVLink_attitude_quaternion_message,
             mavlink.MAVLink_local_position_ned_message, mavlink.MAVLink_global_position_int_message)
HEADER = struct.Struct("<BBBBBBBHB")  # magic, length, incompat, compat, seq, system, component, msgid low, high
MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
FRAME_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # header + CRC (unsigned frames)


def _crc_function():
    """CRC-16/MCRF4XX of bytes with a start value: fastcrc's, as pymavlink uses it, or pymavlink's own."""
    if mavlink.mcrf4xx is not None:
        return mavlink.mcrf4xx

    def crc(data: bytes, start: int) -> int:
        c = mavlink.x25crc()
        c.crc = start
        c.accumulate(data)
        return c.crc
    return crc


_crc = _crc_function()


class MessageCodec:
    """Pack and decode one pymavlink message class with its own struct (no char fields: none of the HOT have any)."""

    def __init__(self, cls):
        if "char" in cls.fieldtypes:
            raise ValueError(f"{cls.msgname}: char fields are not supported on the fast path")
        self.cls, self.id, self.struct = cls, cls.id, cls.unpacker
        self.crc_extra = bytes((cls.crc_extra,))
        self.msgid_low, self.msgid_high = cls.id & 0xFFFF, cls.id >> 16
        # wire order (ordered_fieldnames) → flat struct values; arrays take array_length slots each
        self.wire_getter = attrgetter(*cls.ordered_fieldnames)
        self.wire_arrays = [i for i, n in enumerate(cls.array_lengths) if n]
        self.array_lengths = cls.array_lengths
        # flat struct values → the constructor's arguments (declaration order), arrays as lists as pymavlink gives
        start, slots = 0, {}
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
            slots[name] = slice(start, start + n) if n else start
            start += n or 1
        picks = [slots[name] for name in cls.fieldnames]
        self.arg_getter = itemgetter(*picks)
        self.arg_arrays = [i for i, p in enumerate(picks) if isinstance(p, slice)]

    def wire_values(self, msg) -> tuple | list:
        """msg's fields as the struct packs them: wire order, arrays spread out."""
        values = self.wire_getter(msg)
        if not self.wire_arrays:
            return values
        flat = []
        for value, n in zip(values, self.array_lengths):
            if n:
                flat.extend(value[:n])
            else:
                flat.append(value)
        return flat

    def frame(self, values, mav) -> tuple[bytes, bytes, int]:
        """(frame, payload, CRC) of a message given as its wire values, with mav's ids and sequence number."""
        payload = self.struct.pack(*values)
        payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 drops trailing zero bytes, keeps one
        header = HEADER.pack(MAGIC_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                             self.msgid_low, self.msgid_high)
        crc = _crc(self.crc_extra, _crc(payload, _crc(header[1:], 0xFFFF)))
        return header + payload + crc.to_bytes(2, "little"), payload, crc

    def pack(self, msg, mav) -> bytes:
        frame, payload, crc = self.frame(self.wire_values(msg), mav)
        # what pymavlink's pack leaves on the message (the flight log reads the header from it)
        msg._payload, msg._crc, msg._msgbuf = payload, crc, bytearray(frame)
        msg._header = mavlink.MAVLink_header(self.id, 0, 0, len(payload), mav.seq, mav.srcSystem, mav.srcComponent)
        return frame

    def message(self, values):
        """The pymavlink message with these wire values (no header or buffer yet)."""
        args = self.arg_getter(values)
        if self.arg_arrays:
            args = list(args)
            for i in self.arg_arrays:
                args[i] = list(args[i])
        return self.cls(*args)

    def payload_values(self, data: bytes) -> tuple:
        """The struct values (wire order) of the payload of one MAVLink 2 frame of this message (CRC not checked)."""
        length = data[1]
        payload = data[10:10 + length]
        size = self.struct.size
        if length < size:
            payload += bytes(size - length)  # put back the trailing zeros the sender dropped
        elif length > size:
            payload = payload[:size]  # a newer dialect's extensions: ignored, as pymavlink does
        return self.struct.unpack(payload)

    def decode(self, data: bytes):
        """The message in one whole unsigned frame, or None if its CRC is wrong."""
        length = data[1]
        crc = data[-2] | data[-1] << 8
        if _crc(self.crc_extra, _crc(data[1:-2], 0xFFFF)) != crc:
            return None
        msg = self.message(self.payload_values(data))
        msg._msgbuf = bytearray(data)
        msg._payload = msg._msgbuf[6:-2]  # (sic) pymavlink's offset
        msg._crc = crc
        msg._header = mavlink.MAVLink_header(self.id, data[2], data[3], length, data[4], data[5], data[6])
        return msg


CODECS = {cls: MessageCodec(cls) for cls in HOT + TELEMETRY}
BY_ID = {codec.id: codec for codec in CODECS.values()}


def pack(msg, mav) -> bytes:
    """msg.pack(mav), by the fast path when it applies."""
    codec = CODECS.get(type(msg))
    if codec is None or mav.signing.sign_outgoing:
        return msg.pack(mav)
    return codec.pack(msg, mav)


def renumber(frame: bytes, seq: int, crc_extra: int) -> bytes | None:
    """An unsigned MAVLink 2 frame with another sequence number (and so another CRC); None for any other frame."""
    if frame[0] != MAGIC_V2 or frame[2] & mavlink.MAVLINK_IFLAG_SIGNED:
        return None
    body = frame[1:4] + bytes((seq,)) + frame[5:-2]
    crc = _crc(bytes((crc_extra,)), _crc(body, 0xFFFF))
    return frame[:1] + body + crc.to_bytes(2, "little")


def decode(data: bytes):
    """The message a datagram holds, if it is exactly one plain frame of a type here (HOT, TELEMETRY); None: ask
    pymavlink."""
    if len(data) < FRAME_OVERHEAD or data[0] != MAGIC_V2 or data[2] or len(data) != FRAME_OVERHEAD + data[1]:
        return None
    codec = BY_ID.get(data[7] | data[8] << 8 | data[9] << 16)
    return codec.decode(data) if codec is not None else None
