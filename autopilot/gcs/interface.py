"""Links to ground stations and APIs, the dispatch of what they send, and the telemetry schedule."""

from __future__ import annotations

import re
import select
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs import telemetry
from autopilot.gcs.commands import CommandService
from autopilot.gcs.missions import MissionService
from autopilot.gcs.offboard import OffboardService
from autopilot.gcs.params import ParamService
from quadsitl.mavlink import Address, LinkUrl, UdpLink

PEER_MEMORY_S = 10.0  # keep sending telemetry to a peer this long after it last spoke
PEERS_PER_LINK = 8  # telemetry goes to at most this many peers of a link: HEARTBEAT senders first, newest first
PEER_STATE_PER_LINK = 64  # senders remembered per link (least recently heard forgotten first)
MAX_STATUSTEXT = 50  # bytes of text in one STATUSTEXT
# STATUSTEXT goes out as ASCII: pymavlink (MAVProxy, DroneKit) decodes the field as ASCII, so the few symbols our texts
# use are spelled out (a degree sign, with or without a space before it, as " deg"), and anything else becomes "?"
# rather than two replacement characters
ASCII_SPELLING = str.maketrans({"±": "+/-", "→": "->", "←": "<-", "−": "-", "–": "-", "µ": "u",
                                "×": "x", "·": "*", "≤": "<=", "≥": ">=", "≈": "~", "²": "^2", "³": "^3",
                                "…": "..."})
STREAM_STAGGER_US = 4_000  # a link's streams start this far apart (one 250 Hz frame), so no frame sends them all
# The ground links' share of a frame: a burst waits in the socket for the next frames; a flood (the share used up
# frame after frame) is read and dropped (counted), never queued by us, so it costs the control loop a bounded time
# however fast it comes.
MESSAGES_PER_FRAME = 16  # datagrams handled per link per service() call (4,000/s per link at 250 Hz)
SERVICE_BUDGET_S = 0.002  # wall time one service() call may spend handling what arrived, all links together
FLOOD_FRAMES = 25  # a link that filled its share this many calls in a row is flooded: what is left gets dropped
DRAIN_PER_FRAME = 4096  # datagrams read and dropped per link per call at most (the kernel drops beyond its buffer)
MIN_INTERVAL_US = 4_000  # SET_MESSAGE_INTERVAL below one 250 Hz frame: every frame
REFUSALS_PER_S = 5  # STATUSTEXTs of one kind per wall second; the rest are counted and the count said later
REFUSAL_KINDS = 64  # kinds remembered for the limit


@dataclass
class Schedule:
    """When each telemetry stream is next due, for the peers that share one set of rates."""

    intervals_us: dict[str, int] = field(default_factory=dict)  # per-message overrides (SET_MESSAGE_INTERVAL)
    next_due_us: dict[str, int] = field(default_factory=dict)
    next_any_us: int = 0  # the earliest of next_due_us: most frames nothing is due and the schedule is skipped
    _streams: list | None = field(default=None, repr=False)  # (name, builder, interval µs), from the two above
    table: dict | None = None  # name → (builder, default rate Hz): the flavour's; None: telemetry.STREAMS

    def set_interval(self, name: str, interval_us: int | None) -> None:
        """Override a stream's interval (µs; −1 stops it), or go back to its default rate (None)."""
        if interval_us is None:
            self.intervals_us.pop(name, None)
        else:
            self.intervals_us[name] = interval_us
        self._streams = None
        self.next_any_us = 0

    def default_intervals(self) -> None:
        """Forget every override."""
        self.intervals_us.clear()
        self._streams = None
        self.next_any_us = 0

    def streams(self) -> list[tuple[str, object, int]]:
        """The streams sent on schedule, with their intervals (µs); HEARTBEAT has its own."""
        if self._streams is None:
            out = []
            for name, (builder, rate) in (self.table or telemetry.STREAMS).items():
                interval = self.intervals_us.get(name)
                if interval is None:
                    if rate <= 0:
                        continue
                    interval = int(1e6 / rate)
                elif interval < 0:
                    continue
                if name != "HEARTBEAT":
                    out.append((name, builder, interval))
            self._streams = out
        return self._streams

    def due(self, t_us: int) -> list[tuple[str, object]]:
        """The streams due at t_us (and their next times moved on)."""
        if t_us < self.next_any_us:
            return []
        out = []
        soonest = t_us + 10_000_000
        for k, (name, builder, interval) in enumerate(self.streams()):
            due = self.next_due_us.get(name)
            if due is None:  # new here: staggered
                due = self.next_due_us[name] = t_us + k * STREAM_STAGGER_US % interval
            if t_us >= due:
                due += interval  # keep the phase, so a 10 ms interval averages 100 Hz over 4 ms frames
                if due <= t_us:
                    due = t_us + interval  # behind by more than an interval: start over from now
                self.next_due_us[name] = due
                out.append((name, builder))
            if due < soonest:
                soonest = due
        self.next_any_us = soonest
        return out


