"""The plant's ground truth, as it streams it to a --truth-out address every HIL frame: LOCAL_POSITION_NED (position
and velocity, NED, m and m/s, relative to the start) and HIL_STATE_QUATERNION (attitude), on the sim clock.

Decoded by the shared MAVLink link (quadsitl.mavlink.UdpLink: pymavlink's parser, or its CRC-checked fast path for
whole single frames): a datagram with a bad CRC is counted and dropped, never read as truth.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from quadsitl.mavlink import UdpLink

TRUTH_PERIOD_MS = 4  # the plant sends truth every HIL frame (250 Hz)
RECEIVE_BUFFER = 1 << 23  # bytes: a few seconds of truth and telemetry if this process falls behind for a moment


@dataclass
class TruthSample:
    t: float  # sim time, s
    n: float  # position north of the start, m
    e: float
    d: float
    vn: float  # velocity, m/s
    ve: float
    vd: float


class TruthStream:
    """The truth received so far: `samples` (TruthSample), `attitude` ((t s, (w, x, y, z))), the newest `sim_time`,
    and `gaps`, samples lost on the way (0 unless this process fell far behind)."""

    def __init__(self):
        self.samples: list[TruthSample] = []
        self.attitude: list[tuple[float, tuple[float, float, float, float]]] = []
        self.sim_time = 0.0
        self.gaps = 0
        self.link: UdpLink | None = None

    def open(self, sysid: int) -> int:
        """Listen on a free loopback port; returns it (the plant's --truth-out)."""
        self.link = UdpLink("truth", sysid, 1, local=("127.0.0.1", 0))
        self.link.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        return self.link.local[1]

    @property
    def bad(self) -> int:
        """Datagrams that were no valid MAVLink frame (a wrong CRC, garbage)."""
        return self.link.bad if self.link is not None else 0

    def wait(self, timeout: float) -> None:
        """Until truth is waiting, at most `timeout` wall seconds."""
        self.link.wait(timeout)

    def take(self) -> None:
        """Read every truth message waiting."""
        for msg, _ in self.link.receive():
            kind = msg.get_msgId()
            if kind == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                ms = msg.time_boot_ms
                if self.samples:
                    step = ms - round(self.samples[-1].t * 1000)
                    self.gaps += max(0, step // TRUTH_PERIOD_MS - 1)
                t = ms / 1000.0
                self.sim_time = max(self.sim_time, t)
                self.samples.append(TruthSample(t, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
            elif kind == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                self.attitude.append((msg.time_usec / 1e6, tuple(msg.attitude_quaternion)))

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
