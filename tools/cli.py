"""The `quadsitl` command: one entry point, a subcommand per job.

Each subcommand's module is imported only when it runs, so `quadsitl --help` stays fast and a plant process never
imports rerun or the autopilot.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module

from quadsitl.process import OneLineParser, run_command, whole_lines

# subcommand → (module, help); each module has add_arguments(parser) and run(args) -> int
COMMANDS = {
    "up": ("tools.up", "start the plant and the autopilot of one or more vehicles; Ctrl-C stops them"),
    "plant": ("sitl.main", "run the plant alone: physics and sensors behind PX4's simulator API (UDP 4560+i)"),
    "autopilot": ("autopilot.main", "run the autopilot alone, as a client of a simulator (UDP 4560+i)"),
    "validate": ("tools.validation.runner", "run the seed papers' published cases on the plant and check them"),
    "bench": ("tools.bench", "benchmarks that print speed figures (plant, ...)"),
    "replay": ("tools.replay", "replay a flight log in rerun and/or as MAVLink telemetry to a ground station"),
    "log": ("tools.logtool", "flight log tools: info (summary), export (CSV, MAVLink tlog)"),
    "mission": ("tools.mission_run", "mission tests: run (fly a .plan, .waypoints or scenario headless and judge it)"),
    "params": ("tools.vehicle_params", "vehicle parameters: derive (a plant airframe → the autopilot's .params file)"),
    "campaign": ("tools.campaign", "test campaigns: run (one scenario N times with varied wind, mass, noise, ...)"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand; only `command`'s module is imported for its options (the others' help lines
    need none). Importing them all cost every command ~0.4 s: the autopilot's and the plant's import numba."""
    parser = OneLineParser(prog="quadsitl", description="MAVLink software-in-the-loop quadrotor simulator")
    from quadsitl import __version__

    parser.add_argument("--version", action="version", version=f"quadsitl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            import_module(module).add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    whole_lines()
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)  # the first word that is not an option
    args = build_parser(command).parse_args(argv)
    return run_command(f"quadsitl {args.command}", import_module(args._module).run, args)


if __name__ == "__main__":
    sys.exit(main())
