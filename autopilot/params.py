"""Every tunable of the autopilot, as MAVLink parameters: one registry, typed, ranged and documented.

Names follow PX4 where PX4 has the same idea (ground tools look some of them up by name: MIS_TAKEOFF_ALT,
RTL_RETURN_ALT, MPC_XY_CRUISE, ...). Units are SI. These are all the autopilot knows of its vehicle: the rotor geometry
(CA_ROTORn_*), the hover thrust, the thrust curve and gains on PX4's scale (the rate loops output a normalized torque),
which `tools/vehicle_params.py` derives from a plant airframe into a parameter file (`quadsitl autopilot --params`).
`docs/parameters.md` is generated from this table (`python -m autopilot.params --markdown`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

FLOAT, INT = "float", "int"
MAX_ROTORS = 8
# The default airframe's rotors (sitl/airframes/default.toml, PX4's quad X order): x, y (m, FRD) and the moment ratio
# KM (N·m of drag torque per N of thrust, + for a rotor spinning counter-clockwise seen from above)
DEFAULT_ROTORS = ((0.176777, 0.176777, 0.0164507), (-0.176777, -0.176777, 0.0164507),
                  (0.176777, -0.176777, -0.0164507), (-0.176777, 0.176777, -0.0164507))


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    kind: str = FLOAT
    group: str = ""


def _group(group: str, *defs: tuple) -> list[ParamDef]:
    out = []
    for d in defs:
        name, default, lo, hi, unit, text, *kind = d
        out.append(ParamDef(name, default, lo, hi, unit, text, kind[0] if kind else FLOAT, group))
    return out


def _rotor_geometry(defaults) -> list[tuple]:
    """CA_ROTORn_PX, _PY, _KM for every rotor slot (PX4's control allocation names; unused slots 0)."""
    out = []
    for i in range(MAX_ROTORS):
        x, y, km = defaults[i] if i < len(defaults) else (0.0, 0.0, 0.0)
        out += [(f"CA_ROTOR{i}_PX", x, -10.0, 10.0, "m", f"rotor {i} position, forward of the centre of gravity"),
                (f"CA_ROTOR{i}_PY", y, -10.0, 10.0, "m", f"rotor {i} position, right of the centre of gravity"),
                (f"CA_ROTOR{i}_KM", km, -10.0, 10.0, "m", f"rotor {i} moment ratio: drag torque ÷ thrust, + for "
                                                         "counter-clockwise spin seen from above")]
    return out


DEFINITIONS: list[ParamDef] = [
    *_group("System",
            ("SYS_AUTOSTART", 4001, 0, 9999999, "", "airframe id reported to ground stations (4001 = quad X)", INT),
            ("MAV_SYS_ID", 1, 1, 254, "", "MAVLink system id (set by the instance; read-only in practice)", INT),
            ("MAV_TYPE", 2, 0, 100, "", "MAVLink vehicle type (2 = quadrotor)", INT),
            ("SYS_HITL", 0, 0, 2, "", "hardware-in-the-loop flag as PX4 reports it (0 here: SITL)", INT)),
    *_group("Rate control",
            # PX4's scale: the output is a normalized torque (−1..1) that the mixer turns into rotor thrusts
            # (mixer.py); the defaults are what `tools/vehicle_params.py` derives for the default airframe
            ("MC_ROLLRATE_P", 0.0753372, 0.0, 5.0, "1/(rad/s)",
             "roll rate P: normalized torque per rad/s of rate error (PX4's default 0.15)"),
            ("MC_ROLLRATE_I", 0.0334832, 0.0, 5.0, "1/rad", "roll rate I: normalized torque per rad of error integral"),
            ("MC_ROLLRATE_D", 0.00167416, 0.0, 1.0, "1/(rad/s²)", "roll rate D (on the measured rate's derivative)"),
            ("MC_ROLLRATE_K", 1.0, 0.01, 5.0, "", "roll rate controller gain: multiplies P, I and D"),
            ("MC_PITCHRATE_P", 0.0753372, 0.0, 5.0, "1/(rad/s)", "pitch rate P"),
            ("MC_PITCHRATE_I", 0.0334832, 0.0, 5.0, "1/rad", "pitch rate I"),
            ("MC_PITCHRATE_D", 0.00167416, 0.0, 1.0, "1/(rad/s²)", "pitch rate D (on the measured rate's derivative)"),
            ("MC_PITCHRATE_K", 1.0, 0.01, 5.0, "", "pitch rate controller gain: multiplies P, I and D"),
            ("MC_YAWRATE_P", 0.482417, 0.0, 5.0, "1/(rad/s)", "yaw rate P"),
            ("MC_YAWRATE_I", 0.120604, 0.0, 5.0, "1/rad", "yaw rate I"),
            ("MC_YAWRATE_D", 0.0, 0.0, 1.0, "1/(rad/s²)", "yaw rate D"),
            ("MC_YAWRATE_K", 1.0, 0.01, 5.0, "", "yaw rate controller gain: multiplies P, I and D"),
            ("MC_RR_INT_LIM", 0.0251124, 0.0, 1.0, "", "limit of the roll rate integrator (normalized torque)"),
            ("MC_PR_INT_LIM", 0.0251124, 0.0, 1.0, "", "limit of the pitch rate integrator (normalized torque)"),
            ("MC_YR_INT_LIM", 0.361813, 0.0, 1.0, "", "limit of the yaw rate integrator (normalized torque)"),
            ("IMU_DGYRO_CUTOFF", 30.0, 1.0, 200.0, "Hz", "low-pass cut-off of the rate derivative (the D terms)"),
            ("MC_ROLLRATE_MAX", 3.5, 0.1, 30.0, "rad/s", "largest commanded roll rate"),
            ("MC_PITCHRATE_MAX", 3.5, 0.1, 30.0, "rad/s", "largest commanded pitch rate"),
            ("MC_YAWRATE_MAX", 2.0, 0.1, 30.0, "rad/s", "largest commanded yaw rate")),
    *_group("Attitude control",
            ("MC_ROLL_P", 6.0, 0.0, 50.0, "1/s", "roll angle P: rate per angle error"),
            ("MC_PITCH_P", 6.0, 0.0, 50.0, "1/s", "pitch angle P"),
            ("MC_YAW_P", 3.0, 0.0, 50.0, "1/s", "yaw angle P"),
            ("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "", "share of the yaw error corrected together with tilt"),
            ("MPC_TILTMAX_AIR", 0.61, 0.05, 1.4, "rad", "largest tilt in the position modes (35°)"),
            ("MPC_MAN_TILT_MAX", 0.61, 0.05, 1.4, "rad", "tilt at full stick in the stick modes")),
    *_group("Velocity control",
            ("MPC_XY_VEL_P_ACC", 1.8, 0.0, 20.0, "1/s", "horizontal velocity P: acceleration per speed error"),
            ("MPC_XY_VEL_I_ACC", 0.4, 0.0, 20.0, "1/s²", "horizontal velocity I"),
            ("MPC_XY_VEL_D_ACC", 0.2, 0.0, 5.0, "", "horizontal velocity D (on the measured velocity)"),
            ("MPC_Z_VEL_P_ACC", 4.0, 0.0, 20.0, "1/s", "vertical velocity P"),
            ("MPC_Z_VEL_I_ACC", 2.0, 0.0, 20.0, "1/s²", "vertical velocity I"),
            ("MPC_Z_VEL_D_ACC", 0.0, 0.0, 5.0, "", "vertical velocity D"),
            ("MPC_VEL_I_LIM", 4.0, 0.0, 20.0, "m/s²", "limit of each velocity integrator"),
            ("MPC_ACC_HOR_MAX", 5.0, 0.1, 20.0, "m/s²", "largest horizontal acceleration command"),
            ("MPC_ACC_HOR", 2.0, 0.1, 20.0, "m/s²", "deceleration planned when approaching a position target")),
    *_group("Position control",
            ("MPC_XY_P", 0.95, 0.0, 10.0, "1/s", "horizontal position P: speed per metre of error"),
            ("MPC_Z_P", 1.0, 0.0, 10.0, "1/s", "vertical position P"),
            ("MPC_XY_VEL_MAX", 12.0, 0.1, 30.0, "m/s", "largest horizontal speed"),
            ("MPC_XY_CRUISE", 5.0, 0.1, 30.0, "m/s", "horizontal speed of missions and goto"),
            ("MPC_Z_VEL_MAX_UP", 3.0, 0.1, 10.0, "m/s", "largest climb speed"),
            ("MPC_Z_VEL_MAX_DN", 1.5, 0.1, 10.0, "m/s", "largest descent speed"),
            ("MPC_TKO_SPEED", 1.5, 0.1, 5.0, "m/s", "climb speed of takeoff"),
            ("MPC_LAND_SPEED", 0.7, 0.1, 3.0, "m/s", "descent speed of the last metres of a landing"),
            ("MPC_LAND_ALT1", 5.0, 0.0, 50.0, "m", "below this height a landing slows to MPC_LAND_SPEED"),
            ("MPC_THR_HOVER", 0.264237, 0.05, 0.95, "", "hover thrust, collective 0..1 (the estimator refines it)"),
            ("MPC_THR_MIN", 0.08, 0.0, 0.5, "", "lowest collective thrust in flight"),
            ("MPC_THR_MAX", 0.95, 0.5, 1.0, "", "highest collective thrust"),
            ("MPC_USE_HTE", 1, 0, 1, "", "estimate hover thrust in flight", INT),
            ("MPC_XY_MAN_VEL", 5.0, 0.1, 20.0, "m/s", "horizontal speed at full stick (position mode)"),
            ("MPC_Z_MAN_VEL", 2.0, 0.1, 10.0, "m/s", "vertical speed at full stick (altitude/position modes)"),
            ("MPC_MAN_Y_MAX", 1.5, 0.1, 10.0, "rad/s", "yaw rate at full stick")),
    *_group("Mixer and motors",
            ("MOT_IDLE", 0.05, 0.0, 0.3, "", "motor command while armed on the ground and the lowest in flight"),
            ("THR_MDL_FAC", 0.836434, 0.0, 1.0, "", "thrust curve: thrust fraction t = (1−f)·u + f·u² of command u"),
            ("CA_ROTOR_COUNT", 4, 4, MAX_ROTORS, "", "number of rotors (applies at the next reboot)", INT),
            *_rotor_geometry(DEFAULT_ROTORS)),
    *_group("Battery",
            ("BAT1_N_CELLS", 4, 1, 16, "", "cells in series of the flight battery", INT)),
    *_group("Takeoff, missions, return",
            ("MIS_TAKEOFF_ALT", 2.5, 0.5, 500.0, "m", "takeoff height when a command gives none"),
            ("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m", "waypoint acceptance radius when an item gives none"),
            ("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "vertical acceptance of waypoints"),
            ("MIS_DIST_1WP", 900.0, 0.0, 10000.0, "m", "refuse missions whose first waypoint is farther"),
            ("RTL_RETURN_ALT", 30.0, 0.0, 500.0, "m", "height above home to return at"),
            ("RTL_DESCEND_ALT", 10.0, 0.0, 500.0, "m", "height to descend to over home before landing"),
            ("RTL_LAND_DELAY", 0.0, -1.0, 300.0, "s", "hover over home before landing (−1: stay)"),
            ("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "disarm this long after landing (−1: never)"),
            ("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, "s", "disarm when armed on the ground and idle this long")),
    *_group("Failsafes",
            ("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "GCS heartbeat loss time (wall clock)"),
            ("NAV_DLL_ACT", 0, 0, 3, "", "on GCS loss: 0 warn, 1 hold, 2 return, 3 land", INT),
            ("COM_OF_LOSS_T", 1.0, 0.1, 60.0, "s", "offboard setpoint loss time (wall clock)"),
            ("COM_OBL_RC_ACT", 1, 0, 3, "", "on offboard loss: 0 warn, 1 hold, 2 return, 3 land", INT),
            ("BAT_LOW_THR", 0.15, 0.05, 0.5, "", "low battery: remaining fraction"),
            ("BAT_CRIT_THR", 0.07, 0.01, 0.5, "", "critical battery: remaining fraction"),
            ("COM_LOW_BAT_ACT", 2, 0, 3, "", "on low battery: 0 warn, 1 hold, 2 return, 3 land (critical: land)", INT),
            ("COM_ARM_BAT_MIN", 0.2, 0.0, 1.0, "", "refuse to arm below this remaining fraction"),
            ("GF_ACTION", 2, 0, 3, "", "on geofence breach: 0 warn, 1 hold, 2 return, 3 land", INT),
            ("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "cylinder fence radius around home (0 = off)"),
            ("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "cylinder fence height above home (0 = off)"),
            ("COM_HIL_LOSS_T", 1.0, 0.1, 60.0, "s", "simulator link loss time (wall clock)")),
    *_group("Estimator",
            ("EST_TRUTH", 0, 0, 1, "", "use the simulator's ground truth instead of the sensors (debugging)", INT),
            ("EST_ATT_KP", 0.3, 0.0, 10.0, "1/s", "attitude correction from the accelerometer"),
            ("EST_ATT_KI", 0.02, 0.0, 1.0, "1/s²", "gyro bias learning from the accelerometer"),
            ("EST_MAG_KP", 0.3, 0.0, 10.0, "1/s", "heading correction from the magnetometer"),
            ("EST_XY_TAU", 1.5, 0.1, 30.0, "s", "horizontal position/velocity filter time constant (GPS)"),
            ("EST_Z_TAU", 2.0, 0.1, 30.0, "s", "vertical position/velocity filter time constant (baro)")),
]

BY_NAME = {d.name: d for d in DEFINITIONS}
assert len(BY_NAME) == len(DEFINITIONS) and all(len(d.name) <= 16 for d in DEFINITIONS)


class ParamError(ValueError):
    """A refused parameter value (the caller echoes the current value)."""


class Params:
    """The live values. Read with params['NAME'] (or attribute-style through `values`); set with set()."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self.values: dict[str, float] = {d.name: float(d.default) for d in DEFINITIONS}
        self._listeners: list[Callable[[str, float], None]] = []
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def names(self) -> list[str]:
        return [d.name for d in DEFINITIONS]

    def index(self, name: str) -> int:
        return _INDEX[name]

    def on_change(self, listener: Callable[[str, float], None]) -> None:
        self._listeners.append(listener)

    def forget_listeners(self) -> None:
        """Drop every listener (the autopilot's components are being rebuilt)."""
        self._listeners.clear()

    def set(self, name: str, value: float) -> float:
        """Set a value after checking it; returns the value stored; raises ParamError with the reason."""
        d = BY_NAME.get(name)
        if d is None:
            raise ParamError(f"unknown parameter {name!r}")
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: {value!r} is not a number") from None
        if not math.isfinite(value):
            raise ParamError(f"{name}: {value} is not finite")
        if d.kind == INT and value != int(value):
            raise ParamError(f"{name}: {value:g} is not an integer")
        if not d.minimum <= value <= d.maximum:
            raise ParamError(f"{name}: {value:g} outside {d.minimum:g}..{d.maximum:g} {d.unit}".rstrip())
        self.values[name] = value
        for listener in self._listeners:
            listener(name, value)
        return value


_INDEX = {d.name: i for i, d in enumerate(DEFINITIONS)}


def parse_overrides(items: list[str]) -> dict[str, float]:
    """--param NAME=VALUE items, each checked against the parameter registry (name known, value in range)."""
    from quadsitl.errors import UserError

    out, registry = {}, Params()
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise UserError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name] = registry.set(name, float(value))
        except ValueError as exc:
            detail = exc if isinstance(exc, ParamError) else "value must be a number"
            raise UserError(f"--param {item!r}: {detail}") from None
    return out


def markdown() -> str:
    lines = ["# Parameters", "", "Generated from `autopilot/params.py` (`python -m autopilot.params --markdown`).",
             "Every one is a MAVLink parameter (list/read/set, bytewise encoding); changes apply at once.", "",
             "The autopilot knows its vehicle only through these, as a PX4 does: rotor geometry (`CA_ROTORn_PX/PY/KM`,",
             "PX4's control-allocation names), hover thrust (`MPC_THR_HOVER`), thrust curve (`THR_MDL_FAC`), rate gains",
             "on PX4's normalized-torque scale (`MC_*RATE_*`: the mixer normalizes its allocation as PX4's",
             "ControlAllocationPseudoInverse does) and `BAT1_N_CELLS`. `quadsitl params derive AIRFRAME` writes them for a",
             "plant airframe as a QGroundControl `.params` file (`tools/vehicle_params.py`: the rate loops are designed in",
             "angular acceleration and divided by the vehicle's authority, so every airframe flies); `quadsitl up`, the",
             "Python API, mission runs and campaigns write one per instance into the run's folder and start the",
             "autopilot with `--params FILE`. Without one, the defaults below describe the default airframe.",
             "Order at start: defaults ← `--params` file ← values saved over MAVLink (`--param-file`) ←",
             "`--param`.", ""]
    group = None
    for d in DEFINITIONS:
        if d.group != group:
            group = d.group
            lines += ["", f"## {group}", "", "| name | default | range | unit | type | meaning |",
                      "|---|---|---|---|---|---|"]
        lines.append(f"| `{d.name}` | {d.default:g} | {d.minimum:g} … {d.maximum:g} | {d.unit} | {d.kind} | "
                     f"{d.description} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    if "--markdown" in sys.argv:
        print(markdown(), end="")
