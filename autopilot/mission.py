"""Mission execution: the uploaded items, flown one after another as flight tasks.

Supported items: NAV_WAYPOINT (hold time, acceptance radius, yaw), NAV_TAKEOFF, NAV_LAND, NAV_LOITER_TIME,
NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, DO_JUMP (with repeat count), in frames GLOBAL(_INT) (altitude
AMSL) and GLOBAL_RELATIVE_ALT(_INT) (altitude above home). As with PX4, item 0 is the first real item (home is not in
the list), and a mission started on the ground takes off first to the first item's altitude.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from autopilot import flight_tasks as tasks
from autopilot.control.cascade import NAN, TrajectorySetpoint
from quadsitl import mission_items
from quadsitl.mission_items import MAX_ITEMS, RELATIVE_FRAMES, MissionItem

__all__ = ["MAX_ITEMS", "MissionRunner", "MissionTask", "item_problem"]  # MAX_ITEMS: the GCS's upload limit

M = mavlink


def item_problem(item: MissionItem, count: int) -> tuple[int, str] | None:
    """Why an uploaded item cannot be flown: (MAV_MISSION_RESULT, reason), or None if it can (quadsitl.mission_items
    has the check; the files the ground tools read are held to the same one)."""
    problem = mission_items.item_problem(item, item.seq, count)
    return None if problem is None else (problem.result, f"item {item.seq}: {problem.text}")


class MissionRunner:
    """The current mission: items, which one is current, DO_JUMP counters, what has been reached."""

    def __init__(self, items: list[MissionItem]):
        self.items = items
        self.current = 0
        self.finished = False
        self.started = False
        self.jumps: dict[int, int] = {}
        self.reached: list[int] = []
        self.on_reached = None  # callbacks set by the GCS: MISSION_ITEM_REACHED, MISSION_CURRENT
        self.on_current = None

    def state(self, commander) -> int:
        if not self.items:
            return M.MISSION_STATE_NO_MISSION
        if self.finished:
            return M.MISSION_STATE_COMPLETE
        if not self.started:
            return M.MISSION_STATE_NOT_STARTED
        return M.MISSION_STATE_ACTIVE if commander.mode.name == "MISSION" else M.MISSION_STATE_PAUSED

    def set_current(self, seq: int) -> None:
        self.current = seq
        self.finished = False
        if self.on_current:
            self.on_current()

    def start(self, commander) -> None:
        if self.finished:  # flying a completed mission again starts it over
            self.current, self.finished, self.jumps = 0, False, {}
        self.started = True

    def landed(self) -> None:
        """The vehicle landed during the mission: a NAV_LAND item is thereby reached (and the mission ends)."""
        if self.items and self.items[self.current].command == M.MAV_CMD_NAV_LAND and not self.finished:
            self._reach(self.items[self.current].seq)
            self.advance()
            self.finished = True

    def task(self, commander) -> "MissionTask":
        return MissionTask(self, commander)

    def _reach(self, seq: int) -> None:
        self.reached.append(seq)
        if self.on_reached:
            self.on_reached(seq)

    def advance(self) -> None:
        self.current += 1
        if self.current >= len(self.items):
            self.current = len(self.items) - 1
            self.finished = True
        if self.on_current:
            self.on_current()


class MissionTask(tasks.FlightTask):
    """Flies the runner's items from its current one; one task for the commander, a sub-task per item inside."""

    name = "mission"

    def __init__(self, runner: MissionRunner, commander):
        self.runner, self.c = runner, commander
        self.sub: tasks.FlightTask | None = None
        self.sub_seq: int | None = None
        self.hold_until: int | None = None
        self.previous: tuple[float, float, float] | None = None

    @property
    def target(self):
        return getattr(self.sub, "target", None)

    def cross_track(self, est) -> float:
        return self.sub.cross_track(est) if isinstance(self.sub, tasks.GoTo) else 0.0

    def _ned(self, item: MissionItem) -> tuple[float, float, float]:
        est, c = self.c.est, self.c
        home = c.home or tuple(est.position)
        if item.x == 0 and item.y == 0:
            north, east = est.position[0], est.position[1]
        else:
            north, east, _ = est.frame.to_ned(item.lat_deg, item.lon_deg, est.origin.alt_m)
        if item.frame in RELATIVE_FRAMES:
            down = home[2] - item.z
        else:
            down = est.origin.alt_m - item.z
        return float(north), float(east), float(down)

    def _start_item(self, item: MissionItem, est) -> bool:
        """Set up the sub-task of an item; False if it was a DO_ item handled at once."""
        c, p = self.c, self.c.params
        speed = c.speed_override or p["MPC_XY_CRUISE"]
        yaw = math.radians(item.param4) if math.isfinite(item.param4) and item.param4 != 0 else NAN
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            if item.param2 > 0:
                c.speed_override = item.param2
            return False
        if item.command == M.MAV_CMD_DO_JUMP:
            done = self.runner.jumps.get(item.seq, 0)
            repeats = int(item.param2)
            if repeats < 0 or done < repeats:
                self.runner.jumps[item.seq] = done + 1
                self.runner.current = int(item.param1) - 1  # advance() adds one
            return False
        if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.runner._reach(item.seq)
            self.runner.advance()
            c.set_mode(c.mode.__class__.RTL, "mission item")
            return True
        target = self._ned(item)
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            self.sub = tasks.Takeoff((est.position[0], est.position[1], target[2]), p["MPC_TKO_SPEED"], yaw)
        elif item.command == M.MAV_CMD_NAV_LAND:
            if item.x or item.y:
                self.sub = _Sequence([tasks.GoTo((target[0], target[1], est.position[2]), speed, yaw),
                                      tasks.Land((target[0], target[1]), (c.home or est.position)[2], p, yaw)])
            else:
                self.sub = tasks.Land((est.position[0], est.position[1]), (c.home or est.position)[2], p, yaw)
        else:
            if c.landed.name != "IN_AIR" and self.previous is None:  # started on the ground: take off first
                self.sub = _Sequence([tasks.Takeoff((est.position[0], est.position[1], target[2]),
                                                    p["MPC_TKO_SPEED"]), self._goto(item, target, speed, yaw, est)])
            else:
                self.sub = self._goto(item, target, speed, yaw, est)
        return True

    def _goto(self, item, target, speed, yaw, est) -> tasks.GoTo:
        p = self.c.params
        acceptance = item.param2 if item.command == M.MAV_CMD_NAV_WAYPOINT and item.param2 > 0 else p["NAV_ACC_RAD"]
        goto = tasks.GoTo(target, speed, yaw, acceptance, p["NAV_MC_ALT_RAD"])
        goto.start = self.previous or tuple(est.position)
        return goto

    def setpoint(self, est, t_us: int) -> TrajectorySetpoint:
        r = self.runner
        for _ in range(len(r.items) + 1):  # DO_ items run at once; a loop of jumps only, guarded
            if r.finished:
                break
            if self.sub_seq != r.current:
                self.sub_seq, self.sub, self.hold_until = r.current, None, None
                item = r.items[r.current]
                if not self._start_item(item, est):
                    r._reach(item.seq)
                    r.advance()
                    continue
            break
        if self.sub is None or r.finished:
            self.done = r.finished and not isinstance(self.sub, tasks.Land)
            here = self.previous or tuple(est.position)
            return self.sub.setpoint(est, t_us) if self.sub is not None else TrajectorySetpoint(position=here)
        sp = self.sub.setpoint(est, t_us)
        item = r.items[r.current]
        if self.sub.done and not isinstance(self.sub, tasks.Land):
            hold = item.param1 if item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) else 0.0
            if item.command == M.MAV_CMD_NAV_LOITER_UNLIM:
                return sp  # loiter here until told otherwise
            if self.hold_until is None:
                self.hold_until = t_us + int(hold * 1e6)
            if t_us >= self.hold_until:
                self.previous = tuple(getattr(self.sub, "target", est.position))
                r._reach(item.seq)
                r.advance()
        return sp


class _Sequence(tasks.FlightTask):
    """Sub-tasks one after another (take off, then fly to the first waypoint)."""

    def __init__(self, parts: list[tasks.FlightTask]):
        self.parts = parts

    @property
    def target(self):
        return getattr(self.parts[0], "target", None)

    def cross_track(self, est) -> float:
        return self.parts[0].cross_track(est) if isinstance(self.parts[0], tasks.GoTo) else 0.0

    def setpoint(self, est, t_us):
        sp = self.parts[0].setpoint(est, t_us)
        if self.parts[0].done and len(self.parts) > 1:
            self.parts.pop(0)
            sp = self.parts[0].setpoint(est, t_us)
        self.done = len(self.parts) == 1 and self.parts[0].done
        return sp
