"""The one mission-item check (quadsitl.mission_items.item_problem), used by the autopilot's upload and by the mission
files: any value in any field gets an answer that names the field and the MISSION_ACK code for it, never an
exception; the items a ground station makes pass."""

import itertools
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot import mission
from quadsitl.geodesy import DEFAULT_HOME
from quadsitl.mission_items import (FIELD_RESULTS, SUPPORTED_COMMANDS, ItemProblem, MissionItem, global_waypoint,
                                    item_problem)
from tools.mission_files import square_mission

M = mavlink
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 3e38, -3e38, 1e30, 1.4e-45, -1.4e-45, 0.0, -1.0, 1e6)
HOSTILE_INTS = (0, 1, -1, 2**31 - 1, -2**31, 2**31 - 1 - 1, 900_000_000)
FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_MISSION, M.MAV_FRAME_LOCAL_NED, 255)
WORDS = {"x": ("latitude", "x/y"), "y": ("longitude",), "z": ("altitude", "z "), "param1": ("param1", "DO_JUMP to"),
         "param2": ("param2",), "param3": ("param3",), "param4": ("param4",), "command": ("command",),
         "frame": ("frame",), "autocontinue": ("autocontinue",), "mission_type": ("mission_type",)}


def _valid(command: int) -> MissionItem:
    """An item of `command` that the check takes (in a mission of 3 items, as item 1)."""
    item = global_waypoint(47.397742, 8.545594, 20.0).with_seq(1)
    if command in (M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_JUMP, M.MAV_CMD_NAV_RETURN_TO_LAUNCH):
        item = MissionItem(command, M.MAV_FRAME_MISSION, seq=1)
    item = MissionItem(command, item.frame, item.x, item.y, item.z, param4=math.nan, seq=1)
    if command == M.MAV_CMD_DO_CHANGE_SPEED:
        item = MissionItem(command, M.MAV_FRAME_MISSION, param1=1.0, param2=5.0, param3=-1.0, seq=1)
    if command == M.MAV_CMD_DO_JUMP:
        item = MissionItem(command, M.MAV_FRAME_MISSION, param1=0.0, param2=2.0, seq=1)
    return item


def _replace(item: MissionItem, **fields) -> MissionItem:
    return MissionItem(**{**item.__dict__, **fields})


@pytest.mark.parametrize("command", SUPPORTED_COMMANDS)
def test_every_supported_command_has_a_valid_form(command):
    assert item_problem(_valid(command), 1, 3) is None
    assert mission.item_problem(_valid(command), 3) is None


@pytest.mark.parametrize("command", SUPPORTED_COMMANDS + (31000,))
def test_hostile_values_in_any_field_are_refused_naming_the_field_never_raised(command):
    base = _valid(command)
    cases = [("param1", v) for v in HOSTILE_FLOATS] + [("param2", v) for v in HOSTILE_FLOATS]
    cases += [(k, v) for k in ("param3", "param4", "z") for v in HOSTILE_FLOATS]
    cases += [(k, v) for k in ("x", "y") for v in HOSTILE_INTS]
    cases += [("frame", f) for f in FRAMES] + [("autocontinue", 7), ("mission_type", 1), ("command", 31000)]
    answers = 0
    for key, value in cases:
        item = _replace(base, **{key: value})
        problem = item_problem(item, 1, 3)
        ack = mission.item_problem(item, 3)
        assert (problem is None) == (ack is None)
        if problem is None:
            continue
        answers += 1
        assert isinstance(problem, ItemProblem) and "\n" not in problem.text
        assert any(word in problem.text for word in WORDS[problem.field]), (key, value, problem)
        assert ack == (FIELD_RESULTS.get(problem.field, M.MAV_MISSION_INVALID), f"item 1: {problem.text}")
        assert ack[0] in M.enums["MAV_MISSION_RESULT"]
    assert answers >= 10  # most of these are refused


def test_the_values_the_issue_found_are_refused_with_the_field():
    """DO_JUMP param1 NaN crashed the autopilot (int(nan)); an altitude of 3e38 m, a latitude beyond ±90° and a speed
    of 1.4e-45 m/s were taken."""
    jump = MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=math.nan, param2=1.0, seq=2)
    assert mission.item_problem(jump, 3) == (M.MAV_MISSION_INVALID_PARAM1,
                                             "item 2: param1 (DO_JUMP target) must be an item number, got nan")
    high = _replace(_valid(M.MAV_CMD_NAV_WAYPOINT), z=3e38)
    assert item_problem(high, 1, 3) == ItemProblem("z", "altitude 3e+38 m outside [-1000, 20000]")
    assert item_problem(high, 1, 3).result == M.MAV_MISSION_INVALID_PARAM7
    north = _replace(_valid(M.MAV_CMD_NAV_WAYPOINT), x=2**31 - 1)
    assert item_problem(north, 1, 3) == ItemProblem("x", "latitude 214.7483647 outside [-90, 90]")
    east = _replace(_valid(M.MAV_CMD_NAV_LOITER_TIME), y=-2**31)
    assert item_problem(east, 1, 3).result == M.MAV_MISSION_INVALID_PARAM6_Y
    crawl = _replace(_valid(M.MAV_CMD_DO_CHANGE_SPEED), param2=1.4e-45)
    assert item_problem(crawl, 1, 3).field == "param2" and "param2 (speed)" in item_problem(crawl, 1, 3).text
    for repeat in (math.nan, 1e30, 0.5, -2.0):
        assert item_problem(_replace(_valid(M.MAV_CMD_DO_JUMP), param2=repeat), 1, 3).field == "param2"
    assert item_problem(_replace(_valid(M.MAV_CMD_NAV_WAYPOINT), param1=1e30), 1, 3).field == "param1"  # hold 1e30 s


def test_jumps_must_land_on_another_item():
    jump = _valid(M.MAV_CMD_DO_JUMP)
    assert item_problem(_replace(jump, param1=1.0), 1, 3).text == "DO_JUMP to itself (mission item 1)"
    assert item_problem(_replace(jump, param1=3.0), 1, 3).text.startswith("DO_JUMP to mission item 3: no such item")
    assert item_problem(_replace(jump, param1=-1.0), 1, 3).result == M.MAV_MISSION_INVALID_PARAM1
    assert item_problem(_replace(jump, param1=2.0), 1, 3) is None


def test_a_built_mission_passes_item_by_item():
    items = square_mission(DEFAULT_HOME, speed_m_s=4.0, acceptance_m=1.5).mission_items()
    assert [item_problem(item, i, len(items)) for i, item in enumerate(items)] == [None] * len(items)
    takeoff_here = MissionItem(M.MAV_CMD_NAV_TAKEOFF, z=10.0)  # lat = lon = 0: where the vehicle is
    assert item_problem(takeoff_here, 0, 1) is None
    waypoint_nowhere = MissionItem(M.MAV_CMD_NAV_WAYPOINT, z=10.0)
    assert item_problem(waypoint_nowhere, 0, 1) == ItemProblem("x", "latitude and longitude are both 0: no position "
                                                                    "given")


def test_every_combination_of_two_hostile_floats_gets_an_answer():
    """Two bad fields at once: still one answer, naming one of them, never an exception."""
    for command, (a, b) in itertools.product(SUPPORTED_COMMANDS, itertools.product(HOSTILE_FLOATS, repeat=2)):
        item = _replace(_valid(command), param1=a, z=b)
        problem = item_problem(item, 1, 3)
        assert problem is None or problem.field in ("param1", "z"), (command, a, b, problem)
