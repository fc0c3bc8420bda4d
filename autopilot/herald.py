"""While the autopilot prepares (imports, compiled kernels on a first start): HEARTBEAT at 1 Hz on its ground links.

A ground station shows the vehicle at once, booting (MAV_STATE_BOOT), instead of nothing for as long as numba compiles.
The herald sends from the links' own sockets and hands them over to the ground interface, with what a ground station sent meanwhile
still waiting in them and the sequence number each link is at, so that the ground station sees one peer throughout
and counts no lost packets.
"""

from __future__ import annotations

import socket
import threading

from pymavlink.dialects.v20 import common as mavlink

from quadsitl.mavlink import codec

PERIOD_S = 1.0


class Herald:
    def __init__(self, links: list, sysid: int):
        """links: (name, url, local address) as the ground interface takes them; udpin links have no one to tell."""
        self.sysid = sysid
        self.targets = {}  # link index → (socket, remote address, codec): one numbering per link
        for index, (_name, url, local) in enumerate(links):
            if url is None or url.kind != "udpout":
                continue
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(local)
            except OSError:
                sock.close()
                continue  # the ground interface will say why, when it binds
            self.targets[index] = (sock, url.address, codec(sysid, mavlink.MAV_COMP_ID_AUTOPILOT1))
        self.sequences: dict = {}  # local address → the sequence number its link goes on from (after stop())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="herald", daemon=True)

    def start(self) -> "Herald":
        if self.targets:
            self._thread.start()
        return self

    def _run(self) -> None:
        heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                      mavlink.MAV_STATE_BOOT, 3)
        text = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO,
                                                  b"Preparing the flight software (compiling, once)")
        first = True
        while not self._stop.is_set():
            for sock, address, mav in self.targets.values():
                for msg in (heartbeat, text) if first else (heartbeat,):
                    data = msg.pack(mav)
                    mav.seq = (mav.seq + 1) & 0xFF  # pack() leaves the numbering to its caller
                    try:
                        sock.sendto(data, address)
                    except OSError:
                        pass  # nobody listening yet: UDP
            first = False
            self._stop.wait(PERIOD_S)

    def stop(self, links: list | None = None) -> None:
        """Stop sending. links (as given to __init__): each one the herald spoke on gets its socket in place of its
        local address, for the ground interface to take over; the sockets of links not handed over are closed."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        for index, (sock, _, mav) in list(self.targets.items()):
            if links is not None:
                name, url, _local = links[index]
                links[index] = (name, url, sock)
                self.sequences[sock.getsockname()] = mav.seq
            else:
                sock.close()
        self.targets = {}

    def hand_over(self, links) -> None:
        """The ground links (UdpLinks) go on numbering where the herald's frames on their sockets left off."""
        for link in links:
            if link.local in self.sequences:
                link.mav.seq = self.sequences[link.local]
