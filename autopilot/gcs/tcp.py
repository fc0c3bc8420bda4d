"""A MAVLink TCP server link (ArduPilot SITL's 5760 + 10·i, where DroneKit and Mission Planner connect), with the
interface of quadsitl.mavlink.UdpLink that the ground interface uses: each connected client is a peer, its address
the client's (host, port).

One epoll descriptor stands for the listening socket and every connection (`sock`), so the autopilot's single wait
and the ground interface's per-frame readiness check see a TCP client as they see a UDP peer. What is handled per
call is bounded as on UDP (max_datagrams messages; the rest of a read waits, and TCP flow control holds the sender
back); a client that does not read what we send has its frames dropped (its socket buffer full), never queued by us;
at most CLIENTS connections, the oldest closed first.
"""

from __future__ import annotations

import errno
import select
import socket
from collections import deque

from quadsitl.errors import UserError
from quadsitl.mavlink import Address, Framing, codec

CLIENTS = 8
READ_BYTES = 1024  # per read: at most ~85 frames wait beyond a call's share


class TcpLink(Framing):
    def __init__(self, name: str, sysid: int, compid: int, *, local, tap=None):
        """local: the address to listen on, or (listening socket, [(connection, client)]) handed over by the herald,
        with what its clients sent meanwhile still waiting in their sockets."""
        self.name = name
        handed = []
        if isinstance(local, tuple) and isinstance(local[0], socket.socket):
            self.listener, handed = local
        else:
            self.listener = _listen(name, local)
        self.listener.setblocking(False)
        self.local = self.listener.getsockname()
        self.remote = None
        self.mav = codec(sysid, compid)
        self.tap = tap
        self.sock = select.epoll()  # readable when the listener or any connection is
        self.sock.register(self.listener.fileno(), select.EPOLLIN)
        self.clients: dict[Address, socket.socket] = {}  # oldest first
        self._parsers: dict[Address, object] = {}
        self.sent = self.received = self.bad = 0
        self.last_datagrams = 0
        self.accepted: list[Address] = []  # clients connected since the ground interface last looked
        self.closed: list[Address] = []  # clients gone since then
        self.waiting: deque = deque()  # (message, client) read and not handled yet
        self._rest: dict[Address, bytes] = {}  # the end of a frame a client's socket did not take whole
        self._turn = 0
        for conn, addr in handed:
            self._adopt(conn, addr)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send_bytes(self, data: bytes, to: Address | None = None) -> None:
        """One frame to one client, whole or not at all: when its socket takes only part of a frame, the rest goes
        first next time, and frames meanwhile are dropped (a slow reader loses frames, never half of one)."""
        conn = self.clients.get(to)
        if conn is None:
            return
        try:
            rest = self._rest.get(to)
            if rest:
                sent = conn.send(rest)
                if sent < len(rest):
                    self._rest[to] = rest[sent:]
                    return  # still behind: this frame is lost, as on a radio link
                del self._rest[to]
            sent = conn.send(data)
            if sent < len(data):
                self._rest[to] = data[sent:]
            self.sent += 1
        except BlockingIOError:
            pass  # its buffer is full: this frame is lost
        except OSError:
            self._drop(to)

    def accept(self) -> None:
        """Take in the clients connecting now (receive() does it too)."""
        while True:
            try:
                conn, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self._adopt(conn, addr)

    def _adopt(self, conn: socket.socket, addr: Address) -> None:
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.clients[addr] = conn
        self.sock.register(conn.fileno(), select.EPOLLIN)
        self.accepted.append(addr)
        while len(self.clients) > CLIENTS:
            self._drop(next(iter(self.clients)))

    def _drop(self, addr: Address) -> None:
        conn = self.clients.pop(addr, None)
        self._parsers.pop(addr, None)
        self._rest.pop(addr, None)
        if conn is not None:
            self.closed.append(addr)
            try:
                self.sock.unregister(conn.fileno())
            except (OSError, ValueError):
                pass
            conn.close()

    def receive(self, max_datagrams: int | None = None) -> list[tuple[object, Address]]:
        """At most max_datagrams messages, from every connection in turn, with their client. What a read brings
        beyond that waits here, and nothing more is read until it is handled: a client that sends faster than the
        budget fills its socket, and TCP slows it down (nothing of its stream is lost or queued without bound)."""
        self.accept()
        limit = max_datagrams if max_datagrams is not None else 1 << 30
        clients = list(self.clients.items())
        if clients:  # who is read first takes turns
            self._turn = (self._turn + 1) % len(clients)
            clients = clients[self._turn:] + clients[:self._turn]
        reading = True
        while reading and len(self.waiting) < limit:
            reading = False
            for addr, conn in clients:
                if addr in self.clients and self._read(addr, conn):
                    reading = True
        out = []
        while self.waiting and len(out) < limit:
            out.append(self.waiting.popleft())
        self.last_datagrams = len(out)
        return out

    def _read(self, addr: Address, conn: socket.socket) -> bool:
        """One read from one client into `waiting`; False when it has nothing now (or has gone)."""
        try:
            data = conn.recv(READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            data = b""
        if not data:  # the client has gone
            self._drop(addr)
            return False
        parser = self._parsers.get(addr)
        if parser is None:
            parser = self._parsers[addr] = codec(self.mav.srcSystem, self.mav.srcComponent)
            parser.signing = self.mav.signing  # the link's key and streams, as UdpLink's parsers
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:  # garbage: counted, the stream goes on
            self.bad += 1
            return True
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.bad += 1
                continue
            self.received += 1
            if self.tap:
                self.tap(self.name, "in", msg.get_msgbuf(), msg)
            self.waiting.append((msg, addr))
        return True

    def discard(self, max_datagrams: int) -> int:
        """A flood: what waits here, and up to max_datagrams reads more, dropped unparsed."""
        dropped = len(self.waiting)
        self.waiting.clear()
        for addr, conn in list(self.clients.items()):
            while dropped < max_datagrams:
                try:
                    if not conn.recv(READ_BYTES):
                        self._drop(addr)
                        break
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self._drop(addr)
                    break
                dropped += 1
            self._parsers.pop(addr, None)  # the stream was cut: parse afresh from the next frame's start
        return dropped

    def close(self) -> None:
        for addr in list(self.clients):
            self._drop(addr)
        self.sock.close()
        self.listener.close()


def _listen(name: str, local: Address) -> socket.socket:
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        listener.bind(local)
    except OSError as exc:
        listener.close()
        if exc.errno == errno.EADDRINUSE:
            raise UserError(f"{name}: TCP port {local[1]} on {local[0]} is in use (is another instance running? "
                            "try --instance N or --tcp-port)") from None
        raise UserError(f"{name}: cannot bind TCP {local[0]}:{local[1]} ({exc.strerror})") from None
    listener.listen(4)
    return listener
