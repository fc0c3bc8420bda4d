"""A MAVLink message as a flight-log record (schema `mavlink.NAME`, schema.py): the raw frame, its header, every field.

`reference_record` builds the record as the protobuf class the schema generates: the definition. `RecordEncoder` writes
the same record's protobuf wire bytes directly, from functions generated per message class, because the protobuf path
costs ~5 µs a message and the HIL link alone logs a few per 250 Hz frame. The bytes are a valid encoding of the same
message (fields in number order; zeros written rather than skipped, which protobuf allows and decodes the same):
tests/test_logging_format.py decodes both for every field type and finds them equal.
"""

from __future__ import annotations

import keyword
import struct
from functools import cached_property

from quadsitl.log.schema import MAVLINK_HEADER, mavlink_fields
from quadsitl.mavlink_fast import MAGIC_V2  # a frame starting otherwise is MAVLink 1

VARINT, FIXED64, LENGTH, FIXED32 = 0, 1, 2, 5
FIXED = {"float": ("f", FIXED32), "double": ("d", FIXED64)}
_SMALL = [bytes((v,)) for v in range(128)]


def varint(value: int) -> bytes:
    """Protobuf base-128 varint; negative numbers as their 64-bit two's complement (int32 and int64 alike)."""
    if 0 <= value < 128:
        return _SMALL[value]
    if value < 0:
        value += 1 << 64
    out = []
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _tag(number: int, wire_type: int) -> bytes:
    return varint(number << 3 | wire_type)


def _strings(value) -> str:
    """A char[] field as the record's string: pymavlink gives bytes (latin-1 keeps every byte)."""
    return value if isinstance(value, str) else bytes(value).decode("latin-1")


def reference_record(pb_class, msg_class, raw: bytes, msg):
    """The record as the protobuf message (what RecordEncoder's bytes decode to)."""
    values = {}
    for name, kind, _ in mavlink_fields(msg_class):
        value = getattr(msg, name)
        values[name] = _strings(value) if kind == "string" else value
    header = msg.get_header()
    return pb_class(raw_frame=bytes(raw), src_system=header.srcSystem, src_component=header.srcComponent,
                    packet_seq=header.seq, **values)


