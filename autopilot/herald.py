"""While the autopilot prepares (imports, compiled kernels on a first start): HEARTBEAT at 1 Hz on its ground links.

A ground station shows the vehicle at once, booting (MAV_STATE_BOOT), instead of nothing for as long as numba compiles.
The herald sends from the links' own local ports, so the ground station sees one peer throughout, and hands the ports
over (closes its sockets) just before the ground interface binds them.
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
        self.mav = codec(sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.targets = []
        for _name, url, local in links:
            if url is None or url.kind != "udpout":
                continue
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(local)
            except OSError:
                sock.close()
                continue  # the ground interface will say why, when it binds
            self.targets.append((sock, url.address))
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
            frames = [heartbeat.pack(self.mav)] + ([text.pack(self.mav)] if first else [])
            first = False
            for sock, address in self.targets:
                for data in frames:
                    try:
                        sock.sendto(data, address)
                    except OSError:
                        pass  # nobody listening yet: UDP
            self._stop.wait(PERIOD_S)

    def stop(self) -> None:
        """Stop and free the ports for the ground interface."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        for sock, _ in self.targets:
            sock.close()
        self.targets = []
