"""Judge a flown mission: the checks of a scenario (docs/scenarios.md) measured on one flight's record.

Everything here is a pure function of a `FlightRecord`: the plant's ground truth (position, velocity, attitude at every
HIL frame) for what the vehicle did, and the autopilot's events over MAVLink (items reached, mission item changes,
modes, failsafes, battery) for what the autopilot decided, each stamped with simulation time. The same record always
gives the same report, so two lockstep flights with the same seed give identical reports.

Phases of a flight, from the truth: *liftoff* is the first time the vehicle is LIFTOFF_HEIGHT_M above where it
started; it has *landed* at the first time after liftoff from which it stays within GROUND_HEIGHT_M of the ground for
REST_WINDOW_S (the flight's end is landed + REST_WINDOW_S). A *crash* is a ground impact faster than CRASH_IMPACT_M_S,
or coming to rest tilted more than CRASH_TILT_DEG.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.mission_items import POSITION_COMMANDS, RELATIVE_FRAMES, MissionItem
from tools.scenario import Scenario
from quadsitl.rotations import quat_to_euler_deg

M = mavlink
LIFTOFF_HEIGHT_M = 1.0  # above the start: the vehicle is flying
GROUND_HEIGHT_M = 0.5  # within this of the start height: on the ground (a tipped-over vehicle's centre included)
REST_WINDOW_S = 3.0  # on the ground this long after flying: landed (or crashed), the flight is over
CRASH_IMPACT_M_S = 2.5  # downward speed near the ground beyond this is an impact, not a landing (MPC_LAND_SPEED 0.7)
CRASH_TILT_DEG = 60.0  # at rest tilted beyond this: on its side or upside down
# The autopilot accepts a waypoint when its *estimate* is within the radius; the truth may be off by the estimation
# error (GPS-grade, tens of centimetres), so the truth's closest approach may exceed the radius by this much.
WAYPOINT_TOLERANCE_M = 1.0
WAYPOINT_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM)


@dataclass
class FlightRecord:
    """What one flight left behind: truth arrays and stamped autopilot events (times in s of sim time)."""

    t: np.ndarray  # truth sample times
    ned: np.ndarray  # (n, 3) position, m NED from home
    vel: np.ndarray  # (n, 3) velocity, m/s NED
    att_t: np.ndarray  # attitude sample times
    quat: np.ndarray  # (m, 4) attitude quaternion w, x, y, z (body → NED)
    events: list  # tools.simulation.Event, in arrival order
    battery: list[tuple[float, float]]  # (t, remaining fraction) from BATTERY_STATUS
    armed_at_s: float | None  # when the vehicle armed
    cut_s: float  # the record is complete up to here

    @classmethod
    def from_simulation(cls, sim, armed_at_s, cut_s) -> "FlightRecord":
        truth = [s for s in sim.truth if s.t <= cut_s]
        att = [a for a in sim.attitude_truth if a[0] <= cut_s]
        return cls(t=np.array([s.t for s in truth]), ned=np.array([(s.n, s.e, s.d) for s in truth]).reshape(-1, 3),
                   vel=np.array([(s.vn, s.ve, s.vd) for s in truth]).reshape(-1, 3),
                   att_t=np.array([a[0] for a in att]), quat=np.array([a[1] for a in att]).reshape(-1, 4),
                   events=[e for e in sim.events if e.t <= cut_s and e.kind != "battery"],
                   battery=[(e.t, e.value) for e in sim.events if e.kind == "battery" and e.t <= cut_s],
                   armed_at_s=armed_at_s, cut_s=cut_s)

    def height(self) -> np.ndarray:
        """Truth height above the starting point, m."""
        return self.ned[0, 2] - self.ned[:, 2]

    def of(self, kind: str) -> list:
        return [e for e in self.events if e.kind == kind]


def tilt_deg(quat: np.ndarray) -> np.ndarray:
    """Angle between body down and world down for quaternions (w, x, y, z), degrees."""
    q = np.atleast_2d(quat)
    c = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))




@dataclass
class Phases:
    liftoff_s: float | None = None
    landed_s: float | None = None  # start of the final rest on the ground
    end_s: float | None = None  # landed_s + REST_WINDOW_S


def flight_phases(t: np.ndarray, height: np.ndarray) -> Phases:
    """Liftoff and landing from truth height (see the module docstring)."""
    p = Phases()
    if len(t) == 0:
        return p
    up = np.nonzero(height > LIFTOFF_HEIGHT_M)[0]
    if len(up) == 0:
        return p
    first = up[0]
    p.liftoff_s = float(t[first])
    below = height[first:] < GROUND_HEIGHT_M
    since = None
    for k in range(len(below)):
        i = first + k
        if below[k]:
            if since is None:
                since = i
            if t[i] - t[since] >= REST_WINDOW_S:
                p.landed_s, p.end_s = float(t[since]), float(t[since] + REST_WINDOW_S)
                return p
        else:
            since = None
    return p


class PhaseTracker:
    """flight_phases(), incrementally, for a runner watching the truth arrive."""

    def __init__(self):
        self.start_d: float | None = None
        self.liftoff_s: float | None = None
        self.since: float | None = None
        self.end_s: float | None = None
        self._next = 0

    def update(self, truth: list) -> None:
        for s in truth[self._next:]:
            if self.start_d is None:
                self.start_d = s.d
            h = self.start_d - s.d
            if self.liftoff_s is None:
                if h > LIFTOFF_HEIGHT_M:
                    self.liftoff_s = s.t
                continue
            if self.end_s is not None:
                continue
            if h < GROUND_HEIGHT_M:
                self.since = s.t if self.since is None else self.since
                if s.t - self.since >= REST_WINDOW_S:
                    self.end_s = s.t
            else:
                self.since = None
        self._next = len(truth)


@dataclass
class Check:
    name: str
    passed: bool | None  # None: not applicable to this flight (counts as passing)
    value: float | None  # the measured figure (None when there is none)
    text: str  # the measurement, for people
    limit: str  # the limit, for people
    enabled: bool = True
    detail: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"name": self.name, "enabled": self.enabled, "passed": self.passed, "value": _r(self.value),
                "measured": self.text, "limit": self.limit, "detail": self.detail}


@dataclass(frozen=True)
class Target:
    seq: int
    command: int
    ned: tuple[float, float]  # horizontal position, m from home
    height: float  # planned height above home, m
    acceptance_m: float


def mission_targets(items: list[MissionItem], home: GeoPoint, start_ne: tuple[float, float],
                    nav_acc_rad: float) -> dict[int, Target]:
    """The position items' targets in the plant's local frame (home = the plant's origin)."""
    frame = LocalFrame(home)
    out, here = {}, start_ne
    for item in items:
        if item.command not in POSITION_COMMANDS:
            continue
        if item.x == 0 and item.y == 0:
            ne = here
        else:
            n, e, _ = frame.to_ned(item.lat_deg, item.lon_deg, home.alt_m)
            ne = (float(n), float(e))
        height = item.z if item.frame in RELATIVE_FRAMES else item.z - home.alt_m
        if item.command == M.MAV_CMD_NAV_LAND:
            height = 0.0
        acceptance = item.param2 if item.command == M.MAV_CMD_NAV_WAYPOINT and item.param2 > 0 else nav_acc_rad
        out[item.seq] = Target(item.seq, item.command, ne, float(height), float(acceptance))
        here = ne
    return out


def _segment_distance(p: np.ndarray, a: tuple[float, float], b: tuple[float, float]) -> np.ndarray:
    """Horizontal distance of points p (k, 2) from the segment a→b, m."""
    a_, b_ = np.array(a), np.array(b)
    ab = b_ - a_
    length2 = float(ab @ ab)
    if length2 < 1e-9:
        return np.linalg.norm(p - a_, axis=1)
    s = np.clip((p - a_) @ ab / length2, 0.0, 1.0)
    return np.linalg.norm(p - (a_ + s[:, None] * ab), axis=1)


def _mission_intervals(rec: FlightRecord) -> list[tuple[float, float]]:
    """When the autopilot was (known to be) in MISSION mode: a ground link loss ends it until the mode is heard."""
    out, start = [], None
    for e in rec.events:
        if e.kind == "mode" and e.value == "MISSION" and start is None:
            start = e.t
        elif (e.kind == "mode" and e.value != "MISSION" or e.kind == "link_lost") and start is not None:
            out.append((start, e.t))
            start = None
    if start is not None:
        out.append((start, rec.cut_s))
    return out


def _legs(rec: FlightRecord) -> list[tuple[int, float, float]]:
    """(seq, from, to): each stretch of MISSION mode during which item seq was the current one."""
    changes = rec.of("current")
    legs = []
    for lo, hi in _mission_intervals(rec):
        seq = None
        for e in changes:
            if e.t <= lo:
                seq = e.value
        t = lo
        for e in changes:
            if lo < e.t < hi:
                if seq is not None:
                    legs.append((seq, t, e.t))
                seq, t = e.value, e.t
        if seq is not None:
            legs.append((seq, t, hi))
    return legs


@dataclass
class Evaluation:
    checks: list[Check]
    crash: dict
    flight: dict


def evaluate(scenario: Scenario, items: list[MissionItem], home: GeoPoint, rec: FlightRecord,
             nav_acc_rad: float, alt_rad: float) -> Evaluation:
    """Measure every check of the scenario on the record (disabled checks are measured too, and marked)."""
    c = scenario.checks
    height = rec.height() if len(rec.t) else np.zeros(0)
    phases = flight_phases(rec.t, height)
    start_ne = (float(rec.ned[0, 0]), float(rec.ned[0, 1])) if len(rec.t) else (0.0, 0.0)
    targets = mission_targets(items, home, start_ne, nav_acc_rad)
    legs = _legs(rec)
    reached_at = {}
    for e in rec.of("reached"):
        reached_at.setdefault(e.value, e.t)
    horizontal = rec.ned[:, :2] if len(rec.t) else np.zeros((0, 2))

    # waypoints, cross-track and altitude, leg by leg
    closest: dict[int, float] = {}
    cross_max, cross_where, alt_max, alt_where = 0.0, None, 0.0, None
    last = start = Target(-1, 0, start_ne, 0.0, 0.0)  # the position target flown from
    flying = None
    for seq, lo, hi in legs:
        target = targets.get(seq)
        if target is None:
            continue
        if seq != flying:  # a new leg (the same item again after a pause in another mode keeps its start)
            start, last, flying = last, target, seq
        window = (rec.t >= lo) & (rec.t <= hi)
        if not window.any():
            continue
        p = horizontal[window]
        if target.command in WAYPOINT_COMMANDS:
            d = float(np.min(np.linalg.norm(p - np.array(target.ned), axis=1)))
            closest[seq] = min(closest.get(seq, math.inf), d)
            h = height[window]
            near = np.nonzero(np.abs(h - target.height) < alt_rad)[0]
            if len(near):
                err = np.abs(h[near[0]:] - target.height)
                k = int(np.argmax(err))
                if err[k] > alt_max:
                    alt_max, alt_where = float(err[k]), {"item": seq, "t_s": _r(float(rec.t[window][near[0] + k]))}
        xt = _segment_distance(p, start.ned, target.ned)
        k = int(np.argmax(xt))
        if xt[k] > cross_max:
            cross_max, cross_where = float(xt[k]), {"item": seq, "t_s": _r(float(rec.t[window][k]))}

    checks = []
    waypoint_seqs = [s for s, tg in targets.items() if tg.command in WAYPOINT_COMMANDS]
    missed = [s for s in waypoint_seqs if s not in reached_at
              or closest.get(s, math.inf) > targets[s].acceptance_m + WAYPOINT_TOLERANCE_M]
    margin = [closest.get(s, math.inf) - targets[s].acceptance_m for s in waypoint_seqs]
    worst = max(margin, default=0.0)
    reached_n = sum(1 for s in waypoint_seqs if s in reached_at)
    checks.append(Check("waypoints", not missed, None if math.isinf(worst) else worst,
                        f"{reached_n}/{len(waypoint_seqs)} reached"
                        + (f", closest approach {worst:+.2f} m from the radius" if not math.isinf(worst) else "")
                        + (f"; missed item {', '.join(map(str, missed))}" if missed else ""),
                        f"each within its radius (+{WAYPOINT_TOLERANCE_M:g} m)", c.waypoints,
                        {"items": {str(s): {"reached_s": _r(reached_at.get(s)), "closest_m": _r(closest.get(s)),
                                            "acceptance_m": targets[s].acceptance_m} for s in waypoint_seqs}}))
    checks.append(_limit("cross_track", cross_max, c.max_cross_track_m, "m", cross_where))
    checks.append(_limit("altitude", alt_max, c.max_altitude_error_m, "m", alt_where))

    # landing point: home after an RTL, else the mission's NAV_LAND
    rtl = any(e.value == "RTL" for e in rec.of("mode"))
    lands = [tg for tg in targets.values() if tg.command == M.MAV_CMD_NAV_LAND]
    planned = start_ne if rtl else (lands[-1].ned if lands else None)
    if planned is None:
        checks.append(Check("landing", None, None, "no landing planned", _lim(c.landing_distance_m, "m"),
                            c.landing_distance_m is not None))
    elif phases.landed_s is None:
        checks.append(Check("landing", False, None, "did not land", _lim(c.landing_distance_m, "m"),
                            c.landing_distance_m is not None))
    else:
        i = int(np.searchsorted(rec.t, phases.landed_s))
        d = float(np.hypot(*(horizontal[i] - np.array(planned))))
        checks.append(_limit("landing", d, c.landing_distance_m, "m",
                             {"planned_ne_m": [_r(v) for v in planned],
                              "touchdown_ne_m": [_r(v) for v in horizontal[i]],
                              "planned": "home (after RTL)" if rtl else f"NAV_LAND item {lands[-1].seq}"}))

    # battery: what the plant reports (through the autopilot) once landed, or at the end
    when = phases.landed_s if phases.landed_s is not None else rec.cut_s
    after = [b for b in rec.battery if b[0] >= when]
    battery = after[0][1] if after else (rec.battery[-1][1] if rec.battery else None)
    if battery is None:
        checks.append(Check("battery", False, None, "no battery report", _lim(c.min_battery_remaining, "", "≥"),
                            c.min_battery_remaining is not None))
    else:
        ok = c.min_battery_remaining is None or battery >= c.min_battery_remaining
        checks.append(Check("battery", ok, battery, f"{battery:.0%} left", _lim(c.min_battery_remaining, "", "≥"),
                            c.min_battery_remaining is not None))

    triggered = list(dict.fromkeys(e.value for e in rec.of("failsafe")))
    expected = scenario.expect.failsafe if scenario.expect.outcome == "failsafe" else None
    ok = set(triggered) == ({expected} if expected else set())
    checks.append(Check("failsafe", ok, None, ", ".join(triggered) or "none",
                        f"exactly {expected}" if expected else "none", c.failsafe,
                        {"triggered": triggered, "at_s": [_r(e.t) for e in rec.of("failsafe")]}))

    airborne = np.ones(len(rec.att_t), dtype=bool)
    if phases.liftoff_s is not None:
        lo = phases.liftoff_s - 2.0
        hi = phases.landed_s if phases.landed_s is not None else rec.cut_s
        airborne = (rec.att_t >= lo) & (rec.att_t <= hi)
    tilts = tilt_deg(rec.quat[airborne]) if airborne.any() else np.zeros(1)
    k = int(np.argmax(tilts))
    checks.append(_limit("tilt", float(tilts[k]), c.max_tilt_deg, "°",
                         {"t_s": _r(float(rec.att_t[airborne][k]))} if airborne.any() else {}))

    start_s = rec.armed_at_s
    if phases.landed_s is None or start_s is None:
        checks.append(Check("time", False, None, "did not land", _lim(c.max_total_time_s, "s"),
                            c.max_total_time_s is not None))
    else:
        checks.append(_limit("time", phases.landed_s - start_s, c.max_total_time_s, "s"))

    crash = _crash(rec, height, phases)

    def when(t: float):
        # Before arming, events follow the ground station's upload (wall-clock paced): no time, "before arming".
        return _r(t) if start_s is None or t >= start_s else None

    flight = {"armed_at_s": _r(start_s), "liftoff_s": _r(phases.liftoff_s), "landed_s": _r(phases.landed_s),
              "end_s": _r(phases.end_s), "cut_s": _r(rec.cut_s), "rtl": rtl,
              "reached": [[e.value, when(e.t)] for e in rec.of("reached")],
              "modes": [[e.value, when(e.t)] for e in rec.of("mode")], "failsafes": triggered,
              "statustext": [[e.value, when(e.t)] for e in rec.of("statustext")]}
    return Evaluation(checks, crash, flight)


def _crash(rec: FlightRecord, height: np.ndarray, phases: Phases) -> dict:
    """Ground impact speed (truth vertical speed near the ground, after liftoff) and attitude at impact and at rest."""
    out = {"crashed": False, "impact_speed_m_s": 0.0, "impact_s": None, "impact_attitude_deg": None,
           "rest_tilt_deg": None, "limits": {"impact_speed_m_s": CRASH_IMPACT_M_S, "rest_tilt_deg": CRASH_TILT_DEG}}
    if phases.liftoff_s is None or len(rec.t) == 0:
        return out
    after = rec.t >= phases.liftoff_s
    low = after & (height < GROUND_HEIGHT_M)
    if low.any():
        vd = np.where(low, rec.vel[:, 2], -np.inf)
        k = int(np.argmax(vd))
        out["impact_speed_m_s"] = _r(float(max(vd[k], 0.0)))
        out["impact_s"] = _r(float(rec.t[k]))
        if len(rec.att_t):
            j = min(int(np.searchsorted(rec.att_t, rec.t[k])), len(rec.att_t) - 1)
            out["impact_attitude_deg"] = [_r(v) for v in quat_to_euler_deg(rec.quat[j])]
    rest_t = phases.end_s if phases.end_s is not None else rec.cut_s
    if len(rec.att_t):
        j = min(int(np.searchsorted(rec.att_t, rest_t)), len(rec.att_t) - 1)
        out["rest_tilt_deg"] = _r(float(tilt_deg(rec.quat[j])[0]))
    out["crashed"] = bool(out["impact_speed_m_s"] > CRASH_IMPACT_M_S
                          or (phases.end_s is not None and (out["rest_tilt_deg"] or 0.0) > CRASH_TILT_DEG))
    return out


def crash_check(crash: dict) -> Check:
    impact = crash["impact_speed_m_s"]
    tilt = crash["rest_tilt_deg"]
    text = f"impact {impact:.2f} m/s" + (f", at rest tilted {tilt:.0f}°" if tilt is not None else "")
    if crash["crashed"]:
        text = "CRASH: " + text
    return Check("crash", not crash["crashed"], impact, text,
                 f"impact ≤ {CRASH_IMPACT_M_S:g} m/s, rest tilt ≤ {CRASH_TILT_DEG:g}°", True,
                 {k: v for k, v in crash.items() if k != "limits"})


def verdict(scenario: Scenario, checks: list[Check], crash: dict) -> tuple[bool, list[str]]:
    """Whether the flight met the scenario's expectation, and why not."""
    expect = scenario.expect
    failed = [ch.name for ch in checks if ch.enabled and ch.passed is False and ch.name != "crash"]
    reasons = []
    if expect.outcome == "crash":
        if not crash["crashed"]:
            reasons.append("expected a crash, but the vehicle did not crash")
        return not reasons, reasons
    if crash["crashed"]:
        reasons.append(f"crashed: impact {crash['impact_speed_m_s']:.1f} m/s at t = {crash['impact_s']} s")
    if expect.outcome == "fail":
        for name in expect.failed_checks:
            if name not in failed:
                reasons.append(f"expected check {name} to fail, but it passed")
    else:
        reasons += [f"check {name} failed" for name in failed]
    return not reasons, reasons


def _limit(name: str, value: float, limit: float | None, unit: str, detail: dict | None = None) -> Check:
    ok = limit is None or value <= limit
    text = f"{value:.2f} {unit}".rstrip() if unit != "°" else f"{value:.1f}°"
    return Check(name, ok, value, text, _lim(limit, unit), limit is not None, detail or {})


def _lim(limit: float | None, unit: str, op: str = "≤") -> str:
    if limit is None:
        return "off"
    if unit == "":
        return f"{op} {limit:.0%}"
    return f"{op} {limit:g} {unit}".replace(" °", "°")


def _r(value):
    """Round for the report (deterministic input gives deterministic output; 4 decimals are plenty)."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, float):
        return None if math.isinf(value) or math.isnan(value) else round(value, 4)
    return value
