"""The vehicle as the autopilot knows it: a parameter file (QGroundControl's .params format) and what it describes.

A line of the file is `sysid compid NAME value type`, tab separated (type: MAV_PARAM_TYPE, 6 int32, 9 float), as
QGroundControl saves and loads them; lines starting with # are comments, and `# Airframe: NAME` names the vehicle (for
the logs). Unknown names, refused values and unreadable files are errors (UserError, one line), never a warning: a
vehicle flown with half its parameters is worse than one that does not start.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from autopilot.params import ParamError, Params
from quadsitl.errors import UserError

NAME_PREFIX = "# Airframe:"
PARAM_TYPE_INT32, PARAM_TYPE_REAL32 = 6, 9


@dataclass(frozen=True)
class Rotor:
    position_m: tuple[float, float, float]  # FRD, from CA_ROTORn_PX/PY
    spin: int  # +1 counter-clockwise seen from above (CA_ROTORn_KM > 0), −1 clockwise


@dataclass(frozen=True)
class Battery:
    cells: int  # BAT1_N_CELLS


@dataclass(frozen=True)
class Propulsion:
    max_speed_rad_s: float = 0.0  # not known to the autopilot (0: unknown, for the log's metadata)


@dataclass(frozen=True)
class Vehicle:
    """What the logs and the ground link name and show of the vehicle, all from parameters."""

    name: str
    path: str  # the parameter file ("" without one)
    text: str  # its text, for the log's metadata
    rotors: tuple[Rotor, ...]
    battery: Battery
    propulsion: Propulsion = Propulsion()

    @property
    def rotor_count(self) -> int:
        return len(self.rotors)


def read_params_file(path: Path) -> tuple[str, str, list[tuple[str, float]]]:
    """(vehicle name, text, [(NAME, value), ...]) of a .params file; UserError naming the file and line."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"--params {path}: cannot read it ({getattr(exc, 'strerror', None) or exc})") from None
    name, values = path.stem, []
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped.startswith(NAME_PREFIX):
            name = stripped[len(NAME_PREFIX):].strip() or name
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split("\t") if "\t" in stripped else stripped.split()
        if len(fields) != 5:
            raise UserError(f"--params {path}:{number}: expected 'sysid compid NAME value type' (tab separated), "
                            f"got {stripped!r}")
        try:
            value = float(fields[3])
        except ValueError:
            raise UserError(f"--params {path}:{number}: {fields[2]}: value {fields[3]!r} is not a number") from None
        values.append((fields[2], value))
    return name, text, values


def load_params_file(params: Params, path: Path) -> tuple[str, str]:
    """Set every value of the file in `params`; returns (vehicle name, file text). UserError on any bad line."""
    name, text, values = read_params_file(path)
    for param, value in values:
        try:
            params.set(param, value)
        except ParamError as exc:
            raise UserError(f"--params {path}: {exc}") from None
    return name, text


def vehicle_from_params(params: Params, name: str = "default", path: str = "", text: str = "") -> Vehicle:
    """The vehicle the parameters describe (rotor count fixed from here on: CA_ROTOR_COUNT applies at a reboot)."""
    rotors = []
    for i in range(int(params["CA_ROTOR_COUNT"])):
        km = params[f"CA_ROTOR{i}_KM"]
        rotors.append(Rotor((params[f"CA_ROTOR{i}_PX"], params[f"CA_ROTOR{i}_PY"], 0.0), 1 if km >= 0 else -1))
    return Vehicle(name, path, text, tuple(rotors), Battery(int(params["BAT1_N_CELLS"])))
