"""Scenarios: the small TOML file that says how to fly a mission test and how to judge it (docs/scenarios.md).

A scenario names the mission file, the airframe, the random seed, sensor noise, wind and gusts, the battery's state
of charge at start, faults to inject (motor failure, GPS loss, battery sag, GCS link loss), the sim-time limit, the
expected outcome, and the checks with their limits. It is read once into frozen dataclasses; any problem raises a
one-line UserError naming the file, the key and what is wrong. Times are simulation seconds from the start of the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.failsafe import Failsafe
from autopilot.params import ParamError, Params
from quadsitl.errors import UserError
from quadsitl.geodesy import GeoPoint
from quadsitl.toml_table import Table, read_toml
from sitl.airframe import Airframe, load_airframe
from sitl.wind import Gust

OUTCOMES = ("pass", "failsafe", "fail", "crash")
# The failsafes the autopilot raises, by the names it reports them; a scenario may expect one.
FAILSAFES = tuple(kind.value for kind in Failsafe)
# The checks a run is judged by, in report order.
CHECK_NAMES = ("waypoints", "cross_track", "altitude", "landing", "battery", "failsafe", "tilt", "time")
FAULT_KINDS = ("motor_failure", "gps_loss", "battery_sag", "gcs_link_loss")

DEFAULT_TIME_LIMIT_S = 600.0
MAX_TIME_LIMIT_S = 7 * 86400.0
MAX_WIND_M_S = 50.0


@dataclass(frozen=True)
class Sensors:
    """Sensor noise: every noise density of the airframe's sensors is multiplied by noise_scale (0 = noise-free)."""

    noise_scale: float = 1.0

    @property
    def noise(self) -> bool:
        return self.noise_scale > 0


@dataclass(frozen=True)
class Wind:
    """Mean wind (NED, m/s, the direction it blows towards), Dryden turbulence (W20, m/s; 0 = off) and gusts."""

    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_w20_m_s: float = 0.0
    gusts: tuple[Gust, ...] = ()


@dataclass(frozen=True)
class MotorFailure:
    """From at_s on, motor `motor` (1-based, PX4 numbering) gives `efficiency` (0..1) of its thrust and torque."""

    at_s: float
    motor: int
    efficiency: float = 0.0
    kind: str = "motor_failure"

    @property
    def rotor_index(self) -> int:
        """0-based index into the airframe's rotors."""
        return self.motor - 1


@dataclass(frozen=True)
class GpsLoss:
    """No GPS fix from at_s for duration_s."""

    at_s: float
    duration_s: float
    kind: str = "gps_loss"


@dataclass(frozen=True)
class BatterySag:
    """At at_s the pack ages at once: internal resistance grows by extra_resistance_ohm, and capacity_loss (fraction)
    of its capacity is gone."""

    at_s: float
    extra_resistance_ohm: float = 0.0
    capacity_loss: float = 0.0
    kind: str = "battery_sag"


@dataclass(frozen=True)
class GcsLinkLoss:
    """The ground link carries nothing either way from at_s for duration_s."""

    at_s: float
    duration_s: float
    kind: str = "gcs_link_loss"


Fault = MotorFailure | GpsLoss | BatterySag | GcsLinkLoss


@dataclass(frozen=True)
class Expectation:
    """How the run should end: pass; a named failsafe; named checks failing; or a crash (ground impact)."""

    outcome: str = "pass"
    failsafe: str | None = None  # outcome "failsafe": which one must trigger
    failed_checks: tuple[str, ...] = ()  # outcome "fail": which checks must fail


