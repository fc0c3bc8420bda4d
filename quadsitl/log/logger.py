"""`python -m quadsitl.log.logger`: the logger process. Reads records from its standard input (the pipe of
quadsitl/log/pipe.py), builds the protobuf messages, writes the MCAP file (quadsitl/log/writer.py) and feeds the live
rerun view (quadsitl/log/view.py).

It runs beside the process that started it, on the other core: the frame loop there only hands bytes over. MAVLink
frames are decoded with the message's struct (quadsitl.mavlink_fast.MessageCodec: every message without text fields)
or pymavlink (text fields, MAVLink 1); our records are built from the fixed layouts the recorders declared. Each
message kind is one protobuf object filled again for every record, and goes to mcap's Writer as it comes: at
~1,500 messages per simulated second, what the logger does per message is what logging costs. The file is
finished when the pipe ends (the parent closed it, exited or was killed), and on SIGTERM once what is in the pipe has
been read; SIGINT and SIGHUP are ignored (a terminal's Ctrl-C reaches the whole process group: the parent decides).
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import signal
import struct
import sys
import time
from importlib import import_module
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from quadsitl import mavlink_fast
from quadsitl.log.pipe import DECLARE, HEADER
from quadsitl.log.schema import mavlink_fields, schemas
from quadsitl.log.writer import FLUSH_SIM_S, FLUSH_WALL_S, FlightLog
from quadsitl.process import whole_lines

READ_BYTES = 1 << 20
POLL_S = 0.02  # the shortest pause between reads of the pipe
POLL_MAX_S = 0.25  # the longest (a live view: POLL_VIEW_S)
POLL_VIEW_S = 0.05
POLL_FILL = 0.5  # a pause lasts until the pipe is expected to be this full, at the rate of the last reads
F_GETPIPE_SZ = getattr(fcntl, "F_GETPIPE_SZ", 1032)
DRAIN_QUIET_S = 0.5  # after SIGTERM: the pipe silent this long is its end
TIMESTAMP = "google.protobuf.Timestamp"


def message_class(schema: str):
    """The protobuf class of one of our schemas ('quadsitl.X') or a Foxglove one ('foxglove.X')."""
    package, _, name = schema.partition(".")
    if package == "foxglove":
        return getattr(import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)
    return schemas().message_class(schema)


# --- our records: messages from a record of doubles ----------------------------------------------------------
# Each message kind is one protobuf object, made once and filled again for every record (setting a field costs a
# fraction of what building a message from keyword arguments does); every field of the spec is set each time, the
# others never, so what it serializes to is what a new message would.
def _convert(field) -> Callable | None:
    """How a double becomes this field's value: None for a double or float field (as it is)."""
    f = field
    if f.type == f.TYPE_BOOL:
        return bool
    if f.type in (f.TYPE_DOUBLE, f.TYPE_FLOAT):
        return None
    return int


def _is_run(indices: list) -> bool:
    return bool(indices) and all(isinstance(i, int) for i in indices) and \
        indices == list(range(indices[0], indices[0] + len(indices)))


