"""Ctrl-C and SIGTERM stop a process at the end of a piece of log work, never inside one (quadsitl.stopping)."""

import io
import os
import signal

import pytest
from mcap.reader import make_reader

from quadsitl.log.mcap_writer import LeanWriter
from quadsitl.mavlink import idle_step
from quadsitl.stopping import STOP, stop_on_signals


@pytest.fixture
def stopping():
    """The processes' handlers for SIGTERM and SIGINT, put back afterwards."""
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    stop_on_signals()
    yield
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    STOP.holding = STOP.pending = False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_outside_log_work_stops_at_once(stopping, sig):
    done = []
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), sig)
        done.append("after")
    assert done == []


def test_a_stop_during_an_idle_piece_waits_for_its_end(stopping):
    done = []

    def piece():
        os.kill(os.getpid(), signal.SIGTERM)
        done.append("rest of the piece")
        return True

    with pytest.raises(KeyboardInterrupt):
        idle_step([piece])
    assert done == ["rest of the piece"] and not STOP.pending


def test_a_stop_during_held_work_waits_for_the_block_end(stopping):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with STOP.held():
            with STOP.held():  # nested: the outer block's end is where it stops
                os.kill(os.getpid(), signal.SIGINT)
            done.append("outer block")
    assert done == ["outer block"]


def test_a_log_stopped_while_closing_a_chunk_reads_back_whole(stopping):
    """A SIGTERM that lands between the writes of a chunk record (an idle piece): the chunk is finished first."""

    class StopMidChunk(io.BytesIO):
        armed = True

        def write(self, data):
            n = super().write(data)
            if self.armed and data[:1] == b"\x06":  # a chunk record's header is out, its data not yet
                self.armed = False
                os.kill(os.getpid(), signal.SIGTERM)
            return n

    stream = StopMidChunk()
    w = LeanWriter(stream, chunk_size=64 * 1024)
    w.start()
    cid = w.register_channel("/t", "protobuf", w.register_schema("s", "protobuf", b""), {})
    written = 0
    with pytest.raises(KeyboardInterrupt):
        for i in range(20_000):
            w.add_message(cid, i, bytes(30), i, i)
            written += 1
            idle_step([w.work])
    assert not stream.armed
    w.finish()  # what the process's closer does on the way out
    reader = make_reader(io.BytesIO(stream.getvalue()))
    assert reader.get_summary().statistics.message_count == written
    assert sum(1 for _ in reader.iter_messages()) == written
