"""`quadsitl validate`: run every scenario, print the table, write the plots and optionally JSON; exit 0 if all pass."""

from __future__ import annotations

import argparse
from pathlib import Path

from quadsitl.errors import UserError
from quadsitl.runs import log_dir, utc_stamp
from tools.validation.report import format_table, write_json, write_plots


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="FILE", help="write the rows as a JSON list of objects")
    p.add_argument("--log-dir", metavar="DIR", help="where the plots go (default: logs/)")
    p.add_argument("--only", metavar="NAME", action="append", help="run only scenarios whose name contains NAME")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-log", action="store_true", help="skip the MCAP log of the rows and traces")


def selected_scenarios(only: list[str] | None):
    from tools.validation.scenarios import SCENARIOS

    chosen = [s for s in SCENARIOS if not only or any(o in s.__name__ for o in only)]
    if not chosen:
        names = ", ".join(s.__name__ for s in SCENARIOS)
        raise UserError(f"--only {only}: no scenario matches (scenarios: {names})")
    return chosen


def run(args: argparse.Namespace) -> int:
    rows, traces = [], []
    json_path = Path(args.json) if args.json else None
    if json_path and not json_path.parent.is_dir():
        raise UserError(f"--json {args.json}: directory {str(json_path.parent)!r} does not exist")
    for scenario in selected_scenarios(args.only):
        r, trace = scenario()
        rows += r
        if trace.series:
            traces.append(trace)
    print(format_table(rows))
    stamp = utc_stamp()
    if not args.no_log:
        from tools.validation.logfile import write_validation_log

        path = write_validation_log(log_dir(args.log_dir) / f"{stamp}_validate.mcap", rows, traces)
        print(f"log: {path}")
    if not args.no_plots:
        directory = log_dir(args.log_dir) / f"validate-{stamp}"
        paths = write_plots(traces, directory)
        print(f"plots: {len(paths)} PNG files in {directory}")
    if json_path:
        write_json(rows, json_path)
        print(f"rows: {json_path}")
    return 0 if all(r.passed for r in rows) else 1
