"""The frame loop's end of a flight log: records as bytes into a pipe, to a logger process that writes the file.

A process that logs starts `python -m quadsitl.log.logger` (quadsitl/log/logger.py) with the read end of a pipe as
its standard input, and hands it every record as bytes: what a record is, and how the logger turns it into protobuf
messages, is declared once before the frames (`LogPipe.bytes_channel`, `doubles_record`, `mavlink_link`); then a
frame only appends `HEADER` + payload to a list, and at its end `send()` hands the list over, every WRITE_FRAMES
frames, in one non-blocking `os.write` (a system call costs ~6 µs on a virtual machine; the logger reads the pipe in
pauses of 20–250 ms, as long as the pipe takes to fill by half, rather than waiting on it, so that a write wakes
nobody). Decoding, encoding, compression and writing happen in the logger, on the other core.

The stream: records of `HEADER` (payload length, kind, simulation time µs) and the payload. Kind 0 is a declaration
(JSON): the first one starts the log (`start`: the file's path, metadata, live view), the others declare the kinds
the records use, the last one (`end`) says what was dropped. The logger finishes the file when the pipe reaches its
end, so it outlives a parent killed with SIGKILL; it ignores SIGINT (a terminal's Ctrl-C reaches the whole process
group: the parent decides), and on SIGTERM drains what is in the pipe and finishes.

When the logger falls behind and the pipe (PIPE_BYTES) is full: a lockstep process waits (`lossless`: the log is
complete and the simulation waits, as it would for a slow peer), a free-running one drops whole frames' batches and
counts them (said at the end, and in the log's `quadsitl_log` metadata record).
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import signal
import struct
import subprocess
import sys
from pathlib import Path

from quadsitl.process import STOP_SIGNALS

HEADER = struct.Struct("<IHq")  # payload bytes, kind, simulation time µs
DECLARE = 0  # the kind of a declaration record (JSON)
PIPE_BYTES = 1 << 20  # F_SETPIPE_SZ: what the logger may fall behind by before the frames wait (or drop)
F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
WRITE_FRAMES = 25  # frames between writes (0.1 s of sim time at 250 Hz): what a SIGKILL may cost
LOGGER_EXIT_S = 60.0  # how long close() waits for the logger to finish the file (it goes on without us after)


def _ignore_stops() -> None:
    """In the logger, from before its interpreter starts: SIGINT, SIGHUP and SIGTERM ignored (an ignored signal stays
    so across exec, and Python then installs no Ctrl-C handler); the logger handles SIGTERM once it is ready."""
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


_PRESTARTED: list[tuple[subprocess.Popen, int]] = []  # LogPipe.prestart()'s logger, for the next LogPipe


def _start_logger() -> tuple[subprocess.Popen, int]:
    """A logger process reading a new pipe (PIPE_BYTES); returns it and the pipe's non-blocking write end."""
    read_fd, write_fd = os.pipe()
    try:
        fcntl.fcntl(write_fd, F_SETPIPE_SZ, PIPE_BYTES)
    except OSError:
        pass  # above /proc/sys/fs/pipe-max-size: the default 64 KiB will do, with more waiting
    try:
        logger = subprocess.Popen([sys.executable, "-m", "quadsitl.log.logger"], stdin=read_fd,
                                  stdout=subprocess.DEVNULL, close_fds=True, preexec_fn=_ignore_stops)
    finally:
        os.close(read_fd)
    os.set_blocking(write_fd, False)
    return logger, write_fd


