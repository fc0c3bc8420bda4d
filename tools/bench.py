"""`quadsitl bench ...`: benchmarks that print figures. Speed goals live here, never in timed tests.

Figures are compared as ratios within one run (e.g. this tree against another, alternately), since these machines
are shared.
"""

from __future__ import annotations

import argparse
import json
from importlib import import_module
from pathlib import Path

from quadsitl.errors import UserError

TARGETS = {
    "plant": "sitl.bench",
    "stack": "tools.bench_stack",
    "campaign": "tools.bench_campaign",
    "soak": "tools.bench_soak",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="target", required=True, parser_class=type(p))
    for name, module in TARGETS.items():
        mod = import_module(module)
        q = sub.add_parser(name, help=mod.__doc__.splitlines()[0], description=mod.__doc__)
        q.add_argument("--json", metavar="FILE", help="also write the figures to a JSON file")
        mod.add_arguments(q)
        q.set_defaults(_bench=module)


def run(args: argparse.Namespace) -> int:
    if args.json and not Path(args.json).resolve().parent.is_dir():
        raise UserError(f"--json {args.json}: its directory does not exist")
    figures = import_module(args._bench).run(args)
    width = max(len(k) for k in figures)
    for key, value in figures.items():
        if isinstance(value, list):
            shown = ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in value)
        else:
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key.ljust(width)}  {shown}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0
