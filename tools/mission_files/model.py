"""The mission model: a `Mission` holds what the three MAVLink mission lists carry, ready to upload unchanged: `items`
(MissionItem, mission_type MISSION), a `Fence` (→ MAV_CMD_NAV_FENCE_* items, FENCE) and rally points
(→ MAV_CMD_NAV_RALLY_POINT, RALLY); a small Python builder for it; and its validation (each item by the autopilot's own
check, quadsitl.mission_items.item_problem). The planned home is kept apart: our vehicle is PX4-flavoured, so mission
item 0 is the first real item.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Iterable, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadsitl.errors import UserError
from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.mission_items import (DO_CHANGE_SPEED, DO_JUMP, FENCE, GLOBAL, GLOBAL_RELATIVE_ALT, MAX_ITEMS,
                                    MISSION_FRAME, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH,
                                    NAV_TAKEOFF, NAV_WAYPOINT, RALLY, MissionItem, altitude_problem, command_label,
                                    frame_label, item_problem, position_problem)
from tools.mission_files.encoding import NAN, deg_e7, f32

M = mavlink
POINT_FRAMES = (GLOBAL, GLOBAL_RELATIVE_ALT)  # rally and fence return points: above MSL or above home


def place_problem(lat_deg: float, lon_deg: float, alt_m: float | None = None) -> str | None:
    """Why a position (and altitude) is not one a vehicle can fly to, or None."""
    problem = position_problem(lat_deg, lon_deg) or (altitude_problem(alt_m) if alt_m is not None else None)
    return problem.text if problem else None


# --- geofence and rally points ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    """A WGS-84 position with the frame of its altitude (GLOBAL: m above MSL; GLOBAL_RELATIVE_ALT: m above home)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    frame: int = GLOBAL_RELATIVE_ALT