class LogPipe:
    """The parent's end: declare the record kinds, add() records each frame, send() at its end, close()."""

    def __init__(self, process: str, path: Path | None, metadata: dict[str, str], *, view: dict | None = None,
                 lossless: bool = True):
        """path: the MCAP file to write (None: the live view only); view: the live view's LiveOptions as a dict and
        its rotor geometry (quadsitl.log.logger.open_view). The logger is the one `prestart()` started, if any."""
        self.process, self.path, self.lossless = process, path, lossless
        self.batch: list[bytes] = []
        self.add = self.batch.append  # add(HEADER.pack(len(payload), kind, t_us) + payload): one record
        self.kinds = 0
        self._links: dict[tuple[str, str], int] = {}
        self.dropped_batches = self.dropped_records = 0
        self._must_send = False  # the batch holds a declaration: never dropped
        self.broken = False
        if path is not None:
            from quadsitl.errors import UserError

            try:  # created here, so that a log directory we cannot write to is one line before the flight
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644))
            except OSError as exc:
                raise UserError(f"log file {str(path)!r}: cannot create it ({exc.strerror})") from None
        self.logger, self.fd = _PRESTARTED.pop() if _PRESTARTED else _start_logger()
        self._frames = 0  # frames in the batch
        self.declare({"start": {"process": process, "path": os.path.abspath(path) if path else None,
                                "metadata": metadata, "view": view}})

    @staticmethod
    def prestart() -> None:
        """Start the logger now, for the LogPipe made later: its interpreter and imports (~0.3 s of CPU) then overlap
        the process's own preparation instead of the first second of the flight."""
        if not _PRESTARTED:
            _PRESTARTED.append(_start_logger())

    # --- declarations (before the frames; they are never dropped) -------------------------------------------------
    def declare(self, what: dict) -> int:
        """A declaration record; returns the kind it declares (records of it follow)."""
        self.kinds += 1
        data = json.dumps({"kind": self.kinds, **what}).encode()
        self.add(HEADER.pack(len(data), DECLARE, 0) + data)
        self._must_send = True
        return self.kinds

    def bytes_channel(self, topic: str, schema: str) -> int:
        """Records of this kind are `schema`'s protobuf messages, serialized: written as they are on `topic`."""
        return self.declare({"channel": {"topic": topic, "schema": schema}})

    def doubles_record(self, size: int, messages: list[dict], flags: int | None = None) -> int:
        """Records of this kind are `size` little-endian doubles (struct '<{size}d', numpy's tobytes()), from which
        the logger builds `messages`: each {"topic", "schema", "fields", "when"}. `fields` maps a field to where its
        value is: an index, a list of indices (repeated), "@t" (the record's time: µs, or a Timestamp), another
        string (a constant), {"@": index, "scale": factor}, a dict (a nested message) or a list of dicts (repeated
        messages). With `flags` (an index), a message with "when": bits is built only if the value there has one of
        those bits."""
        return self.declare({"doubles": {"size": size, "flags": flags, "messages": messages}})

    def mavlink_link(self, link: str, direction: str) -> int:
        """Records of this kind are MAVLink frames as they went over `link` in `direction` ("in" or "out"): the logger
        writes each on /mavlink/LINK/DIR/NAME with the decoded fields. One kind per link and direction."""
        kind = self._links.get((link, direction))
        if kind is None:
            kind = self._links[link, direction] = self.declare({"mavlink": {"link": link, "direction": direction}})
        return kind

    # --- the frames ---------------------------------------------------------------------------------------------
    def send(self) -> None:
        """The end of a frame: every WRITE_FRAMES frames (and after a declaration) the batch goes to the logger."""
        self._frames += 1
        if self._frames >= WRITE_FRAMES or self._must_send:
            self.flush()

    def flush(self) -> None:
        """Hand the batch over now, in one non-blocking os.write, with SIGINT and SIGTERM held until it is all out
        (a record cut in half would garble the rest of the stream; two system calls, once every WRITE_FRAMES frames).
        When the pipe is full: wait for room if lossless, else drop the batch and count it."""
        batch = self.batch
        self._frames = 0
        if not batch:
            return
        records = len(batch)
        data = b"".join(batch)
        batch.clear()
        if self.broken:
            return
        wait = self.lossless or self._must_send
        self._must_send = False
        old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            view = memoryview(data)
            while view:
                try:
                    view = view[os.write(self.fd, view):]
                except BlockingIOError:
                    if len(view) < len(data):  # part of it is out: the rest follows before anything else
                        select.select([], [self.fd], [], 1.0)  # room, or a second
                        continue
                    if not wait:  # nothing of it written: drop it whole
                        self.dropped_batches += 1
                        self.dropped_records += records
                        return
                    signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a stop may come while the logger catches up
                    try:
                        select.select([], [self.fd], [], 1.0)
                    finally:
                        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
                except BrokenPipeError:
                    self._logger_gone()
                    return
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def _logger_gone(self) -> None:
        if not self.broken:
            self.broken = True
            code = self.logger.poll()
            print(f"{self.process}: the logger (pid {self.logger.pid}) has gone "
                  f"({'exit code ' + str(code) if code is not None else 'closed its pipe'}); no more logging",
                  file=sys.stderr, flush=True)

    def close(self, quiet: bool = False) -> None:
        """Send what is left, end the stream, wait for the logger to finish the file; print its path."""
        if self.fd < 0:
            return
        if self.dropped_batches:
            self.declare({"end": {"dropped_batches": self.dropped_batches,
                                  "dropped_records": self.dropped_records}})
        self.flush()
        os.close(self.fd)
        self.fd = -1
        what = f"log {self.path}" if self.path else "live view"
        try:
            code = self.logger.wait(LOGGER_EXIT_S)
        except subprocess.TimeoutExpired:
            print(f"{self.process}: the logger (pid {self.logger.pid}) is still finishing {what}; it goes on in the "
                  "background", file=sys.stderr, flush=True)
            return
        if self.dropped_batches:
            print(f"{self.process}: the logger fell behind: {self.dropped_batches} frames' records dropped "
                  f"({self.dropped_records} records)", file=sys.stderr, flush=True)
        if code != 0:
            print(f"{self.process}: the logger failed (exit code {code}); {what} may be incomplete", file=sys.stderr,
                  flush=True)
        elif self.path and not quiet:
            print(f"{self.process}: log {self.path}", file=sys.stderr, flush=True)
