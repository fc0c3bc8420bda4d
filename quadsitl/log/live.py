"""Where a rerun view goes: the --rerun* options, the viewer processes behind them, and how `up` tells its children.

- `--rerun`: start the native viewer (`rerun --bind 127.0.0.1`), or use one already listening on --rerun-port;
- `--rerun-web`: start `rerun --serve-web` bound to 127.0.0.1 and print the URL to open in a browser;
- `--rerun-save FILE.rrd`: write a recording (`quadsitl up` has each process write a part and merges them);
- `--rerun-connect URL`: stream to an existing viewer or server (what `up` passes to its children, through the
  QUADSITL_RERUN environment variable, which the autopilot reads too).

This module does not import rerun; quadsitl.log.view does, only when a view is wanted.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

from quadsitl.errors import UserError

HOST = "127.0.0.1"
DEFAULT_VIEWER_PORT = 9876
RERUN_ENV = "QUADSITL_RERUN"  # set by `quadsitl up --rerun*`: JSON {"url", "recording_id"} of the live view


def add_arguments(p: argparse.ArgumentParser, save_help: str = "write the live view to a rerun recording") -> None:
    group = p.add_argument_group("live view (rerun)")
    group.add_argument("--rerun", action="store_true",
                       help="show the flight in the rerun viewer (started if none listens on --rerun-port)")
    group.add_argument("--rerun-web", action="store_true",
                       help="serve rerun's web viewer on 127.0.0.1 and print its URL (for machines without a display)")
    group.add_argument("--rerun-save", metavar="FILE.rrd", help=save_help)
    group.add_argument("--rerun-port", type=int, default=DEFAULT_VIEWER_PORT, metavar="PORT",
                       help=f"the viewer's gRPC port for --rerun (default {DEFAULT_VIEWER_PORT}; --rerun-web picks a free one)")
    group.add_argument("--rerun-connect", metavar="URL", help=argparse.SUPPRESS)


@dataclass(frozen=True)
class LiveOptions:
    """A view to feed: a gRPC URL to stream to, or a file to save, and the recording both processes share."""

    recording_id: str
    connect: str | None = None
    save: str | None = None
    save_parts: bool = False  # save to part_path(save, ...) per process; `up` merges them

    def save_path(self, process: str) -> str | None:
        if self.save and self.save_parts:
            return part_path(self.save, self.recording_id, process)
        return self.save

    @classmethod
    def from_env(cls, text: str | None) -> "LiveOptions | None":
        if not text:
            return None
        try:
            return cls(**json.loads(text))
        except (ValueError, TypeError):
            raise UserError(f"QUADSITL_RERUN={text!r}: expected the JSON that `quadsitl up` sets") from None

    def to_env(self) -> str:
        return json.dumps(asdict(self))


def new_recording_id() -> str:
    return f"quadsitl-{uuid.uuid4().hex[:12]}"


def check_save_path(path: str) -> None:
    if not path.endswith(".rrd"):
        raise UserError(f"--rerun-save {path}: expected a file name ending in .rrd")
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise UserError(f"--rerun-save {path}: directory {parent} does not exist")


def wants_view(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "rerun", False) or getattr(args, "rerun_web", False) or getattr(args, "rerun_save", None)
                or getattr(args, "rerun_connect", None))


def _rerun_executable() -> str:
    exe = Path(sys.executable).with_name("rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    if not found:
        raise UserError("the rerun viewer is not installed (pip install rerun-sdk)")
    return found


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((HOST, port)) == 0


class Viewer:
    """A rerun viewer or web server this process started (or found running), and the URL to stream to."""

    def __init__(self, web: bool, port: int = DEFAULT_VIEWER_PORT):
        self.process: subprocess.Popen | None = None
        self.web_url = None
        if web:
            port, web_port = _free_tcp_port(), _free_tcp_port()
            cmd = [_rerun_executable(), "--serve-web", "--bind", HOST, "--port", str(port), "--web-viewer-port",
                   str(web_port)]
        elif _listening(port):
            cmd = None  # a viewer is already there: use it
        else:
            cmd = [_rerun_executable(), "--bind", HOST, "--port", str(port), "--expect-data-soon"]
        self.url = f"rerun+http://{HOST}:{port}/proxy"
        if cmd:
            self.process = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                            stdin=subprocess.DEVNULL)
            deadline = time.monotonic() + 10.0
            while not _listening(port):
                if self.process.poll() is not None:
                    err = (self.process.stderr.read() or b"").decode(errors="replace").strip().splitlines()
                    raise UserError(f"the rerun viewer did not start ({err[-1] if err else 'no message'}); "
                                    "without a display use --rerun-web or --rerun-save")
                if time.monotonic() > deadline:
                    self.close()
                    raise UserError(f"the rerun viewer did not open port {port} within 10 s")
                time.sleep(0.05)
        if web:
            self.web_url = f"http://{HOST}:{web_port}/?url={self.url}"

    def close(self, linger: bool = False) -> None:
        """Stop the server we started; a native viewer window (linger) stays open for the user."""
        if self.process is not None and self.process.poll() is None and not linger:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def open_view_target(args: argparse.Namespace, what: str) -> tuple[LiveOptions | None, Viewer | None]:
    """For a process with its own --rerun* options (plant, replay): start what they ask for."""
    if not wants_view(args):
        return None, None
    if getattr(args, "rerun_save", None):
        check_save_path(args.rerun_save)
    viewer = None
    connect = getattr(args, "rerun_connect", None)
    if getattr(args, "rerun_web", False) or getattr(args, "rerun", False):
        viewer = Viewer(web=bool(getattr(args, "rerun_web", False)), port=getattr(args, "rerun_port",
                                                                                    DEFAULT_VIEWER_PORT))
        connect = viewer.url
        if viewer.web_url:
            print(f"{what}: rerun web viewer at {viewer.web_url}", file=sys.stderr, flush=True)
    options = LiveOptions(getattr(args, "rerun_recording", None) or new_recording_id(), connect,
                          getattr(args, "rerun_save", None))
    return options, viewer


def part_path(save: str, recording_id: str, process: str) -> str:
    """Where one process of `quadsitl up` writes its share of --rerun-save FILE.rrd (merged when the run ends)."""
    return f"{save[:-len('.rrd')]}.{recording_id}.{process}.part.rrd"


class RunView:
    """`quadsitl up --rerun*`: one viewer (or file) for every process of every vehicle, one recording per vehicle."""

    def __init__(self, args: argparse.Namespace, label: str = "quadsitl up"):
        self.label = label  # who says so in the lines it prints
        self.save = getattr(args, "rerun_save", None)
        if self.save:
            check_save_path(self.save)
        self.viewer = None
        if getattr(args, "rerun", False) or getattr(args, "rerun_web", False):
            self.viewer = Viewer(web=bool(args.rerun_web), port=args.rerun_port)
            if self.viewer.web_url:
                print(f"{self.label}: rerun web viewer at {self.viewer.web_url}", flush=True)
        self.parts: list[str] = []

    def options_for(self, instance: int) -> LiveOptions:
        recording_id = f"{new_recording_id()}-i{instance}"
        if self.save:
            self.parts += [part_path(self.save, recording_id, p) for p in ("plant", "autopilot")]
        return LiveOptions(recording_id, self.viewer.url if self.viewer else None, self.save, save_parts=True)

    def finish(self) -> None:
        """Merge the processes' parts into the --rerun-save file; stop a web server we started."""
        if self.viewer is not None:
            self.viewer.close(linger=self.viewer.web_url is None)
        parts = [p for p in self.parts if Path(p).exists()]
        if self.save and parts:
            done = subprocess.run([_rerun_executable(), "rrd", "merge", "-o", self.save, *parts],
                                  capture_output=True, text=True)
            if done.returncode == 0:
                for p in parts:
                    Path(p).unlink()
                print(f"{self.label}: rerun recording {self.save}", flush=True)
            else:
                last = (done.stderr.strip().splitlines() or ["no message"])[-1]
                print(f"{self.label}: could not merge the rerun parts into {self.save} ({last}); they are kept: "
                      f"{' '.join(parts)}", file=sys.stderr, flush=True)
