"""Protobuf wire bytes of our per-frame records in one `struct.pack`, without building protobuf messages.

Filling a protobuf message field by field and serializing it costs ~4 µs; the plant and the autopilot each write three
such records every 250 Hz frame. `FlatEncoder` is built once per schema of the table (quadsitl.log.schema) with the
length of each repeated field, and packs a record from a flat list of its numbers: tags are constants of the struct,
doubles and the table's fixed-width integers are themselves, booleans one varint byte (protobuf decodes written zeros
the same as skipped ones). Repeated fields must have the declared lengths (encode refuses others; the recorders fill a
mixer output not there yet with NaNs). tests/test_log_flat.py holds `encode` and the protobuf fill (`reference`) to
the same decoded message.
"""

from __future__ import annotations

import struct

from quadsitl.log.mavlink_record import FIXED32, FIXED64, LENGTH, VARINT, _tag, varint
from quadsitl.log.schema import MESSAGES, schemas

_DEFS = {m.name: m for m in MESSAGES}
_FIXED_INTEGERS = {"fixed64": ("Q", FIXED64), "fixed32": ("I", FIXED32), "sfixed32": ("i", FIXED32)}


class FlatEncoder:
    """encode(values) → the record's bytes; values: the message's numbers in field order, repeated fields spread.

    `lengths` gives the length of each repeated double field; `nested` gives, for a repeated message field (PidTerms'
    terms), the fixed names of its items: each item is then (name, p, i, d)-shaped with only its doubles in values.
    """

    def __init__(self, schema: str, lengths: dict[str, int] | None = None, nested: dict[str, list[str]] | None = None):
        self.schema = schema
        self.message_class = schemas().message_class(f"quadsitl.{schema}")
        self.lengths = dict(lengths or {})
        codes, args = ["<"], []
        index = 0

        def const(data: bytes) -> None:
            codes.append(f"{len(data)}s")
            args.append(repr(data))

        def values(code: str, n: int) -> None:
            nonlocal index
            codes.append(f"{n}{code}")
            args.extend(f"v[{index + k}]" for k in range(n))
            index += n

        for number, field in enumerate(_DEFS[schema].fields, start=1):
            base, repeated = field.type.removesuffix("[]"), field.type.endswith("[]")
            if repeated and base == "double":
                n = self.lengths[field.name]
                const(_tag(number, LENGTH) + varint(8 * n))
                values("d", n)
            elif repeated and base in _DEFS:  # nested items with fixed names: name, then doubles
                for name in (nested or {})[field.name]:
                    item = self._nested_item_prefix(_DEFS[base], name)
                    item_size = len(item[0]) + sum(len(t) + 8 for t in item[1])
                    const(_tag(number, LENGTH) + varint(item_size) + item[0])
                    for tag in item[1]:
                        const(tag)
                        values("d", 1)
            elif base == "double":
                const(_tag(number, FIXED64))
                values("d", 1)
            elif base == "bool":
                const(_tag(number, VARINT))
                values("B", 1)
            elif base in _FIXED_INTEGERS:
                code, wire_type = _FIXED_INTEGERS[base]
                const(_tag(number, wire_type))
                values(code, 1)
            else:
                raise ValueError(f"{schema}.{field.name}: {field.type} has no flat encoding")
        self.size = index
        layout = struct.Struct("".join(codes))
        self._encode = eval(f"lambda v: _pack({', '.join(args)})", {"_pack": layout.pack})  # noqa: S307 (our table)

    @staticmethod
    def _nested_item_prefix(item_def, name: str) -> tuple[bytes, list[bytes]]:
        """(name field bytes, tags of the double fields) of one nested item (PidTerm: name, p, i, d)."""
        first, *rest = item_def.fields
        assert first.type == "string" and all(f.type == "double" for f in rest), item_def.name
        data = name.encode()
        return _tag(1, LENGTH) + varint(len(data)) + data, [_tag(k, FIXED64) for k in range(2, len(rest) + 2)]

    def encode(self, values) -> bytes:
        """The record's bytes; values as the class doc says (integers and booleans as Python ints or bools)."""
        if len(values) != self.size:
            raise ValueError(f"{self.schema}: {len(values)} values for a record of {self.size}")
        return self._encode(values)

    def reference(self, values):
        """The same record as a protobuf message, filled field by field: the definition `encode` is held to."""
        m = self.message_class()
        k = 0
        for field in _DEFS[self.schema].fields:
            base, repeated = field.type.removesuffix("[]"), field.type.endswith("[]")
            if repeated and base == "double":
                n = self.lengths[field.name]
                getattr(m, field.name).extend(values[k:k + n])
                k += n
            elif repeated:
                raise ValueError("reference: nested items are filled by the caller")
            else:
                setattr(m, field.name, values[k])
                k += 1
        return m


