"""ArduCopter's parameter names and units on the wire, mapped onto the registry's (autopilot/params.py) by one table.

Each ArduCopter name is either a view of one registry parameter (its ArduPilot unit converted from the registry's
unit, or its values mapped one to one for the action enums), or one the flight code has no counterpart of, kept here
(FENCE_ENABLE, ARMING_CHECK, SRn_* stream rates, ...) and saved next to the parameter file. Registry parameters that
no ArduCopter name covers are listed under their own names, so nothing the flight code has is out of reach. Values go
as C casts to float (ArduPilot's encoding, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), not bytewise.

A table entry whose registry name does not exist (the registry changed) is left out, never an error.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.params import BY_NAME, DEFINITIONS, INT, ParamError

M = mavlink

# the factor from a registry unit to an ArduPilot unit (registry value × factor = ArduPilot value)
UNIT_FACTORS = {("m", "cm"): 100.0, ("m/s", "cm/s"): 100.0, ("m/s²", "cm/s/s"): 100.0, ("s", "ms"): 1000.0,
                ("rad", "cdeg"): math.degrees(1.0) * 100.0, ("deg", "cdeg"): 100.0, ("°", "cdeg"): 100.0,
                ("s", "s"): 1.0, ("", ""): 1.0, ("m", "m"): 1.0}
SAME = "as the registry"  # the value as it is, whatever the registry's unit (the gains: by name only)
# actions: the registry's 0 warn, 1 hold, 2 return, 3 land  ↔  ArduCopter's numbers (ArduPilot → registry)
FENCE_ACTION = {0: 0, 1: 2, 2: 3, 3: 2, 4: 1, 5: 2}  # report, RTL/land, land, SmartRTL/RTL, brake, SmartRTL/land
BATT_FS_ACTION = {0: 0, 1: 3, 2: 2, 3: 2, 4: 3}  # none, land, RTL, SmartRTL/RTL, SmartRTL/land
FS_GCS_ENABLE = {0: 0, 1: 2, 2: 2, 3: 2, 4: 3, 5: 3}  # off, RTL, RTL/continue, SmartRTL/RTL, SmartRTL/land, land

# ArduCopter name → (registry name, ArduPilot unit) or (registry name, {ArduPilot value: registry value})
MAPPED: dict[str, tuple[str, object]] = {
    "SYSID_THISMAV": ("MAV_SYS_ID", ""),
    "RTL_ALT": ("RTL_RETURN_ALT", "cm"),
    "RTL_LOIT_TIME": ("RTL_LAND_DELAY", "ms"),
    "PILOT_TKOFF_ALT": ("MIS_TAKEOFF_ALT", "cm"),
    "WPNAV_SPEED": ("MPC_XY_CRUISE", "cm/s"),
    "WPNAV_SPEED_UP": ("MPC_Z_VEL_MAX_UP", "cm/s"),
    "WPNAV_SPEED_DN": ("MPC_Z_VEL_MAX_DN", "cm/s"),
    "WPNAV_RADIUS": ("NAV_ACC_RAD", "cm"),
    "WPNAV_ACCEL": ("MPC_ACC_HOR", "cm/s/s"),
    "LOIT_SPEED": ("MPC_XY_MAN_VEL", "cm/s"),
    "LAND_SPEED": ("MPC_LAND_SPEED", "cm/s"),
    "ANGLE_MAX": ("MPC_TILTMAX_AIR", "cdeg"),
    "MOT_THST_HOVER": ("MPC_THR_HOVER", ""),
    "MOT_SPIN_ARM": ("MOT_IDLE", ""),
    "DISARM_DELAY": ("COM_DISARM_LAND", "s"),
    "FENCE_ACTION": ("GF_ACTION", FENCE_ACTION),
    "BATT_FS_LOW_ACT": ("COM_LOW_BAT_ACT", BATT_FS_ACTION),
    "FS_GCS_ENABLE": ("NAV_DLL_ACT", FS_GCS_ENABLE),
    "FS_GCS_TIMEOUT": ("COM_DL_LOSS_T", "s"),
    # the gains by name, values as the registry has them (PX4's rate and angle gains: the same role as ArduCopter's,
    # in units near theirs, tuned for this vehicle)
    "ATC_RAT_RLL_P": ("MC_ROLLRATE_P", SAME), "ATC_RAT_RLL_I": ("MC_ROLLRATE_I", SAME),
    "ATC_RAT_RLL_D": ("MC_ROLLRATE_D", SAME), "ATC_RAT_PIT_P": ("MC_PITCHRATE_P", SAME),
    "ATC_RAT_PIT_I": ("MC_PITCHRATE_I", SAME), "ATC_RAT_PIT_D": ("MC_PITCHRATE_D", SAME),
    "ATC_RAT_YAW_P": ("MC_YAWRATE_P", SAME), "ATC_RAT_YAW_I": ("MC_YAWRATE_I", SAME),
    "ATC_RAT_YAW_D": ("MC_YAWRATE_D", SAME), "ATC_ANG_RLL_P": ("MC_ROLL_P", SAME),
    "ATC_ANG_PIT_P": ("MC_PITCH_P", SAME), "ATC_ANG_YAW_P": ("MC_YAW_P", SAME),
}

# ArduCopter parameters the flight code has no counterpart of: (default, minimum, maximum, integer)
OWN = {
    "FRAME_CLASS": (1, 1, 1, True),  # quad
    "FRAME_TYPE": (1, 1, 1, True),  # X
    "ARMING_CHECK": (1, 0, 2 ** 20, True),  # 0: arm without the pre-arm checks
    "FENCE_ENABLE": (0, 0, 1, True),
    "FENCE_TYPE": (7, 0, 15, True),  # 1 max altitude, 2 circle, 4 polygon
    "FENCE_RADIUS": (300.0, 30.0, 10000.0, False),  # m, circle around home
    "FENCE_ALT_MAX": (100.0, 10.0, 1000.0, False),  # m above home
}
# SRn_*: stream rates (Hz) of link n, per ArduPilot stream group (ArduCopter/GCS_Mavlink.cpp); those of our
# messages in each group (the rest, e.g. EXTENDED_SYS_STATE, ATTITUDE_QUATERNION, ALTITUDE, keep their own rates)
STREAM_GROUPS = OrderedDict([
    ("RAW_SENS", (M.MAV_DATA_STREAM_RAW_SENSORS, ())),
    ("EXT_STAT", (M.MAV_DATA_STREAM_EXTENDED_STATUS, ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT",
                                                      "NAV_CONTROLLER_OUTPUT"))),
    ("RC_CHAN", (M.MAV_DATA_STREAM_RC_CHANNELS, ("SERVO_OUTPUT_RAW",))),
    ("RAW_CTRL", (M.MAV_DATA_STREAM_RAW_CONTROLLER, ())),
    ("POSITION", (M.MAV_DATA_STREAM_POSITION, ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"))),
    ("EXTRA1", (M.MAV_DATA_STREAM_EXTRA1, ("ATTITUDE",))),
    ("EXTRA2", (M.MAV_DATA_STREAM_EXTRA2, ("VFR_HUD",))),
    ("EXTRA3", (M.MAV_DATA_STREAM_EXTRA3, ("SYSTEM_TIME", "BATTERY_STATUS", "EKF_STATUS_REPORT"))),
])


@dataclass(frozen=True)
class WireParam:
    name: str
    is_int: bool


def _factor(registry_unit: str, ap_unit: str) -> float | None:
    return 1.0 if ap_unit == SAME else UNIT_FACTORS.get((registry_unit, ap_unit))


def mapped_table() -> dict[str, tuple[str, object]]:
    """MAPPED without the entries whose registry parameter or unit conversion is not there (the registry changed)."""
    out = {}
    for name, (ours, how) in MAPPED.items():
        d = BY_NAME.get(ours)
        if d is None or (isinstance(how, str) and _factor(d.unit, how) is None):
            continue
        out[name] = (ours, how)
    return out


class ArduPilotParams:
    """The parameter view an ArduCopter ground station sees: names, values, the ones kept here, and saving."""

    def __init__(self, params, n_links: int, path: Path | None):
        self.params = params
        self.mapped = mapped_table()
        covered = {ours for ours, _ in self.mapped.values()}
        self.own: dict[str, float] = {name: float(v[0]) for name, v in OWN.items()}
        for n in range(n_links):
            for group in STREAM_GROUPS:
                self.own[f"SR{n}_{group}"] = -1.0  # −1 until set: each message at its default rate
        self.path = path
        self._load()
        self.names = list(self.mapped) + list(self.own) + [d.name for d in DEFINITIONS if d.name not in covered]
        self.index = {name: i for i, name in enumerate(self.names)}
        self.listeners = []  # told (name, value) after an own parameter changed

    def is_int(self, name: str) -> bool:
        if name in self.own:
            return OWN[name][3] if name in OWN else True  # SRn_* are integers (Hz)
        ours, how = self.mapped.get(name, (name, None))
        return isinstance(how, dict) or BY_NAME[ours].kind == INT

    def get(self, name: str) -> float:
        if name in self.own:
            return self.own[name]
        ours, how = self.mapped.get(name, (name, None))
        value = self.params[ours]
        if isinstance(how, dict):
            back = {v: k for k, v in reversed(list(how.items()))}  # the first ArduPilot value of each of ours
            return float(back.get(int(value), 0))
        if how is None:
            return value
        return value * _factor(BY_NAME[ours].unit, how)

    def set(self, name: str, value: float) -> str | None:
        """Set by ArduPilot name; the registry name changed (to save), or None for an own one. ParamError if refused."""
        if not math.isfinite(value):
            raise ParamError(f"{name}: {value} is not finite")
        if name in self.own:
            lo, hi = (OWN[name][1], OWN[name][2]) if name in OWN else (-1, 500)
            if self.is_int(name) and value != int(value):
                raise ParamError(f"{name}: {value:g} is not an integer")
            if not lo <= value <= hi:
                raise ParamError(f"{name}: {value:g} outside {lo:g}..{hi:g}")
            self.own[name] = float(value)
            self._save()
            for listener in self.listeners:
                listener(name, float(value))
            return None
        ours, how = self.mapped.get(name, (name, None))
        if isinstance(how, dict):
            if int(value) != value or int(value) not in how:
                raise ParamError(f"{name}: {value:g}: expected one of {', '.join(map(str, sorted(how)))}")
            self.params.set(ours, how[int(value)])
        elif how is None:
            self.params.set(ours, value)
        else:
            d = BY_NAME[ours]
            factor = _factor(d.unit, how)
            scaled = value / factor
            if d.kind == INT:
                scaled = round(scaled)
            try:
                self.params.set(ours, scaled)
            except ParamError:
                raise ParamError(f"{name}: {value:g} outside {d.minimum * factor:g}..{d.maximum * factor:g} {how}"
                                 .rstrip()) from None
        return ours

    # --- the own ones, kept next to the parameter file ----------------------------------------------------------
    def _load(self) -> None:
        if self.path is None or not self.path.exists():
            return
        try:
            data = json.loads(self.path.read_text())
            for name, value in data.items():
                if name in self.own and isinstance(value, (int, float)):
                    self.own[name] = float(value)
        except (OSError, ValueError, AttributeError) as exc:
            from autopilot.param_store import warn

            warn(f"{self.path}: ArduPilot parameters ignored ({exc})")

    def _save(self) -> None:
        if self.path is None:
            return
        changed = {k: v for k, v in self.own.items() if k not in OWN or v != OWN[k][0]}
        changed = {k: v for k, v in changed.items() if not (k.startswith("SR") and v == -1.0)}
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text(json.dumps(changed, indent=1, sort_keys=True))
            tmp.replace(self.path)
        except OSError as exc:
            from autopilot.param_store import warn

            warn(f"parameter file {self.path}: cannot save ({exc.strerror})")
