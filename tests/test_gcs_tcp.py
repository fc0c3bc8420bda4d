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


def test_the_herald_listens_on_tcp_and_hands_its_clients_over():
    """While the autopilot prepares, a TCP client is taken in and greeted (HEARTBEAT, ArduPilot, booting); the ground
    link then goes on with the same connection, numbering on, and reads what the client sent meanwhile."""
    from autopilot.herald import Herald
    from quadsitl.mavlink import LinkUrl

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    links = [("tcp", LinkUrl("tcpin", ("127.0.0.1", port)), None)]
    herald = Herald(links, 7, "ardupilot").start()
    try:
        client = socket.create_connection(("127.0.0.1", port), timeout=5)
        parser = codec(250, 190)
        greeting = []
        while not greeting:
            greeting = [m for m in parser.parse_buffer(client.recv(4096)) or [] if m.get_type() == "HEARTBEAT"]
        hb = greeting[0]
        assert (hb.get_srcSystem(), hb.autopilot, hb.system_status) == (7, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                                        M.MAV_STATE_BOOT)
        client.sendall(_heartbeats(3))  # said while the autopilot prepares: waits in the socket
    finally:
        herald.stop(links)
    link = TcpLink("tcp", 7, 1, local=links[0][2])
    try:
        herald.hand_over([link])
        assert link.accepted == [client.getsockname()] and link.mav.seq == herald.sequences[link.local]
        got = []
        _until(lambda: got.extend(link.receive(16)) or len(got) >= 3)
        assert [m.get_type() for m, _ in got] == ["HEARTBEAT"] * 3
        link.send_bytes(link.pack(M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)), client.getsockname())
        later = []
        while not any(m.get_type() == "HEARTBEAT" and m.system_status == 4 for m in later):
            later += parser.parse_buffer(client.recv(4096)) or []
        client.close()
    finally:
        link.close()
