"""Failsafes: loss of the GCS heartbeat, low and critical battery, geofence breach, loss of the position estimate, of
the offboard stream and of the sticks. Each has an action (`Action`: 0 warn, 1 hold, 2 return, 3 land; the *_ACT
parameters choose it) and a STATUSTEXT when it starts ("Failsafe: Battery low (14%), returning") and, unless it
latches, when it ends ("Geofence: back inside").

The link checks count wall time (peers live in wall time); battery and fence are judged on the sim clock.
"""

from __future__ import annotations

import enum
import math
import time
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.modes import STICK_MODES, LandedState, Mode
from quadsitl.mission_items import MissionItem

M = mavlink
STICK_LOSS_S = 1.0
CHECK_PERIOD_US = 10_000  # 100 Hz of sim time, as PX4's commander checks (COMMANDER_MONITORING_INTERVAL)
FENCE_CLEAR_US = 1_000_000  # a geofence breach ends after this long back inside (sim time)
FENCE_CLEAR_M = 2.0  # ... and this far inside: a vehicle holding where its breach began (RTL climbs there) hovers on
#                      the fence line, and a wobble across it after a second is no new breach


class Action(enum.IntEnum):
    """What a failsafe does: the values of NAV_DLL_ACT, COM_LOW_BAT_ACT, GF_ACTION and COM_OBL_RC_ACT."""

    WARN = 0
    HOLD = 1
    RETURN = 2
    LAND = 3

    @property
    def verb(self) -> str:
        """As the announcement says it: "Failsafe: ..., returning"."""
        return ("warning only", "holding", "returning", "landing")[self]


class Failsafe(enum.StrEnum):
    """The failsafes, by the names they are reported under (the log's `failsafe`, a scenario's expectation)."""

    GCS = "gcs"
    BATTERY_LOW = "battery_low"
    BATTERY_CRITICAL = "battery_critical"
    GEOFENCE = "geofence"
    POSITION = "position"
    OFFBOARD = "offboard"
    STICKS = "sticks"

    @property
    def started(self) -> str:
        """What the announcement of its start begins with, after "Failsafe: "."""
        return _STARTED[self]

    @property
    def ended(self) -> str | None:
        """What is said when it ends (None: it latches until disarmed)."""
        return _ENDED.get(self)


_STARTED = {Failsafe.GCS: "GCS connection lost", Failsafe.BATTERY_CRITICAL: "Battery critical",
            Failsafe.BATTERY_LOW: "Battery low", Failsafe.GEOFENCE: "Geofence breached",
            Failsafe.POSITION: "Position estimate lost", Failsafe.OFFBOARD: "Offboard setpoints lost",
            Failsafe.STICKS: "Manual control lost"}
_ENDED = {Failsafe.GCS: "GCS connection regained", Failsafe.GEOFENCE: "Geofence: back inside",
          Failsafe.POSITION: "Position estimate regained", Failsafe.OFFBOARD: "Offboard setpoints regained",
          Failsafe.STICKS: "Manual control regained"}


def announcement(kind: Failsafe, detail: str, action: Action) -> str:
    """The STATUSTEXT of a failsafe that starts: "Failsafe: Battery low (14%), returning"."""
    return f"Failsafe: {kind.started}{detail}, {action.verb}"


def failsafe_of(text: str) -> Failsafe | None:
    """The failsafe a STATUSTEXT announces the start of, or None."""
    return next((kind for kind in Failsafe if text.startswith(f"Failsafe: {kind.started}")), None)


