"""Links to ground stations and APIs, the dispatch of what they send, and the telemetry schedule."""

from __future__ import annotations

import select
import time
from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs import telemetry
from autopilot.gcs.commands import CommandService
from autopilot.gcs.missions import MissionService
from autopilot.gcs.offboard import OffboardService
from autopilot.gcs.params import ParamService
from quadsitl.mavlink import Address, LinkUrl, UdpLink

PEER_MEMORY_S = 10.0  # keep sending telemetry to a peer this long after it last spoke
MAX_STATUSTEXT = 50
STREAM_STAGGER_US = 4_000  # a link's streams start this far apart (one 250 Hz frame), so no frame sends them all


@dataclass
class GroundLink:
    """One ground link: a socket, the address we send to by default (if any), and who has talked to us."""

    name: str
    udp: UdpLink
    default_remote: Address | None
    peers: dict[Address, float] = field(default_factory=dict)  # address → wall time last heard
    intervals_us: dict[str, int] = field(default_factory=dict)  # per-message overrides (SET_MESSAGE_INTERVAL)
    next_due_us: dict[str, int] = field(default_factory=dict)
    next_any_us: int = 0  # the earliest of next_due_us: most frames nothing is due and the link is skipped
    _streams: list | None = field(default=None, repr=False)  # (name, builder, interval µs), from the two above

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
        """The streams this link sends on schedule, with their intervals (µs); HEARTBEAT has its own."""
        if self._streams is None:
            out = []
            for name, (builder, rate) in telemetry.STREAMS.items():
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

    def targets(self, now_wall: float) -> list[Address]:
        out = [self.default_remote] if self.default_remote else []
        for addr, heard in list(self.peers.items()):
            if now_wall - heard > PEER_MEMORY_S:
                del self.peers[addr]
            elif addr not in out:
                out.append(addr)
        return out


