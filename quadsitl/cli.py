"""The `quadsitl` command: one entry point, a subcommand per job.

Each subcommand's module is imported only when it runs, so `quadsitl --help` stays fast and a plant process never
imports rerun or the autopilot.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib import import_module

from quadsitl.errors import UserError

# subcommand → (module, help); each module has add_arguments(parser) and run(args) -> int
COMMANDS = {
    "up": ("quadsitl.up", "start the plant and the autopilot of one or more vehicles; Ctrl-C stops them"),
    "plant": ("sitl.main", "run the plant alone: physics and sensors behind PX4's simulator API (UDP 4560+i)"),
    "autopilot": ("autopilot.main", "run the autopilot alone, as a client of a simulator (UDP 4560+i)"),
    "validate": ("sitl.validation.runner", "run the seed papers' published cases on the plant and check them"),
    "bench": ("quadsitl.bench", "benchmarks that print speed figures (plant, ...)"),
    "replay": ("tools.replay", "replay a flight log in rerun and/or as MAVLink telemetry to a ground station"),
    "log": ("tools.logtool", "flight log tools: info (summary), export (CSV, MAVLink tlog)"),
    "mission": ("tools.mission_run", "mission tests: run (fly a .plan, .waypoints or scenario headless and judge it)"),
    "campaign": ("tools.campaign", "test campaigns: run (one scenario N times with varied wind, mass, noise, ...)"),
}


# Young-generation collections this far apart, and the older ones rarer: a 250 Hz frame allocates a few hundred
# short-lived objects that reference counting frees anyway
GC_THRESHOLDS = (20_000, 20, 100)


def settle_heap() -> None:
    """Before a process's frame loop: move everything built so far (modules, numba's compiled code, the vehicle) out
    of the cyclic garbage collector's sight, and collect young objects less often. A full collection walked ~115,000
    startup objects, 30-45 ms at a time, inside a frame; in lockstep that is time added to the run."""
    import gc

    gc.collect()
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLDS)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadsitl", description="MAVLink software-in-the-loop quadrotor simulator")
    from quadsitl import __version__

    parser.add_argument("--version", action="version", version=f"quadsitl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        import_module(module).add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(import_module(args._module).run(args) or 0)
    except UserError as exc:
        print(f"quadsitl {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # the reader went away (`quadsitl log info LOG | head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush at exit
        return 141  # what a shell shows for a process stopped by SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
