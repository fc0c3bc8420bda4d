"""A UDP relay between an autopilot and its plant that loses a share of the datagrams, both ways (seeded).

For the lockstep-under-loss test and `quadsitl bench stack`: the autopilot is pointed at the relay (`--plant
127.0.0.1:RELAY`), the relay forwards to the plant and back to whoever wrote to it last from elsewhere.
"""

from __future__ import annotations

import random
import socket
import threading


class LossyLink:
    def __init__(self, plant_port: int, loss: float, seed: int = 1, host: str = "127.0.0.1"):
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss {loss}: expected 0 <= loss < 1")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.plant = (host, plant_port)
        self.loss, self.rng = loss, random.Random(seed)
        self.autopilot = None
        self.dropped = self.forwarded = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-link", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, ConnectionRefusedError):
                continue
            except OSError:
                return
            if addr != self.plant:
                self.autopilot = addr
            target = self.autopilot if addr == self.plant else self.plant
            if target is None:
                continue
            if self.rng.random() < self.loss:
                self.dropped += 1
                continue
            self.forwarded += 1
            try:
                self.sock.sendto(data, target)
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()

    def __enter__(self) -> "LossyLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