@dataclass
class Peer:
    """Someone who talks to us on a link: when we last heard them, whether they sent a HEARTBEAT, their own rates."""

    heard_wall: float
    heartbeat: bool = False
    schedule: Schedule | None = None  # None: the link's rates


@dataclass
class GroundLink:
    """One ground link: a socket, the address we send to by default (if any), and who has talked to us."""

    name: str
    udp: UdpLink
    default_remote: Address | None
    peers: OrderedDict = field(default_factory=OrderedDict)  # Address → Peer, least recently heard first
    schedule: Schedule = field(default_factory=Schedule)  # the default remote's and every peer's without their own
    own_schedules: bool = False  # a peer has asked for its own rates: look at every peer's schedule every frame
    dropped: int = 0  # datagrams read and dropped beyond the per-frame budget
    full_calls: int = 0  # service() calls in a row that used this link's whole share

    def heard(self, addr: Address, now_wall: float) -> Peer:
        peer = self.peers.get(addr)
        if peer is None:
            peer = self.peers[addr] = Peer(now_wall)
            while len(self.peers) > PEER_STATE_PER_LINK:
                self.peers.popitem(last=False)
        else:
            peer.heard_wall = now_wall
            self.peers.move_to_end(addr)
        return peer

    def schedule_of(self, addr: Address) -> Schedule:
        """The rates a stream request from addr changes: the link's own for its default remote, else the peer's."""
        if addr == self.default_remote:
            return self.schedule
        peer = self.heard(addr, time.monotonic())
        if peer.schedule is None:
            peer.schedule = Schedule(dict(self.schedule.intervals_us), table=self.schedule.table)
            self.own_schedules = True
        return peer.schedule

    def targets(self, now_wall: float) -> list[Address]:
        """Who gets telemetry: the default remote, then up to PEERS_PER_LINK peers (HEARTBEAT senders first)."""
        for addr in [a for a, p in self.peers.items() if now_wall - p.heard_wall > PEER_MEMORY_S]:
            del self.peers[addr]
        out = [self.default_remote] if self.default_remote else []
        recent = [a for a in reversed(self.peers) if a != self.default_remote]
        ranked = [a for a in recent if self.peers[a].heartbeat] + [a for a in recent if not self.peers[a].heartbeat]
        return out + ranked[:PEERS_PER_LINK]