class GroundInterface:
    def __init__(self, autopilot, links: list[tuple[str, LinkUrl | None, Address]]):
        """links: (name, url, local address); url None = udpout to nothing fixed."""
        self.ap = autopilot
        self.sysid = autopilot.sysid
        self.links: list[GroundLink] = []
        for name, url, local in links:
            if url is not None and url.kind == "udpin":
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
        self.last_gcs_heartbeat_wall: float | None = None
        self._heartbeat_wall = 0.0
        self._heartbeat_sim = -10**12
        self._frame_cache: dict[str, object] = {}
        self._pending: deque = deque()  # (stream name, builder, link) due and not sent yet
        self.blackout: tuple[int, int] | None = None  # sim µs window of a simulated link loss
        self._statustext_id = 0
        autopilot.commander.listeners.append(self._state_changed)

    def rebind(self, autopilot) -> None:
        """After an autopilot reboot: keep the links, follow the fresh state."""
        self.ap = autopilot
        autopilot.commander.listeners.append(self._state_changed)
        self.missions.reload()

    # --- sending ------------------------------------------------------------------------------------------------
    def in_blackout(self) -> bool:
        """A simulated loss of the ground link (--gcs-loss): nothing in, nothing out."""
        if self.blackout is None:
            return False
        start, end = self.blackout
        return start <= (self.ap.last_us or 0) < end

    def send(self, msg, link: GroundLink | None = None, to: Address | None = None) -> None:
        """To one address, one link's targets, or every link's targets."""
        if msg is None or self.in_blackout():
            return
        now = time.monotonic()
        data = None
        for gl in ([link] if link else self.links):
            targets = [to] if to else gl.targets(now)
            if not targets:
                continue
            # each link numbers its own frames, as each PX4 MAVLink instance does: packed once, renumbered per link
            data = gl.udp.pack(msg) if data is None else gl.udp.pack_again(data, msg)
            for addr in targets:
                gl.udp.send_bytes(data, addr)
            if gl.udp.tap:
                gl.udp.tap(gl.name, "out", data, msg)

    def reply(self, msg, source: tuple[GroundLink, Address]) -> None:
        self.send(msg, source[0], source[1])

    def statustext(self, event) -> None:
        text = event.text
        chunks = [text[i:i + MAX_STATUSTEXT] for i in range(0, len(text), MAX_STATUSTEXT)] or [""]
        ident = 0
        if len(chunks) > 1:  # MAVLink 2 chunked STATUSTEXT: one id for all the pieces
            self._statustext_id = self._statustext_id % 0xFFFF + 1
            ident = self._statustext_id
        for k, chunk in enumerate(chunks):
            self.send(mavlink.MAVLink_statustext_message(event.severity, chunk.encode()[:50], ident, k))

    def _state_changed(self, what: str) -> None:
        self.send(telemetry.heartbeat(self.ap))  # at once on arming and mode changes: tools read state from it
        self._heartbeat_wall = time.monotonic()

    # --- the per-frame work -------------------------------------------------------------------------------------
    def update(self, t_us: int) -> None:
        self.send_due()  # what an earlier update found due and there was no time for: first, to keep the order
        self.poll()
        now_wall = time.monotonic()
        # heartbeat: 1 Hz of sim time, and never less than 1 Hz of wall time (GCS timeouts run on the wall clock)
        if t_us - self._heartbeat_sim >= 1_000_000 or now_wall - self._heartbeat_wall >= 1.0:
            self._heartbeat_sim, self._heartbeat_wall = t_us, now_wall
            self.send(telemetry.heartbeat(self.ap))
        self._frame_cache.clear()
        pending = self._pending
        for gl in self.links:
            if (not gl.default_remote and not gl.peers) or t_us < gl.next_any_us:
                continue
            soonest = t_us + 10_000_000
            for k, (name, builder, interval) in enumerate(gl.streams()):
                due = gl.next_due_us.get(name)
                if due is None:  # new on this link: staggered
                    due = gl.next_due_us[name] = t_us + k * STREAM_STAGGER_US % interval
                if t_us >= due:
                    due += interval  # keep the phase, so a 10 ms interval averages 100 Hz over 4 ms frames
                    if due <= t_us:
                        due = t_us + interval  # behind by more than an interval: start over from now
                    gl.next_due_us[name] = due
                    pending.append((name, builder, gl))
                if due < soonest:
                    soonest = due
            gl.next_any_us = soonest
        self.missions.update(t_us)
        self.offboard.update(t_us)

    def sockets(self) -> list:
        """The links' sockets, for the autopilot's one wait on everything."""
        return [gl.udp.sock for gl in self.links]

    def keep_alive(self) -> None:
        """HEARTBEAT at 1 Hz of wall time while no frames come: a ground station sees a living vehicle (its system
        status says the simulator is gone) and its timeouts, which run on the wall clock, stay quiet."""
        now_wall = time.monotonic()
        if now_wall - self._heartbeat_wall >= 1.0:
            self._heartbeat_wall = now_wall
            self.send(telemetry.heartbeat(self.ap))

    def send_next(self) -> bool:
        """Send one of the telemetry messages update() found due; False if none is left. The autopilot calls this in
        the time it waits for the next sensor frame, so that frame waits for one message at most, not for all."""
        if not self._pending:
            return False
        name, builder, gl = self._pending.popleft()
        msg = self._frame_cache.get(name)
        if msg is None:  # built once for every link that sends it this frame
            msg = self._frame_cache[name] = builder(self.ap)
        self.send(msg, gl)
        return True

    def send_due(self) -> None:
        while self.send_next():
            pass

    def poll(self) -> None:
        """Handle everything waiting on every link."""
        if not self._readable.poll(0):
            return
        blackout = self.in_blackout()
        for gl in self.links:
            for msg, addr in gl.udp.receive():
                if blackout:
                    continue
                gl.peers[addr] = time.monotonic()
                target = getattr(msg, "target_system", 0)
                if target not in (0, self.sysid):
                    continue  # for another vehicle on the same network
                handler = self.handlers.get(msg.get_type())
                if handler is not None:
                    handler(msg, (gl, addr))

    # --- small handlers -----------------------------------------------------------------------------------------
    def _on_heartbeat(self, msg, source) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcComponent() == mavlink.MAV_COMP_ID_MISSIONPLANNER:
            self.last_gcs_heartbeat_wall = time.monotonic()

    def _on_timesync(self, msg, source) -> None:
        if msg.tc1 == 0:
            now_ns = (self.ap.last_us or 0) * 1000
            self.reply(mavlink.MAVLink_timesync_message(now_ns, msg.ts1), source)

    def _on_request_data_stream(self, msg, source) -> None:
        """Legacy stream requests (MAVProxy sends them): treat start_stop = 0 as 'stop all', else keep our rates."""
        gl, _ = source
        if not msg.start_stop:
            for name in telemetry.STREAMS:
                if name not in ("HEARTBEAT",):
                    gl.set_interval(name, -1)
        else:
            gl.default_intervals()

    def set_interval(self, link: GroundLink, msg_id: int, interval_us: float) -> bool:
        name = telemetry.BY_ID.get(msg_id)
        if name is None:
            return False
        if interval_us == 0:
            link.set_interval(name, None)  # back to the default rate
        else:
            link.set_interval(name, -1 if interval_us < 0 else int(interval_us))
            link.next_due_us[name] = 0
        return True

    def request_message(self, msg_id: int, source) -> bool:
        name = telemetry.BY_ID.get(msg_id)
        if name is None:
            return False
        msg = telemetry.STREAMS[name][0](self.ap)
        if msg is None:
            return False
        self.reply(msg, source)
        return True

    def close(self) -> None:
        for gl in self.links:
            gl.udp.close()
