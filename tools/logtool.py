"""`quadsitl log info|export LOG.mcap...`: what a flight log holds, and the log as CSV files or a MAVLink tlog.

Give one file or a run's files (its plant and autopilot logs): they are read as one time-ordered stream.
Truncated files (a killed run) are read up to where they end, damaged chunks are skipped, with a warning per file saying
how much was skipped and recovered; when not one message can be read the command fails (exit 2).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import struct
import sys
from collections import Counter, defaultdict
from pathlib import Path

from quadsitl.errors import UserError
from quadsitl.progress import Progress

DEFAULT_TLOG_LINK = "gcs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, parser_class=type(p))
    info = sub.add_parser("info", help="duration, channels, flight time, altitude, speed, distance, battery, events",
                          description="summarize flight logs")
    info.add_argument("logs", nargs="+", metavar="LOG.mcap")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    export = sub.add_parser("export", help="write the log as CSV files (one per channel) and/or a MAVLink .tlog",
                            description="export flight logs")
    export.add_argument("logs", nargs="+", metavar="LOG.mcap")
    export.add_argument("--csv", metavar="DIR", help="write one CSV per channel into DIR (created if needed)")
    export.add_argument("--tlog", metavar="FILE", help="write the MAVLink messages as a telemetry log (.tlog)")
    export.add_argument("--link", action="append", default=[], metavar="NAME",
                        help=f"--tlog: this link's traffic, both directions (hil, gcs, api, ...; repeatable; default "
                             f"{DEFAULT_TLOG_LINK}: a ground station's view, each message once)")


# --- info ---------------------------------------------------------------------------------------------------------
def summarize(logs) -> dict:
    """The figures `log info` prints, from one pass over the records."""
    counts: Counter = Counter()
    first = last = None
    truth_prev = None
    distance = max_alt = max_speed = 0.0
    air_us = 0
    air_since = None
    consumed_Ah = None
    reached = 0
    mission_items = 0
    failsafes: list[str] = []
    seen_failsafes: set[str] = set()
    status_air_us, status_prev = 0, None
    wanted = {"/plant/truth", "/plant/battery", "/autopilot/status", "/autopilot/mission", "/autopilot/events"}
    for rec in logs.records():
        counts[rec.topic] += 1
        first = rec.t_us if first is None else min(first, rec.t_us)
        last = rec.t_us if last is None else max(last, rec.t_us)
        if rec.topic not in wanted:
            continue
        m = rec.decode()
        if rec.topic == "/plant/truth":
            p, v = m.position_ned, m.velocity_ned
            if truth_prev is not None:
                distance += math.dist(p, truth_prev)
            truth_prev = list(p)
            max_alt = max(max_alt, -p[2])
            max_speed = max(max_speed, math.sqrt(sum(c * c for c in v)))
            if not m.on_ground and air_since is None:
                air_since = rec.t_us
            elif m.on_ground and air_since is not None:
                air_us += rec.t_us - air_since
                air_since = None
        elif rec.topic == "/plant/battery":
            consumed_Ah = m.consumed_Ah
        elif rec.topic == "/autopilot/status":
            flying = m.armed and m.landed_state != "ON_GROUND"
            if status_prev is not None and status_prev[1]:
                status_air_us += rec.t_us - status_prev[0]
            status_prev = (rec.t_us, flying)
            if m.failsafe and m.failsafe not in seen_failsafes:
                seen_failsafes.add(m.failsafe)
                failsafes.append(f"{rec.t_us / 1e6:.2f} s: {m.failsafe}")
        elif rec.topic == "/autopilot/mission":
            mission_items = len(m.items)
            reached = max(reached, m.reached_count)
        elif rec.topic == "/autopilot/events" and "failsafe" in m.text.lower():
            failsafes.append(f"{m.time_us / 1e6:.2f} s: {m.text}")
    if air_since is not None and last is not None:
        air_us += last - air_since
    if not counts:
        raise UserError(f"{', '.join(str(f.path) for f in logs.files)}: no messages could be read"
                        + (f" ({logs.problems()[0]})" if logs.problems() else ""))
    flight_s = air_us * 1e-6 if "/plant/truth" in counts else status_air_us * 1e-6
    return {
        "files": [{"path": str(f.path), "process": f.process, "bytes": f.size, "messages": f.messages,
                   "complete": f.complete, "damaged_chunks": f.damaged_chunks, "skipped_bytes": f.skipped_bytes,
                   "problem": f.describe_problem()} for f in logs.files],
        "start_s": first * 1e-6, "end_s": last * 1e-6, "duration_s": (last - first) * 1e-6,
        "channels": dict(sorted(counts.items())),
        "flight_time_s": flight_s,
        "max_altitude_m": max_alt if "/plant/truth" in counts else None,
        "max_speed_m_s": max_speed if "/plant/truth" in counts else None,
        "distance_m": distance if "/plant/truth" in counts else None,
        "battery_used_mAh": consumed_Ah * 1000 if consumed_Ah is not None else None,
        "mission_items": mission_items,
        "mission_items_reached": reached,
        "failsafes": failsafes,
        "airframe": logs.metadata().get("airframe_name", ""),
        "git_revision": logs.metadata().get("git_revision", ""),
    }


def _print_info(s: dict) -> None:
    def fmt(value, unit, digits=1):
        return "n/a (no plant log)" if value is None else f"{value:.{digits}f} {unit}"

    for f in s["files"]:
        state = "complete" if f["complete"] else "INCOMPLETE"
        if f["damaged_chunks"]:
            state += f", DAMAGED: {f['skipped_bytes']} bytes in {f['damaged_chunks']} chunks skipped"
        print(f"{f['path']}: {f['process'] or '?'} log, {f['bytes']} bytes, {f['messages']} messages, {state}")
    print(f"airframe {s['airframe'] or '?'}, git {s['git_revision'] or '?'}")
    print(f"time {s['start_s']:.2f} … {s['end_s']:.2f} s (duration {s['duration_s']:.2f} s)")
    print(f"flight time {s['flight_time_s']:.1f} s, max altitude {fmt(s['max_altitude_m'], 'm')}, "
          f"max speed {fmt(s['max_speed_m_s'], 'm/s')}, distance {fmt(s['distance_m'], 'm')}, "
          f"battery used {fmt(s['battery_used_mAh'], 'mAh', 0)}")
    print(f"mission: {s['mission_items']} items, {s['mission_items_reached']} reached")
    print(f"failsafes: {', '.join(s['failsafes']) if s['failsafes'] else 'none'}")
    print("channels:")
    width = max(len(t) for t in s["channels"])
    duration = max(s["duration_s"], 1e-9)
    for topic, n in s["channels"].items():
        print(f"  {topic.ljust(width)}  {n:8d}  {n / duration:8.1f} Hz")


# --- export -------------------------------------------------------------------------------------------------------
def flatten(message, prefix: str = "") -> dict:
    """A protobuf message as flat CSV columns: repeated numbers → name[i], bytes → hex, nested → name.field."""
    out = {}
    for fd in message.DESCRIPTOR.fields:
        name = prefix + fd.name
        value = getattr(message, fd.name)
        repeated = fd.label == fd.LABEL_REPEATED if hasattr(fd, "label") else fd.is_repeated
        if fd.message_type is not None:
            if repeated:
                for i, item in enumerate(value):
                    out.update(flatten(item, f"{name}[{i}]."))
            else:
                out.update(flatten(value, name + "."))
        elif repeated:
            for i, item in enumerate(value):
                out[f"{name}[{i}]"] = item
        elif isinstance(value, bytes):
            out[name] = value.hex()
        else:
            out[name] = value
    return out


def export_csv(logs, directory: Path) -> dict[str, int]:
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--csv {directory}: cannot create it ({exc.strerror})") from None
    rows: dict[str, list[dict]] = defaultdict(list)
    progress = Progress("quadsitl log export --csv")
    for n, rec in enumerate(logs.records()):
        progress.at(rec.t_us, n)
        row = {"log_time_us": rec.t_us}
        row.update(flatten(rec.decode()))
        rows[rec.topic].append(row)
    progress.done()
    for topic, items in rows.items():
        columns = list(dict.fromkeys(k for row in items for k in row))
        with open(directory / (topic.strip("/").replace("/", ".") + ".csv"), "w", newline="") as f:
            writer = csv.DictWriter(f, columns)
            writer.writeheader()
            writer.writerows(items)
    return {topic: len(items) for topic, items in rows.items()}


def export_tlog(logs, path: Path, links: list[str]) -> Counter:
    """A MAVLink telemetry log of the given links: per message an 8-byte big-endian µs timestamp (UTC), the raw frame.

    A link that is not in the log is a UserError naming the links that are (the file is not left behind).
    """
    meta = logs.metadata()
    epoch_us = _epoch_us(meta.get("started_utc", ""))
    counts: Counter = Counter()
    present: set[str] = set()
    try:
        f = open(path, "wb")
    except OSError as exc:
        raise UserError(f"--tlog {path}: cannot create it ({exc.strerror})") from None
    progress = Progress("quadsitl log export --tlog", "messages")
    written = 0
    with f:
        for rec in logs.records():
            progress.at(rec.t_us, written)
            parts = rec.topic.split("/")
            if len(parts) != 5 or parts[1] != "mavlink":
                continue
            present.add(parts[2])
            if parts[2] in links:
                f.write(struct.pack(">Q", epoch_us + rec.t_us) + rec.decode().raw_frame)
                counts[parts[4]] += 1
                written += 1
    progress.done()
    missing = [link for link in links if link not in present]
    if missing:
        path.unlink(missing_ok=True)
        has = ", ".join(sorted(present)) or "no MAVLink traffic"
        raise UserError(f"--link {missing[0]}: no such link in the log (it has: {has})")
    return counts


def _epoch_us(text: str) -> int:
    import datetime as dt

    try:
        stamp = dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=dt.timezone.utc)
    except ValueError:
        return 0
    return int(stamp.timestamp() * 1e6)


def run(args: argparse.Namespace) -> int:
    from quadsitl.log.reader import FlightLogs

    logs = FlightLogs(args.logs)
    logs.require_messages()
    if args.action == "info":
        summary = summarize(logs)
        if args.json:
            print(json.dumps(summary, indent=2))
        else:
            _print_info(summary)
    else:
        if not args.csv and not args.tlog:
            raise UserError("log export: give --csv DIR and/or --tlog FILE")
        if args.csv:
            counts = export_csv(logs, Path(args.csv))
            print(f"quadsitl log export: {len(counts)} CSV files, {sum(counts.values())} rows in {args.csv}")
        if args.tlog:
            links = args.link or [DEFAULT_TLOG_LINK]
            counts = export_tlog(logs, Path(args.tlog), links)
            if not counts:
                raise UserError(f"log export --tlog: no MAVLink messages on link(s) {', '.join(links)} in the log")
            print(f"quadsitl log export: {sum(counts.values())} MAVLink messages in {args.tlog}")
    for problem in logs.problems():
        print(f"quadsitl log: warning: {problem}", file=sys.stderr)
    return 0
