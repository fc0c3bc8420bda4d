"""`quadsitl replay LOG.mcap...`: show a recorded flight again, in rerun and/or as MAVLink telemetry to a ground station.

Give the run's files (its plant and autopilot logs, e.g. `logs/20260101T120000Z_default_i0_*.mcap`): the view needs
the plant's truth and the autopilot's setpoints, the telemetry is in the autopilot's log.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time

from quadsitl import options
from quadsitl.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    from quadsitl.log import live

    p.add_argument("logs", nargs="+", metavar="LOG.mcap", help="flight log file(s) of one run")
    p.add_argument("--speed", type=options.speed_value, default=1.0, metavar="X",
                   help="replay X times faster than recorded (default 1; 'max' = as fast as possible; "
                        "--rerun-save alone defaults to max)")
    p.add_argument("--from", dest="start", type=options.non_negative, default=None, metavar="S",
                   help="start at S seconds of simulation time")
    p.add_argument("--to", dest="end", type=options.non_negative, default=None, metavar="S",
                   help="stop at S seconds of simulation time")
    p.add_argument("--mavlink", metavar="URL", help="re-send the vehicle's telemetry to udpout:HOST:PORT (QGC, MAVProxy)")
    p.add_argument("--link", default=None, metavar="NAME",
                   help="which recorded ground link to re-send (default gcs, else the first one logged)")
    live.add_arguments(p, save_help="write the replay to a rerun recording")


def _target(url: str) -> tuple[str, int]:
    from quadsitl.mavlink import LinkUrl

    link = LinkUrl.parse(url)
    if link.kind != "udpout":
        raise UserError(f"--mavlink {url}: expected udpout:HOST:PORT (the ground station listens there)")
    return link.address


def _telemetry_link(logs, wanted: str | None) -> str:
    links = sorted({rec.topic.split("/")[2] for rec in logs.records() if rec.topic.startswith("/mavlink/")
                    and rec.topic.split("/")[3] == "out" and rec.topic.split("/")[2] != "hil"})
    if wanted:
        if wanted not in links:
            raise UserError(f"--link {wanted}: no such ground link in the log (it has: {', '.join(links) or 'none'})")
        return wanted
    if not links:
        raise UserError("the log has no outgoing ground-link telemetry (expected /mavlink/gcs/out/...: give the "
                        "autopilot's log)")
    return "gcs" if "gcs" in links else links[0]


class _Pacer:
    """Sleeps so that simulation time t plays at `speed` × real time (None: as fast as possible)."""

    def __init__(self, speed: float | None):
        self.speed, self.origin = speed, None

    def wait(self, t_us: int) -> None:
        if self.speed is None:
            return
        now = time.monotonic()
        if self.origin is None:
            self.origin = (now, t_us)
        target = self.origin[0] + (t_us - self.origin[1]) * 1e-6 / self.speed
        if target > now:
            time.sleep(target - now)


def run(args: argparse.Namespace) -> int:
    from quadsitl.log import live
    from quadsitl.progress import Progress
    from quadsitl.log.reader import FlightLogs

    logs = FlightLogs(args.logs)
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise UserError(f"--to {args.end:g} must be after --from {args.start:g}")
    if not args.mavlink and not live.wants_view(args):
        raise UserError("nothing to replay to: give --rerun, --rerun-web, --rerun-save FILE.rrd and/or --mavlink URL")
    logs.require_messages()  # nothing readable: exit 2 before a recording is started
    start_us = None if args.start is None else int(args.start * 1e6)
    end_us = None if args.end is None else int(args.end * 1e6)
    speed = args.speed
    if args.rerun_save and not (args.rerun or args.rerun_web or args.mavlink) and args.speed == 1.0:
        speed = None  # only a file to write: no reason to wait

    sock = target = prefix = None
    if args.mavlink:
        target = _target(args.mavlink)
        prefix = f"/mavlink/{_telemetry_link(logs, args.link)}/out/"
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    view = viewer = None
    if live.wants_view(args):
        from quadsitl.log.view import FlightView

        view_options, viewer = live.open_view_target(args, "quadsitl replay")
        positions, max_speed = logs.rotor_geometry()
        view = FlightView.open(view_options, positions, max_speed, viewer,
                               flush_period_us=1_000_000 if speed is None else 100_000)
    pacer = _Pacer(speed)
    sent = shown = 0
    progress = Progress("quadsitl replay", "messages")
    try:
        for rec in logs.records(start_us=start_us, end_us=end_us):
            progress.at(rec.t_us, sent + shown)
            if sock is not None and rec.topic.startswith(prefix):
                pacer.wait(rec.t_us)
                sock.sendto(rec.decode().raw_frame, target)
                sent += 1
            elif view is not None and rec.topic in view.handlers:
                pacer.wait(rec.t_us)
                view.add(rec.topic, rec.t_us, rec.decode())
                shown += 1
    except KeyboardInterrupt:
        pass
    finally:
        progress.done()
        if view is not None:
            view.close(keep_viewer=True)
        if sock is not None:
            sock.close()
    for problem in logs.problems():
        print(f"quadsitl replay: warning: {problem}", file=sys.stderr)
    parts = []
    if sock is not None:
        parts.append(f"{sent} MAVLink messages to {target[0]}:{target[1]}")
    if view is not None:
        parts.append(f"{shown} records to rerun" + (f" ({args.rerun_save})" if args.rerun_save else ""))
    print("quadsitl replay: " + "; ".join(parts), flush=True)
    if viewer is not None and viewer.web_url:
        print(f"quadsitl replay: serving {viewer.web_url} until Ctrl-C", flush=True)
        try:
            while viewer.process.poll() is None:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        viewer.close()
    return 0
