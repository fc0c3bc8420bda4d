"""`QGC WPL 110` `.waypoints` files (MAVProxy, Mission Planner) read into a `Mission` and written back.

Line 0 is home when it is a NAV_WAYPOINT (ArduPilot's convention); DO_JUMP param1 counts file lines, so it is our
seq + 1 when the file has a home line. The format holds no geofence or rally points. Every problem raises a one-line
UserError naming the file, the line, the item and what is wrong.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, NoReturn

from quadsitl.errors import UserError
from quadsitl.geodesy import GeoPoint
from quadsitl.mission_items import DO_JUMP, GLOBAL, GLOBAL_FRAMES, GLOBAL_INT, NAV_WAYPOINT, frame_label, item_problem
from tools.mission_files.encoding import make_item, params7, read_text, short
from tools.mission_files.model import Mission, place_problem

WPL_HEADER = "QGC WPL 110"
WPL_HEADER_NO_HOME = "QGC WPL 120"  # old QGroundControl files: no home line
WPL_FIELDS = "seq current frame command param1 param2 param3 param4 lat lon alt autocontinue"


def load_waypoints(path: str | Path) -> Mission:
    """Read a `QGC WPL 110` file (MAVProxy, Mission Planner); UserError naming the file, the line and the problem."""
    return parse_waypoints(read_text(path), str(path))


def parse_waypoints(text: str, source: str = "waypoints") -> Mission:
    lines = text.lstrip("\ufeff").splitlines()
    header = lines[0].strip() if lines else ""
    if header not in (WPL_HEADER, WPL_HEADER_NO_HOME):
        got = repr(header) if lines else "an empty file"
        raise UserError(f'{source}: line 1: expected the header "{WPL_HEADER}", got {got}')
    rows = []  # (line number, fields)
    for number, line in enumerate(lines[1:], start=2):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        rows.append((number, stripped.split()))
    has_home = bool(rows) and header == WPL_HEADER and rows[0][1][3:4] in (["16"], ["0"])
    mission = Mission(source=source)
    offset = 1 if has_home else 0

    parsed = []
    for position, (number, fields) in enumerate(rows):
        label = "home" if has_home and position == 0 else f"mission item {position - offset}"
        where = f"{source}: line {number} ({label})"

        def fail(problem: str, where: str = where) -> NoReturn:
            raise UserError(f"{where}: {problem}")

        if len(fields) != 12:
            fail(f"expected 12 fields ({WPL_FIELDS}), got {len(fields)}")
        seq, current, frame, command = (_wpl_int(f, n, fail) for f, n in zip(fields[:4], WPL_FIELDS.split()))
        autocontinue = _wpl_int(fields[11], "autocontinue", fail)
        values = [_wpl_float(f, n, fail) for f, n in zip(fields[4:11], WPL_FIELDS.split()[4:11])]
        if seq != position:
            fail(f"seq {seq}, expected {position} (lines must be numbered 0, 1, 2, ... in order)")
        if current not in (0, 1) or autocontinue not in (0, 1):
            fail(f"current and autocontinue must be 0 or 1, got {current} and {autocontinue}")
        parsed.append((where, fail, frame, command, values, autocontinue))

    if has_home:
        where, fail, frame, _, values, _ = parsed.pop(0)
        if frame not in (GLOBAL, GLOBAL_INT):
            fail(f"frame {frame_label(frame)}: the home line must give its altitude above MSL (frame 0, GLOBAL)")
        lat, lon, alt = values[4:7]
        if lat != 0 or lon != 0:  # Mission Planner writes 0, 0 when it does not know home
            problem = place_problem(lat, lon, alt)
            if problem:
                fail(problem)
            mission.home = GeoPoint(lat, lon, alt)
    count = len(parsed)
    for index, (where, fail, frame, command, values, autocontinue) in enumerate(parsed):
        if command == DO_JUMP:  # param1 counts file lines (home is line seq 0); ours counts items
            target = values[0]
            if not (math.isfinite(target) and target.is_integer() and offset <= target < count + offset):
                home_note = " (seq 0 is home)" if has_home and target == 0 else ""
                fail(f"DO_JUMP to seq {target:g}: no such mission item{home_note}")
            values[0] = target - offset
        item = make_item(command, frame, values, autocontinue, fail)
        problem = item_problem(item, index, count)
        if problem:
            fail(problem.text)
        mission.items.append(item.with_seq(index))
    return mission.validate()


def _wpl_int(text: str, name: str, fail: Callable[[str], NoReturn]) -> int:
    try:
        return int(text)
    except ValueError:
        fail(f"{name}: expected an integer, got {text!r}")


def _wpl_float(text: str, name: str, fail: Callable[[str], NoReturn]) -> float:
    try:
        value = float(text)
    except ValueError:
        fail(f"{name}: expected a number, got {text!r}")
    if math.isinf(value):
        fail(f"{name}: must be finite or nan, got {text!r}")
    return value


def waypoints_text(mission: Mission, drop_fence_and_rally: bool = False) -> str:
    """The mission as a `QGC WPL 110` file: line 0 home (frame GLOBAL, altitude above MSL; 0, 0, 0 if unknown)."""
    mission.validate()
    if (mission.fence or mission.rally_points) and not drop_fence_and_rally:
        raise UserError(f"{mission.source}: a QGC WPL 110 file holds no geofence or rally points "
                        f"(this mission has {len(mission.fence_items())} fence and {len(mission.rally_points)} rally "
                        f"items); write a .plan file instead")
    home = mission.home
    home_fields = (repr(home.lat_deg), repr(home.lon_deg), repr(home.alt_m)) if home else ("0", "0", "0")
    rows = ["\t".join(("0", "1", str(GLOBAL), str(NAV_WAYPOINT), "0", "0", "0", "0", *home_fields, "1"))]
    for i, item in enumerate(mission.items):
        params = params7(item)
        if item.command == DO_JUMP:
            params[0] += 1  # → the target's line seq
        if item.frame in GLOBAL_FRAMES:
            coords = (f"{item.x / 1e7:.7f}", f"{item.y / 1e7:.7f}")
        else:
            coords = (str(item.x), str(item.y))
        rows.append("\t".join((str(i + 1), "0", str(item.frame), str(item.command),
                               *(_wpl_number(v) for v in params[:4]), *coords, _wpl_number(params[6]),
                               str(item.autocontinue))))
    return WPL_HEADER + "\n" + "\n".join(rows) + "\n"


def _wpl_number(value: float) -> str:
    if math.isnan(value):
        return "nan"
    return str(short(value))


def save_waypoints(mission: Mission, path: str | Path, drop_fence_and_rally: bool = False) -> None:
    Path(path).write_text(waypoints_text(mission, drop_fence_and_rally), encoding="utf-8")

