"""What the two file formats share with the wire: float32 parameters and degE7 positions as MISSION_ITEM_INT carries
them, the seven numbers a ground station shows for an item, the shortest decimals that read back to the same float32,
and reading a file's text with a one-line error."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, NoReturn, Sequence

import numpy as np

from quadsitl.errors import UserError
from quadsitl.mission_items import GLOBAL_FRAMES, INT32_MAX, POSITION_COMMANDS, MissionItem, command_label, \
    position_problem

NAN = float("nan")


def f32(value: float) -> float:
    """The float32 that MISSION_ITEM_INT will carry (inf if it does not fit)."""
    with np.errstate(over="ignore"):
        return float(np.float32(value))


def deg_e7(deg: float) -> int:
    return int(round(deg * 1e7))


def short(value: float) -> float | int:
    """The shortest decimal that reads back as the same float32 (an int when whole, as QGroundControl writes it)."""
    text = str(np.float32(value))
    number = float(text)
    return int(number) if number.is_integer() and abs(number) < 2**53 else number


def params7(item: MissionItem) -> list[float]:
    """param1..4, x, y, z as a ground station shows them: x, y in degrees for global frames, raw for MISSION."""
    if item.frame in GLOBAL_FRAMES:
        x, y = item.x / 1e7, item.y / 1e7
    else:
        x, y = float(item.x), float(item.y)
    return [item.param1, item.param2, item.param3, item.param4, x, y, item.z]


def make_item(command: int, frame: int, p: Sequence[float], autocontinue: int,
              fail: Callable[[str], NoReturn]) -> MissionItem:
    """A MissionItem from a ground station's 7 params (x, y in degrees for global frames), checked as it is built."""
    names = ("param1", "param2", "param3", "param4")
    floats = []
    for name, v in zip(names, p[:4]):
        f = f32(v)
        if math.isinf(f):
            fail(f"{name} {v!r} is not a finite float32")
        floats.append(f)
    z = f32(p[6])
    if math.isinf(z):
        fail(f"altitude (param7) {p[6]!r} is not a finite float32")
    lat, lon = p[4], p[5]
    if frame in GLOBAL_FRAMES:
        if command in POSITION_COMMANDS and (math.isnan(lat) or math.isnan(lon) or math.isnan(z)):
            fail(f"{command_label(command)} needs a latitude, longitude and altitude (got null/NaN)")
        if math.isinf(lat) or math.isinf(lon):
            fail("latitude and longitude must be finite")
        problem = position_problem(0.0 if math.isnan(lat) else lat, 0.0 if math.isnan(lon) else lon)
        if problem:
            fail(problem.text)
        x = 0 if math.isnan(lat) else deg_e7(lat)
        y = 0 if math.isnan(lon) else deg_e7(lon)
    else:  # MISSION (or an unsupported frame, refused later): x, y are plain integers
        x, y = (int(round(v)) if math.isfinite(v) and abs(v) <= INT32_MAX else 0 for v in (lat, lon))
    return MissionItem(command, frame, x, y, z, *floats, autocontinue=autocontinue)


def read_text(path: str | Path) -> str:
    """A mission file's text; UserError in one line if it cannot be read."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a directory, not a mission file") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file (expected a .plan or .waypoints mission)") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror}") from None