class FoxglovePoseEncoder:
    """The vehicle's pose as `foxglove.FrameTransform` and `foxglove.PoseInFrame` wire bytes, in one struct.pack each
    as FlatEncoder packs ours (filling the protobuf messages and serializing them cost ~4 µs a record, 100 a second
    in the plant). The layout is Foxglove's: Vector3 {x 1, y 2, z 3}, Quaternion {x 1, y 2, z 3, w 4} (doubles),
    Timestamp {seconds 1, nanos 2}; FrameTransform {timestamp 1, parent_frame_id 2, child_frame_id 3, translation 4,
    rotation 5}; PoseInFrame {timestamp 1, frame_id 2, pose 3 {position 1, orientation 2}}. tests/test_log_flat.py
    holds the bytes to what protobuf decodes and encodes."""

    # a Vector3 and a Quaternion, each a length-delimited field: (field tag, length), then tag and value per double
    _BODY = struct.Struct("<2sBdBdBd2sBdBdBdBd")
    _VECTOR_TAGS, _QUATERNION_TAGS = (0x09, 0x11, 0x19), (0x09, 0x11, 0x19, 0x21)
    _VECTOR_SIZE, _QUATERNION_SIZE = 9 * len(_VECTOR_TAGS), 9 * len(_QUATERNION_TAGS)  # a 1-byte tag and 8 bytes each

    def __init__(self, parent_frame_id: str, child_frame_id: str, frame_id: str):
        def string(number: int, text: str) -> bytes:
            data = text.encode()
            return _tag(number, LENGTH) + varint(len(data)) + data

        self._tf_names = string(2, parent_frame_id) + string(3, child_frame_id)
        self._tf_fields = (_tag(4, LENGTH) + varint(self._VECTOR_SIZE),
                           _tag(5, LENGTH) + varint(self._QUATERNION_SIZE))
        self._pose_head = string(2, frame_id) + _tag(3, LENGTH) + varint(self._BODY.size)
        self._pose_fields = (_tag(1, LENGTH) + varint(self._VECTOR_SIZE),
                             _tag(2, LENGTH) + varint(self._QUATERNION_SIZE))

    def _body(self, fields: tuple[bytes, bytes], position, q_wxyz) -> bytes:
        (vx, vy, vz), (qx, qy, qz, qw) = self._VECTOR_TAGS, self._QUATERNION_TAGS
        w, x, y, z = q_wxyz
        return self._BODY.pack(fields[0], vx, position[0], vy, position[1], vz, position[2],
                               fields[1], qx, x, qy, y, qz, z, qw, w)

    @staticmethod
    def _timestamp(t_us: int) -> bytes:
        seconds, micros = divmod(t_us, 1_000_000)
        body = b"\x08" + varint(seconds) + b"\x10" + varint(micros * 1000)
        return b"\x0a" + varint(len(body)) + body

    def transform(self, t_us: int, position, q_wxyz) -> bytes:
        """FrameTransform at t_us: translation `position` (x, y, z), rotation `q_wxyz` (w, x, y, z)."""
        return self._timestamp(t_us) + self._tf_names + self._body(self._tf_fields, position, q_wxyz)

    def pose(self, t_us: int, position, q_wxyz) -> bytes:
        """PoseInFrame at t_us, the same pose."""
        return self._timestamp(t_us) + self._pose_head + self._body(self._pose_fields, position, q_wxyz)
