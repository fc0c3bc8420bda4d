"""Mission files: QGroundControl .plan and QGC WPL 110 .waypoints read item by item into MISSION_ITEM_INT-shaped items,
written back unchanged, converted into each other, and every bad file refused in one line naming file, item and
problem."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsitl.errors import UserError
from quadsitl.geodesy import DEFAULT_HOME, GeoPoint, LocalFrame
from quadsitl.mission_items import FENCE, MISSION, RALLY, MissionItem
from tools.mission_files import (Fence, FenceCircle, FencePolygon, Mission, Point, load_mission, load_plan,
                                 load_waypoints, parse_plan, parse_waypoints, plan_text, save_mission,
                                 square_mission, waypoints_text)

M = mavlink
EXAMPLES = Path(__file__).parent.parent / "examples"
NAN = float("nan")

# A plan in the shape QGroundControl 4.x saves (QJsonDocument: 4-space indent, keys sorted, empty arrays split over two
# lines; SimpleItems with AMSLAltAboveTerrain/Altitude/AltitudeMode, doJumpId numbered from 1, null for NaN; map
# clicks give full-double coordinates). Modelled on QGC-written plans (MAVSDK's test_plans, QGC's Plan File Format
# page), with our own numbers.
QGC_PLAN = """{
    "fileType": "Plan",
    "geoFence": {
        "circles": [
            {
                "circle": {
                    "center": [
                        47.39832108470372,
                        8.546845346689224
                    ],
                    "radius": 25.5
                },
                "inclusion": false,
                "version": 1
            }
        ],
        "polygons": [
            {
                "inclusion": true,
                "polygon": [
                    [
                        47.39938416236364,
                        8.543351292610168
                    ],
                    [
                        47.39938416236364,
                        8.548597097396851
                    ],
                    [
                        47.39603581207911,
                        8.548597097396851
                    ],
                    [
                        47.39603581207911,
                        8.543351292610168
                    ]
                ],
                "version": 1
            }
        ],
        "version": 2
    },
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 12,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 15,
                "AltitudeMode": 1,
                "autoContinue": true,
                "command": 22,
                "doJumpId": 1,
                "frame": 3,
                "params": [
                    0,
                    0,
                    0,
                    null,
                    47.3977419,
                    8.545594,
                    15
                ],
                "type": "SimpleItem"
            },
            {
                "autoContinue": true,
                "command": 178,
                "doJumpId": 2,
                "frame": 2,
                "params": [
                    1,
                    4.5,
                    -1,
                    0,
                    0,
                    0,
                    0
                ],
                "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 25,
                "AltitudeMode": 1,
                "autoContinue": true,
                "command": 16,
                "doJumpId": 3,
                "frame": 3,
                "params": [
                    0,
                    0,
                    0,
                    null,
                    47.39813518163925,
                    8.545961380004883,
                    25
                ],
                "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 25,
                "AltitudeMode": 1,
                "autoContinue": true,
                "command": 16,
                "doJumpId": 4,
                "frame": 3,
                "params": [
                    2,
                    1.5,
                    0,
                    90,
                    47.39812788074532,
                    8.546571969985962,
                    25
                ],
                "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 510.5,
                "AltitudeMode": 2,
                "autoContinue": true,
                "command": 19,
                "doJumpId": 5,
                "frame": 0,
                "params": [
                    10,
                    0,
                    0,
                    1,
                    47.397658931232935,
                    8.546577334403992,
                    510.5
                ],
                "type": "SimpleItem"
            },
            {
                "autoContinue": true,
                "command": 177,
                "doJumpId": 6,
                "frame": 2,
                "params": [
                    3,
                    2,
                    0,
                    0,
                    0,
                    0,
                    0
                ],
                "type": "SimpleItem"
            },
            {
                "autoContinue": true,
                "command": 20,
                "doJumpId": 7,
                "frame": 2,
                "params": [
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0
                ],
                "type": "SimpleItem"
            }
        ],
        "plannedHomePosition": [
            47.3977419,
            8.545594,
            487.989
        ],
        "vehicleType": 2,
        "version": 2
    },
    "rallyPoints": {
        "points": [
            [
                47.39760401,
                8.5509154,
                50
            ]
        ],
        "version": 2
    },
    "version": 1
}
"""


def e7(deg: float) -> int:
    return int(round(deg * 1e7))


def f32(value: float) -> float:
    return float(np.float32(value))


def same_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    return len(a) == len(b) and all(x.matches(y) for x, y in zip(a, b))


def write(tmp_path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --- reading what QGroundControl writes -------------------------------------------------------------------------------
def test_qgc_plan_items_fence_rally_and_home_item_by_item(tmp_path):
    m = load_plan(write(tmp_path, "qgc.plan", QGC_PLAN))
    assert m.home == GeoPoint(47.3977419, 8.545594, 487.989)
    assert (m.cruise_speed_m_s, m.hover_speed_m_s) == (15.0, 5.0)
    items = m.mission_items()
    assert [i.command for i in items] == [22, 178, 16, 16, 19, 177, 20]
    assert [i.seq for i in items] == list(range(7)) and [i.current for i in items] == [1, 0, 0, 0, 0, 0, 0]
    assert all(i.mission_type == MISSION and i.autocontinue == 1 for i in items)

    takeoff, speed, wp1, wp2, loiter, jump, rtl = items
    assert (takeoff.frame, takeoff.x, takeoff.y, takeoff.z) == (3, 473977419, 85455940, 15.0)
    assert math.isnan(takeoff.param4)  # null → NaN
    assert (speed.frame, speed.param1, speed.param2, speed.param3, speed.x, speed.y) == (2, 1.0, 4.5, -1.0, 0, 0)
    assert (wp1.x, wp1.y, wp1.z) == (e7(47.39813518163925), e7(8.545961380004883), 25.0) == (473981352, 85459614, 25.0)
    assert (wp2.param1, wp2.param2, wp2.param4) == (2.0, 1.5, 90.0)
    assert (loiter.frame, loiter.param1, loiter.param4, loiter.z) == (0, 10.0, 1.0, 510.5)  # AMSL altitude kept
    # DO_JUMP param1 3 is a doJumpId in the file: the item with doJumpId 3 is the first waypoint, index 2
    assert (jump.param1, jump.param2) == (2.0, 2.0)
    assert (rtl.frame, rtl.x, rtl.y, rtl.z) == (2, 0, 0, 0.0)

    fence = m.fence_items()
    assert [f.command for f in fence] == [M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION]
    assert all(f.mission_type == FENCE and f.frame == M.MAV_FRAME_GLOBAL and f.autocontinue == 0 for f in fence)
    assert [f.seq for f in fence] == [0, 1, 2, 3, 4] and all(f.current == 0 for f in fence)
    assert [f.param1 for f in fence[:4]] == [4.0] * 4  # vertex count
    assert (fence[0].x, fence[0].y) == (e7(47.39938416236364), e7(8.543351292610168))
    assert (fence[4].x, fence[4].y, fence[4].param1) == (e7(47.39832108470372), e7(8.546845346689224), 25.5)

    rally = m.rally_items()
    assert len(rally) == 1 and rally[0].command == M.MAV_CMD_NAV_RALLY_POINT and rally[0].mission_type == RALLY
    assert (rally[0].frame, rally[0].x, rally[0].y, rally[0].z) == (3, 473976040, 85509154, 50.0)


def test_items_go_over_mavlink_unchanged(tmp_path):
    """Pack every item into a MISSION_ITEM_INT frame and parse it back: what arrives is what was loaded."""
    m = load_plan(write(tmp_path, "qgc.plan", QGC_PLAN))
    sender, receiver = mavlink.MAVLink(None, srcSystem=255), mavlink.MAVLink(None)
    for item in m.mission_items() + m.fence_items() + m.rally_items():
        frame = item.to_message(1, 1).pack(sender)
        received = MissionItem.from_message(receiver.decode(bytearray(frame)))
        assert received.matches(item), (item, received)


def test_items_match_as_the_wire_carries_them():
    a = MissionItem(16, 3, 473977419, 85455940, 20.0, 0.1, 2.0, 0.0, NAN)
    assert a.matches(MissionItem(16, 3, 473977419, 85455940, 20.0, f32(0.1), 2.0, 0.0, NAN))
    assert not a.matches(MissionItem(16, 3, 473977419, 85455940, 20.0, 0.1, 2.0, 0.0, 0.0))  # NaN is not 0
    assert not MissionItem(16, param4=0.0).matches(MissionItem(16, param4=NAN))
    assert not a.matches(MissionItem(16, 3, 473977420, 85455940, 20.0, 0.1, 2.0, 0.0, NAN))
    assert not a.matches(MissionItem(16, 3, 473977419, 85455940, 20.001, 0.1, 2.0, 0.0, NAN))


# --- round trips ------------------------------------------------------------------------------------------------------
def test_plan_round_trip_item_by_item_and_text_is_stable(tmp_path):
    m = load_plan(write(tmp_path, "qgc.plan", QGC_PLAN))
    text = plan_text(m)
    again = parse_plan(text, "again.plan")
    assert same_items(again.mission_items(), m.mission_items())
    assert same_items(again.fence_items(), m.fence_items()) and again.fence == m.fence
    assert again.rally_points == m.rally_points and again.home == m.home
    assert (again.cruise_speed_m_s, again.hover_speed_m_s) == (15.0, 5.0)
    assert plan_text(again) == text
    doc = json.loads(text)
    jump = doc["mission"]["items"][5]
    assert jump["command"] == 177 and jump["params"][0] == 3  # back to the target's doJumpId
    assert [i["doJumpId"] for i in doc["mission"]["items"]] == list(range(1, 8))
    assert doc["mission"]["items"][0]["params"][3] is None  # NaN → null


def test_waypoints_round_trip_item_by_item_and_text_is_stable():
    m = square_mission(DEFAULT_HOME, side_m=40.0, alt_m=15.0, speed_m_s=3.0)
    m.jump(2, 3)
    m.loiter_time(*m.offset(10, 10), 12.5, seconds=0.1)
    text = waypoints_text(m)
    again = parse_waypoints(text, "again.waypoints")
    assert same_items(again.mission_items(), m.mission_items()) and again.home == m.home
    assert waypoints_text(again) == text
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t") == ["0", "1", "0", "16", "0", "0", "0", "0", "47.397742", "8.545594", "488.0", "1"]
    jump = lines[1 + 8].split("\t")  # item 7 is on file line seq 8
    assert jump[3] == "177" and jump[4] == "3" and jump[5] == "3"  # target seq 2 is file line seq 3
    loiter = lines[-1].split("\t")
    assert loiter[4] == "0.1" and f32(0.1) == again.items[-1].param1  # shortest decimal of the float32


def test_plan_and_waypoints_convert_into_each_other(tmp_path):
    plan = load_plan(write(tmp_path, "qgc.plan", QGC_PLAN))
    save_mission(plan, tmp_path / "qgc.waypoints", drop_fence_and_rally=True)
    wpl = load_mission(tmp_path / "qgc.waypoints")
    assert same_items(wpl.mission_items(), plan.mission_items()) and wpl.home == plan.home
    assert not wpl.fence and wpl.rally_points == []
    save_mission(wpl, tmp_path / "back.plan")
    back = load_mission(tmp_path / "back.plan")
    assert same_items(back.mission_items(), plan.mission_items()) and back.home == plan.home


def test_shipped_examples_are_the_same_square():
    plan, wpl = load_plan(EXAMPLES / "square.plan"), load_waypoints(EXAMPLES / "square.waypoints")
    assert same_items(plan.mission_items(), wpl.mission_items()) and plan.home == wpl.home == DEFAULT_HOME
    frame = LocalFrame(plan.home)
    corners = [frame.to_ned(i.lat_deg, i.lon_deg, plan.home.alt_m)[:2] for i in plan.items if i.command == 16]
    assert np.allclose(corners, [[50, 0], [50, 50], [0, 50], [0, 0]], atol=0.02)
    assert {i.z for i in plan.items if i.command == 16} == {20.0}
    nofly = load_mission(EXAMPLES / "square_nofly.plan")
    assert same_items(nofly.mission_items(), plan.mission_items())
    exclusion = [c for c in nofly.fence.circles if not c.inclusion]
    ne = frame.to_ned(exclusion[0].lat_deg, exclusion[0].lon_deg, plan.home.alt_m)
    assert len(exclusion) == 1 and np.hypot(ne[0] - 50, ne[1] - 50) < exclusion[0].radius_m  # the corner is inside


def test_fence_items_rebuild_the_fence():
    fence = Fence((FencePolygon(((47.1, 8.1), (47.2, 8.1), (47.2, 8.2)), True),
                   FencePolygon(((47.15, 8.15), (47.16, 8.15), (47.16, 8.16), (47.15, 8.16)), False)),
                  (FenceCircle(47.3, 8.3, 120.0, True),), Point(47.11, 8.12, 30.0))
    items = fence.to_items()
    assert [i.param1 for i in items] == [3, 3, 3, 4, 4, 4, 4, 120.0, 0.0] and [i.seq for i in items] == list(range(9))
    assert items[-1].command == M.MAV_CMD_NAV_FENCE_RETURN_POINT and items[-1].z == 30.0
    assert Fence.from_items(items) == fence
    broken = items[:2] + items[3:]  # a triangle missing a vertex
    with pytest.raises(UserError, match=r"fence item 0: polygon of 3 vertices, but only 2"):
        Fence.from_items(broken, "vehicle")


def test_mission_from_downloaded_items_matches():
    m = load_plan_text(QGC_PLAN)
    again = Mission.from_items(m.mission_items(), m.fence_items(), m.rally_items(), m.home)
    assert same_items(again.mission_items(), m.mission_items()) and same_items(again.fence_items(), m.fence_items())
    assert same_items(again.rally_items(), m.rally_items())


def load_plan_text(text: str, source: str = "t.plan") -> Mission:
    return parse_plan(text, source)


# --- .waypoints conventions -------------------------------------------------------------------------------------------
def test_waypoints_home_line_and_jump_offset():
    text = ("QGC WPL 110\n"
            "# written by hand\n"
            "0\t1\t0\t16\t0\t0\t0\t0\t-35.363262\t149.165237\t584.09\t1\n"
            "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n"
            "\n"
            "2 0 3 16 0 0 0 0 -35.3632 149.1652 10 1\n"  # spaces, as hand-edited files have them
            "3\t0\t3\t177\t2\t1\t0\t0\t0\t0\t0\t1\n"
            "4\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1\n")
    m = parse_waypoints(text, "ardupilot.waypoints")
    assert m.home == GeoPoint(-35.363262, 149.165237, 584.09)
    assert [i.command for i in m.items] == [22, 16, 177, 20]
    takeoff = m.items[0]
    assert (takeoff.x, takeoff.y, takeoff.z) == (0, 0, 10.0)  # ArduPilot's "take off here"
    assert m.items[2].param1 == 1.0  # file line seq 2 is our item 1


def test_waypoints_without_home_line_and_placeholder_home():
    no_home = ("QGC WPL 110\n0\t1\t5\t22\t0\t0\t0\t0\t47.3978101\t8.5455380\t15\t1\n"
               "1\t0\t5\t16\t0\t0\t0\t0\t47.3977992\t8.5454669\t15\t1\n2\t0\t5\t20\t0\t0\t0\t0\t0\t0\t0\t1\n")
    m = parse_waypoints(no_home, "mavsdk.waypoints")
    assert m.home is None and [i.command for i in m.items] == [22, 16, 20] and m.items[0].frame == 5
    placeholder = "QGC WPL 110\n0\t1\t0\t0\t0\t0\t0\t0\t0\t0\t0\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.4\t8.5\t10\t1\n"
    m = parse_waypoints(placeholder, "mp.waypoints")
    assert m.home is None and len(m.items) == 1 and m.items[0].x == 474000000
    old = "QGC WPL 120\n0\t1\t3\t16\t0\t0\t0\t0\t47.4\t8.5\t10\t1\n1\t0\t2\t177\t0\t1\t0\t0\t0\t0\t0\t1\n"
    m = parse_waypoints(old, "old.txt")
    assert m.home is None and len(m.items) == 2 and m.items[1].param1 == 0.0
    text = waypoints_text(Mission(items=m.items))
    assert text.splitlines()[1].split("\t")[8:11] == ["0", "0", "0"]  # no home: Mission Planner's placeholder
    assert parse_waypoints(text, "x").home is None


# --- the builder ------------------------------------------------------------------------------------------------------
def test_builder_square_and_items():
    m = square_mission(DEFAULT_HOME, side_m=60.0, alt_m=25.0, speed_m_s=4.0, acceptance_m=1.5)
    items = m.mission_items()
    assert [i.command for i in items] == [22, 178, 16, 16, 16, 16, 21]
    assert all(i.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT for i in items if i.command != 178)
    assert items[1].frame == M.MAV_FRAME_MISSION and (items[1].param1, items[1].param2) == (1.0, 4.0)
    frame = LocalFrame(DEFAULT_HOME)
    ned = [frame.to_ned(i.lat_deg, i.lon_deg, DEFAULT_HOME.alt_m) for i in items if i.command == 16]
    assert np.allclose(np.array(ned)[:, :2], [[60, 0], [60, 60], [0, 60], [0, 0]], atol=0.02)
    assert all(i.param2 == 1.5 and i.z == 25.0 for i in items if i.command == 16)
    assert items[-1].z == 0.0 and (items[-1].x, items[-1].y) == (e7(DEFAULT_HOME.lat_deg), e7(DEFAULT_HOME.lon_deg))


def test_builder_needs_home_and_checks_jumps():
    with pytest.raises(UserError, match="takeoff without a position needs the mission's home"):
        Mission().takeoff(10.0)
    m = Mission(home=DEFAULT_HOME)
    m.takeoff(10.0)
    m.jump(5, 1)
    with pytest.raises(UserError, match=r"mission item 1: DO_JUMP to mission item 5: no such item"):
        m.validate()
    with pytest.raises(UserError, match=r"needs the planned home"):
        plan_text(Mission(items=[MissionItem(20, M.MAV_FRAME_MISSION)]))
    m = square_mission(DEFAULT_HOME)
    m.add_fence_circle(47.4, 8.5, 100.0)
    with pytest.raises(UserError, match=r"holds no geofence or rally points \(this mission has 1 fence and 0 rally"):
        waypoints_text(m)


# --- errors -----------------------------------------------------------------------------------------------------------
def _plan_with(mutate) -> str:
    doc = json.loads(QGC_PLAN)
    mutate(doc)
    return json.dumps(doc, indent=4)


def _item(i, **changes):
    def mutate(doc):
        doc["mission"]["items"][i].update(changes)
    return mutate


def _param(i, k, value):
    def mutate(doc):
        doc["mission"]["items"][i]["params"][k] = value
    return mutate


def _set(path, value):
    def mutate(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        if value is ...:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return mutate


PLAN_ERRORS = [
    (_set(["fileType"], "Mission"), 'fileType: expected "Plan", got "Mission"'),
    (_set(["fileType"], ...), 'fileType: missing (expected "Plan")'),
    (_set(["version"], 2), "version: 2 is not supported (expected 1)"),
    (_set(["mission"], ...), "mission: missing (expected an object)"),
    (_set(["mission", "version"], 1), "mission.version: 1 is not supported (expected 2)"),
    (_set(["mission", "plannedHomePosition"], ...), "mission.plannedHomePosition: missing"),
    (_set(["mission", "plannedHomePosition"], [47.4, 8.5]), "mission.plannedHomePosition: expected [latitude, "
                                                             "longitude, altitude]"),
    (_set(["mission", "items"], ...), "mission.items: missing (expected a list)"),
    (_set(["mission", "hoverSpeed"], -3), "mission.hoverSpeed: must be ≥ 0 m/s, got -3"),
    (_item(3, command=31000), "mission item 3: command 31000 is not supported (supported: NAV_WAYPOINT, NAV_TAKEOFF, "
                              "NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, "
                              "DO_JUMP)"),
    (_item(2, type="ComplexItem", complexItemType="survey"), 'mission item 2: ComplexItem "survey" is not supported'),
    (_item(2, type="Waypoint"), 'mission item 2: unknown item type "Waypoint"'),
    (_item(2, command=None), "mission item 2: command: expected an integer, got null"),
    (_item(2, autoContinue=1), "mission item 2: autoContinue: expected true or false, got 1"),
    (_item(2, params=[0, 0, 0, 0, 47.4, 8.5]), "mission item 2: params: expected 7 values"),
    (_param(2, 1, "2"), 'mission item 2: params[1]: expected a number or null, got "2"'),
    (_param(2, 4, 95.0), "mission item 2: latitude 95 outside [-90, 90]"),
    (_param(3, 5, -190.5), "mission item 3: longitude -190.5 outside [-180, 180]"),
    (_param(3, 6, 25000), "mission item 3: altitude 25000 m outside [-1000, 20000]"),
    (_param(2, 4, None), "mission item 2: NAV_WAYPOINT needs a latitude, longitude and altitude (got null/NaN)"),
    (_param(2, 0, -1), "mission item 2: param1 (hold time) must be within [0, 86400] s, got -1"),
    (_param(2, 0, 1e39), "mission item 2: param1 1e+39 is not a finite float32"),
    (_param(1, 0, 7), "mission item 1: param1 (speed type) must be one of 0 airspeed, 1 ground speed"),
    (_param(1, 1, 80), "mission item 1: param2 (speed) must be within [0.1, 50] m/s"),
    (_item(2, frame=10), "mission item 2: frame 10 (GLOBAL_TERRAIN_ALT) is not supported for NAV_WAYPOINT (supported: "
                         "0 (GLOBAL), 5 (GLOBAL_INT), 3 (GLOBAL_RELATIVE_ALT), 6 (GLOBAL_RELATIVE_ALT_INT))"),
    (_item(2, frame=2), "mission item 2: frame 2 (MISSION) is not supported for NAV_WAYPOINT"),
    (_item(2, params=[0, 0, 0, None, 0, 0, 20]), "mission item 2: latitude and longitude are both 0: no position"),
    (_param(5, 0, 9), "mission item 5: DO_JUMP to doJumpId 9: no mission item has it"),
    (_param(5, 0, 6), "mission item 5: DO_JUMP to itself (mission item 5)"),
    (_param(5, 1, 1.5), "mission item 5: param2 (repeat count) must be an integer within [-1, 65535]"),
    (_item(4, doJumpId=3), "mission item 4: doJumpId 3 is already used by mission item 2"),
    (_set(["geoFence", "version"], 1), "geoFence.version: 1 is not supported (expected 2; version 1 is the old"),
    (_set(["geoFence", "polygons", 0, "polygon"], [[47.4, 8.5], [47.5, 8.5]]),
     "geoFence.polygons[0].polygon: needs at least 3 vertices, got 2"),
    (_set(["geoFence", "polygons", 0, "polygon", 2], [91, 8.5]),
     "geoFence.polygons[0].polygon[2]: latitude 91 outside [-90, 90]"),
    (_set(["geoFence", "polygons", 0, "inclusion"], ...), "geoFence.polygons[0].inclusion: missing"),
    (_set(["geoFence", "circles", 0, "circle", "radius"], -5), "geoFence.circles[0].circle.radius: must be > 0 m, "
                                                               "got -5"),
    (_set(["geoFence", "circles", 0, "homeCentered"], True), "geoFence.circles[0]: home-centred fence circles"),
    (_set(["rallyPoints", "version"], 1), "rallyPoints.version: 1 is not supported"),
    (_set(["rallyPoints", "points", 0], [47.4, 8.5]),
     "rallyPoints.points[0]: expected [latitude, longitude, altitude]"),
    (_set(["rallyPoints", "points", 0, 2], 30000), "rallyPoints.points[0]: altitude 30000 m outside [-1000, 20000]"),
]


@pytest.mark.parametrize("mutate,problem", PLAN_ERRORS, ids=[p for _, p in PLAN_ERRORS])
def test_bad_plan_refused_naming_file_item_problem(tmp_path, mutate, problem):
    path = write(tmp_path, "square.plan", _plan_with(mutate))
    with pytest.raises(UserError) as info:
        load_mission(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {problem}"), message


def test_plan_not_json_and_not_an_object(tmp_path):
    with pytest.raises(UserError, match=r"x\.plan: not valid JSON: Expecting ',' delimiter: line 1 column 21"):
        load_plan(write(tmp_path, "x.plan", '{"fileType": "Plan" "version": 1}'))
    with pytest.raises(UserError, match=r"x\.plan: expected a JSON object, got a list"):
        load_plan(write(tmp_path, "x.plan", "[1, 2]"))
    with pytest.raises(UserError, match=r"x\.plan: mission item 0: expected a JSON object, got a string"):
        parse_plan(_plan_with(_set(["mission", "items", 0], "takeoff")), "x.plan")
    infinite = QGC_PLAN.replace('"radius": 25.5', '"radius": Infinity')
    with pytest.raises(UserError, match=r"geoFence.circles\[0\].circle.radius: expected a finite number, got Infinity"):
        parse_plan(infinite, "x.plan")


def _wpl(*rows: str, header: str = "QGC WPL 110") -> str:
    home = "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1"
    return "\n".join((header, home) + rows) + "\n"


TAKEOFF = "1\t0\t3\t22\t0\t0\t0\tnan\t47.397742\t8.545594\t20\t1"
WAYPOINT = "2\t0\t3\t16\t0\t0\t0\tnan\t47.398\t8.546\t20\t1"

WPL_ERRORS = [
    ("", 'line 1: expected the header "QGC WPL 110", got an empty file'),
    ("QGC WPL 100\n", "line 1: expected the header \"QGC WPL 110\", got 'QGC WPL 100'"),
    ("{\"fileType\": \"Plan\"}", "line 1: expected the header \"QGC WPL 110\""),
    (_wpl(TAKEOFF, "2\t0\t3\t16\t0\t0\t0\t0\t47.398\t8.546\t20"),
     "line 4 (mission item 1): expected 12 fields (seq current frame command param1 param2 param3 param4 lat lon alt "
     "autocontinue), got 11"),
    (_wpl(TAKEOFF, "2\t0\tthree\t16\t0\t0\t0\t0\t47.398\t8.546\t20\t1"),
     "line 4 (mission item 1): frame: expected an integer, got 'three'"),
    (_wpl(TAKEOFF, "2\t0\t3\t16\t0\tfar\t0\t0\t47.398\t8.546\t20\t1"),
     "line 4 (mission item 1): param2: expected a number, got 'far'"),
    (_wpl(TAKEOFF, "2\t0\t3\t16\t0\t0\t0\t0\t47.398\t8.546\tinf\t1"),
     "line 4 (mission item 1): alt: must be finite or nan, got 'inf'"),
    (_wpl(TAKEOFF, WAYPOINT.replace("2\t", "3\t", 1)),
     "line 4 (mission item 1): seq 3, expected 2 (lines must be numbered 0, 1, 2, ... in order)"),
    (_wpl(TAKEOFF, WAYPOINT, "3\t0\t3\t31000\t0\t0\t0\t0\t47.398\t8.546\t20\t1"),
     "line 5 (mission item 2): command 31000 is not supported (supported: NAV_WAYPOINT"),
    (_wpl(TAKEOFF, WAYPOINT.replace("47.398", "95")), "line 4 (mission item 1): latitude 95 outside [-90, 90]"),
    (_wpl(TAKEOFF, WAYPOINT.replace("\t20\t1", "\t-2000\t1")),
     "line 4 (mission item 1): altitude -2000 m outside [-1000, 20000]"),
    (_wpl(TAKEOFF, WAYPOINT, "3\t0\t2\t177\t0\t1\t0\t0\t0\t0\t0\t1"),
     "line 5 (mission item 2): DO_JUMP to seq 0: no such mission item (seq 0 is home)"),
    (_wpl(TAKEOFF, WAYPOINT, "3\t0\t2\t177\t7\t1\t0\t0\t0\t0\t0\t1"),
     "line 5 (mission item 2): DO_JUMP to seq 7: no such mission item"),
    (_wpl(TAKEOFF, WAYPOINT, "3\t0\t2\t177\t3\t1\t0\t0\t0\t0\t0\t1"),
     "line 5 (mission item 2): DO_JUMP to itself (mission item 2)"),
    (_wpl(TAKEOFF, WAYPOINT.replace("\t0\t3\t16", "\t2\t3\t16")),
     "line 4 (mission item 1): current and autocontinue must be 0 or 1, got 2 and 1"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t47.397742\t8.545594\t0\t1\n" + TAKEOFF + "\n",
     "line 2 (home): frame 3 (GLOBAL_RELATIVE_ALT): the home line must give its altitude above MSL (frame 0, GLOBAL)"),
    (_wpl(TAKEOFF.replace("\t3\t22", "\t10\t22")),
     "line 3 (mission item 0): frame 10 (GLOBAL_TERRAIN_ALT) is not supported for NAV_TAKEOFF"),
]


@pytest.mark.parametrize("text,problem", WPL_ERRORS, ids=[p for _, p in WPL_ERRORS])
def test_bad_waypoints_refused_naming_file_line_item_problem(tmp_path, text, problem):
    path = write(tmp_path, "square.waypoints", text)
    with pytest.raises(UserError) as info:
        load_mission(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {problem}"), message


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(UserError, match=re.escape(f"{tmp_path / 'none.plan'}: file not found")):
        load_mission(tmp_path / "none.plan")
    with pytest.raises(UserError, match="is a directory"):
        load_mission(tmp_path)
    (tmp_path / "x.bin").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(UserError, match="not a text file"):
        load_mission(tmp_path / "x.bin")
    with pytest.raises(UserError, match=r"x\.kml: not a mission file"):
        load_mission(write(tmp_path, "x.kml", "<kml/>"))
    with pytest.raises(UserError, match=r"unknown mission file type"):
        save_mission(square_mission(DEFAULT_HOME), tmp_path / "x.kml")
