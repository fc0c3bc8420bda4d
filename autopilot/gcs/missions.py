"""The MAVLink mission protocol, vehicle side: upload, download, clear and set-current for missions, fences and rally
points, with timeouts and retries; MISSION_CURRENT and MISSION_ITEM_REACHED in flight.

A bad upload (unsupported command or frame, coordinates out of range, an item out of sequence, too many items) is
refused with the matching MISSION_ACK error, and the previous list stays as it was.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot import envelope as env
from autopilot.mission import MAX_ITEMS, MissionRunner, item_problem
from autopilot.modes import Mode
from quadsitl.mission_items import FENCE, MISSION, RALLY, MissionItem

M = mavlink
REQUEST_RETRY_S = 0.25  # resend an item request this often (QGC: 250 ms)
REQUEST_ATTEMPTS = 8  # then give up on the upload
FENCE_COMMANDS = (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                  M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                  M.MAV_CMD_NAV_FENCE_RETURN_POINT)
RALLY_COMMANDS = (M.MAV_CMD_NAV_RALLY_POINT,)
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
# items a GCS sends in a global frame with x, y, z of 0 or NaN: no position to check
NO_POSITION_COMMANDS = (M.MAV_CMD_DO_JUMP, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)


@dataclass
class Upload:
    mission_type: int
    count: int
    source: tuple
    target: tuple[int, int]  # the uploader's (sysid, compid)
    items: list[MissionItem] = field(default_factory=list)
    asked_wall: float = 0.0
    attempts: int = 0


def _frame_problem(msg) -> tuple[int, str] | None:
    """The position fields of an uploaded item against its frame and the flight envelope (before anything else reads
    them): x, y latitude and longitude within range in global frames, and a float item's x, y representable in degE7;
    z NaN or within ±MAX_ALTITUDE_M."""
    seq = msg.seq
    degrees = msg.get_type() == "MISSION_ITEM"
    x, y = (msg.x, msg.y) if degrees else (msg.x * 1e-7, msg.y * 1e-7)
    if degrees:
        for name, value, code in (("x", x, M.MAV_MISSION_INVALID_PARAM5_X), ("y", y, M.MAV_MISSION_INVALID_PARAM6_Y)):
            if not math.isfinite(value) or abs(value * 1e7) >= 2 ** 31:
                return code, f"item {seq}: {name} {value:g} not finite or beyond ±214.7 (degE7 in int32)"
    if msg.frame in GLOBAL_FRAMES and msg.command not in NO_POSITION_COMMANDS:
        if not -90 <= x <= 90:
            return M.MAV_MISSION_INVALID_PARAM5_X, f"item {seq}: latitude x {x:g}° outside -90..90°"
        if not -180 <= y <= 180:
            return M.MAV_MISSION_INVALID_PARAM6_Y, f"item {seq}: longitude y {y:g}° outside -180..180°"
    if math.isinf(msg.z) or (msg.frame in GLOBAL_FRAMES and abs(msg.z) > env.MAX_ALTITUDE_M):
        return M.MAV_MISSION_INVALID_PARAM7, f"item {seq}: altitude z {msg.z:g} m outside ±{env.MAX_ALTITUDE_M:g} m"
    return None


def _fence_or_rally_problem(item: MissionItem) -> tuple[int, str] | None:
    allowed = FENCE_COMMANDS if item.mission_type == FENCE else RALLY_COMMANDS
    if item.command not in allowed:
        return M.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: command {item.command} not allowed in this list"
    if not -90 <= item.lat_deg <= 90:
        return M.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude {item.lat_deg:g} out of range"
    if not -180 <= item.lon_deg <= 180:
        return M.MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude {item.lon_deg:g} out of range"
    if item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION) and not (
            0 < item.param1 <= env.MAX_DISTANCE_M):
        return M.MAV_MISSION_INVALID_PARAM1, f"item {item.seq}: circle radius param1 {item.param1:g} m outside " \
                                             f"0..{env.MAX_DISTANCE_M:g} m"
    return None


class MissionService:
    def __init__(self, gcs):
        self.gcs = gcs
        self.lists: dict[int, list[MissionItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self.upload: Upload | None = None

    @property
    def commander(self):
        return self.gcs.ap.commander

    def _ack(self, source, target, kind: int, mission_type: int) -> None:
        self.gcs.reply(M.MAVLink_mission_ack_message(target[0], target[1], kind, mission_type), source)

    # --- upload -------------------------------------------------------------------------------------------------
    def on_count(self, msg, source) -> None:
        mission_type = getattr(msg, "mission_type", MISSION)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if mission_type not in self.lists:
            self._ack(source, target, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if msg.count > MAX_ITEMS:
            self.gcs.refusal("MISSION_COUNT", f"Mission refused: count {msg.count} items, at most {MAX_ITEMS}")
            self._ack(source, target, M.MAV_MISSION_NO_SPACE, mission_type)
            return
        if msg.count == 0:
            self._commit(mission_type, [])
            self._ack(source, target, M.MAV_MISSION_ACCEPTED, mission_type)
            return
        self.upload = Upload(mission_type, msg.count, source, target)
        self._request_next()

    def _request_next(self) -> None:
        up = self.upload
        up.asked_wall = time.monotonic()
        up.attempts += 1
        self.gcs.reply(M.MAVLink_mission_request_int_message(up.target[0], up.target[1], len(up.items),
                                                             up.mission_type), up.source)

    def on_item(self, msg, source) -> None:
        up = self.upload
        mission_type = getattr(msg, "mission_type", MISSION)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.mission_type != mission_type:
            self._ack(source, target, M.MAV_MISSION_DENIED, mission_type)  # no upload in progress
            return
        if msg.seq != len(up.items):
            if msg.seq == len(up.items) - 1:
                return  # a duplicate of the last item (our request crossed their resend): ignore
            self._fail(M.MAV_MISSION_INVALID_SEQUENCE, f"got item {msg.seq}, expected {len(up.items)}")
            return
        problem = _frame_problem(msg)
        if problem:
            self._fail(*problem)
            return
        if msg.get_type() == "MISSION_ITEM":  # float variant: degrees, not degE7
            item = MissionItem(msg.command, _int_frame(msg.frame), int(round(msg.x * 1e7)), int(round(msg.y * 1e7)),
                               float(msg.z), msg.param1, msg.param2, msg.param3, msg.param4, msg.seq, msg.current,
                               msg.autocontinue, mission_type)
        else:
            item = MissionItem.from_message(msg)
        problem = item_problem(item, up.count) if mission_type == MISSION else _fence_or_rally_problem(item)
        if problem:
            self._fail(*problem)
            return
        up.items.append(item)
        if len(up.items) < up.count:
            up.attempts = 0
            self._request_next()
            return
        self.upload = None
        self._commit(mission_type, up.items)
        kind = {MISSION: "Mission", FENCE: "Geofence", RALLY: "Rally points"}[mission_type]
        self.commander.say(f"{kind} uploaded: {len(up.items)} items")
        self._ack(up.source, up.target, M.MAV_MISSION_ACCEPTED, mission_type)

    def _fail(self, code: int, reason: str) -> None:
        up = self.upload
        self.upload = None
        self.gcs.refusal("mission upload", f"Upload refused: {reason}")
        self._ack(up.source, up.target, code, up.mission_type)

    def _commit(self, mission_type: int, items: list[MissionItem]) -> None:
        self.lists[mission_type] = list(items)
        c = self.commander
        if mission_type == MISSION:
            if c.mode == Mode.MISSION and c.armed:
                c.set_mode(Mode.LOITER, "mission replaced")
            runner = MissionRunner(list(items)) if items else None
            if runner is not None:
                runner.on_reached = self._reached
                runner.on_current = self.announce_current
            c.mission = runner
            self.announce_current()
        elif mission_type == FENCE:
            self.gcs.ap.failsafes.set_fence(items)
        else:
            c.rally_points = list(items)

    def reload(self) -> None:
        """Give a rebooted autopilot the stored lists again (PX4 keeps missions across reboots too)."""
        for mission_type, items in self.lists.items():
            self._commit(mission_type, items)

    # --- download -----------------------------------------------------------------------------------------------
    def on_request_list(self, msg, source) -> None:
        mission_type = getattr(msg, "mission_type", MISSION)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if mission_type not in self.lists:
            self._ack(source, target, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        self.gcs.reply(M.MAVLink_mission_count_message(target[0], target[1], len(self.lists[mission_type]),
                                                       mission_type), source)

    def on_request(self, msg, source) -> None:
        mission_type = getattr(msg, "mission_type", MISSION)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        items = self.lists.get(mission_type)
        if items is None or not 0 <= msg.seq < len(items):
            self._ack(source, target, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        item = items[msg.seq]
        if msg.get_type() == "MISSION_REQUEST":  # float request: answer with the float item
            reply = M.MAVLink_mission_item_message(target[0], target[1], item.seq, _float_frame(item.frame),
                                                   item.command, item.current, item.autocontinue, item.param1,
                                                   item.param2, item.param3, item.param4, item.x * 1e-7,
                                                   item.y * 1e-7, item.z, mission_type)
        else:
            reply = item.to_message(target[0], target[1])
        self.gcs.reply(reply, source)

    def on_ack(self, msg, source) -> None:
        pass  # the end of a download: nothing to do

    # --- clear, current, progress -------------------------------------------------------------------------------
    def on_clear_all(self, msg, source) -> None:
        mission_type = getattr(msg, "mission_type", MISSION)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        types = list(self.lists) if mission_type == M.MAV_MISSION_TYPE_ALL else [mission_type]
        if any(t not in self.lists for t in types):
            self._ack(source, target, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        for t in types:
            self._commit(t, [])
        self._ack(source, target, M.MAV_MISSION_ACCEPTED, mission_type)

    def on_set_current(self, msg, source) -> None:
        c = self.commander
        if c.mission is None or not 0 <= msg.seq < len(c.mission.items):
            self.gcs.refusal("MISSION_SET_CURRENT", f"MISSION_SET_CURRENT refused: seq {msg.seq}: no such item")
            return
        c.mission.set_current(msg.seq)
        c.task = None if c.mode == Mode.MISSION else c.task

    def announce_current(self) -> None:
        from autopilot.gcs.telemetry import mission_current

        self.gcs.send(mission_current(self.gcs.ap))

    def _reached(self, seq: int) -> None:
        self.gcs.send(M.MAVLink_mission_item_reached_message(seq))

    def update(self, t_us: int) -> None:
        up = self.upload
        if up is not None and time.monotonic() - up.asked_wall > REQUEST_RETRY_S:
            if up.attempts >= REQUEST_ATTEMPTS:
                self._fail(M.MAV_MISSION_OPERATION_CANCELLED, f"no item {len(up.items)} after {up.attempts} requests")
            else:
                self._request_next()


def _int_frame(frame: int) -> int:
    return {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}.get(frame, frame)


def _float_frame(frame: int) -> int:
    return {M.MAV_FRAME_GLOBAL_INT: M.MAV_FRAME_GLOBAL,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(frame, frame)