class _Filled:
    """A message (descriptor) kept for a fields spec (LogPipe.doubles_record) and filled again for every record:
    fill(v, t), v the record's doubles, t its time (µs). What never changes (constants, the items of a repeated
    message) is set once; every other field, at any depth, is one entry of a flat list naming the object it is set on
    (the message or one of its sub-messages, which stay the same objects), so a record costs one short loop per kind
    of field, not a walk of the spec."""

    def __init__(self, cls, spec: dict):
        self.message = cls()
        self.scalars: list[tuple[object, str, int]] = []  # a double of the record, as it is
        self.converted: list[tuple[object, str, int, Callable]] = []  # to an integer or a boolean
        self.runs: list[tuple[object, slice]] = []  # (repeated field, slice): a run of doubles
        self.lists: list[tuple[object, list[int], Callable]] = []  # (repeated field, indices, convert): any other
        self.scaled: list[tuple[object, str, int, float]] = []
        self.times: list[tuple[object, str]] = []  # the record's time in µs
        self.stamps: list[object] = []  # google.protobuf.Timestamp sub-messages: the record's time
        self._add(self.message, spec)

    def _add(self, m, spec: dict) -> None:
        fields = m.DESCRIPTOR.fields_by_name
        unknown = sorted(set(spec) - set(fields))
        if unknown:
            raise ValueError(f"{m.DESCRIPTOR.full_name} has no field {unknown[0]!r}")
        for name, s in spec.items():
            field = fields[name]
            convert = _convert(field)
            if isinstance(s, str):
                if s != "@t":
                    setattr(m, name, s)
                elif field.message_type is not None and field.message_type.full_name == TIMESTAMP:
                    self.stamps.append(getattr(m, name))
                else:
                    self.times.append((m, name))
            elif isinstance(s, int):
                if convert is None:
                    self.scalars.append((m, name, s))
                else:
                    self.converted.append((m, name, s, convert))
            elif isinstance(s, list) and s and isinstance(s[0], dict):
                items = getattr(m, name)
                for item in s:
                    self._add(items.add(), item)
            elif isinstance(s, list) and convert is None and _is_run(s):
                self.runs.append((getattr(m, name), slice(s[0], s[0] + len(s))))
            elif isinstance(s, list):
                self.lists.append((getattr(m, name), s, convert or float))
            elif isinstance(s, dict) and "@" in s:
                self.scaled.append((m, name, s["@"], float(s.get("scale", 1.0))))
            elif isinstance(s, dict):
                self._add(getattr(m, name), s)
            else:
                raise ValueError(f"field {field.full_name}: cannot take {s!r}")

    def fill(self, v: tuple, t: int):
        """The message, with this record's values."""
        for m, name, i in self.scalars:
            setattr(m, name, v[i])
        for m, name, i, convert in self.converted:
            setattr(m, name, convert(v[i]))
        for repeated, part in self.runs:
            repeated[:] = v[part]
        for repeated, indices, convert in self.lists:
            repeated[:] = [convert(v[i]) for i in indices]
        for m, name, i, scale in self.scaled:
            setattr(m, name, v[i] * scale)
        for m, name in self.times:
            setattr(m, name, t)
        for stamp in self.stamps:
            stamp.seconds, stamp.nanos = t // 1_000_000, t % 1_000_000 * 1000
        return self.message


# --- MAVLink records -------------------------------------------------------------------------------------------
def _text(value) -> str:
    """A char[] field as the record's string: pymavlink gives bytes or str (latin-1 keeps every byte)."""
    return value if isinstance(value, str) else bytes(value).decode("latin-1")


def _codec(cls) -> mavlink_fast.MessageCodec | None:
    """The struct codec of a message without text fields (those go through pymavlink)."""
    try:
        return mavlink_fast.MessageCodec(cls)
    except ValueError:
        return None


