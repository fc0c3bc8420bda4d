"""`FlightLog`: one MCAP file, written by one process, that survives being killed.

zstd chunks of at most CHUNK_BYTES (written by `LeanWriter`, see mcap_writer.py), and every FLUSH_S of wall time the
open chunk is closed (in pieces, in the process's idle time: milliseconds) and the file flushed, so a process killed
with SIGKILL loses at most that much; `quadsitl.log.reader` recovers the rest. `close()` (normal exit,
Ctrl-C, SIGTERM) writes the summary and the index.

Channels are protobuf: `channel(topic, schema)` registers one and returns a small object whose `write(t_us, message)`
serializes and appends. MAVLink messages go to `/mavlink/LINK/DIR/NAME`, one channel per message type, registered on
first sight (`mavlink(...)`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable


from quadsitl import __version__, mavlink_fast
from quadsitl.errors import UserError
from quadsitl.log.mcap_writer import LeanWriter
from quadsitl.log.mavlink_record import RecordEncoder
from quadsitl.log.schema import schemas

CHUNK_BYTES = 256 * 1024
FLUSH_S = 0.5  # wall seconds between forced flushes: the most a SIGKILL can take away
PROFILE = "quadsitl"


def log_path(directory: Path, stamp: str, airframe: str, instance: int, process: str) -> Path:
    """logs/20260101T120000Z_default_i0_plant.mcap: UTC start, airframe, instance, process."""
    return directory / f"{stamp}_{airframe}_i{instance}_{process}.mcap"


def git_revision() -> str:
    """The checkout's commit (with '+dirty' if it has changes), or '' when not run from a git checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=2).stdout.strip()
        if not rev:
            return ""
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=2).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return ""


def _foxglove_descriptor_set(message_class) -> bytes:
    from google.protobuf import descriptor_pb2

    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd):
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fds.file.add().ParseFromString(fd.serialized_pb)

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


class Channel:
    """One registered topic: write(t_us, message) appends it at simulation time t_us."""

    __slots__ = ("log", "id", "topic", "count", "_add")

    def __init__(self, log: "FlightLog", channel_id: int, topic: str):
        self.log, self.id, self.topic, self.count = log, channel_id, topic, 0
        self._add = log.writer.add_message

    def write(self, t_us: int, message) -> None:
        self.write_bytes(t_us, message.SerializeToString())

    def write_bytes(self, t_us: int, data: bytes) -> None:
        t_ns = t_us * 1000
        self.count += 1
        self._add(self.id, t_ns, data, t_ns, self.count)
        log = self.log
        if time.monotonic() >= log._flush_at:
            log.flush_soon()


