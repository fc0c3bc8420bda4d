"""QGroundControl `.plan` files (JSON) read into a `Mission` and written back.

null in `params` ↔ NaN. DO_JUMP param1 holds the target's `doJumpId` in the file, its index (seq) here. Files are
written as QGroundControl saves them (4-space indent, sorted keys), with the shortest decimals that read back to the
same float32, so a round trip changes nothing. Every problem raises a one-line UserError naming the file, the item
and what is wrong.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, NoReturn

from pymavlink.dialects.v20 import common as mavlink

from quadsitl.errors import UserError
from quadsitl.geodesy import GeoPoint
from quadsitl.mission_items import DO_JUMP, GLOBAL_FRAMES, GLOBAL_RELATIVE_ALT, MissionItem, item_problem
from tools.mission_files.encoding import NAN, make_item, params7, read_text, short
from tools.mission_files.model import Fence, FenceCircle, FencePolygon, Mission, Point, place_problem, point_problem

M = mavlink
PLAN_FILE_VERSION = 1
PLAN_MISSION_VERSION = 2
PLAN_GEOFENCE_VERSION = 2
PX4_AUTOPILOT = M.MAV_AUTOPILOT_PX4
QUADROTOR = M.MAV_TYPE_QUADROTOR


class _Json:
    """A JSON object being read: getters that raise `FILE: WHERE: PROBLEM`."""

    def __init__(self, data: Any, where: str, source: str, key_separator: str = "."):
        self.data, self.where, self.source, self.sep = data, where, source, key_separator
        if not isinstance(data, dict):
            self.fail(f"expected a JSON object, got {_json_type(data)}")

    def fail(self, problem: str, key: str | None = None) -> NoReturn:
        where = self.where + (f"{self.sep}{key}" if key and self.where else (key or ""))
        raise UserError(f"{self.source}: {where + ': ' if where else ''}{problem}")

    def get(self, key: str, kind: str, default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                self.fail(f"missing (expected {kind})", key)
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ...) -> Any:
        if key not in self.data and default is not ...:
            return default
        value = self.get(key, "a number")
        if not _is_number(value):
            self.fail(f"expected a number, got {_json_type(value)} {json.dumps(value)}", key)
        if not math.isfinite(value):
            self.fail(f"expected a finite number, got {json.dumps(value)}", key)
        return float(value)

    def integer(self, key: str, default: Any = ...) -> Any:
        if key not in self.data and default is not ...:
            return default
        value = self.get(key, "an integer")
        if not (_is_number(value) and float(value).is_integer()):
            self.fail(f"expected an integer, got {json.dumps(value)}", key)
        return int(value)

    def boolean(self, key: str) -> bool:
        value = self.get(key, "true or false")
        if not isinstance(value, bool):
            self.fail(f"expected true or false, got {json.dumps(value)}", key)
        return value

    def array(self, key: str, default: Any = ...) -> list:
        value = self.get(key, "a list", default)
        if not isinstance(value, list):
            self.fail(f"expected a list, got {_json_type(value)}", key)
        return value

    def child(self, key: str, default: Any = ...) -> "_Json | None":
        value = self.get(key, "an object", default)
        if value is None and default is None:
            return None
        return _Json(value, f"{self.where}.{key}" if self.where else key, self.source)

    def coordinate(self, key: str, length: int) -> tuple[float, ...]:
        """[lat, lon] or [lat, lon, alt]: finite numbers."""
        value = self.get(key, f"[{'latitude, longitude' + (', altitude' if length == 3 else '')}]")
        return _coordinate(value, length, lambda problem: self.fail(problem, key))


def _coordinate(value: Any, length: int, fail: Callable[[str], NoReturn]) -> tuple[float, ...]:
    names = "latitude, longitude" + (", altitude" if length == 3 else "")
    if not (isinstance(value, list) and len(value) == length and all(_is_number(v) for v in value)):
        fail(f"expected [{names}], got {json.dumps(value)}")
    values = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in values):
        fail(f"expected finite numbers, got {json.dumps(value)}")
    problem = place_problem(values[0], values[1], values[2] if length == 3 else None)
    if problem:
        fail(problem)
    return values


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _json_type(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "true/false", type(None): "null"}.get(
        type(value), "a number")


def load_plan(path: str | Path) -> Mission:
    """Read a QGroundControl .plan file; UserError naming the file, the item and the problem."""
    return parse_plan(read_text(path), str(path))


def parse_plan(text: str, source: str = "plan") -> Mission:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{source}: not valid JSON: {exc}") from None
    root = _Json(data, "", source)
    file_type = root.get("fileType", '"Plan"')
    if file_type != "Plan":
        root.fail(f'expected "Plan", got {json.dumps(file_type)}', "fileType")
    version = root.integer("version")
    if version != PLAN_FILE_VERSION:
        root.fail(f"{version} is not supported (expected {PLAN_FILE_VERSION})", "version")

    plan = root.child("mission")
    mission_version = plan.integer("version", None)
    if mission_version is not None and mission_version != PLAN_MISSION_VERSION:
        plan.fail(f"{mission_version} is not supported (expected {PLAN_MISSION_VERSION})", "version")
    home_lat, home_lon, home_alt = plan.coordinate("plannedHomePosition", 3)
    mission = Mission(home=GeoPoint(home_lat, home_lon, home_alt), source=source)
    for key, attr in (("cruiseSpeed", "cruise_speed_m_s"), ("hoverSpeed", "hover_speed_m_s")):
        speed = plan.number(key, None)
        if speed is not None and not speed >= 0:
            plan.fail(f"must be ≥ 0 m/s, got {speed:g}", key)
        setattr(mission, attr, speed)

    raw_items = plan.array("items")
    jump_ids: dict[int, int] = {}
    for i, raw in enumerate(raw_items):
        item, jump_id = _plan_item(raw, i, source)
        if jump_id in jump_ids:
            raise UserError(f"{source}: mission item {i}: doJumpId {jump_id} is already used by mission item "
                            f"{jump_ids[jump_id]}")
        jump_ids[jump_id] = i
        mission.items.append(item.with_seq(i))
    for i, item in enumerate(mission.items):
        if item.command == DO_JUMP:  # param1: a doJumpId in the file, an item index here
            jump_id = item.param1
            if not (math.isfinite(jump_id) and jump_id.is_integer() and int(jump_id) in jump_ids):
                raise UserError(f"{source}: mission item {i}: DO_JUMP to doJumpId {jump_id:g}: no mission item has it")
            item = mission.items[i] = replace(item, param1=float(jump_ids[int(jump_id)]))
        problem = item_problem(item, i, len(mission.items))
        if problem:
            raise UserError(f"{source}: mission item {i}: {problem.text}")

    fence = root.child("geoFence", None)
    mission.fence = _plan_fence(fence) if fence is not None else Fence()
    rally = root.child("rallyPoints", None)
    mission.rally_points = _plan_rally(rally) if rally is not None else []
    return mission.validate()


def _plan_item(raw: Any, index: int, source: str) -> tuple[MissionItem, int]:
    obj = _Json(raw, f"mission item {index}", source, key_separator=": ")
    kind = obj.get("type", '"SimpleItem"')
    if kind == "ComplexItem":
        complex_type = obj.data.get("complexItemType", "?")
        obj.fail(f'ComplexItem "{complex_type}" is not supported: only SimpleItem items can be flown here '
                 f"(QGroundControl's surveys, scans and landing patterns are not expanded)")
    if kind != "SimpleItem":
        obj.fail(f'unknown item type {json.dumps(kind)} (expected "SimpleItem")')
    command = obj.integer("command")
    frame = obj.integer("frame")
    autocontinue = obj.boolean("autoContinue")
    jump_id = obj.integer("doJumpId", index + 1)  # QGroundControl numbers them from 1 (0 is home)
    params = obj.array("params")
    if len(params) != 7:
        obj.fail(f"expected 7 values (param1..4, latitude, longitude, altitude), got {len(params)}", "params")
    values = []
    for k, v in enumerate(params):
        if v is None:
            values.append(NAN)
        elif _is_number(v):
            values.append(float(v))
        else:
            obj.fail(f"params[{k}]: expected a number or null, got {json.dumps(v)}")
    item = make_item(command, frame, values, int(autocontinue), obj.fail)
    return item, jump_id


def _plan_fence(obj: _Json) -> Fence:
    version = obj.integer("version", None)
    if version != PLAN_GEOFENCE_VERSION:
        obj.fail(f"{version} is not supported (expected {PLAN_GEOFENCE_VERSION}; version 1 is the old single-polygon "
                 f"format: open and save the plan in a recent QGroundControl)", "version")
    polygons = []
    for i, raw in enumerate(obj.array("polygons", [])):
        p = _Json(raw, f"geoFence.polygons[{i}]", obj.source)
        _part_version(p, 1)
        vertices = p.array("polygon")
        if len(vertices) < 3:
            p.fail(f"needs at least 3 vertices, got {len(vertices)}", "polygon")
        points = tuple(_coordinate(v, 2, lambda problem, j=j: p.fail(problem, f"polygon[{j}]"))
                       for j, v in enumerate(vertices))
        polygons.append(FencePolygon(points, p.boolean("inclusion")))
    circles = []
    for i, raw in enumerate(obj.array("circles", [])):
        c = _Json(raw, f"geoFence.circles[{i}]", obj.source)
        if c.data.get("homeCentered") or c.data.get("version") == 2:
            c.fail("home-centred fence circles (homeCentered) are not supported; use a circle with a centre")
        _part_version(c, 1)
        circle = c.child("circle")
        lat, lon = circle.coordinate("center", 2)
        radius = circle.number("radius")
        if not radius > 0:
            circle.fail(f"must be > 0 m, got {radius:g}", "radius")
        circles.append(FenceCircle(lat, lon, radius, c.boolean("inclusion")))
    return_point = None
    if "breachReturn" in obj.data:
        lat, lon, alt = obj.coordinate("breachReturn", 3)
        return_point = Point(lat, lon, alt, GLOBAL_RELATIVE_ALT)
    return Fence(tuple(polygons), tuple(circles), return_point)


def _part_version(obj: _Json, expected: int) -> None:
    version = obj.integer("version", None)
    if version is not None and version != expected:
        obj.fail(f"{version} is not supported (expected {expected})", "version")


def _plan_rally(obj: _Json) -> list[Point]:
    version = obj.integer("version", None)
    if version not in (2, 3):
        obj.fail(f"{version} is not supported (expected 2: [lat, lon, alt] above home, or 3: with a frame)", "version")
    points = []
    for i, raw in enumerate(obj.array("points", [])):
        where = f"points[{i}]"
        if version == 2:
            lat, lon, alt = _coordinate(raw, 3, lambda problem: obj.fail(problem, where))
            points.append(Point(lat, lon, alt, GLOBAL_RELATIVE_ALT))
            continue
        p = _Json(raw, f"rallyPoints.{where}", obj.source)
        lat, lon, alt = p.coordinate("coordinate", 3)
        frame = p.integer("frame")
        point = Point(lat, lon, alt, frame)
        problem = point_problem(point)
        if problem:
            p.fail(problem)
        points.append(point)
    return points


def plan_text(mission: Mission) -> str:
    """The mission as a QGroundControl .plan document (JSON, 4-space indent, sorted keys, as QGroundControl saves)."""
    mission.validate()
    if mission.home is None:
        raise UserError(f"{mission.source}: a .plan file needs the planned home position (set Mission.home)")
    items = []
    for i, item in enumerate(mission.items):
        params = params7(item)
        if item.command == DO_JUMP:
            params[0] = params[0] + 1  # → the target's doJumpId
        items.append({
            "autoContinue": bool(item.autocontinue),
            "command": item.command,
            "doJumpId": i + 1,
            "frame": item.frame,
            "params": [None if math.isnan(v) else (short(v) if k < 4 or k == 6 else _coord(v, item.frame))
                       for k, v in enumerate(params)],
            "type": "SimpleItem",
        })
    plan_mission: dict[str, Any] = {
        "firmwareType": PX4_AUTOPILOT,
        "globalPlanAltitudeMode": 1,  # QGroundControl's "relative to launch"; each item's frame is what counts
        "items": items,
        "plannedHomePosition": [mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m],
        "vehicleType": QUADROTOR,
        "version": PLAN_MISSION_VERSION,
    }
    if mission.cruise_speed_m_s is not None:
        plan_mission["cruiseSpeed"] = _number(mission.cruise_speed_m_s)
    if mission.hover_speed_m_s is not None:
        plan_mission["hoverSpeed"] = _number(mission.hover_speed_m_s)
    fence: dict[str, Any] = {
        "circles": [{"circle": {"center": [c.lat_deg, c.lon_deg], "radius": _number(c.radius_m)},
                     "inclusion": c.inclusion, "version": 1} for c in mission.fence.circles],
        "polygons": [{"inclusion": p.inclusion, "polygon": [[lat, lon] for lat, lon in p.vertices], "version": 1}
                     for p in mission.fence.polygons],
        "version": PLAN_GEOFENCE_VERSION,
    }
    if mission.fence.return_point is not None:
        r = mission.fence.return_point
        fence["breachReturn"] = [r.lat_deg, r.lon_deg, r.alt_m]
    if all(p.frame == GLOBAL_RELATIVE_ALT for p in mission.rally_points):
        rally = {"points": [[p.lat_deg, p.lon_deg, p.alt_m] for p in mission.rally_points], "version": 2}
    else:
        rally = {"points": [{"coordinate": [p.lat_deg, p.lon_deg, p.alt_m], "frame": p.frame}
                            for p in mission.rally_points], "version": 3}
    document = {"fileType": "Plan", "geoFence": fence, "groundStation": "quadsitl", "mission": plan_mission,
                "rallyPoints": rally, "version": PLAN_FILE_VERSION}
    return json.dumps(document, indent=4, sort_keys=True, allow_nan=False) + "\n"


def _coord(value: float, frame: int) -> float | int:
    return value if frame in GLOBAL_FRAMES else int(value)


def _number(value: float) -> float | int:
    return int(value) if float(value).is_integer() else float(value)


def save_plan(mission: Mission, path: str | Path) -> None:
    Path(path).write_text(plan_text(mission), encoding="utf-8")
