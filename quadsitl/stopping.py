"""Ctrl-C and SIGTERM stop a process with KeyboardInterrupt, but never in the middle of a piece of log work.

The processes stop by unwinding: KeyboardInterrupt, so that `finally` blocks finish the logs and stop children. Raised
inside a piece of deferred work, it would cut a record group or a chunk's compression in half, and a chunk record
half written makes the rest of the file unreadable. So a stop that arrives while `STOP.holding` is set waits for the
piece to end (microseconds): `idle_step` holds it around every piece, `STOP.held()` around longer work.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager


class StopRequest:
    __slots__ = ("holding", "pending")

    def __init__(self):
        self.holding = False  # a stop now waits for the current piece of work to end
        self.pending = False  # a stop came while holding

    def raise_pending(self) -> None:
        """Stop now if a stop came while holding (KeyboardInterrupt)."""
        if self.pending and not self.holding:
            self.pending = False
            raise KeyboardInterrupt

    @contextmanager
    def held(self):
        """A stop inside the block waits for its end."""
        was, self.holding = self.holding, True
        try:
            yield
        finally:
            self.holding = was
            self.raise_pending()


STOP = StopRequest()


def stop_on_signals() -> None:
    """SIGTERM stops a command as Ctrl-C does, and either waits for the end of a piece of log work (see the module)."""

    def _stop(signum, frame):
        if STOP.holding:
            STOP.pending = True
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