class Failsafes:
    def __init__(self, autopilot):
        self.ap = autopilot
        self.active: set[Failsafe] = set()
        self.fence_items: list[MissionItem] = []
        self._fence_local = None  # the fence in local NED, built once the origin is known
        self.fence_breached = False
        self._check_due_us = 0
        self.t_us = 0  # the sim time of the current check
        self._clear_since: dict[Failsafe, int] = {}  # an active failsafe's condition clear since (sim µs)

    @property
    def c(self):
        return self.ap.commander

    def set_fence(self, items: list[MissionItem]) -> None:
        self.fence_items = list(items)
        self._fence_local = None

    def fence_active(self) -> bool:
        p = self.ap.params
        return bool(self.fence_items) or p["GF_MAX_HOR_DIST"] > 0 or p["GF_MAX_VER_DIST"] > 0

    # --- the check loop -----------------------------------------------------------------------------------------
    def update(self, t_us: int) -> None:
        if t_us < self._check_due_us:
            return
        self._check_due_us = t_us + CHECK_PERIOD_US
        self.t_us = t_us
        c, p = self.c, self.ap.params
        if not c.armed or c.landed == LandedState.ON_GROUND:
            if not c.armed:
                self.active.clear()
                c.failsafe = None
            return
        now = time.monotonic()
        gcs = self.ap.gcs
        if gcs is not None and gcs.last_gcs_heartbeat_wall is not None:
            lost = now - gcs.last_gcs_heartbeat_wall > p["COM_DL_LOSS_T"]
            self._check(Failsafe.GCS, lost, Action(int(p["NAV_DLL_ACT"])),
                        lambda: f" for {p['COM_DL_LOSS_T']:g} s")
        battery = c.battery
        if battery.known:
            self._check(Failsafe.BATTERY_CRITICAL, battery.remaining < p["BAT_CRIT_THR"], Action.LAND,
                        lambda: f" ({battery.remaining:.0%})")
            if Failsafe.BATTERY_CRITICAL not in self.active:
                self._check(Failsafe.BATTERY_LOW, battery.remaining < p["BAT_LOW_THR"],
                            Action(int(p["COM_LOW_BAT_ACT"])), lambda: f" ({battery.remaining:.0%})")
        breach = self._fence_breach(FENCE_CLEAR_M if Failsafe.GEOFENCE in self.active else 0.0)
        self.fence_breached = breach is not None
        self._check(Failsafe.GEOFENCE, breach is not None, Action(int(p["GF_ACTION"])), lambda: f": {breach}",
                    settle_us=FENCE_CLEAR_US)
        lost = c.mode.needs_position and not c.est.position_ok and c.mode != Mode.LAND
        self._check(Failsafe.POSITION, lost, Action.LAND, lambda: "")
        if c.mode == Mode.OFFBOARD:
            stale = c.offboard_setpoint is None or now - c.offboard_wall > p["COM_OF_LOSS_T"]
            # without setpoints the vehicle cannot fly on: "warn" holds
            action = Action(int(p["COM_OBL_RC_ACT"])) or Action.HOLD
            self._check(Failsafe.OFFBOARD, stale, action, lambda: "")
        if c.mode in STICK_MODES:
            stale = now - c.sticks.time_wall > STICK_LOSS_S
            self._check(Failsafe.STICKS, stale, Action.HOLD if c.est.position_ok else Action.LAND, lambda: "")

    def _check(self, kind: Failsafe, bad: bool, action: Action, detail: Callable[[], str], settle_us: int = 0) -> None:
        """Start or end one failsafe; `detail` (what follows the start text) is only formatted when one starts (this
        runs every frame, and nearly always nothing changes). An active one ends once it has been clear for
        `settle_us` of sim time: a vehicle on its way back along a fence's edge is not breached again at each wobble."""
        if not bad:
            if kind in self.active and settle_us:
                since = self._clear_since.setdefault(kind, self.t_us)
                if self.t_us - since < settle_us:
                    return
            self._clear_since.pop(kind, None)
            if kind in self.active and kind.ended is not None:
                self.active.discard(kind)
                self.c.say(kind.ended)
                if self.c.failsafe == kind.value:  # another one may still be active
                    self.c.failsafe = next((k.value for k in Failsafe if k in self.active), None)
            return
        self._clear_since.pop(kind, None)
        if kind in self.active:
            return
        self.active.add(kind)
        self.c.failsafe = kind.value
        self.c.say(announcement(kind, detail(), action), M.MAV_SEVERITY_CRITICAL)
        self.apply(action, kind.value)

    def apply(self, action: Action, reason: str) -> None:
        c = self.c
        if action == Action.HOLD and c.est.position_ok:
            c.set_mode(Mode.LOITER, reason)
        elif action == Action.RETURN and c.home is not None and c.est.position_ok:
            c.set_mode(Mode.RTL, reason)
        elif action != Action.WARN:  # without a position estimate, landing is all that is left
            c.set_mode(Mode.LAND, reason)

    # --- geofence -----------------------------------------------------------------------------------------------
    def _local_fence(self):
        est = self.c.est
        if self._fence_local is None and est.frame is not None:
            circles, polygons, vertices = [], [], []
            for item in self.fence_items:
                n, e, _ = est.frame.to_ned(item.lat_deg, item.lon_deg, est.origin.alt_m)
                if item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
                    circles.append((n, e, item.param1, item.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION))
                elif item.command in (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                      M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
                    vertices.append((n, e))
                    if len(vertices) >= int(item.param1):
                        polygons.append((vertices, item.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION))
                        vertices = []
            self._fence_local = (circles, polygons)
        return self._fence_local

    def _fence_breach(self, margin: float = 0.0) -> str | None:
        """Why the estimate is outside the fence, or None; with a margin (m), against the fence drawn that much
        tighter (when a breach may end)."""
        c, p = self.c, self.ap.params
        est = c.est
        home = c.home
        if home is not None:
            horizontal = math.hypot(est.position[0] - home[0], est.position[1] - home[1])
            if p["GF_MAX_HOR_DIST"] > 0 and horizontal > p["GF_MAX_HOR_DIST"] - margin:
                return f"{horizontal:.0f} m from home, limit {p['GF_MAX_HOR_DIST']:g} m"
            if p["GF_MAX_VER_DIST"] > 0 and c.height_above_home() > p["GF_MAX_VER_DIST"] - margin:
                return f"{c.height_above_home():.0f} m above home, limit {p['GF_MAX_VER_DIST']:g} m"
        if not self.fence_items:
            return None
        fence = self._local_fence()
        if fence is None:
            return None
        circles, polygons = fence
        n, e = est.position[0], est.position[1]
        inclusions = [inside for inside in
                      [math.hypot(n - cn, e - ce) <= r - margin for cn, ce, r, inc in circles if inc]
                      + [_inside(n, e, poly) and _edge_distance(n, e, poly) >= margin for poly, inc in polygons if inc]]
        if inclusions and not any(inclusions):
            return "outside the inclusion fence"
        for cn, ce, r, inc in circles:
            if not inc and math.hypot(n - cn, e - ce) < r + margin:
                return "inside an exclusion circle"
        for poly, inc in polygons:
            if not inc and (_inside(n, e, poly) or margin and _edge_distance(n, e, poly) < margin):
                return "inside an exclusion polygon"
        return None


def _inside(n: float, e: float, polygon: list[tuple[float, float]]) -> bool:
    """Ray casting point-in-polygon, in local north/east metres."""
    inside = False
    j = len(polygon) - 1
    for i in range(len(polygon)):
        ni, ei = polygon[i]
        nj, ej = polygon[j]
        if (ei > e) != (ej > e) and n < (nj - ni) * (e - ei) / (ej - ei) + ni:
            inside = not inside
        j = i
    return inside


def _edge_distance(n: float, e: float, polygon: list[tuple[float, float]]) -> float:
    """The distance from a point to a polygon's nearest edge, in local north/east metres."""
    best = math.inf
    for (n0, e0), (n1, e1) in zip(polygon, polygon[1:] + polygon[:1]):
        dn, de = n1 - n0, e1 - e0
        length2 = dn * dn + de * de
        k = 0.0 if length2 == 0 else max(0.0, min(1.0, ((n - n0) * dn + (e - e0) * de) / length2))
        best = min(best, math.hypot(n - (n0 + k * dn), e - (e0 + k * de)))
    return best