class MavlinkRecords:
    """MAVLink frames → `mavlink.NAME` records (schema.mavlink_file_proto): the raw frame, its header, every field."""

    def __init__(self):
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self._builders: dict[int, tuple] = {}  # msgid → (pymavlink class, protobuf class, build(raw))

    def builder(self, raw: bytes) -> tuple | None:
        """(pymavlink class, protobuf class, build(raw) → message or None) of a frame's message type; None if the
        frame is neither MAVLink 2 nor 1, or of a type we do not know."""
        if raw[0] == mavlink_fast.MAGIC_V2 and len(raw) > 9:
            msgid = raw[7] | raw[8] << 8 | raw[9] << 16
        elif raw[0] == mavlink.PROTOCOL_MARKER_V1 and len(raw) > 5:
            msgid = raw[5]
        else:
            return None
        entry = self._builders.get(msgid)
        if entry is None:
            cls = mavlink.mavlink_map.get(msgid)
            if cls is None:
                return None
            pb = schemas().mavlink_class(cls)
            codec = mavlink_fast.BY_ID.get(msgid) or _codec(cls)
            entry = self._builders[msgid] = (cls, pb, self._fast(codec, pb) if codec else self._decoded(cls, pb))
        return entry

    def _fast(self, codec, pb) -> Callable[[bytes], object]:
        """From a MAVLink 2 frame's own payload with the message's struct (quadsitl.mavlink_fast.MessageCodec), into
        one protobuf message filled again for every frame (setting a field costs a tenth of what building a message
        from keyword arguments does; every field is set each time); a MAVLink 1 frame through pymavlink."""
        cls, payload_values, slow = codec.cls, codec.payload_values, self._decoded(codec.cls, pb)
        args = codec.arg_getter  # struct values → the fields in declaration order (an array as a tuple)
        arrays = set(codec.arg_arrays)
        scalars = [(i, name) for i, name in enumerate(cls.fieldnames) if i not in arrays]
        array_fields = [(i, name) for i, name in enumerate(cls.fieldnames) if i in arrays]
        single = len(cls.fieldnames) == 1  # then arg_getter gives the one value, not a tuple
        msg = pb()

        def build(raw: bytes):
            if raw[0] != mavlink_fast.MAGIC_V2:
                return slow(raw)
            values = args(payload_values(raw))
            if single:
                values = (values,)
            msg.raw_frame, msg.src_system, msg.src_component, msg.packet_seq = raw, raw[5], raw[6], raw[4]
            for i, name in scalars:
                setattr(msg, name, values[i])
            for i, name in array_fields:
                getattr(msg, name)[:] = values[i]
            return msg
        return build

    def _decoded(self, cls, pb) -> Callable[[bytes], object]:
        """Through pymavlink's decoder (checks the CRC; None if the frame does not decode)."""
        fields = [(name, kind == "string") for name, kind, _ in mavlink_fields(cls)]
        decode = self.parser.decode

        def build(raw: bytes):
            try:
                msg = decode(bytearray(raw))
            except Exception:  # pymavlink raises on a frame it cannot decode
                return None
            header = msg.get_header()
            values = {name: _text(getattr(msg, name)) if text else getattr(msg, name) for name, text in fields}
            return pb(raw_frame=raw, src_system=header.srcSystem, src_component=header.srcComponent,
                      packet_seq=header.seq, **values)
        return build


# --- the logger ------------------------------------------------------------------------------------------------
def open_view(view: dict, process: str):
    """The live rerun view a parent asked for: {"options": LiveOptions as a dict, "rotor_positions",
    "max_speed_rad_s"}."""
    from quadsitl.log.live import LiveOptions
    from quadsitl.log.view import FlightView

    return FlightView.open(LiveOptions(**view["options"]), view["rotor_positions"], view["max_speed_rad_s"],
                           process=process)


