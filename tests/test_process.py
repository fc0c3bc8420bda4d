"""The processes' stop: SIGINT or SIGTERM raises KeyboardInterrupt once; later ones do nothing; one swallowed by a
callback from C code still stops the process, silently (quadsitl.process)."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

import quadsitl.process
from quadsitl.process import STOP_SIGNALS, stop_on_signals


@pytest.fixture
def handlers():
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    hook = sys.unraisablehook
    yield
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    sys.unraisablehook = hook
    quadsitl.process._stop_requested = False  # this test process goes on to other tests


@pytest.mark.parametrize("first, second", [(signal.SIGINT, signal.SIGTERM), (signal.SIGTERM, signal.SIGINT),
                                           (signal.SIGINT, signal.SIGINT)])
def test_a_stop_signal_stops_once_and_the_next_ones_do_nothing(handlers, first, second):
    stop_on_signals()
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), first)
    finished = []
    os.kill(os.getpid(), second)  # while stopping: the finally blocks run to their end
    os.kill(os.getpid(), first)
    finished.append("logs")
    assert finished == ["logs"]


def test_a_stop_swallowed_by_a_c_callback_stops_when_the_preparation_ends():
    """As under numba's compiler: the signal lands while Python runs a ctypes callback (llvmlite's object cache
    notification), where KeyboardInterrupt cannot propagate. Without stop_requested the preparation went on and the
    process served frames it should not have, with a traceback on the terminal."""
    script = textwrap.dedent("""
        import ctypes, os, signal, time
        from quadsitl.process import preparing, stop_on_signals, stop_requested

        stop_on_signals()

        @ctypes.CFUNCTYPE(None)
        def callback():  # the signal's handler runs in here
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)

        try:
            with preparing(print, "compiling", after_s=60):
                callback()
                print("the preparation went on")
        except KeyboardInterrupt:
            print("stopped", stop_requested())
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["the preparation went on", "stopped True"], proc.stdout
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
