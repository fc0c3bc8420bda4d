"""`FlightLog`: one MCAP file on the `mcap` library's Writer, protobuf channels, zstd chunks; and what every log holds.

The logger process (quadsitl/log/logger.py) is its only writer: it flushes (closes the open chunk and hands it to the
OS) every FLUSH_SIM_S of simulation time in the records and at least every FLUSH_WALL_S of wall time, so that a
logger killed with SIGKILL loses at most about that much; `quadsitl.log.reader` recovers the rest. `close()` writes the
summary and the indexes. Schemas are the protobuf message classes' own FileDescriptorSets
(mcap_protobuf.schema.register_schema), so `mcap`'s reader, Foxglove and rerun decode every channel from the file.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from quadsitl import __version__

CHUNK_BYTES = 256 * 1024
FLUSH_SIM_S = 0.5  # simulation seconds between flushes: what a SIGKILL of the logger can take away in lockstep
FLUSH_WALL_S = 1.0  # and wall seconds, for runs slower than real time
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


class FlightLog:
    """One MCAP file: channel(topic, message class) registers a channel, write(channel, t_us, bytes) appends."""

    def __init__(self, file, metadata: dict[str, str]):
        """file: a binary file object, written from its current position (empty)."""
        self.file = file
        self.writer = Writer(file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self.writer.start(profile=PROFILE, library=f"quadsitl {__version__}")
        self.writer.add_metadata("quadsitl", metadata)
        self._schema_ids: dict[str, int] = {}
        self._sequences: dict[int, Iterator[int]] = {}  # channel id → the sequence numbers of its messages, from 1
        self._add = self.writer.add_message
        self.closed = False
        self.writer.flush()

    def channel(self, topic: str, message_class, metadata: dict[str, str] | None = None) -> int:
        """Register topic with a protobuf message class (its schema once per class); returns the channel id."""
        name = message_class.DESCRIPTOR.full_name
        sid = self._schema_ids.get(name)
        if sid is None:
            sid = self._schema_ids[name] = register_schema(self.writer, message_class)
        cid = self.writer.register_channel(topic, "protobuf", sid, metadata or {})
        self._sequences[cid] = itertools.count(1)
        return cid

    def write(self, channel_id: int, t_us: int, data: bytes) -> None:
        """One message at simulation time t_us (the MCAP log and publish time, ns)."""
        t_ns = t_us * 1000
        self._add(channel_id, t_ns, data, t_ns, next(self._sequences[channel_id]))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.writer.add_metadata(name, data)

    def flush(self) -> None:
        """Close the open chunk and push it to the OS: what a SIGKILL from now on cannot take away."""
        self.writer.flush()

    def close(self) -> None:
        """Finish the file: the last chunk, the summary and the indexes."""
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.finish()
        finally:
            self.file.close()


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