@dataclass(frozen=True)
class Checks:
    """Limits a run is judged by; None turns a check off."""

    waypoints: bool = True  # every waypoint reached within its acceptance radius (param2, or NAV_ACC_RAD)
    max_cross_track_m: float | None = 5.0  # horizontal distance from the planned leg between waypoints
    max_altitude_error_m: float | None = 3.0  # from the planned altitude, once a leg's altitude is reached
    landing_distance_m: float | None = 3.0  # touchdown from the planned landing point (NAV_LAND, or home after RTL)
    min_battery_remaining: float | None = 0.15  # fraction left at the end (the autopilot's BAT_LOW_THR)
    failsafe: bool = True  # no failsafe, or exactly the expected one
    max_tilt_deg: float | None = 40.0  # largest roll/pitch tilt in flight
    max_total_time_s: float | None = None  # from start to landed; None: only the scenario's time limit

    def enabled(self) -> tuple[str, ...]:
        values = {"waypoints": self.waypoints, "cross_track": self.max_cross_track_m,
                  "altitude": self.max_altitude_error_m, "landing": self.landing_distance_m,
                  "battery": self.min_battery_remaining, "failsafe": self.failsafe, "tilt": self.max_tilt_deg,
                  "time": self.max_total_time_s}
        return tuple(name for name in CHECK_NAMES if values[name] not in (None, False))


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path | None  # the scenario file (None: built in code)
    text: str = ""  # the file's text, for the run folder and the log
    description: str = ""
    mission_path: Path | None = None  # resolved against the scenario's folder
    airframe: str = "default"  # shipped name, or a path to an airframe TOML
    seed: int = 0
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    home: GeoPoint | None = None  # None: the mission's planned home, else PX4's default
    sensors: Sensors = field(default_factory=Sensors)
    wind: Wind = field(default_factory=Wind)
    initial_soc: float | None = None  # battery state of charge at start, 0..1; None: the airframe's
    faults: tuple[Fault, ...] = ()
    expect: Expectation = field(default_factory=Expectation)
    checks: Checks = field(default_factory=Checks)
    params: tuple[tuple[str, float], ...] = ()  # autopilot parameters set before the flight, e.g. NAV_DLL_ACT

    @property
    def param_values(self) -> dict[str, float]:
        return dict(self.params)