class RecordEncoder:
    """The protobuf bytes of one pymavlink message class's records, without building protobuf messages.

    Functions are generated per class, each when first needed: the header part from a frame's bytes `lambda raw:
    b"".join([...])` (MAVLink 2 or 1) and the fields part from a message object `lambda m: ...`, apart (a message sent
    on two links is encoded once); or the whole record from a MAVLink 2 frame's bytes alone (`encode_frame`). Each
    joins the record's fields in number order: the raw frame and header varints, runs of fixed-width scalars in one
    precompiled struct each (tags as constants), varints, strings and arrays through the helpers below.
    Written zeros decode like skipped ones."""

    def __init__(self, msg_class):
        self.msg_class = msg_class
        self._env = {"varint": varint, "_string": _string_field, "_varints": _varint_array, "_RAW": _RAW_TAG}

    # each function is generated the first time it is needed (compiling one costs ~0.3 ms)
    def _compile(self, arguments: str, parts: str):
        return eval(f"lambda {arguments}: b''.join([{parts}])", self._env)  # noqa: S307 (generated here)

    @cached_property
    def _encode_head_v2(self):
        """The header part from a MAVLink 2 frame's own bytes: system, component, sequence."""
        return self._compile("raw", self._head(("raw[5]", "raw[6]", "raw[4]")))

    @cached_property
    def _encode_head_v1(self):
        return self._compile("raw", self._head(("raw[3]", "raw[4]", "raw[2]")))

    @cached_property
    def _encode_fields(self):
        """The fields part from the message object: a message sent on several links has one."""
        def attribute(name: str) -> str:
            return f"m.{name}" if name.isidentifier() and not keyword.iskeyword(name) else f"getattr(m, {name!r})"

        return self._compile("m", self._fields(self.msg_class, attribute))

    @cached_property
    def _encode_frame(self):
        """The whole record from a MAVLink 2 frame's own bytes: the payload unpacked with the message's struct
        (trailing zeros the sender dropped put back, a newer dialect's extensions ignored, as pymavlink does), then
        every field."""
        cls = self.msg_class
        slots, start = {}, 0
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
            slots[name] = f"v[{start}:{start + n}]" if n else f"v[{start}]"
            start += n or 1
        size = cls.unpacker.size
        self._env.update(_unpack=cls.unpacker.unpack, _pad=[bytes(size - n) for n in range(size + 1)])
        head = self._head(("raw[5]", "raw[6]", "raw[4]"))
        source = (f"def encode(raw):\n"
                  f"    n = raw[1]\n"
                  f"    v = _unpack(raw[10:10 + n] + _pad[n] if n < {size} else raw[10:{10 + size}])\n"
                  f"    return b''.join([{head}, {self._fields(cls, slots.__getitem__)}])\n")
        exec(source, self._env)  # noqa: S102 (generated here)
        return self._env.pop("encode")

    def prepare(self, from_frame_bytes: bool) -> None:
        """Generate now the functions a MAVLink 2 record will need (encode_frame's, or encode's), not in a frame."""
        if from_frame_bytes:
            self._encode_frame
        else:
            self._encode_head_v2, self._encode_fields

    def _constant(self, value) -> str:
        key = f"_c{len(self._env)}"
        self._env[key] = value
        return key

    def _head(self, header: tuple[str, str, str]) -> str:
        """The record's raw frame and header fields, from the system, component and sequence expressions."""
        system, component, seq = header
        # a byte's field (tag and varint) is a table lookup: no call for the header and the uint8_t fields
        return ", ".join(["_RAW, varint(len(raw)), raw", f"{self._constant(_byte_fields(2))}[{system}]",
                          f"{self._constant(_byte_fields(3))}[{component}]",
                          f"{self._constant(_byte_fields(4))}[{seq}]"])

    def _fields(self, msg_class, value_of) -> str:
        """The message's fields, in number order, from each field's value expression (value_of(name)); the
        constants go into self._env."""
        constant = self._constant
        parts = []
        run: list[tuple[bytes, str, str]] = []  # consecutive fixed-width scalars: tag, struct code, attribute

        def end_run() -> None:
            if run:
                layout = struct.Struct("<" + "".join(f"{len(tag)}s{code}" for tag, code, _ in run))
                args = ", ".join(f"{constant(tag)}, {attr}" for tag, _, attr in run)
                parts.append(f"{constant(layout.pack)}({args})")
                run.clear()

        first = len(MAVLINK_HEADER) + 1
        lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths))
        ctypes = dict(zip(msg_class.fieldnames, msg_class.fieldtypes))
        for number, (name, kind, ptype) in enumerate(mavlink_fields(msg_class), start=first):
            attr = value_of(name)
            base = ptype.removesuffix("[]")
            if kind == "scalar" and base in FIXED:
                code, wire_type = FIXED[base]
                run.append((_tag(number, wire_type), code, attr))
                continue
            end_run()
            if kind == "scalar" and ctypes[name] == "uint8_t":
                parts.append(f"{constant(_byte_fields(number))}[{attr}]")
            elif kind == "scalar":
                parts.append(f"{constant(_tag(number, VARINT))} + varint({attr})")
            elif kind == "string":
                parts.append(f"_string({constant(_tag(number, LENGTH))}, {attr})")
            elif base in FIXED:
                parts.append(f"{constant(_fixed_array(number, FIXED[base][0], lengths[name]))}({attr})")
            else:
                parts.append(f"_varints({constant(_tag(number, LENGTH))}, {attr})")
        end_run()
        return ", ".join(parts)

    def encode(self, raw: bytes, msg) -> bytes:
        """The record of msg (pymavlink message) sent or received as the frame raw."""
        return self.encode_with_fields(raw, self._encode_fields(msg))

    def encode_fields(self, msg) -> bytes:
        """The fields part of msg's record (encode_with_fields puts a frame's header part before it)."""
        return self._encode_fields(msg)

    def encode_with_fields(self, raw: bytes, fields: bytes) -> bytes:
        """The record of the frame raw, given encode_fields of its message."""
        head = self._encode_head_v2 if raw[0] == MAGIC_V2 else self._encode_head_v1
        return head(raw) + fields

    def encode_frame(self, raw: bytes) -> bytes:
        """The same record from the MAVLink 2 frame raw alone: no message object needed."""
        return self._encode_frame(raw)


def _byte_fields(number: int) -> list[bytes]:
    """Field `number`'s bytes (tag and varint) for each value 0..255."""
    tag = _tag(number, VARINT)
    return [tag + varint(v) for v in range(256)]


def _string_field(tag: bytes, value) -> bytes:
    data = _strings(value).encode()
    return tag + varint(len(data)) + data


def _fixed_array(number: int, code: str, length: int):
    """The packed field of a float/double array, from a struct of its full length (any other length also works)."""
    tag = _tag(number, LENGTH)
    layout = struct.Struct(f"<{length}{code}")
    prefix = tag + varint(layout.size)

    def encode(values) -> bytes:
        if len(values) == length:
            return prefix + layout.pack(*values)
        data = struct.pack(f"<{len(values)}{code}", *values)
        return tag + varint(len(data)) + data
    return encode


def _varint_array(tag: bytes, values) -> bytes:
    data = b"".join(varint(v) for v in values)
    return tag + varint(len(data)) + data


_RAW_TAG = _tag(1, LENGTH)
