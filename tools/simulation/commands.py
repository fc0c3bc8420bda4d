"""What the Python API asks of the vehicle, as a ground station asks it: COMMAND_LONG with retries, PARAM_SET, and
the mission protocol (upload, download) for missions, fences and rally points."""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mavlink

from autopilot.modes import Mode
from quadsitl.mission_items import FENCE, MISSION, RALLY, MissionItem
from tools.simulation.waits import SimulationTimeout

M = mavlink
NAN = float("nan")


class Commands:
    """The requests of a Simulation (which gives mav, sysid, messages, pump and wait_message)."""

    def command(self, command: int, *params: float, timeout: float = 5.0) -> int:
        """COMMAND_LONG; returns the COMMAND_ACK result (retries like a GCS, in wall time)."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(3):
            self.messages.pop("COMMAND_ACK", None)
            self.mav.mav.command_long_send(self.sysid, 1, command, 0, *p)
            deadline = time.monotonic() + max(1.0, timeout / 3)
            while time.monotonic() < deadline:
                self.pump(0.02)
                ack = self.messages.get("COMMAND_ACK")
                if ack is not None and ack.command == command:
                    return ack.result
        raise SimulationTimeout(f"no COMMAND_ACK for command {command}")

    def arm(self, force: bool = False) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET; returns the value the vehicle answers with."""
        from autopilot.gcs.telemetry import param_set_value, param_value_float
        from autopilot.params import BY_NAME, INT

        is_int = BY_NAME[name].kind == INT if name in BY_NAME else False
        kind = M.MAV_PARAM_TYPE_INT32 if is_int else M.MAV_PARAM_TYPE_REAL32
        self.mav.mav.param_set_send(self.sysid, 1, name.encode(), param_value_float(value, is_int), kind)
        msg = self.wait_message("PARAM_VALUE", lambda m: m.param_id == name, timeout=5.0)
        return param_set_value(msg.param_value, msg.param_type, is_int)

    def takeoff(self, height: float | None = None) -> int:
        if height is not None:
            self.set_param("MIS_TAKEOFF_ALT", height)
        return self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)

    def land(self) -> int:
        return self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)

    def return_to_launch(self) -> int:
        return self.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def set_mode(self, mode: Mode) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub)

    def request(self, kind: str, timeout: float = 10.0):
        """REQUEST_MESSAGE for `kind`; returns the message (raises if the command is refused)."""
        self.messages.pop(kind, None)
        result = self.command(M.MAV_CMD_REQUEST_MESSAGE, getattr(M, f"MAVLINK_MSG_ID_{kind}"))
        if result != M.MAV_RESULT_ACCEPTED:
            raise AssertionError(f"REQUEST_MESSAGE {kind} refused ({result})")
        return self.wait_message(kind, timeout=timeout, fresh=False)

    def global_position(self):
        return self.wait_message("GLOBAL_POSITION_INT", timeout=5.0)

    def home_position(self):
        return self.wait_message("HOME_POSITION", timeout=5.0, fresh=False)

    def offset_to_global(self, north: float, east: float) -> tuple[float, float]:
        """A point `north`, `east` metres from home, in degrees."""
        home = self.home_position()
        lat, lon = home.latitude * 1e-7, home.longitude * 1e-7
        return lat + north / 111_320.0, lon + east / (111_320.0 * math.cos(math.radians(lat)))

    def goto(self, north: float, east: float, height: float, speed: float = -1) -> int:
        """DO_REPOSITION to a point relative to home (m), at `height` above home."""
        home = self.home_position()
        lat, lon = self.offset_to_global(north, east)
        return self.command(M.MAV_CMD_DO_REPOSITION, speed, 0, 0, NAN, lat, lon, home.altitude / 1000.0 + height)

    def upload(self, items: list[MissionItem], mission_type: int = MISSION, timeout: float = 10.0) -> int:
        """The MAVLink mission upload, as a GCS does it; returns the MISSION_ACK type."""
        self.messages.pop("MISSION_ACK", None)
        self.mav.mav.mission_count_send(self.sysid, 1, len(items), mission_type)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump(0.01)
            ack = self.messages.pop("MISSION_ACK", None)
            if ack is not None and ack.mission_type == mission_type:
                return ack.type
            request = self.messages.pop("MISSION_REQUEST_INT", None)
            if request is not None and request.mission_type == mission_type and request.seq < len(items):
                item = items[request.seq].with_seq(request.seq)
                self.mav.mav.send(item.to_message(self.sysid, 1))
        raise SimulationTimeout("mission upload: no MISSION_ACK")

    def download(self, mission_type: int = MISSION, timeout: float = 10.0) -> list[MissionItem]:
        self.messages.pop("MISSION_COUNT", None)
        self.mav.mav.mission_request_list_send(self.sysid, 1, mission_type)
        count = self.wait_message("MISSION_COUNT", timeout=timeout).count
        items = []
        for seq in range(count):
            self.messages.pop("MISSION_ITEM_INT", None)
            self.mav.mav.mission_request_int_send(self.sysid, 1, seq, mission_type)
            msg = self.wait_message("MISSION_ITEM_INT", lambda m: m.seq == seq, timeout=timeout)
            items.append(MissionItem.from_message(msg))
        self.mav.mav.mission_ack_send(self.sysid, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        return items

    def upload_mission(self, mission) -> None:
        """Upload a tools.mission_files.Mission as a ground station does: fence, rally points, then the items."""
        for kind, items in ((FENCE, mission.fence_items()), (RALLY, mission.rally_items()),
                            (MISSION, mission.mission_items())):
            if items or kind == MISSION:
                result = self.upload(items, kind)
                if result != M.MAV_MISSION_ACCEPTED:
                    raise AssertionError(f"upload of mission_type {kind} refused: "
                                         f"{M.enums['MAV_MISSION_RESULT'][result].name}")

    def start_mission(self) -> int:
        return self.command(M.MAV_CMD_MISSION_START, 0, 0)