def default_scenario(mission_path: str | Path | None = None) -> Scenario:
    """The scenario `mission run FILE` uses without a scenario file: every default."""
    path = Path(mission_path) if mission_path is not None else None
    return Scenario(name=path.stem if path else "mission", path=None, mission_path=path)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; UserError with file, key and problem on any defect."""
    path = Path(path)
    data, text = read_toml(path)
    return parse_scenario(data, path, text)


def parse_scenario(data: dict, path: Path, text: str = "") -> Scenario:
    file = str(path)
    root = Table(data, "", file)
    meta = root.table("scenario", required=False) or Table({}, "scenario", file)
    name = meta.string("name", path.stem)
    description = meta.string("description", "")
    mission_path = _mission_path(meta, path)
    airframe_name, airframe = _airframe(meta, path)
    seed = meta.integer("seed", 0, min=0, max=2**63 - 1)
    time_limit = meta.number("time_limit_s", DEFAULT_TIME_LIMIT_S, positive=True, max=MAX_TIME_LIMIT_S, unit="s")
    home = _home(meta)
    meta.done()

    sensors = _sensors(root.table("sensors", required=False))
    wind = _wind(root.table("wind", required=False))
    battery = root.table("battery", required=False)
    initial_soc = None
    if battery is not None:
        if battery.has("initial_soc") and airframe.battery is None:
            raise battery.fail("initial_soc", f"airframe {airframe.name!r} has no battery model")
        initial_soc = battery.number("initial_soc", None, min=0, max=1)
        battery.done()
    faults = tuple(_fault(t, airframe, time_limit) for t in root.tables("faults", required=False))
    checks = _checks(root.table("checks", required=False), time_limit)
    expect = _expect(root.table("expect", required=False), checks)
    params = _params(root.table("params", required=False))
    root.done()
    return Scenario(name=name, path=path, text=text, description=description, mission_path=mission_path,
                    airframe=airframe_name, seed=seed, time_limit_s=time_limit, home=home, sensors=sensors, wind=wind,
                    initial_soc=initial_soc, faults=faults, expect=expect, checks=checks, params=params)


def _mission_path(meta: Table, scenario_path: Path) -> Path | None:
    value = meta.raw("mission", None, "a path to a .plan or .waypoints file")
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise meta.fail("mission", f"expected a path to a .plan or .waypoints file, got {value!r}")
    mission = (scenario_path.parent / value).resolve()
    if not mission.is_file():
        raise meta.fail("mission", f"file {value!r} not found (looked for {mission})")
    return mission


def _airframe(meta: Table, scenario_path: Path) -> tuple[str, Airframe]:
    """A shipped airframe name, or a path to an airframe TOML (relative to the scenario's folder)."""
    value = meta.string("airframe", "default")
    is_path = value.endswith(".toml") or "/" in value
    name = str(scenario_path.parent / value) if is_path and not Path(value).is_absolute() else value
    try:
        return name, load_airframe(name)
    except UserError as exc:
        raise meta.fail("airframe", str(exc)) from None


def _home(meta: Table) -> GeoPoint | None:
    if not meta.has("home"):
        meta.raw("home", None)
        return None
    lat, lon, alt = meta.vector("home", 3)
    if not -90 <= lat <= 90:
        raise meta.fail("home", f"latitude {lat:g} outside [-90, 90]")
    if not -180 <= lon <= 180:
        raise meta.fail("home", f"longitude {lon:g} outside [-180, 180]")
    if not -500 <= alt <= 10000:
        raise meta.fail("home", f"altitude {alt:g} m outside [-500, 10000]")
    return GeoPoint(lat, lon, alt)


def _sensors(t: Table | None) -> Sensors:
    if t is None:
        return Sensors()
    if t.has("noise") and t.has("noise_scale"):
        raise t.fail("noise_scale", "give either noise (true/false) or noise_scale, not both")
    if t.has("noise"):
        scale = 1.0 if t.boolean("noise") else 0.0
    else:
        scale = t.number("noise_scale", 1.0, min=0, max=100)
    t.done()
    return Sensors(scale)


def _wind(t: Table | None) -> Wind:
    if t is None:
        return Wind()
    mean = t.vector("mean_ned_m_s", 3, [0.0, 0.0, 0.0])
    if math.hypot(*mean) > MAX_WIND_M_S:
        raise t.fail("mean_ned_m_s", f"wind of {math.hypot(*mean):.1f} m/s is beyond {MAX_WIND_M_S:g} m/s")
    w20 = t.number("turbulence_w20_m_s", 0.0, min=0, max=MAX_WIND_M_S, unit="m/s")
    gusts = []
    for g in t.tables("gusts", required=False):
        start = g.number("start_s", min=0, unit="s")
        duration = g.number("duration_s", positive=True, unit="s")
        velocity = g.vector("velocity_ned_m_s", 3)
        if math.hypot(*velocity) > MAX_WIND_M_S:
            raise g.fail("velocity_ned_m_s", f"gust of {math.hypot(*velocity):.1f} m/s is beyond {MAX_WIND_M_S:g} m/s")
        ramp = g.number("ramp_s", 0.5, min=0, unit="s")
        if 2 * ramp > duration:
            raise g.fail("ramp_s", f"ramps of {ramp:g} s up and down do not fit a gust of duration_s = {duration:g}")
        g.done()
        gusts.append(Gust(start, duration, velocity, ramp))
    t.done()
    return Wind(mean, w20, tuple(gusts))


def _fault(t: Table, airframe: Airframe, time_limit: float) -> Fault:
    kind = t.string("kind", choices=FAULT_KINDS)
    at = t.number("at_s", min=0, unit="s")
    if at >= time_limit:
        raise t.fail("at_s", f"{at:g} s is not before scenario.time_limit_s = {time_limit:g} s: it would never happen")
    fault: Fault
    if kind == "motor_failure":
        motor = t.integer("motor", min=1, max=airframe.rotor_count)
        efficiency = t.number("efficiency", 0.0, min=0, max=1)
        if efficiency == 1:
            raise t.fail("efficiency", "1 is a healthy motor; use 0 (dead) up to just below 1")
        fault = MotorFailure(at, motor, efficiency)
    elif kind in ("gps_loss", "gcs_link_loss"):
        duration = t.number("duration_s", positive=True, unit="s")
        fault = GpsLoss(at, duration) if kind == "gps_loss" else GcsLinkLoss(at, duration)
    else:
        if airframe.battery is None:
            raise t.fail("kind", f"battery_sag needs a battery, and airframe {airframe.name!r} has no battery model")
        resistance = t.number("extra_resistance_ohm", 0.0, min=0, max=10, unit="Ω")
        loss = t.number("capacity_loss", 0.0, min=0, max=1)
        if loss == 1:
            raise t.fail("capacity_loss", "1 would leave no capacity at all; use less than 1")
        if resistance == 0 and loss == 0:
            raise t.fail("extra_resistance_ohm", "battery_sag needs extra_resistance_ohm > 0 or capacity_loss > 0")
        fault = BatterySag(at, resistance, loss)
    t.done()
    return fault


def _params(t: Table | None) -> tuple[tuple[str, float], ...]:
    """Autopilot parameters by their MAVLink names, checked against the autopilot's registry (autopilot/params.py)."""
    if t is None:
        return ()
    registry = Params()
    values = []
    for name in t.data:
        value = t.raw(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise t.fail(name, f"expected a number, got {type(value).__name__} {value!r}")
        try:
            values.append((name, registry.set(name, value)))
        except ParamError as exc:
            raise t.fail(name, str(exc).removeprefix(f"{name}: ")) from None
    return tuple(values)


def _checks(t: Table | None, time_limit: float) -> Checks:
    d = Checks()
    if t is None:
        return d
    checks = Checks(
        waypoints=t.boolean("waypoints", d.waypoints),
        max_cross_track_m=t.number_or_off("max_cross_track_m", d.max_cross_track_m, positive=True, unit="m"),
        max_altitude_error_m=t.number_or_off("max_altitude_error_m", d.max_altitude_error_m, positive=True, unit="m"),
        landing_distance_m=t.number_or_off("landing_distance_m", d.landing_distance_m, positive=True, unit="m"),
        min_battery_remaining=t.number_or_off("min_battery_remaining", d.min_battery_remaining, min=0, max=1),
        failsafe=t.boolean("failsafe", d.failsafe),
        max_tilt_deg=t.number_or_off("max_tilt_deg", d.max_tilt_deg, positive=True, max=180, unit="degrees"),
        max_total_time_s=t.number_or_off("max_total_time_s", d.max_total_time_s, positive=True, unit="s"),
    )
    if checks.max_total_time_s is not None and checks.max_total_time_s > time_limit:
        raise t.fail("max_total_time_s", f"{checks.max_total_time_s:g} s is beyond scenario.time_limit_s = "
                                         f"{time_limit:g} s: the run stops first")
    t.done()
    return checks


def _expect(t: Table | None, checks: Checks) -> Expectation:
    if t is None:
        return Expectation()
    outcome = t.string("outcome", "pass", choices=OUTCOMES)
    failsafe = t.string("failsafe", None, choices=FAILSAFES) if t.has("failsafe") else t.raw("failsafe", None)
    failed = t.strings("failed_checks", (), choices=CHECK_NAMES) if t.has("failed_checks") else ()
    if outcome == "failsafe":
        if failsafe is None:
            raise t.fail("failsafe", f"missing: outcome = \"failsafe\" needs the failsafe's name "
                                     f"({', '.join(FAILSAFES)})")
        if not checks.failsafe:
            raise t.fail("outcome", "\"failsafe\" is judged by the failsafe check, which [checks] turns off")
    elif failsafe is not None:
        raise t.fail("failsafe", f"only goes with outcome = \"failsafe\" (outcome is {outcome!r})")
    if outcome == "fail":
        if not failed:
            raise t.fail("failed_checks", f"missing: outcome = \"fail\" needs the checks that must fail "
                                          f"({', '.join(CHECK_NAMES)})")
        off = [name for name in failed if name not in checks.enabled()]
        if off:
            raise t.fail("failed_checks", f"{off[0]!r} is turned off in [checks], so it cannot fail")
    elif failed:
        raise t.fail("failed_checks", f"only goes with outcome = \"fail\" (outcome is {outcome!r})")
    t.done()
    return Expectation(outcome, failsafe, tuple(failed))
