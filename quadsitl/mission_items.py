"""Mission items as the MAVLink mission protocol carries them (MISSION_ITEM_INT), and the one check of whether the
autopilot can fly one (`item_problem`): shared by the autopilot's mission microservice, the mission file formats
(.plan, .waypoints) and the mission runner, so a file is refused with the same reason a vehicle would give.

`x`/`y` are latitude/longitude in degE7 for global frames (or local metres ×1e4 for local frames, as MAVLink defines);
`z` is altitude in metres in the item's frame. `mission_type` says which list the item belongs to.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink

M = mavlink

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY


@dataclass(frozen=True)
class MissionItem:
    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    x: int = 0  # latitude, degE7
    y: int = 0  # longitude, degE7
    z: float = 0.0  # altitude, m (relative to home for *_RELATIVE_ALT frames)
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    seq: int = 0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7  # division, not × 1e-7: 472000000 gives exactly the double nearest 47.2

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @classmethod
    def from_message(cls, msg) -> "MissionItem":
        """From a MISSION_ITEM_INT message."""
        return cls(msg.command, msg.frame, msg.x, msg.y, float(msg.z), float(msg.param1), float(msg.param2),
                   float(msg.param3), float(msg.param4), msg.seq, msg.current, msg.autocontinue,
                   getattr(msg, "mission_type", MISSION))

    def to_message(self, target_system: int, target_component: int):
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z, self.mission_type)

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=seq, current=1 if seq == 0 and self.mission_type == MISSION else 0)

    def matches(self, other: "MissionItem") -> bool:
        """True if both travel as the same MISSION_ITEM_INT: floats compared at float32 precision, NaN equal to NaN.

        (`==` is too strict for items that went through a file or the wire: NaN != NaN, and 0.1 != float32(0.1).)
        """
        ints = ("command", "frame", "x", "y", "seq", "current", "autocontinue", "mission_type")
        floats = ("param1", "param2", "param3", "param4", "z")
        return (all(getattr(self, k) == getattr(other, k) for k in ints)
                and all(_same_float32(getattr(self, k), getattr(other, k)) for k in floats))


def _same_float32(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    try:
        return struct.pack("<f", a) == struct.pack("<f", b)
    except OverflowError:  # beyond float32: compare as they are
        return a == b


def global_waypoint(lat_deg: float, lon_deg: float, alt_m: float, hold_s: float = 0.0, acceptance_m: float = 0.0,
                    yaw_deg: float = float("nan")) -> MissionItem:
    """A NAV_WAYPOINT at a WGS-84 position, altitude relative to home."""
    return MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                       int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(alt_m), hold_s, acceptance_m, 0.0,
                       yaw_deg)


# --- what the autopilot flies, and the one check of an item --------------------------------------------------------
NAV_WAYPOINT = M.MAV_CMD_NAV_WAYPOINT
NAV_TAKEOFF = M.MAV_CMD_NAV_TAKEOFF
NAV_LAND = M.MAV_CMD_NAV_LAND
NAV_LOITER_TIME = M.MAV_CMD_NAV_LOITER_TIME
NAV_LOITER_UNLIM = M.MAV_CMD_NAV_LOITER_UNLIM
NAV_RETURN_TO_LAUNCH = M.MAV_CMD_NAV_RETURN_TO_LAUNCH
DO_CHANGE_SPEED = M.MAV_CMD_DO_CHANGE_SPEED
DO_JUMP = M.MAV_CMD_DO_JUMP

COMMAND_NAMES = {
    NAV_WAYPOINT: "NAV_WAYPOINT", NAV_TAKEOFF: "NAV_TAKEOFF", NAV_LAND: "NAV_LAND",
    NAV_LOITER_TIME: "NAV_LOITER_TIME", NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM",
    NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH", DO_CHANGE_SPEED: "DO_CHANGE_SPEED", DO_JUMP: "DO_JUMP",
}
SUPPORTED_COMMANDS = tuple(COMMAND_NAMES)
SUPPORTED_TEXT = ", ".join(COMMAND_NAMES.values())
POSITION_COMMANDS = (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM)
HERE_COMMANDS = (NAV_TAKEOFF, NAV_LAND)  # lat = lon = 0 means "where the vehicle is" (ArduPilot files do this)
YAW_COMMANDS = POSITION_COMMANDS  # param4: the yaw at the point, degrees (NaN: the vehicle's yaw mode)

GLOBAL = M.MAV_FRAME_GLOBAL
GLOBAL_INT = M.MAV_FRAME_GLOBAL_INT
GLOBAL_RELATIVE_ALT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
GLOBAL_RELATIVE_ALT_INT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION_FRAME = M.MAV_FRAME_MISSION
GLOBAL_FRAMES = (GLOBAL, GLOBAL_INT, GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT)
RELATIVE_FRAMES = (GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT)
ANY_FRAME = GLOBAL_FRAMES + (MISSION_FRAME,)  # RTL and DO_ commands carry no position; MISSION is their usual frame

SPEED_TYPES = {M.SPEED_TYPE_AIRSPEED: "airspeed", M.SPEED_TYPE_GROUNDSPEED: "ground speed",
               M.SPEED_TYPE_CLIMB_SPEED: "climb speed", M.SPEED_TYPE_DESCENT_SPEED: "descent speed"}
SPEED_RANGE_M_S = (0.1, 50.0)  # DO_CHANGE_SPEED; below 0.1 m/s a leg would never end
SPEED_NO_CHANGE = (0.0, -1.0, -2.0)  # 0 and -1: keep the speed; -2: back to the default (MAVLink)
HOLD_MAX_S = 86400.0  # NAV_WAYPOINT / NAV_LOITER_TIME: a day
ACCEPTANCE_MAX_M = 1000.0
REPEAT_MAX = 65535  # DO_JUMP repeat count (-1: for ever)
ALTITUDE_RANGE_M = (-1000.0, 20000.0)
INT32_MAX = 2**31 - 1
MAX_ITEMS = 500  # the most mission items the autopilot takes

# the MISSION_ACK answer to an item whose field is at fault
FIELD_RESULTS = {"command": M.MAV_MISSION_UNSUPPORTED, "frame": M.MAV_MISSION_UNSUPPORTED_FRAME,
                 "param1": M.MAV_MISSION_INVALID_PARAM1, "param2": M.MAV_MISSION_INVALID_PARAM2,
                 "param3": M.MAV_MISSION_INVALID_PARAM3, "param4": M.MAV_MISSION_INVALID_PARAM4,
                 "x": M.MAV_MISSION_INVALID_PARAM5_X, "y": M.MAV_MISSION_INVALID_PARAM6_Y,
                 "z": M.MAV_MISSION_INVALID_PARAM7}


@dataclass(frozen=True)
class ItemProblem:
    """Why a mission item cannot be flown: the field at fault and a one-line reason that names it."""

    field: str  # a MissionItem field: command, frame, param1..4, x, y, z, autocontinue, mission_type
    text: str

    @property
    def result(self) -> int:
        """The MAV_MISSION_RESULT a vehicle answers with (MISSION_ACK)."""
        return FIELD_RESULTS.get(self.field, M.MAV_MISSION_INVALID)

    def __str__(self) -> str:
        return self.text


def command_label(command: int) -> str:
    return COMMAND_NAMES.get(command) or _enum_name("MAV_CMD", command, "MAV_CMD_") or str(command)


def frame_label(frame: int) -> str:
    name = _enum_name("MAV_FRAME", frame, "MAV_FRAME_")
    return f"{frame} ({name})" if name else str(frame)


def _enum_name(enum: str, value: int, prefix: str) -> str | None:
    entry = M.enums.get(enum, {}).get(value)
    return entry.name.removeprefix(prefix) if entry is not None else None


def item_problem(item: MissionItem, index: int, count: int) -> ItemProblem | None:
    """Why item `index` of a mission of `count` items cannot be flown, or None if it can.

    Any field values (NaN, ±inf, ±1e38, the type limits) give an answer, never an exception."""
    name = COMMAND_NAMES.get(item.command)
    if name is None:
        return ItemProblem("command", f"command {item.command} is not supported (supported: {SUPPORTED_TEXT})")
    if item.mission_type != MISSION:
        return ItemProblem("mission_type", f"mission_type {item.mission_type} is not MISSION ({MISSION})")
    frames = GLOBAL_FRAMES if item.command in POSITION_COMMANDS else ANY_FRAME
    if item.frame not in frames:
        return ItemProblem("frame", f"frame {frame_label(item.frame)} is not supported for {name} "
                                    f"(supported: {', '.join(frame_label(f) for f in frames)})")
    if item.autocontinue not in (0, 1):
        return ItemProblem("autocontinue", f"autocontinue must be 0 or 1, got {item.autocontinue}")
    for key in ("param1", "param2", "param3", "param4", "z"):
        if math.isinf(getattr(item, key)):
            return ItemProblem(key, f"{key} must be finite (or NaN where allowed), got {getattr(item, key)}")
    if item.command in POSITION_COMMANDS:
        if item.x == 0 and item.y == 0 and item.command not in HERE_COMMANDS:
            return ItemProblem("x", "latitude and longitude are both 0: no position given")
        problem = position_problem(item.lat_deg, item.lon_deg)
        if problem:
            return problem
        problem = altitude_problem(item.z)
        if problem:
            return problem
    elif not (-INT32_MAX <= item.x <= INT32_MAX and -INT32_MAX <= item.y <= INT32_MAX):
        return ItemProblem("x", "x/y do not fit MISSION_ITEM_INT's int32")
    return _param_problem(item, index, count)


def _param_problem(item: MissionItem, index: int, count: int) -> ItemProblem | None:
    p1, p2, p4 = item.param1, item.param2, item.param4
    c = item.command
    if c in (NAV_WAYPOINT, NAV_LOITER_TIME) and not 0 <= p1 <= HOLD_MAX_S:
        what = "hold time" if c == NAV_WAYPOINT else "loiter time"
        return ItemProblem("param1", f"param1 ({what}) must be within [0, {HOLD_MAX_S:g}] s, got {p1:g}")
    if c == NAV_WAYPOINT and not (math.isnan(p2) or 0 <= p2 <= ACCEPTANCE_MAX_M):  # 0 or NaN: NAV_ACC_RAD
        return ItemProblem("param2", f"param2 (acceptance radius) must be NaN or within [0, {ACCEPTANCE_MAX_M:g}] m, "
                                     f"got {p2:g}")
    if c in YAW_COMMANDS and not (math.isnan(p4) or -360 <= p4 <= 360):
        return ItemProblem("param4", f"param4 (yaw) must be NaN or within [-360, 360] degrees, got {p4:g}")
    if c == DO_CHANGE_SPEED:
        if p1 not in SPEED_TYPES:
            kinds = ", ".join(f"{k:g} {v}" for k, v in SPEED_TYPES.items())
            return ItemProblem("param1", f"param1 (speed type) must be one of {kinds}, got {p1:g}")
        lo, hi = SPEED_RANGE_M_S
        if not (p2 in SPEED_NO_CHANGE or lo <= p2 <= hi):
            return ItemProblem("param2", f"param2 (speed) must be within [{lo:g}, {hi:g}] m/s, or 0 / -1 (no change) "
                                         f"/ -2 (default), got {p2:g}")
    if c == DO_JUMP:
        if not (math.isfinite(p1) and p1 == int(p1)):
            return ItemProblem("param1", f"param1 (DO_JUMP target) must be an item number, got {p1:g}")
        target = int(p1)
        if not 0 <= target < count:
            return ItemProblem("param1", f"DO_JUMP to mission item {target}: no such item "
                                         f"(the mission has items 0..{count - 1})")
        if target == index:
            return ItemProblem("param1", f"DO_JUMP to itself (mission item {target})")
        if not (math.isfinite(p2) and p2 == int(p2) and -1 <= p2 <= REPEAT_MAX):
            return ItemProblem("param2", f"param2 (repeat count) must be an integer within [-1, {REPEAT_MAX}] "
                                         f"(-1: for ever), got {p2:g}")
    return None


def position_problem(lat_deg: float, lon_deg: float) -> ItemProblem | None:
    """Why (lat°, lon°) is no WGS-84 position, or None."""
    if not (math.isfinite(lat_deg) and -90 <= lat_deg <= 90):
        return ItemProblem("x", f"latitude {_deg(lat_deg)} outside [-90, 90]")
    if not (math.isfinite(lon_deg) and -180 <= lon_deg <= 180):
        return ItemProblem("y", f"longitude {_deg(lon_deg)} outside [-180, 180]")
    return None


def altitude_problem(alt_m: float) -> ItemProblem | None:
    """Why alt_m is no altitude a vehicle flies at, or None."""
    lo, hi = ALTITUDE_RANGE_M
    if not (math.isfinite(alt_m) and lo <= alt_m <= hi):
        return ItemProblem("z", f"altitude {alt_m:g} m outside [{lo:g}, {hi:g}]")
    return None


def _deg(value: float) -> str:
    return f"{value:.7f}".rstrip("0").rstrip(".") if math.isfinite(value) else str(value)