@dataclass(frozen=True)
class FenceCircle:
    """A circular fence: the vehicle must stay inside (inclusion) or outside (exclusion) radius_m of the centre."""

    lat_deg: float
    lon_deg: float
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True)
class FencePolygon:
    """A polygonal fence: vertices (lat°, lon°) in order, at least 3."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool = True


@dataclass(frozen=True)
class Fence:
    """Geofence: polygons and circles, each an inclusion or exclusion zone, and an optional breach return point."""

    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
    return_point: Point | None = None

    def __bool__(self) -> bool:
        return bool(self.polygons or self.circles or self.return_point)

    def to_items(self) -> list[MissionItem]:
        """The fence as MISSION_ITEM_INT items of mission_type FENCE, as QGroundControl uploads it: every polygon
        vertex an item with param1 = the polygon's vertex count, every circle an item with param1 = its radius."""
        items = []
        for polygon in self.polygons:
            command = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if polygon.inclusion
                       else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
            for lat, lon in polygon.vertices:
                items.append(MissionItem(command, GLOBAL, deg_e7(lat), deg_e7(lon), 0.0, float(len(polygon.vertices)),
                                         autocontinue=0, mission_type=FENCE))
        for circle in self.circles:
            command = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if circle.inclusion else M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            items.append(MissionItem(command, GLOBAL, deg_e7(circle.lat_deg), deg_e7(circle.lon_deg), 0.0,
                                     f32(circle.radius_m), autocontinue=0, mission_type=FENCE))
        if self.return_point is not None:
            p = self.return_point
            items.append(MissionItem(M.MAV_CMD_NAV_FENCE_RETURN_POINT, p.frame, deg_e7(p.lat_deg), deg_e7(p.lon_deg),
                                     f32(p.alt_m), autocontinue=0, mission_type=FENCE))
        return [item.with_seq(i) for i, item in enumerate(items)]

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], source: str = "fence") -> "Fence":
        """Rebuild the fence from FENCE items (e.g. downloaded from a vehicle); UserError if they do not add up."""
        polygons, circles, return_point = [], [], None
        i = 0
        while i < len(items):
            item = items[i]
            where = f"{source}: fence item {i}"
            if item.command in (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
                count = item.param1
                if not (math.isfinite(count) and count >= 3 and count == int(count)):
                    raise UserError(f"{where}: polygon vertex count (param1) must be an integer ≥ 3, got {count:g}")
                count = int(count)
                group = items[i:i + count]
                if len(group) < count or any(g.command != item.command or g.param1 != item.param1 for g in group):
                    raise UserError(f"{where}: polygon of {count} vertices, but only "
                                    f"{sum(1 for _ in _same_run(group, item))} consecutive vertex items follow")
                polygons.append(FencePolygon(tuple((g.lat_deg, g.lon_deg) for g in group),
                                             item.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION))
                i += count
                continue
            if item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
                if not item.param1 > 0:
                    raise UserError(f"{where}: circle radius (param1) must be > 0 m, got {item.param1:g}")
                circles.append(FenceCircle(item.lat_deg, item.lon_deg, item.param1,
                                           item.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION))
            elif item.command == M.MAV_CMD_NAV_FENCE_RETURN_POINT:
                return_point = Point(item.lat_deg, item.lon_deg, item.z, item.frame)
            else:
                raise UserError(f"{where}: command {command_label(item.command)} is not a fence item")
            i += 1
        return cls(tuple(polygons), tuple(circles), return_point)


def _same_run(group: Sequence[MissionItem], first: MissionItem) -> Iterable[MissionItem]:
    for g in group:
        if g.command != first.command or g.param1 != first.param1:
            return
        yield g


def rally_items(points: Sequence[Point]) -> list[MissionItem]:
    """Rally points as MISSION_ITEM_INT items of mission_type RALLY (MAV_CMD_NAV_RALLY_POINT)."""
    return [MissionItem(M.MAV_CMD_NAV_RALLY_POINT, p.frame, deg_e7(p.lat_deg), deg_e7(p.lon_deg), f32(p.alt_m),
                        autocontinue=0, seq=i, mission_type=RALLY) for i, p in enumerate(points)]


# --- the mission -----------------------------------------------------------------------------------------------------
@dataclass
class Mission:
    """A mission being read, built or written: items (seq = index), fence, rally points and the planned home.

    The builder methods append one item each and return its seq (a DO_JUMP target). Positions are degrees and metres;
    altitudes of built items are relative to home (frame GLOBAL_RELATIVE_ALT, as QGroundControl writes them).
    """

    items: list[MissionItem] = field(default_factory=list)
    home: GeoPoint | None = None
    fence: Fence = field(default_factory=Fence)
    rally_points: list[Point] = field(default_factory=list)
    cruise_speed_m_s: float | None = None  # .plan "cruiseSpeed" (fixed wing); carried through, not used here
    hover_speed_m_s: float | None = None  # .plan "hoverSpeed": the multicopter's planned speed between waypoints
    source: str = "mission"  # where it came from, for messages

    # builder ----------------------------------------------------------------------------------------------------------
    def add(self, item: MissionItem) -> int:
        seq = len(self.items)
        self.items.append(item.with_seq(seq))
        return seq

    def offset(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat°, lon°) of the point north_m, east_m from home (needs a home)."""
        lat, lon, _ = LocalFrame(self._home("offset")).to_geodetic(np.array([north_m, east_m, 0.0]))
        return lat, lon

    def takeoff(self, alt_m: float, lat_deg: float | None = None, lon_deg: float | None = None,
                yaw_deg: float = NAN) -> int:
        """NAV_TAKEOFF to alt_m above home, at (lat, lon) or, by default, at home."""
        lat, lon = self._here(lat_deg, lon_deg, "takeoff")
        return self.add(_global(NAV_TAKEOFF, lat, lon, alt_m, p4=yaw_deg))

    def waypoint(self, lat_deg: float, lon_deg: float, alt_m: float, hold_s: float = 0.0, acceptance_m: float = 0.0,
                 yaw_deg: float = NAN) -> int:
        """NAV_WAYPOINT; acceptance_m = 0 uses the vehicle's NAV_ACC_RAD, yaw NaN keeps the vehicle's yaw mode."""
        return self.add(_global(NAV_WAYPOINT, lat_deg, lon_deg, alt_m, hold_s, acceptance_m, 0.0, yaw_deg))

    def loiter_time(self, lat_deg: float, lon_deg: float, alt_m: float, seconds: float) -> int:
        """NAV_LOITER_TIME: hold at the point for `seconds` after reaching it."""
        return self.add(_global(NAV_LOITER_TIME, lat_deg, lon_deg, alt_m, seconds))

    def loiter_unlimited(self, lat_deg: float, lon_deg: float, alt_m: float, yaw_deg: float = NAN) -> int:
        """NAV_LOITER_UNLIM: hold at the point until told otherwise."""
        return self.add(_global(NAV_LOITER_UNLIM, lat_deg, lon_deg, alt_m, p4=yaw_deg))

    def land(self, lat_deg: float | None = None, lon_deg: float | None = None, yaw_deg: float = NAN) -> int:
        """NAV_LAND at (lat, lon) or, by default, at home."""
        lat, lon = self._here(lat_deg, lon_deg, "land")
        return self.add(_global(NAV_LAND, lat, lon, 0.0, p4=yaw_deg))

    def return_to_launch(self) -> int:
        return self.add(MissionItem(NAV_RETURN_TO_LAUNCH, MISSION_FRAME))

    def change_speed(self, speed_m_s: float, speed_type: int = M.SPEED_TYPE_GROUNDSPEED) -> int:
        """DO_CHANGE_SPEED (param3 = −1: throttle unchanged), as QGroundControl writes it."""
        return self.add(MissionItem(DO_CHANGE_SPEED, MISSION_FRAME, param1=float(speed_type), param2=f32(speed_m_s),
                                    param3=-1.0))

    def jump(self, target_seq: int, repeat: int) -> int:
        """DO_JUMP to item target_seq, `repeat` more times (−1: for ever)."""
        return self.add(MissionItem(DO_JUMP, MISSION_FRAME, param1=float(target_seq), param2=float(repeat)))

    def add_fence_circle(self, lat_deg: float, lon_deg: float, radius_m: float, inclusion: bool = True) -> None:
        self.fence = replace(self.fence, circles=self.fence.circles + (FenceCircle(lat_deg, lon_deg, radius_m,
                                                                                   inclusion),))

    def add_fence_polygon(self, vertices: Sequence[tuple[float, float]], inclusion: bool = True) -> None:
        polygon = FencePolygon(tuple((float(a), float(b)) for a, b in vertices), inclusion)
        self.fence = replace(self.fence, polygons=self.fence.polygons + (polygon,))

    def add_rally_point(self, lat_deg: float, lon_deg: float, alt_m: float, frame: int = GLOBAL_RELATIVE_ALT) -> None:
        self.rally_points.append(Point(lat_deg, lon_deg, alt_m, frame))

    # what goes over the wire ------------------------------------------------------------------------------------------
    def mission_items(self) -> list[MissionItem]:
        """The items to upload (mission_type MISSION), seq 0.. with item 0 current."""
        return [item.with_seq(i) for i, item in enumerate(self.items)]

    def fence_items(self) -> list[MissionItem]:
        return self.fence.to_items()

    def rally_items(self) -> list[MissionItem]:
        return rally_items(self.rally_points)

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], fence: Sequence[MissionItem] = (),
                   rally: Sequence[MissionItem] = (), home: GeoPoint | None = None,
                   source: str = "vehicle") -> "Mission":
        """A mission from the three item lists (e.g. as downloaded from a vehicle); validated."""
        mission = cls([item.with_seq(i) for i, item in enumerate(items)], home, Fence.from_items(fence, source),
                      [Point(r.lat_deg, r.lon_deg, r.z, r.frame) for r in rally], source=source)
        mission.validate()
        return mission

    def validate(self) -> "Mission":
        """Check every item, the fence and the rally points; UserError naming the source and the item."""
        if len(self.items) > MAX_ITEMS:
            raise UserError(f"{self.source}: {len(self.items)} mission items, the vehicle takes at most {MAX_ITEMS}")
        for i, item in enumerate(self.items):
            problem = item_problem(item, i, len(self.items))
            if problem:
                raise UserError(f"{self.source}: mission item {i}: {problem.text}")
        if self.home is not None:
            problem = place_problem(self.home.lat_deg, self.home.lon_deg, self.home.alt_m)
            if problem:
                raise UserError(f"{self.source}: home: {problem}")
        check_fence(self.fence, self.source)
        for i, p in enumerate(self.rally_points):
            problem = point_problem(p)
            if problem:
                raise UserError(f"{self.source}: rally point {i}: {problem}")
        for s in ("cruise_speed_m_s", "hover_speed_m_s"):
            v = getattr(self, s)
            if v is not None and not (math.isfinite(v) and 0 <= v <= 1000):
                raise UserError(f"{self.source}: {s} must be a speed ≥ 0 m/s, got {v}")
        return self

    def _home(self, what: str) -> GeoPoint:
        if self.home is None:
            raise UserError(f"{self.source}: {what} needs the mission's home position (set Mission.home)")
        return self.home

    def _here(self, lat: float | None, lon: float | None, what: str) -> tuple[float, float]:
        if lat is None or lon is None:
            home = self._home(f"{what} without a position")
            return home.lat_deg, home.lon_deg
        return lat, lon


def square_mission(home: GeoPoint, side_m: float = 50.0, alt_m: float = 20.0, speed_m_s: float | None = None,
                   acceptance_m: float = 0.0) -> Mission:
    """Take off at home, fly a square of side_m (north, then east, then back), land at home: the standard test."""
    mission = Mission(home=home, source="square mission")
    mission.takeoff(alt_m)
    if speed_m_s is not None:
        mission.change_speed(speed_m_s)
    for north, east in ((side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)):
        mission.waypoint(*mission.offset(north, east), alt_m, acceptance_m=acceptance_m)
    mission.land()
    return mission.validate()


def _global(command: int, lat: float, lon: float, alt: float, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
            p4: float = 0.0) -> MissionItem:
    return MissionItem(command, GLOBAL_RELATIVE_ALT, deg_e7(lat), deg_e7(lon), f32(alt), f32(p1), f32(p2),
                       f32(p3), f32(p4))


def point_problem(p: Point) -> str | None:
    """Why a rally or fence return point cannot be flown to, or None."""
    if p.frame not in POINT_FRAMES:
        supported = ", ".join(frame_label(f) for f in POINT_FRAMES)
        return f"frame {frame_label(p.frame)} is not supported (supported: {supported})"
    return place_problem(p.lat_deg, p.lon_deg, p.alt_m)


def check_fence(fence: Fence, source: str) -> None:
    """UserError naming the source and the part if the fence cannot be flown with."""
    for i, polygon in enumerate(fence.polygons):
        where = f"{source}: geofence polygon {i}"
        if len(polygon.vertices) < 3:
            raise UserError(f"{where}: needs at least 3 vertices, got {len(polygon.vertices)}")
        for j, (lat, lon) in enumerate(polygon.vertices):
            problem = place_problem(lat, lon)
            if problem:
                raise UserError(f"{where}: vertex {j}: {problem}")
    for i, circle in enumerate(fence.circles):
        where = f"{source}: geofence circle {i}"
        problem = place_problem(circle.lat_deg, circle.lon_deg)
        if problem:
            raise UserError(f"{where}: centre: {problem}")
        if not (math.isfinite(circle.radius_m) and circle.radius_m > 0):
            raise UserError(f"{where}: radius must be > 0 m, got {circle.radius_m:g}")
    if fence.return_point is not None:
        problem = point_problem(fence.return_point)
        if problem:
            raise UserError(f"{source}: geofence return point: {problem}")

