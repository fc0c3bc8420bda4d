"""What the plant's and the autopilot's recorders (sitl/recorder.py, autopilot/recorder.py) share: where the log goes,
the live view, the logger process behind both, link taps and the closer.

`open_pipe(args, airframe, process, metadata)` starts the logger (quadsitl.log.pipe.LogPipe) for the log file the
arguments ask for and/or the live rerun view (`--rerun*`, or the one `quadsitl up` set up through RERUN_ENV); None
when there is neither (`--no-log`), and then no recorder costs the frames anything.
"""

from __future__ import annotations

import os
from dataclasses import asdict
from typing import Callable

from quadsitl.log.live import RERUN_ENV, LiveOptions, open_view_target, wants_view
from quadsitl.log.pipe import LogPipe
from quadsitl.log.writer import log_path
from quadsitl.process import ignore_stop_signals
from quadsitl.runs import RUN_STAMP_ENV, log_dir, utc_stamp


def prestart_logger(args) -> None:
    """Start the logger ahead (LogPipe.prestart), if these arguments will want one: call it first thing."""
    if not getattr(args, "no_log", False) or wants_view(args) or os.environ.get(RERUN_ENV):
        LogPipe.prestart()


def open_pipe(args, airframe, process: str, metadata: Callable[[], dict[str, str]],
              lossless: bool = True) -> LogPipe | None:
    """The logger for this process's log and live view, as its arguments say; None if neither is wanted. metadata()
    gives the log's metadata record (quadsitl.log.writer.run_metadata). The pipe's `viewer` is a rerun viewer this
    process started for its own --rerun (closed with the pipe), or None."""
    options, viewer = open_view_target(args, process)
    if options is None:
        options = LiveOptions.from_env(os.environ.get(RERUN_ENV))
    no_log = getattr(args, "no_log", False)
    if no_log and options is None:
        return None
    path = None
    if not no_log:
        stamp = os.environ.get(RUN_STAMP_ENV) or utc_stamp()
        path = log_path(log_dir(getattr(args, "log_dir", None)), stamp, airframe.name, getattr(args, "instance", 0),
                        process)
    view = None
    if options is not None:
        view = {"options": asdict(options), "rotor_positions": [list(r.position_m) for r in airframe.rotors],
                "max_speed_rad_s": airframe.propulsion.max_speed_rad_s}
    pipe = LogPipe(process, path, metadata(), view=view, lossless=lossless)
    pipe.viewer = viewer
    return pipe


def tap_link(recorder, link) -> None:
    """Record every message on `link` (a quadsitl.mavlink.UdpLink), both directions, keeping any tap it had."""
    previous = link.tap
    if previous is None:
        link.tap = recorder.on_mavlink
    else:
        def both(name, direction, raw, msg):
            previous(name, direction, raw, msg)
            recorder.on_mavlink(name, direction, raw, msg)
        link.tap = both


def closer(recorder, pipe: LogPipe, quiet: bool) -> Callable[[], None]:
    """close(): the recorder's last records, then the logger finishes the file (its path is printed unless quiet)."""
    def close() -> None:
        ignore_stop_signals()  # a Ctrl-C now must not cut the last records short
        try:
            recorder.close()
        finally:
            pipe.close(quiet)
            if pipe.viewer is not None:
                pipe.viewer.close(linger=pipe.viewer.web_url is None)
    close.recorder = recorder  # for tap_link(close.recorder, link) on links made later
    return close


def nothing_to_record() -> Callable[[], None]:
    """The closer when there is neither a log nor a live view (--no-log)."""
    def close() -> None:
        pass
    close.recorder = None
    return close