class Logger:
    """The records of one stream, into a FlightLog and/or a live view."""

    def __init__(self):
        self.log: FlightLog | None = None
        self.view = None
        self.process = "logger"
        self.handlers: dict[int, Callable[[int, bytes], None]] = {}
        self.mavlink = MavlinkRecords()
        self.records = self.undecodable = 0
        self.dropped = {"dropped_batches": 0, "dropped_records": 0}
        self.latest_us = 0
        self.flush_due_us = int(FLUSH_SIM_S * 1e6)
        self.flush_wall_at = time.monotonic() + FLUSH_WALL_S
        self.unflushed = False
        self._said: set[str] = set()

    def say_once(self, what: str, text: str) -> None:
        if what not in self._said:
            self._said.add(what)
            print(f"{self.process} logger: {text}", file=sys.stderr, flush=True)

    # --- declarations -------------------------------------------------------------------------------------------
    def declare(self, data: bytes) -> None:
        decl = json.loads(data)
        kind = decl["kind"]
        if "start" in decl:
            self._start(decl["start"])
        elif "channel" in decl:
            self.handlers[kind] = self._bytes_channel(**decl["channel"])
        elif "doubles" in decl:
            self.handlers[kind] = self._doubles(**decl["doubles"])
        elif "mavlink" in decl:
            self.handlers[kind] = self._mavlink_link(**decl["mavlink"])
        elif "end" in decl:
            self.dropped.update(decl["end"])

    def _start(self, start: dict) -> None:
        self.process = start["process"]
        if start.get("path") is not None:  # the parent created it (so a bad --log-dir was its error, not ours)
            self.path = start["path"]
            self.log = FlightLog(open(self.path, "wb"), start["metadata"])
        if start.get("view"):
            try:
                self.view = open_view(start["view"], self.process)
            except Exception as exc:  # the flight goes on without its view
                self.say_once("view", f"no live view ({type(exc).__name__}: {exc})")

    def _viewed(self, topic: str) -> bool:
        return self.view is not None and topic in self.view.handlers

    def _bytes_channel(self, topic: str, schema: str) -> Callable[[int, bytes], None]:
        cls = message_class(schema)
        log, viewed = self.log, self._viewed(topic)
        cid = log.channel(topic, cls) if log else None

        def handle(t: int, data: bytes) -> None:
            if cid is not None:
                log.write(cid, t, data)
            if viewed:
                self.view.add(topic, t, cls.FromString(data))
        return handle

    def _doubles(self, size: int, messages: list[dict], flags: int | None) -> Callable[[int, bytes], None]:
        unpack = struct.Struct(f"<{size}d").unpack
        log = self.log
        outputs = []
        for m in messages:
            cls = message_class(m["schema"])
            topic, viewed = m["topic"], self._viewed(m["topic"])
            cid = log.channel(topic, cls) if log else None
            if cid is not None or viewed:
                outputs.append((m.get("when", 0), cid, topic, viewed, _Filled(cls, m["fields"]).fill))
        write = log.write if log else None

        def handle(t: int, data: bytes) -> None:
            v = unpack(data)
            bits = int(v[flags]) if flags is not None else 0
            for when, cid, topic, viewed, fill in outputs:
                if when and not bits & when:
                    continue
                msg = fill(v, t)
                if cid is not None:
                    write(cid, t, msg.SerializeToString())
                if viewed:  # the view takes the values out at once (the message is filled again next record)
                    self.view.add(topic, t, msg)
        return handle

    def _mavlink_link(self, link: str, direction: str) -> Callable[[int, bytes], None]:
        log, records = self.log, self.mavlink
        channels: dict[int, int] = {}  # msgid → channel id

        def handle(t: int, raw: bytes) -> None:
            if log is None:
                return
            entry = records.builder(raw)
            if entry is None:
                raise ValueError("not a MAVLink frame of a known message")
            cls, pb, build = entry
            msg = build(raw)
            if msg is None:
                raise ValueError(f"a {cls.msgname} frame that does not decode")
            cid = channels.get(cls.id)
            if cid is None:
                cid = channels[cls.id] = log.channel(f"/mavlink/{link}/{direction}/{cls.msgname}", pb,
                                                     {"link": link, "direction": direction, "msgid": str(cls.id)})
            log.write(cid, t, msg.SerializeToString())
        return handle

    # --- records ------------------------------------------------------------------------------------------------
    def feed(self, buf: bytes | bytearray) -> int:
        """Handle every whole record in buf; returns how many bytes that was."""
        pos, end, size = 0, len(buf), HEADER.size
        unpack, handlers = HEADER.unpack_from, self.handlers
        latest, records, due = self.latest_us, 0, self.flush_due_us
        while end - pos >= size:
            length, kind, t = unpack(buf, pos)
            start = pos + size
            if end - start < length:
                break
            pos = start + length
            data = bytes(buf[start:pos])  # one copy from bytes (run() reads into bytes), two from a bytearray
            if kind == DECLARE:
                self.declare(data)
                continue
            records += 1
            if t > latest:
                latest = t
                if latest >= due:  # a chunk every FLUSH_SIM_S, however much one read brought
                    self.latest_us, self.unflushed = latest, True
                    self.flush()
                    due = self.flush_due_us
            try:
                handlers[kind](t, data)
            except Exception as exc:  # one bad record costs that record
                self.undecodable += 1
                self.say_once(f"bad{kind}", f"a record it cannot use ({type(exc).__name__}: {exc}); counted in the "
                                            "log's quadsitl_log metadata")
        self.records += records
        self.latest_us = latest
        self.unflushed = True
        return pos

    def flush(self) -> None:
        if self.log is not None and self.unflushed:
            self.log.flush()
        self.unflushed = False
        self.flush_due_us = self.latest_us + int(FLUSH_SIM_S * 1e6)
        self.flush_wall_at = time.monotonic() + FLUSH_WALL_S

    def finish(self, leftover: int) -> None:
        """The last records, the summary: the file is whole."""
        if self.log is not None:
            stats = {"records": str(self.records), "undecodable_records": str(self.undecodable),
                     "cut_bytes": str(leftover), **{k: str(v) for k, v in self.dropped.items()},
                     "logger_cpu_s": f"{time.process_time():.3f}"}
            self.log.add_metadata("quadsitl_log", stats)
            self.log.close()
        if self.view is not None:
            self.view.close()

    def run(self, fd: int = 0) -> None:
        """Read the stream to its end (or, after SIGTERM, until it is quiet), then finish.

        The pipe is read in pauses, not waited on: a reader blocked on a pipe is woken by every write, which costs
        the writer (the frame loop) a wake-up per frame and the machine a context switch. A pause lasts until the pipe
        is about POLL_FILL full at the rate the last reads found (POLL_S to POLL_MAX_S): a lockstep run at ×25 is
        read every ~0.15 s in batches of thousands of records (in time-sliced pairs, `quadsitl bench stack`'s way, a
        logging cost of 31 % against 38 % for a read every 20 ms, in one run of five pairs). The pause ends at once
        when the writer closes the pipe (POLLHUP), so the file is finished as soon as the stream ends."""
        terminated = []
        signal.signal(signal.SIGTERM, lambda signum, frame: terminated.append(signum))
        os.set_blocking(fd, False)
        try:
            capacity = fcntl.fcntl(fd, F_GETPIPE_SZ)
        except OSError:  # not a pipe (a file, in tests)
            capacity = 1 << 16
        hangup = select.poll()
        hangup.register(fd, 0)  # no events asked for: only POLLHUP (the writer has gone) ends a pause early
        buf = b""  # what is left of the last read: a record cut by the read's end
        quiet_since = None
        emptied, arrived = time.monotonic(), 0  # when the pipe was last read empty; bytes read since
        while True:
            try:
                data = os.read(fd, READ_BYTES)
            except BlockingIOError:
                data = None
            if data == b"":
                break  # the parent closed the pipe, exited or was killed
            if data:
                arrived += len(data)
                buf = buf + data if buf else data
                buf = buf[self.feed(buf):]
                quiet_since = None
            elif terminated:
                now = time.monotonic()
                quiet_since = quiet_since or now
                if now - quiet_since >= DRAIN_QUIET_S:
                    break  # SIGTERM, and the pipe has been drained
            if time.monotonic() >= self.flush_wall_at:
                self.flush()
            if not data or len(data) < READ_BYTES // 4:
                now = time.monotonic()
                rate = arrived / max(now - emptied, 1e-3)  # bytes per second into the pipe, lately
                longest = POLL_VIEW_S if self.view is not None else POLL_MAX_S
                pause = min(max(POLL_FILL * capacity / rate if rate > 0 else longest, POLL_S), longest)
                emptied, arrived = now, 0
                hangup.poll(POLL_S * 1000 if terminated else pause * 1000)
        self.finish(len(buf))


def main() -> int:
    whole_lines()
    for sig in (signal.SIGINT, signal.SIGHUP):  # as LogPipe started us; and when started by hand
        signal.signal(sig, signal.SIG_IGN)
    logger = Logger()
    try:
        logger.run(sys.stdin.fileno())
    except OSError as exc:  # the disk is full, the file went away: say so; the parent says the logger has gone
        print(f"{logger.process} logger: cannot write {getattr(logger, 'path', 'the log')} ({exc.strerror or exc})",
              file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