class RefusalLimit:
    """STATUSTEXT refusals at most REFUSALS_PER_S per kind per wall second; the suppressed are counted and said."""

    def __init__(self):
        self.kinds: OrderedDict[str, list] = OrderedDict()  # kind → [window start, said in window, suppressed]

    def allow(self, kind: str, now_wall: float) -> bool:
        state = self.kinds.get(kind)
        if state is None:
            state = self.kinds[kind] = [now_wall, 0, 0]
            while len(self.kinds) > REFUSAL_KINDS:
                self.kinds.popitem(last=False)
        self.kinds.move_to_end(kind)
        if now_wall - state[0] >= 1.0 and not state[2]:
            state[0], state[1] = now_wall, 0
        if state[1] < REFUSALS_PER_S:
            state[1] += 1
            return True
        state[2] += 1
        return False

    def suppressed(self, now_wall: float) -> list[tuple[str, int]]:
        """(kind, count) of the refusals held back in windows that have ended; their windows start again."""
        out = []
        for kind, state in self.kinds.items():
            if state[2] and now_wall - state[0] >= 1.0:
                out.append((kind, state[2]))
                state[0], state[1], state[2] = now_wall, 0, 0
        return out


class GroundInterface:
    def __init__(self, autopilot, links: list[tuple[str, LinkUrl | None, Address]], signing=None, flavour=None):
        """links: (name, url, local address); url None = udpout to nothing fixed. signing: a gcs.signing.Signing.
        flavour: None (PX4 on the wire) or a flavour object (gcs.ardupilot) that attaches its handlers."""
        self.ap = autopilot
        self.sysid = autopilot.sysid
        self.links: list[GroundLink] = []
        self.streams, self.by_id = telemetry.STREAMS, telemetry.BY_ID  # a flavour may replace them
        for name, url, local in links:
            if url is not None and url.kind == "tcpin":  # a TCP server: every client that connects is a peer
                from autopilot.gcs.tcp import TcpLink

                udp, remote = TcpLink(name, self.sysid, 1, local=local or url.address), None  # (or the herald's)
            elif url is not None and url.kind == "udpin":
                udp = UdpLink(name, self.sysid, 1, local=url.address, learn_peer=False)
                remote = None
            else:
                udp = UdpLink(name, self.sysid, 1, local=local, learn_peer=False)
                remote = url.address if url else None
            self.links.append(GroundLink(name, udp, remote))
        self._readable = select.poll()  # one syscall per frame tells whether any link has something waiting
        for gl in self.links:
            self._readable.register(gl.udp.sock, select.POLLIN)
        self.commands = CommandService(self)
        self.params = ParamService(self)
        self.missions = MissionService(self)
        self.offboard = OffboardService(self)
        self.signing = signing
        self.handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self.commands.on_command_long,
            "COMMAND_INT": self.commands.on_command_int,
            "SET_MODE": self.commands.on_set_mode,
            "PARAM_REQUEST_LIST": self.params.on_request_list,
            "PARAM_REQUEST_READ": self.params.on_request_read,
            "PARAM_SET": self.params.on_set,
            "MISSION_COUNT": self.missions.on_count,
            "MISSION_ITEM_INT": self.missions.on_item,
            "MISSION_ITEM": self.missions.on_item,
            "MISSION_REQUEST_LIST": self.missions.on_request_list,
            "MISSION_REQUEST_INT": self.missions.on_request,
            "MISSION_REQUEST": self.missions.on_request,
            "MISSION_ACK": self.missions.on_ack,
            "MISSION_CLEAR_ALL": self.missions.on_clear_all,
            "MISSION_SET_CURRENT": self.missions.on_set_current,
            "SET_POSITION_TARGET_LOCAL_NED": self.offboard.on_position_target_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self.offboard.on_position_target_global,
            "SET_ATTITUDE_TARGET": self.offboard.on_attitude_target,
            "MANUAL_CONTROL": self.offboard.on_manual_control,
            "TIMESYNC": self._on_timesync,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
        }
        self.flavour = flavour
        if flavour is not None:
            flavour.attach(self)
        if signing is not None:
            signing.attach(self)
        self.last_gcs_heartbeat_wall: float | None = None
        self._heartbeat_wall = 0.0
        self._heartbeat_sim = -10**12
        self._frame_cache: dict[str, object] = {}
        self._pending: deque = deque()  # (stream name, builder, link, targets) due and not sent yet
        self.blackout: tuple[int, int] | None = None  # sim µs window of a simulated link loss
        self._statustext_id = 0
        self._refusals = RefusalLimit()
        self._first_link = 0
        self._dispatching = False  # in a handler: what it says is limited per message type (dispatch)
        self._suppressed_check_wall = 0.0
        self.handler_errors = 0  # messages whose handler raised (caught here, said once per message type)
        self._handler_errors_said: set[str] = set()
        autopilot.commander.listeners.append(self._state_changed)

    def rebind(self, autopilot) -> None:
        """After an autopilot reboot: keep the links, follow the fresh state."""
        self.ap = autopilot
        autopilot.commander.listeners.append(self._state_changed)
        if self.flavour is not None:
            self.flavour.rebind(autopilot)
        self.missions.reload()

    # --- sending ------------------------------------------------------------------------------------------------
    def in_blackout(self) -> bool:
        """A simulated loss of the ground link (--gcs-loss): nothing in, nothing out."""
        if self.blackout is None:
            return False
        start, end = self.blackout
        return start <= (self.ap.last_us or 0) < end

    def send(self, msg, link: GroundLink | None = None, to: Address | None = None, targets=None) -> None:
        """To one address, a list of addresses on one link, one link's targets, or every link's targets."""
        if msg is None or self.in_blackout():
            return
        now = time.monotonic()
        data = None
        for gl in ([link] if link else self.links):
            addresses = [to] if to else (targets if targets is not None else gl.targets(now))
            if not addresses:
                continue
            # each link numbers its own frames, as each PX4 MAVLink instance does: packed once, renumbered per link
            data = gl.udp.pack(msg) if data is None else gl.udp.pack_again(data, msg)
            for addr in addresses:
                gl.udp.send_bytes(data, addr)
            if gl.udp.tap:
                gl.udp.tap(gl.name, "out", data, msg)

    def reply(self, msg, source: tuple[GroundLink, Address]) -> None:
        self.send(msg, source[0], source[1])

    def statustext(self, event) -> None:
        text = re.sub(" ?°", " deg", event.text).translate(ASCII_SPELLING).encode("ascii", "replace")
        chunks = [text[i:i + MAX_STATUSTEXT] for i in range(0, len(text), MAX_STATUSTEXT)] or [b""]
        ident = 0
        if len(chunks) > 1:  # MAVLink 2 chunked STATUSTEXT: one id for all the pieces; a piece with a null (shorter
            # than 50 bytes, or an empty one after a text of an exact multiple of 50) is the last
            self._statustext_id = ident = self._statustext_id % 0xFFFF + 1
            if len(chunks[-1]) == MAX_STATUSTEXT:
                chunks.append(b"")
        for k, chunk in enumerate(chunks):
            self.send(mavlink.MAVLink_statustext_message(event.severity, chunk, ident, k))

    def refusal(self, kind: str, text: str) -> None:
        """Say why something a peer sent was refused: at most REFUSALS_PER_S a second per kind (the count of the
        rest is said when its second is over), so a flood of bad input gets a trickle of answers, not a flood."""
        if self._dispatching or self._refusals.allow(kind, time.monotonic()):  # (dispatch holds its own limit)
            self.ap.commander.say(text, mavlink.MAV_SEVERITY_WARNING)

    def _say_suppressed(self, now_wall: float) -> None:
        if now_wall - self._suppressed_check_wall < 1.0:
            return
        self._suppressed_check_wall = now_wall
        for kind, count in self._refusals.suppressed(now_wall):
            self.ap.commander.say(f"{count} more STATUSTEXTs about {kind} not shown", mavlink.MAV_SEVERITY_WARNING)

    def _state_changed(self, what: str) -> None:
        self.send(self.streams["HEARTBEAT"][0](self.ap))  # at once on arming and mode changes: tools read state from it
        self._heartbeat_wall = time.monotonic()

    # --- the per-frame work -------------------------------------------------------------------------------------
    def service(self, t_us: int, budget_s: float = SERVICE_BUDGET_S) -> None:
        """The ground links' bounded share of one frame: what arrived (at most MESSAGES_PER_FRAME datagrams a link
        and budget_s of wall time, the rest dropped and counted), then the telemetry now due, queued for
        send_next(). The autopilot calls this once per frame, after the frame's answer to the plant has left."""
        self.send_due()  # what an earlier call found due and there was no time for: first, to keep the order
        self.poll(budget_s)
        now_wall = time.monotonic()
        # heartbeat: 1 Hz of sim time, and never less than 1 Hz of wall time (GCS timeouts run on the wall clock)
        if t_us - self._heartbeat_sim >= 1_000_000 or now_wall - self._heartbeat_wall >= 1.0:
            self._heartbeat_sim, self._heartbeat_wall = t_us, now_wall
            self.send(self.streams["HEARTBEAT"][0](self.ap))
        self._frame_cache.clear()
        pending = self._pending
        for gl in self.links:
            if not gl.default_remote and not gl.peers:
                continue
            if t_us < gl.schedule.next_any_us and not gl.own_schedules:
                continue  # nothing due on this link (most frames: streams run at 50 Hz and less, frames at 250)
            targets = gl.targets(now_wall)
            shared = [a for a in targets if a not in gl.peers or gl.peers[a].schedule is None]
            if shared:
                for name, builder in gl.schedule.due(t_us):
                    pending.append((name, builder, gl, shared))
            for addr in targets:
                peer = gl.peers.get(addr)
                if peer is not None and peer.schedule is not None:
                    for name, builder in peer.schedule.due(t_us):
                        pending.append((name, builder, gl, [addr]))
        self.missions.update(t_us)
        self.params.update()
        self._say_suppressed(now_wall)

    def sockets(self) -> list:
        """The links' sockets, for the autopilot's one wait on everything."""
        return [gl.udp.sock for gl in self.links]

    def keep_alive(self) -> None:
        """HEARTBEAT at 1 Hz of wall time while no frames come: a ground station sees a living vehicle (its system
        status says the simulator is gone) and its timeouts, which run on the wall clock, stay quiet."""
        now_wall = time.monotonic()
        if now_wall - self._heartbeat_wall >= 1.0:
            self._heartbeat_wall = now_wall
            self.send(self.streams["HEARTBEAT"][0](self.ap))

    def send_next(self) -> bool:
        """Send one of the telemetry messages service() found due; False if none is left. The autopilot calls this in
        the time it waits for the next sensor frame, so that frame waits for one message at most, not for all."""
        if not self._pending:
            return False
        name, builder, gl, targets = self._pending.popleft()
        msg = self._frame_cache.get(name)
        if msg is None:  # built once for every link that sends it this frame
            msg = self._frame_cache[name] = builder(self.ap)
        self.send(msg, gl, targets=targets)
        return True

    def send_due(self) -> None:
        while self.send_next():
            pass

    def poll(self, budget_s: float = SERVICE_BUDGET_S) -> None:
        """Handle what waits on every link, within the budget; read and drop the rest (counted in `dropped`)."""
        if not self._readable.poll(0) and not any(getattr(gl.udp, "waiting", None) for gl in self.links):
            return  # nothing in the sockets, nor read and left for this call (TCP: beyond a call's share)
        blackout = self.in_blackout()
        end = time.perf_counter() + budget_s
        self._first_link = (self._first_link + 1) % len(self.links)  # who goes first takes turns
        for gl in self.links[self._first_link:] + self.links[:self._first_link]:
            if time.perf_counter() >= end:
                break  # the rest waits for the next call
            accepted, closed = getattr(gl.udp, "accepted", None), getattr(gl.udp, "closed", None)
            if accepted is not None:  # TCP: clients connected now are peers before anything they sent is handled
                gl.udp.accept()  # (so that what is said about it reaches them)
                while accepted:
                    gl.heard(accepted.pop(), time.monotonic()).heartbeat = True
            received = gl.udp.receive(MESSAGES_PER_FRAME)
            while closed:  # TCP clients gone: no more telemetry for them
                gl.peers.pop(closed.pop(), None)
            for msg, addr in received:
                if not blackout:
                    self.dispatch(msg, (gl, addr))
            gl.full_calls = gl.full_calls + 1 if gl.udp.last_datagrams >= MESSAGES_PER_FRAME else 0
            if gl.full_calls >= FLOOD_FRAMES:
                gl.dropped += gl.udp.discard(DRAIN_PER_FRAME)

    def dispatch(self, msg, source: tuple[GroundLink, Address]) -> None:
        """One decoded message to its handler. Nothing a peer sends can raise out of here: a handler that fails is
        counted and said once per message type, and the vehicle goes on."""
        gl, addr = source
        kind = msg.get_type()
        peer = gl.heard(addr, time.monotonic())
        if kind == "HEARTBEAT":
            peer.heartbeat = True
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.sysid):
            return  # for another vehicle on the same network
        handler = self.handlers.get(kind)
        if handler is None:
            return
        commander = self.ap.commander
        said = commander.say
        limit = self._refusals
        what = f"{kind} {msg.command}" if kind.startswith("COMMAND_") else kind

        def say_within_limit(text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
            if limit.allow(what, time.monotonic()):  # what the commander says about a flood of one kind: a trickle
                said(text, severity)

        commander.say = say_within_limit
        self._dispatching = True
        try:
            handler(msg, source)
        except Exception as exc:  # a defect, not the sender's fault: keep flying, say it once, count it
            self.handler_errors += 1
            if kind not in self._handler_errors_said:
                self._handler_errors_said.add(kind)
                said(f"{kind} handling failed ({type(exc).__name__}: {exc}); message ignored",
                     mavlink.MAV_SEVERITY_ERROR)
        finally:
            del commander.say  # the commander's own again
            self._dispatching = False

    # --- small handlers -----------------------------------------------------------------------------------------
    def _on_heartbeat(self, msg, source) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcComponent() == mavlink.MAV_COMP_ID_MISSIONPLANNER:
            self.last_gcs_heartbeat_wall = time.monotonic()

    def _on_timesync(self, msg, source) -> None:
        """Answer a request (tc1 0) with our clock, simulation time. Not before the first frame: a reply whose tc1 is
        0 would read as a request (the peer asks again)."""
        if msg.tc1 == 0 and self.ap.last_us:
            self.reply(mavlink.MAVLink_timesync_message(self.ap.last_us * 1000, msg.ts1), source)

    def _on_request_data_stream(self, msg, source) -> None:
        """Legacy stream requests (MAVProxy sends them): start_stop = 0 stops all, else back to our rates; for the
        peer that asked only (a stranger's "stop" blinds nobody else)."""
        gl, addr = source
        schedule = gl.schedule_of(addr)
        if not msg.start_stop:
            for name in self.streams:
                if name not in ("HEARTBEAT",):
                    schedule.set_interval(name, -1)
        else:
            schedule.default_intervals()

    def set_interval(self, source, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL for the peer that asked (µs; 0 = default rate, < 0 = stop)."""
        name = self.by_id.get(msg_id)
        if name is None:
            return False
        gl, addr = source
        schedule = gl.schedule_of(addr)
        if interval_us == 0:
            schedule.set_interval(name, None)  # back to the default rate
        else:
            schedule.set_interval(name, -1 if interval_us < 0 else max(MIN_INTERVAL_US, int(interval_us)))
            schedule.next_due_us[name] = 0
        return True

    def request_message(self, msg_id: int, source) -> bool:
        name = self.by_id.get(msg_id)
        if name is None:
            return False
        msg = self.streams[name][0](self.ap)
        if msg is None:
            return False
        self.reply(msg, source)
        return True

    def close(self) -> None:
        for gl in self.links:
            gl.udp.close()
