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


CALLBACK = textwrap.dedent('''
    import ctypes, os, signal, sys, time
    from quadsitl.process import preparing, stop_on_signals, stop_requested

    stop_on_signals()
    source = """
    @ctypes.CFUNCTYPE(None)
    def callback():  # the signal's handler runs in here
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        print("the callback finished")
    """
    code = {}
    exec(compile(textwrap.dedent(source), sys.argv[1], "exec"), globals(), code)  # as if in the file sys.argv[1]
    try:
        with preparing(print, "compiling", after_s=60):
            code["callback"]()
            print("the preparation went on")
            time.sleep(0.5)
            print("the preparation ended")
    except KeyboardInterrupt:
        print("stopped", stop_requested())
''').replace("import ctypes,", "import textwrap, ctypes,")


@pytest.mark.parametrize("filename, expected", [
    # llvmlite's object-cache callback (numba compiling): the stop waits until Python is out of it, then comes
    ("/site-packages/llvmlite/binding/executionengine.py",
     ["the callback finished", "the preparation went on", "stopped True"]),
    # any other callback from C: its KeyboardInterrupt is swallowed, silently; the preparation's end stops us
    ("/somewhere/else.py", ["the preparation went on", "the preparation ended", "stopped True"]),
])
def test_a_stop_inside_a_c_callback_still_stops_the_process_silently(filename, expected):
    """As under numba's compiler: a signal that lands while Python runs a ctypes callback. Raised there,
    KeyboardInterrupt was swallowed with a traceback on the terminal, the process went on, and numba's library was
    left without its object code (a RuntimeError later)."""
    proc = subprocess.run([sys.executable, "-c", CALLBACK, filename], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == expected, proc.stdout
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
