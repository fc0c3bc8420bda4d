"""What every long-running process of ours does the same way before its frame loop."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from types import ModuleType
from typing import Callable

from quadsitl.errors import UserError

# Young-generation collections this far apart, and the older ones rarer: a 250 Hz frame allocates a few hundred
# short-lived objects that reference counting frees anyway
GC_THRESHOLDS = (20_000, 20, 100)


def settle_heap() -> None:
    """Before a process's frame loop: move everything built so far (modules, numba's compiled code, the vehicle) out
    of the cyclic garbage collector's sight, and collect young objects less often. A full collection walked ~115,000
    startup objects, 30-45 ms at a time, inside a frame; in lockstep that is time added to the run. No collection
    first: at this point one frees nothing (measured) and takes 70-170 ms of the start."""
    import gc

    gc.freeze()
    gc.set_threshold(*GC_THRESHOLDS)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _stopping_already(signum, frame) -> None:
    """A stop signal after the first: the process is on its way out."""


def ignore_stop_signals() -> None:
    """From now on SIGINT and SIGTERM do nothing. A handler that does nothing, not SIG_IGN: SIG_IGN set while a signal
    is on its way makes Python raise "Signal 15 ignored due to race condition" in whatever runs next."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _stopping_already)


_stop_requested = False
DEFER_S = 0.01  # how soon a stop deferred out of llvmlite's code looks again


def stop_requested() -> bool:
    """A stop signal has come. Its KeyboardInterrupt may have been swallowed: raised while Python ran a callback for
    C code (a __del__, a ctypes callback), it goes to sys.unraisablehook, not to the main loop. So `preparing` and
    the frame loops look here too."""
    return _stop_requested


def _in_llvmlite(frame) -> bool:
    """Is Python running llvmlite's code (numba compiling)? LLVM calls back into it through ctypes, and a
    KeyboardInterrupt raised in such a callback is swallowed, and leaves numba's compiled library without its object
    code (later: "RuntimeError: no compiled object yet for <Library 'frame'>")."""
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            return True
        frame = frame.f_back
    return False


def _stop_now_or_soon(signum, frame) -> None:
    """KeyboardInterrupt here, unless this is llvmlite's code: then again in DEFER_S (SIGALRM), until it is not."""
    if _in_llvmlite(frame):
        signal.signal(signal.SIGALRM, _stop_now_or_soon)
        signal.setitimer(signal.ITIMER_REAL, DEFER_S)
        return
    raise KeyboardInterrupt


def _quiet_swallowed_stop(unraisable) -> None:
    if issubclass(unraisable.exc_type, KeyboardInterrupt) and _stop_requested:
        return  # our stop, where it could not propagate: not a traceback on the terminal; the next check stops us
    sys.__unraisablehook__(unraisable)


def stop_on_signals() -> None:
    """SIGINT (Ctrl-C) and SIGTERM stop the process as Ctrl-C does: KeyboardInterrupt in the main thread, once. Both
    do nothing from then on, so that a second Ctrl-C (or `up`'s SIGTERM after a terminal's Ctrl-C reached the whole
    process group) cannot cut the way out short: the `finally` blocks stop the loops and finish the logs. While numba
    compiles, the KeyboardInterrupt waits until Python is out of llvmlite's code (a few milliseconds)."""

    def stop(signum, frame):
        global _stop_requested
        _stop_requested = True
        ignore_stop_signals()
        _stop_now_or_soon(signum, frame)

    sys.unraisablehook = _quiet_swallowed_stop
    for sig in STOP_SIGNALS:
        signal.signal(sig, stop)


@contextmanager
def preparing(say: Callable[[str], None], what: str, after_s: float = 1.0):
    """Say `what` if the block is still running after `after_s` (compiling on a first start), and how long it took;
    a warm start says nothing. A stop that came meanwhile and was swallowed by a callback from C code
    (stop_requested) is raised when the block ends."""
    started = time.monotonic()
    timer = threading.Timer(after_s, say, (f"{what} (once: the compiled code is cached for the next start) ...",))
    timer.daemon = True
    timer.start()
    try:
        yield
        if _stop_requested:
            raise KeyboardInterrupt
    finally:
        timer.cancel()
        if time.monotonic() - started > after_s:
            say(f"ready after {time.monotonic() - started:.1f} s")


class OneLineParser(argparse.ArgumentParser):
    """argparse with the house rule for bad input: one line naming what is wrong, exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def run_command(prog: str, run: Callable[[argparse.Namespace], int | None], args: argparse.Namespace) -> int:
    """run(args) with the outcomes every command shares: a UserError is one line and its exit code (2); a reader that
    went away (`quadsitl log info LOG | head`) ends quietly, as Unix tools do."""
    try:
        return int(run(args) or 0)
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush at exit
        return 141  # what a shell shows for a process stopped by SIGPIPE


def whole_lines() -> None:
    """Standard output and error written a line at a time, each line in one write: processes that share a terminal
    or a pipe (up's children) then never cut into each other's lines. Unbuffered (PYTHONUNBUFFERED, -u), print()
    writes its text and its newline separately, and another process's line could land between them."""
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(line_buffering=True, write_through=False)


def module_main(prog: str, module: ModuleType, argv: list[str] | None = None) -> int:
    """`python -m PACKAGE`: one process's own command line (module.add_arguments, module.run)."""
    whole_lines()
    parser = OneLineParser(prog=prog, description=(module.__doc__ or "").splitlines()[0])
    module.add_arguments(parser)
    return run_command(prog, module.run, parser.parse_args(argv))
