"""Port and system-id conventions, as PX4 SITL uses them, so every tool works with its defaults."""

from __future__ import annotations

import socket
from dataclasses import dataclass

HOST = "127.0.0.1"
SIMULATOR_PORT = 4560  # plant listens here (PX4 simulator API)
GCS_PORT = 14550  # QGroundControl, MAVProxy
API_PORT = 14540  # MAVSDK, offboard APIs


def local_port_or_any(port: int, host: str = HOST) -> int:
    """The conventional local port if it is free, else 0 (any): the peer replies to whichever we send from."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return 0
    return port


@dataclass(frozen=True)
class InstancePorts:
    """The ports and MAVLink system id of vehicle instance i (0-based)."""

    instance: int

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def simulator(self) -> int:
        return SIMULATOR_PORT + self.instance

    @property
    def gcs(self) -> int:
        return GCS_PORT + self.instance

    @property
    def api(self) -> int:
        return API_PORT + self.instance
