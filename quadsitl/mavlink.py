"""MAVLink 2 over UDP, shared by the plant, the autopilot and the tools: one small endpoint class on top of pymavlink.

`UdpLink` owns a socket and a pymavlink codec. It packs and sends messages, decodes whole datagrams (one parser per
remote address, so senders never corrupt each other's streams), learns its peer from the first datagram when asked to,
and hands every message in either direction to an optional tap (the flight log records them).
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import os
import select
import socket
import time
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from quadsitl import mavlink_fast
from quadsitl.errors import UserError

Address = tuple[str, int]
# (link name, "in"|"out", raw bytes, message or None: see send_values; mavlink_fast.decode(raw) gives it)
Tap = Callable[[str, str, bytes, object], None]
PARSERS_KEPT = 64  # per-sender parsers per link (frames split over datagrams); the least recently created go first


class _NullFile:
    def write(self, data: bytes) -> None:  # pymavlink wants a file; we send the bytes ourselves
        pass


class _Codec(mavlink.MAVLink):
    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """pymavlink's check with the signature verified before the stream's timestamp moves on (pymavlink moves it
        first: one forged frame with a far-future timestamp would lock the real sender's stream out)."""
        signing = self.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (link_id, srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay, or older than what this stream already sent
        if last is None and timestamp + 6_000_000 < signing.timestamp:
            return False  # a new stream more than a minute behind our clock
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def codec(sysid: int, compid: int) -> mavlink.MAVLink:
    """A pymavlink MAVLink 2 codec with our identity, that never writes anywhere by itself."""
    mav = _Codec(_NullFile(), srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def parse_endpoint(text: str, default_host: str = "127.0.0.1") -> Address:
    """'HOST:PORT' or 'PORT' → (host, port), with a clear error."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise UserError(f"{text!r}: expected HOST:PORT or PORT, e.g. 127.0.0.1:4560") from None
    if not 0 < number < 65536:
        raise UserError(f"{text!r}: port {number} outside 1..65535")
    return (host or default_host, number)


@dataclass(frozen=True)
class LinkUrl:
    """A link in pymavlink's URL syntax: udpout:HOST:PORT (we send first), udpin:HOST:PORT (we listen)."""

    kind: str
    address: Address

    @classmethod
    def parse(cls, text: str) -> "LinkUrl":
        kind, sep, rest = text.partition(":")
        if not sep or kind not in ("udpout", "udpin", "udp"):
            raise UserError(f"link {text!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
        return cls("udpin" if kind in ("udpin", "udp") else "udpout", parse_endpoint(rest))

    def __str__(self) -> str:
        return f"{self.kind}:{self.address[0]}:{self.address[1]}"


def bind_udp(address: Address | socket.socket, what: str) -> socket.socket:
    """A non-blocking UDP socket bound to address (or one bound already, taken over with what waits in it); 'port in
    use' and friends become one clear line."""
    if isinstance(address, socket.socket):
        address.setblocking(False)
        address.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        return address
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(address)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise UserError(f"{what}: UDP port {address[1]} on {address[0]} is in use (is another instance running?)")
        raise UserError(f"{what}: cannot bind UDP {address[0]}:{address[1]} ({exc.strerror})") from None
    sock.setblocking(False)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    return sock


class Spin:
    """A brief poll for the peer's datagram before blocking, only while it pays.

    On a quiet machine a lockstep peer answers within ~100 µs, and a process that polls for it sees it ~20 µs sooner
    than one woken from the kernel: a few per cent of a lockstep run. On a busy one the peer may be waiting for the
    very core the poll holds, and polling made a round trip a hundred times longer. So a spin lasts at most SPIN_S,
    and when more than a quarter of the last WINDOW spins ran out without the datagram (a peer paced by the wall
    clock, or a busy machine), spinning stops for the next REST waits before it is tried again.
    """

    SPIN_S, WINDOW, REST = 0.0005, 64, 4096

    def __init__(self):
        self.hits = self.misses = self.resting = 0

    def wait(self, poll, timeout: float) -> bool:
        """poll(0) until it returns something or the spin ends; True if it did."""
        if self.resting:
            self.resting -= 1
            return False
        end = time.perf_counter() + min(self.SPIN_S, timeout)
        while not poll(0):
            if time.perf_counter() >= end:
                self._count(hit=False)
                return False
        self._count(hit=True)
        return True

    def _count(self, hit: bool) -> None:
        if hit:
            self.hits += 1
        else:
            self.misses += 1
        if self.hits + self.misses >= self.WINDOW:
            if self.misses * 4 > self.WINDOW:
                self.resting = self.REST
            self.hits = self.misses = 0


class Framing:
    """The framing a MAVLink link does for its own messages, on its codec `self.mav`: one numbering per link. A link
    has `name`, `remote` (its default peer, or None), `tap` and `send_bytes(data, to)`."""

    def send(self, msg, to: Address | None = None) -> bytes | None:
        """Pack and send to `to` or the peer; returns the bytes, or None if there is nobody to send to yet."""
        target = to or self.remote
        if target is None:
            return None
        data = self.pack(msg)
        self.send_bytes(data, target)
        if self.tap:
            self.tap(self.name, "out", data, msg)
        return data

    def pack(self, msg) -> bytes:
        """The frame for msg, with this link's next sequence number (receivers count lost packets by it)."""
        data = mavlink_fast.pack(msg, self.mav)
        self._next_seq()
        return data

    def _next_seq(self) -> None:
        """The number the next frame packed here carries: receivers count lost packets by the gaps."""
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def pack_again(self, frame: bytes, msg) -> bytes:
        """msg as pack(msg) gives it, from the frame another link with our ids packed (only the number differs)."""
        data = mavlink_fast.renumber(frame, self.mav.seq, msg.crc_extra) if not self.mav.signing.sign_outgoing \
            else None
        if data is None:
            return self.pack(msg)
        self._next_seq()
        return data


class UdpLink(Framing):
    """One MAVLink endpoint over UDP."""

    def __init__(self, name: str, sysid: int, compid: int, *, local: Address | socket.socket = ("127.0.0.1", 0),
                 remote: Address | None = None, learn_peer: bool = True, tap: Tap | None = None,
                 only_remote: bool = False):
        """only_remote: the socket is connected to `remote`, so the kernel drops anyone else's datagrams and sends to
        it without a route lookup each time (a third of a loopback send on a virtual machine)."""
        self.name = name
        self.sock = bind_udp(local, name)
        self.connected = None
        if only_remote and remote is not None:
            self.sock.connect(remote)
            self.connected = remote
        self.local = self.sock.getsockname()
        self.remote = remote
        self.learn_peer = learn_peer and remote is None
        self.mav = codec(sysid, compid)
        self.tap = tap
        self._parsers: dict[Address, mavlink.MAVLink] = {}
        self._poll = select.poll()
        self._poll.register(self.sock, select.POLLIN)
        self.sent = self.received = self.bad = 0
        self.last_datagrams = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def send_values(self, cls, values, to: Address | None = None) -> bytes | None:
        """send(cls(...)) for a 250 Hz message given as its wire values (mavlink_fast.MessageCodec.wire_values),
        without building the message: the tap gets None for it and decodes the bytes when it has time."""
        target = to or self.remote
        if target is None:
            return None
        codec = mavlink_fast.CODECS[cls]
        if self.mav.signing.sign_outgoing:
            return self.send(codec.message(values), to)
        data = codec.frame(values, self.mav)[0]
        self._next_seq()
        self.send_bytes(data, target)
        if self.tap:
            self.tap(self.name, "out", data, None)
        return data

    def send_bytes(self, data: bytes, to: Address | None = None) -> None:
        target = to or self.remote
        if target is None:
            return
        try:
            if target is self.connected:
                self.sock.send(data)
            else:
                self.sock.sendto(data, target)
            self.sent += 1
        except (BlockingIOError, ConnectionRefusedError, OSError):
            pass  # a UDP peer that is not there yet; MAVLink is lossy by design

    def wait(self, timeout: float, spin: "Spin | None" = None) -> bool:
        """Wait until a datagram is readable or timeout seconds pass; True if one is. A `spin` polls briefly first
        while that pays (see Spin); otherwise the process blocks in the kernel, where the CPU it does not take is the
        one its peer needs on a busy machine."""
        if spin is not None and spin.wait(self._poll.poll, timeout):
            return True
        readable, _, _ = select.select((self.sock,), (), (), max(timeout, 0.0))  # µs resolution (poll's is ms)
        return bool(readable)

    def receive(self, max_datagrams: int | None = None) -> list[tuple[object, Address]]:
        """The messages waiting in the socket (in at most max_datagrams datagrams, if given), decoded, with their
        sender."""
        out = []
        taken = self.last_datagrams = 0  # last_datagrams: how many this call read
        while max_datagrams is None or taken < max_datagrams:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue
            taken += 1
            self.last_datagrams = taken
            if self.learn_peer and self.remote is None:
                self.remote = addr
            parser = self._parsers.get(addr)
            if parser is None:
                parser = self._parsers[addr] = self._new_parser()
                while len(self._parsers) > PARSERS_KEPT:  # strangers by the thousand: the oldest parser goes
                    del self._parsers[next(iter(self._parsers))]
            # one whole frame of a 250 Hz message, nothing half-parsed before it: the fast path gives pymavlink's result
            # (unsigned frames only: with a key set every frame goes through the signature check)
            fast = mavlink_fast.decode(data) if parser.buf_index == len(parser.buf) and \
                self.mav.signing.secret_key is None else None
            if fast is not None:
                messages = (fast,)
            else:
                try:
                    messages = parser.parse_buffer(data) or []
                except Exception:  # pymavlink raises on garbage (bad signature, truncated v2 frame): count and go on
                    self.bad += 1
                    continue
            for msg in messages:
                if msg.get_type() == "BAD_DATA":
                    self.bad += 1
                    continue
                self.received += 1
                if self.tap:
                    self.tap(self.name, "in", msg.get_msgbuf(), msg)
                out.append((msg, addr))
            if not self._poll.poll(0):  # nothing more: a poll costs a third of the failing read that would say so
                return out
        return out

    def discard(self, max_datagrams: int) -> int:
        """Read and drop up to max_datagrams waiting datagrams, unparsed; returns how many."""
        dropped = 0
        sock = self.sock
        while dropped < max_datagrams:
            try:
                sock.recv(1)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            dropped += 1
        return dropped

    def _new_parser(self) -> mavlink.MAVLink:
        """A parser for one sender; it shares the link's signing state (key, replay timestamps, counters)."""
        parser = codec(self.mav.srcSystem, self.mav.srcComponent)
        parser.signing = self.mav.signing
        return parser

    def close(self) -> None:
        self.sock.close()
