"""The ground station's side of the Python API: a pymavlink connection (mavutil, CRC-checked) on the autopilot's GCS
port, what it heard — the latest message of each type, STATUSTEXTs (chunks reassembled), mission items reached — and
the autopilot's events, each stamped with the sim time its own telemetry carried when it arrived, so the record does
not depend on how fast this process happened to read it."""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from typing import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.failsafe import failsafe_of
from autopilot.modes import Mode
from tools.simulation.truth import RECEIVE_BUFFER

M = mavlink
GCS_SYSID, GCS_COMPID = 255, 190
TELEMETRY_GAP_S = 1.0  # sim s without timestamped telemetry (ATTITUDE alone is 20 Hz): the ground link was down
GCS_HEARTBEAT_PERIOD_S = 0.5  # wall: twice QGroundControl's rate, so COM_DL_LOSS_T of 1-2 s stays clear of jitter


@dataclass(frozen=True)
class Event:
    """Something the autopilot told the ground, at the sim time (s) of its telemetry when it arrived.

    kind: "statustext" (value: the text), "failsafe" (its name), "reached" (mission seq), "current" (mission seq),
    "mode" (Mode name), "armed" (bool), "landed" (MAV_LANDED_STATE value), "battery" (remaining fraction, 1 Hz),
    "link_lost" / "link_back" (the telemetry stopped, and resumed: what happened in between was not heard).
    """

    t: float
    kind: str
    value: object


def failsafe_name(text: str) -> str | None:
    """The failsafe a STATUSTEXT announces ("Failsafe: Battery low (14%), returning" → "battery_low"), or None."""
    if not text.startswith("Failsafe:"):
        return None
    kind = failsafe_of(text)
    return kind.value if kind is not None else "unknown"


class GroundLink:
    """A ground station's link to one vehicle, and what it heard from it."""

    def __init__(self):
        self.mav = None  # the mavutil connection, once connected
        self.sysid = 0
        self.mode_of = Mode.from_custom_mode  # HEARTBEAT.custom_mode → our Mode (the flavour's numbering)
        self.seq_offset = 0  # 1 for ArduPilot (home is mission item 0 on the wire): events count mission items
        self.messages: dict[str, object] = {}  # the latest of each type
        self.collected: dict[str, list] = {}  # every message of the types being collected
        self.statustexts: list[str] = []
        self.reached: list[int] = []
        self.events: list[Event] = []
        self.link_time = 0.0  # sim time of the newest timestamped telemetry from the autopilot, s
        self._chunks: dict[int, list[str]] = {}
        self._seen: dict[str, object] = {}
        self._heartbeat_due = 0.0
        self.on_message: Callable[[object], None] | None = None  # sees every message of the vehicle's (subclasses)

    def connect(self, gcs_port: int, sysid: int) -> None:
        """Listen where the autopilot sends its GCS telemetry; take only what system `sysid` sends."""
        self.mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=GCS_SYSID,
                                              source_component=GCS_COMPID, dialect="common")
        self.mav.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self.sysid = sysid

    def heartbeat_if_due(self) -> None:
        """A GCS HEARTBEAT, at GCS_HEARTBEAT_PERIOD_S of wall time."""
        if self.mav is not None and time.monotonic() >= self._heartbeat_due:
            self._heartbeat_due = time.monotonic() + GCS_HEARTBEAT_PERIOD_S
            self.mav.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)

    def take(self, before_each: Callable[[], None]) -> None:
        """Read every message waiting; `before_each()` runs before each one (and once more at the end)."""
        while True:
            before_each()
            msg = self.mav.recv_match(blocking=False)
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "BAD_DATA" or msg.get_srcSystem() != self.sysid:
                continue
            self.messages[kind] = msg
            if kind in self.collected:
                self.collected[kind].append(msg)
            stamp = getattr(msg, "time_boot_ms", None)
            if stamp is not None:
                self._stamp(stamp / 1000.0)
            self._note(kind, msg)
            if self.on_message is not None:
                self.on_message(msg)

    def _stamp(self, t: float) -> None:
        if t - self.link_time > TELEMETRY_GAP_S and self.link_time > 0:
            self._event("link_lost", None)  # at the last telemetry before the silence
            self.link_time = t
            self._event("link_back", None)
            for kind in ("mode", "current", "landed"):  # unknown since: the next report counts as a change
                self._seen.pop(kind, None)
        self.link_time = max(self.link_time, t)

    def _note(self, kind: str, msg) -> None:
        """The events a message carries."""
        if kind == "STATUSTEXT":
            self._statustext(msg)
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append(msg.seq - self.seq_offset)
            self._event("reached", msg.seq - self.seq_offset)
        elif kind == "MISSION_CURRENT":
            self._change("current", msg.seq - self.seq_offset)
        elif kind == "HEARTBEAT":
            self._change("armed", bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED))
            mode = self.mode_of(msg.custom_mode)
            self._change("mode", mode.name if mode else str(msg.custom_mode))
        elif kind == "EXTENDED_SYS_STATE":
            self._change("landed", msg.landed_state)
        elif kind == "BATTERY_STATUS" and msg.battery_remaining >= 0:
            self._event("battery", msg.battery_remaining / 100.0)

    def _event(self, kind: str, value) -> None:
        self.events.append(Event(self.link_time, kind, value))

    def _change(self, kind: str, value) -> None:
        if self._seen.get(kind, Ellipsis) != value:
            self._seen[kind] = value
            self._event(kind, value)

    def _statustext(self, msg) -> None:
        """Reassemble MAVLink 2 chunked STATUSTEXT (id ≠ 0: pieces of 50 characters until a shorter one)."""
        if not msg.id:
            self._statustext_done(msg.text)
            return
        parts = self._chunks.setdefault(msg.id, [])
        parts.append(msg.text)
        if len(msg.text) < 50:
            self._statustext_done("".join(parts))
            del self._chunks[msg.id]

    def _statustext_done(self, text: str) -> None:
        self.statustexts.append(text)
        self._event("statustext", text)
        name = failsafe_name(text)
        if name:
            self._event("failsafe", name)

    def close(self) -> None:
        if self.mav is not None:
            self.mav.close()
