"""The flight envelope a ground command may ask for, defined once: the edge checks of every commanded position, speed,
rate and attitude (autopilot/gcs) and the commander's own checks read these numbers.

A value beyond them is not a target any real flight has (3e38 m, 1e-45 m/s): it is refused with a reason that names
the field, never flown, clamped or packed into telemetry.
"""

from __future__ import annotations

import math

MAX_ALTITUDE_M = 10_000.0  # |altitude| AMSL, and |height| above home or the local origin
MAX_DISTANCE_M = 100_000.0  # horizontal distance from home (or the local origin before there is a home)
MIN_SPEED_M_S = 0.1  # a commanded cruise speed below this would never arrive
MAX_SPEED_M_S = 100.0  # |velocity| component or cruise speed
MAX_ACCELERATION_M_S2 = 50.0  # |acceleration| component (≈ 5 g)
MAX_RATE_RAD_S = 20.0  # |body rate| or |yaw rate|
MAX_ANGLE_RAD = 4 * math.pi  # |yaw| setpoint (radians; a few turns either way is still a heading)
MAX_ANGLE_DEG = 360.0  # |yaw| given in degrees (DO_REPOSITION param4)


class FieldError(ValueError):
    """A decoded field the vehicle cannot act on: `field` names it (e.g. "param7", "vx"), str() says why."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field} {reason}")
        self.field = field


def finite(field: str, value: float) -> float:
    """value if it is a finite number, else FieldError."""
    if not math.isfinite(value):
        raise FieldError(field, f"is {value}: expected a finite number")
    return value


def within(field: str, value: float, limit: float, unit: str) -> float:
    """value if |value| ≤ limit; NaN passes (MAVLink's "unchanged" or "not commanded"), inf never does."""
    if math.isnan(value):
        return value
    if not math.isfinite(value) or abs(value) > limit:
        raise FieldError(field, f"{value:g} {unit} outside ±{limit:g} {unit}")
    return value


def position_problem(ned, home_ned, fields: tuple[str, str, str] = ("x", "y", "z")) -> None:
    """FieldError if a local NED point (components NaN = not commanded) lies outside the envelope around home."""
    hn, he, hd = home_ned if home_ned is not None else (0.0, 0.0, 0.0)
    n, e, d = ned
    for name, value in zip(fields, ned):
        if math.isinf(value):
            raise FieldError(name, f"is {value}: expected a finite number")
    if not (math.isnan(n) or math.isnan(e)) and math.hypot(n - hn, e - he) > MAX_DISTANCE_M:
        raise FieldError(f"{fields[0]}/{fields[1]}", f"{math.hypot(n - hn, e - he):.3g} m from home, beyond "
                                                     f"{MAX_DISTANCE_M:g} m")
    for name, value, ref in ((fields[0], n, hn), (fields[1], e, he)):
        if not math.isnan(value) and abs(value - ref) > MAX_DISTANCE_M:
            raise FieldError(name, f"{value:g} m: beyond {MAX_DISTANCE_M:g} m from home")
    if not math.isnan(d) and abs(d - hd) > MAX_ALTITUDE_M:
        raise FieldError(fields[2], f"{-(d - hd):g} m above home: outside ±{MAX_ALTITUDE_M:g} m")


def speed_problem(field: str, speed: float) -> None:
    """FieldError unless MIN_SPEED_M_S ≤ speed ≤ MAX_SPEED_M_S (a cruise speed)."""
    if not (MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S):
        raise FieldError(field, f"{speed:g} m/s outside {MIN_SPEED_M_S:g}..{MAX_SPEED_M_S:g} m/s")
