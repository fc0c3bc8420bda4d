"""The processes' stop: SIGINT or SIGTERM raises KeyboardInterrupt once; later ones do nothing (quadsitl.process)."""

import os
import signal

import pytest

from quadsitl.process import STOP_SIGNALS, stop_on_signals


@pytest.fixture
def handlers():
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    yield
    for sig, handler in previous.items():
        signal.signal(sig, handler)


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
