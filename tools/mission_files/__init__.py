"""Mission files as users have them: QGroundControl `.plan` (JSON, plan.py) and `QGC WPL 110` `.waypoints` (MAVProxy,
Mission Planner; waypoints.py), read into a `Mission` (model.py) and written back; and a small Python builder for the
same `Mission`.

Conventions (docs/scenarios.md has the long form):
- An item keeps the frame its file gives (QGroundControl sends frame 3 in MISSION_ITEM_INT as it is, and so do we).
- Floats are stored as float32 and positions as degE7 integers, as MISSION_ITEM_INT carries them (encoding.py). Files
  are written with the shortest decimals that read back to the same float32, so a round trip changes nothing.
- Every item is held to the autopilot's own check (quadsitl.mission_items.item_problem): a file loads only if the
  vehicle would take its items.

Every problem in a file raises a one-line UserError naming the file, the item (its index, and the line for
`.waypoints`) and what is wrong.
"""

from __future__ import annotations

from pathlib import Path

from quadsitl.errors import UserError
from tools.mission_files.encoding import read_text
from tools.mission_files.model import Fence, FenceCircle, FencePolygon, Mission, Point, rally_items, square_mission
from tools.mission_files.plan import load_plan, parse_plan, plan_text, save_plan
from tools.mission_files.waypoints import (WPL_HEADER, load_waypoints, parse_waypoints, save_waypoints,
                                           waypoints_text)

__all__ = ["Fence", "FenceCircle", "FencePolygon", "Mission", "Point", "rally_items", "square_mission", "load_plan",
           "parse_plan", "plan_text", "save_plan", "load_waypoints", "parse_waypoints", "save_waypoints",
           "waypoints_text", "load_mission", "save_mission", "WAYPOINT_SUFFIXES"]

WAYPOINT_SUFFIXES = (".waypoints", ".mission", ".txt")


def load_mission(path: str | Path) -> Mission:
    """Read a .plan or a QGC WPL file, chosen by suffix (.plan; .waypoints/.mission/.txt) or, failing that, content."""
    path = Path(path)
    text = read_text(path)
    if path.suffix == ".plan":
        return parse_plan(text, str(path))
    if path.suffix in WAYPOINT_SUFFIXES or text.lstrip("\ufeff").startswith("QGC WPL"):
        return parse_waypoints(text, str(path))
    if text.lstrip().startswith("{"):
        return parse_plan(text, str(path))
    raise UserError(f"{path}: not a mission file (expected a QGroundControl .plan or a {WPL_HEADER} .waypoints file)")


def save_mission(mission: Mission, path: str | Path, drop_fence_and_rally: bool = False) -> None:
    """Write a .plan (by suffix) or a QGC WPL 110 file (.waypoints, .mission, .txt)."""
    path = Path(path)
    if path.suffix == ".plan":
        save_plan(mission, path)
    elif path.suffix in WAYPOINT_SUFFIXES:
        save_waypoints(mission, path, drop_fence_and_rally)
    else:
        raise UserError(f"{path}: unknown mission file type (use .plan or .waypoints)")