class FlightLog:
    def __init__(self, path: Path, metadata: dict[str, str], writer_class=LeanWriter):
        """writer_class: LeanWriter, or mcap.writer.Writer (the reference; same interface, slower)."""
        self.path = Path(path)
        try:
            self.file = open(self.path, "wb")
        except OSError as exc:
            raise UserError(f"log file {str(self.path)!r}: cannot create it ({exc.strerror})") from None
        self.writer = writer_class(self.file, chunk_size=CHUNK_BYTES)
        self.writer.start(profile=PROFILE, library=f"quadsitl {__version__}")
        self.writer.add_metadata("quadsitl", metadata)
        self.schemas = schemas()
        self._schema_ids: dict[str, int] = {}
        self.channels: dict[str, Channel] = {}
        self._mavlink: dict[tuple[str, str, int], tuple[Channel, RecordEncoder]] = {}
        # the fast path's messages, once seen on a link and direction: (link, direction, msgid) → write(t_us, raw)
        self._frame_writers: dict[tuple[str, str, int], Callable[[int, bytes], None]] = {}
        self._encoders: dict[type, RecordEncoder] = {}
        self._last_fields: tuple[object, bytes] = (None, b"")  # the last message recorded, its fields part
        self._flush_at = time.monotonic() + FLUSH_S
        self.closed = False
        self.writer.flush()

    # --- channels -----------------------------------------------------------------------------------------------
    def _schema_id(self, name: str, data: bytes | None = None) -> int:
        sid = self._schema_ids.get(name)
        if sid is None:
            sid = self._schema_ids[name] = self.writer.register_schema(
                name, "protobuf", data if data is not None else self.schemas.descriptor_set(name))
        return sid

    def channel(self, topic: str, schema: str | type, metadata: dict[str, str] | None = None) -> Channel:
        """Register topic with one of our schemas ('quadsitl.X', by name) or a Foxglove message class."""
        if isinstance(schema, str):
            sid = self._schema_id(schema)
        else:
            sid = self._schema_id(schema.DESCRIPTOR.full_name, _foxglove_descriptor_set(schema))
        cid = self.writer.register_channel(topic, "protobuf", sid, metadata or {})
        channel = self.channels[topic] = Channel(self, cid, topic)
        return channel

    def message(self, schema: str):
        """A fresh protobuf message of one of our schemas, to fill and reuse."""
        return self.schemas.message_class(schema)()

    def mavlink(self, t_us: int, link: str, direction: str, raw: bytes, msg) -> None:
        """Record one MAVLink message: raw frame plus every decoded field, on /mavlink/LINK/DIR/NAME.

        The fast path's messages (mavlink_fast.CODECS) in MAVLink 2 frames are encoded from the frame's own bytes, so
        msg may be None for them (UdpLink.send_values builds none); anything else from the pymavlink message."""
        codec = None
        if raw[0] == mavlink_fast.MAGIC_V2:
            msgid = raw[7] | raw[8] << 8 | raw[9] << 16
            write_frame = self._frame_writers.get((link, direction, msgid))
            if write_frame is not None:
                write_frame(t_us, raw)
                return
            codec = mavlink_fast.BY_ID.get(msgid)
        cls = codec.cls if codec is not None else type(msg)
        key = (link, direction, cls.id)
        entry = self._mavlink.get(key)
        if entry is None:
            topic = f"/mavlink/{link}/{direction}/{cls.msgname}"
            encoder = self._mavlink_encoder(cls)
            sid = self._schema_id(f"mavlink.{cls.msgname}")
            cid = self.writer.register_channel(topic, "protobuf", sid, {"link": link, "direction": direction,
                                                                            "msgid": str(cls.id)})
            entry = self._mavlink[key] = (Channel(self, cid, topic), encoder)
            self.channels[topic] = entry[0]
            if codec is not None:  # from now on through the frame writer, above
                self._frame_writers[key] = write_frame = _frame_writer(entry[0], encoder)
                write_frame(t_us, raw)
                return
        channel, encoder = entry
        if msg is not self._last_fields[0]:  # the same message on the next link: its fields are encoded already
            self._last_fields = (msg, encoder.encode_fields(msg))
        channel.write_bytes(t_us, encoder.encode_with_fields(raw, self._last_fields[1]))

    def _mavlink_encoder(self, cls) -> RecordEncoder:
        """The record encoder of a MAVLink message type, one for every link and direction that carries it."""
        encoder = self._encoders.get(cls)
        if encoder is None:
            self.schemas.mavlink_class(cls)  # builds the schema
            encoder = self._encoders[cls] = RecordEncoder(cls)
        return encoder

    def prepare_mavlink(self, classes) -> None:
        """Build the schemas and record encoders of these MAVLink message types now, before the frames: the first
        record of a type costs ~1 ms, which a lockstep frame would otherwise pay (channels still appear when used)."""
        for cls in classes:
            self._mavlink_encoder(cls).prepare(from_frame_bytes=cls in mavlink_fast.CODECS)

    # --- durability ---------------------------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open chunk and push it to the OS: what a SIGKILL from now on cannot take away."""
        self.writer.flush()
        self._flush_at = time.monotonic() + FLUSH_S

    def flush_soon(self) -> None:
        """flush(), the chunk's closing done in pieces by idle_step() (a lean writer; the reference one flushes now)."""
        getattr(self.writer, "flush_soon", self.writer.flush)()
        self._flush_at = time.monotonic() + FLUSH_S

    def idle_step(self) -> Callable[[], bool]:
        """The deferred work of this log, as an idle hook: one piece of closing the last full chunk (LeanWriter.work)
        per call; False when there is none (always, with the reference writer, which closes chunks at once)."""
        return getattr(self.writer, "work", None) or (lambda: False)

    def close(self) -> None:
        """Finish the file: the last chunk, the summary and the index."""
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.finish()
        finally:
            self.file.close()


def _frame_writer(channel: Channel, encoder: RecordEncoder) -> Callable[[int, bytes], None]:
    """write(t_us, raw): the record of one MAVLink 2 frame of a fast-path message, from its bytes alone."""
    write, encode = channel.write_bytes, encoder.encode_frame

    def write_frame(t_us: int, raw: bytes) -> None:
        write(t_us, encode(raw))
    return write_frame


def run_metadata(airframe, params: dict[str, float] | None, seed: int | None, process: str,
                 extra: dict[str, str] | None = None) -> dict[str, str]:
    """The metadata record every log starts with (MCAP metadata values are strings; structured ones are JSON)."""
    meta = {
        "process": process,
        "command_line": json.dumps(sys.argv),
        "quadsitl_version": __version__,
        "git_revision": git_revision(),
        "airframe_name": airframe.name,
        "airframe_path": str(airframe.path),
        "airframe_toml": airframe.text,
        "rotor_count": str(airframe.rotor_count),
        "rotor_positions_m": json.dumps([list(r.position_m) for r in airframe.rotors]),
        "rotor_spins": json.dumps([r.spin for r in airframe.rotors]),
        "rotor_max_speed_rad_s": repr(airframe.propulsion.max_speed_rad_s),
        "seed": "" if seed is None else str(seed),
        "parameters": json.dumps(params or {}, sort_keys=True),
        "hostname": os.uname().nodename,
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    meta.update(extra or {})
    return meta
