"""The ArduPilot flavour's MAVLink TCP server link (autopilot/gcs/tcp.py) on its own: clients are peers, what is
handled per call is bounded however fast a client sends (the rest waits, TCP holds the sender back), frames go out
whole, and a client that goes is said to have gone."""

import socket
import time

from pymavlink.dialects.v20 import common as M

from autopilot.gcs.tcp import READ_BYTES, TcpLink
from quadsitl.mavlink import codec


def _heartbeats(n: int) -> bytes:
    mav = codec(200, 190)
    out = bytearray()
    for _ in range(n):
        out += M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
    return bytes(out)


def _until(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline
        time.sleep(0.01)


def test_a_flooding_client_is_handled_a_share_at_a_time_and_its_stream_stays_whole():
    link = TcpLink("tcp", 1, 1, local=("127.0.0.1", 0))
    try:
        client = socket.create_connection(link.local)
        client.sendall(_heartbeats(3000))  # 63 kB in one go
        _until(lambda: link.receive(0) == [] and link.clients)  # accepted (a call that handles nothing)
        addr = client.getsockname()
        assert link.accepted == [addr]
        got = link.receive(16)
        assert len(got) == 16 and link.last_datagrams == 16  # the share, not everything that came
        assert len(link.waiting) <= READ_BYTES // 12  # at most one read beyond the share (12 bytes: the least frame)
        total = len(got)
        deadline = time.monotonic() + 10
        while total < 3000 and time.monotonic() < deadline:
            total += len(link.receive(16))
        assert total == 3000 and link.bad == 0  # nothing lost, nothing garbled

        # out: whole frames to the client
        data = link.pack(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"hello"))
        link.send_bytes(data, addr)
        client.settimeout(5)
        assert client.recv(4096) == data
        client.close()
        _until(lambda: link.receive(16) == [] and link.closed)
        assert link.closed == [addr] and not link.clients
    finally:
        link.close()
