"""The commander: arming, flight modes and the tasks behind them, the land detector, home, and events.

Everything here runs on the autopilot's clock, the HIL_SENSOR timestamp. The ground interface (gcs.py), the flight
script (script.py) and the mission runner call the same methods; each returns a Result saying whether it was done and,
if not, why (the GCS turns that into COMMAND_ACK and STATUSTEXT).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from autopilot import flight_tasks as tasks
from autopilot.control.cascade import NAN, TrajectorySetpoint, yaw_of
from autopilot.envelope import MIN_SPEED_M_S
from autopilot.modes import STICK_MODES, LandedState, Mode
from autopilot.params import Params

FORCE_ARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm/disarm regardless of checks
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED


@dataclass(frozen=True)
class Result:
    result: int = ACCEPTED
    reason: str = ""
    said: bool = False  # already reported in a STATUSTEXT

    @property
    def ok(self) -> bool:
        return self.result == ACCEPTED


OK = Result()


class Output(enum.Enum):
    """What the motors do this frame."""

    OFF = "off"  # disarmed: stopped
    IDLE = "idle"  # armed on the ground, no mode asking to fly yet: spinning at idle
    FLY = "fly"  # the controller flies the setpoint


@dataclass(frozen=True)
class Demand:
    """The commander's answer for one frame: motors off, idle, or a setpoint for the controller to fly."""

    output: Output
    setpoint: TrajectorySetpoint | None = None  # with Output.FLY


MOTORS_OFF = Demand(Output.OFF)
MOTORS_IDLE = Demand(Output.IDLE)
FLYING_MODES = (Mode.TAKEOFF, Mode.MISSION, Mode.OFFBOARD, *STICK_MODES)  # modes that take off from the ground


@dataclass
class Battery:
    """What the autopilot knows of the battery (from the plant's BATTERY_STATUS)."""

    voltage_V: float = 0.0
    current_A: float = 0.0
    remaining: float = 1.0  # fraction
    consumed_mAh: float = 0.0
    known: bool = False


@dataclass
class Event:
    time_us: int
    severity: int  # MAV_SEVERITY
    text: str


class LandDetector:
    """Landed when, commanded down or hovering low, the vehicle stops: slow, low thrust, for a while."""

    MAYBE_S, LANDED_S = 0.3, 1.0

    def __init__(self):
        self.since_us: int | None = None

    def update(self, est, collective: float, hover: float, t_us: int) -> bool:
        v = est.velocity
        still = abs(v[2]) < 0.15 and math.hypot(v[0], v[1]) < 0.5
        low_thrust = collective < 0.75 * hover
        rotating = max(abs(r) for r in est.rates) > 0.5
        if still and low_thrust and not rotating:
            if self.since_us is None:
                self.since_us = t_us
            return t_us - self.since_us >= self.LANDED_S * 1e6
        self.since_us = None
        return False


@dataclass
class StickInput:
    """MANUAL_CONTROL, normalised: x pitch (forward +), y roll (right +), z throttle 0..1, r yaw (right +)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.5
    r: float = 0.0
    time_wall: float = 0.0


class Commander:
    def __init__(self, params: Params, controller, estimator, on_event: Callable[[Event], None] | None = None):
        self.params, self.controller, self.estimator = params, controller, estimator
        self.on_event = on_event
        self.armed = False
        self.mode = Mode.LOITER
        self.landed = LandedState.ON_GROUND
        self.task: tasks.FlightTask | None = None
        self.home: tuple[float, float, float] | None = None  # NED
        self.home_set_by_user = False
        self.battery = Battery()
        self.events: list[Event] = []
        self.land_detector = LandDetector()
        self.now_us = 0
        self.armed_at_us = 0
        self.landed_at_us: int | None = None
        self.took_off = False
        self.speed_override: float | None = None
        self.failsafe: str | None = None  # the active failsafe's name, if any
        self.sticks = StickInput()
        self.offboard_setpoint = None  # set by the GCS in offboard mode
        self.mission = None  # a MissionRunner (mission.py) once one is uploaded
        self.rally_points = []
        self.offboard_wall = 0.0
        self.listeners: list[Callable[[str], None]] = []  # told "armed", "mode" when they change

    # --- events -------------------------------------------------------------------------------------------------
    def say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        event = Event(self.now_us, severity, text)
        self.events.append(event)
        if self.on_event:
            self.on_event(event)

    def _changed(self, what: str) -> None:
        for listener in self.listeners:
            listener(what)

    @property
    def est(self):
        return self.estimator.estimate

    # --- queries ------------------------------------------------------------------------------------------------
    def height_above_home(self) -> float:
        home_down = self.home[2] if self.home else 0.0
        return home_down - self.est.position[2]

    def preflight_problems(self, mode: Mode | None = None) -> list[str]:
        """Why the vehicle may not arm now (empty: it may)."""
        est, p = self.est, self.params
        mode = mode or self.mode
        problems = []
        if not est.imu_ok or not est.attitude_ok:
            problems.append("attitude estimate not converged")
        if not est.baro_ok:
            problems.append("no barometer data")
        if est.gps_fix < 3:
            problems.append("no 3D GPS fix")
        if mode.needs_position and not est.position_ok:
            problems.append("position estimate not converged")
        if self.battery.known and self.battery.remaining < p["COM_ARM_BAT_MIN"]:
            problems.append(f"battery {self.battery.remaining:.0%} below {p['COM_ARM_BAT_MIN']:.0%}")
        if self.failsafe:
            problems.append(f"failsafe active ({self.failsafe})")
        if self.landed not in (LandedState.ON_GROUND, LandedState.UNDEFINED):
            problems.append("not landed")
        return problems

    # --- commands -----------------------------------------------------------------------------------------------
    def return_point(self, here) -> tuple[float, float, float]:
        """Where RTL goes: the nearest of home and the rally points (PX4's RTL_TYPE 0, ArduCopter's rally RTL), at
        home's ground height (a rally point's altitude is where it loiters, not where it lands)."""
        home = self.home or here
        frame = self.est.frame
        if not self.rally_points or frame is None:
            return home
        points = [home] + [(*frame.to_ned(r.lat_deg, r.lon_deg, frame.home.alt_m)[:2], home[2])
                           for r in self.rally_points]
        return min(points, key=lambda q: math.hypot(q[0] - here[0], q[1] - here[1]))

    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return OK
        problems = [] if force else self.preflight_problems()
        if problems:
            self.say(f"Arming denied: {problems[0]}", mavlink.MAV_SEVERITY_CRITICAL)
            return Result(DENIED, problems[0], said=True)
        self.armed = True
        self.armed_at_us = self.now_us
        self.took_off = False
        self.failsafe = None
        if not self.home_set_by_user or self.home is None:
            self.home = tuple(self.est.position)
        self.controller.reset()
        self.say("Armed" + (" (forced)" if force else ""))
        self._changed("armed")
        return OK

    def disarm(self, force: bool = False, reason: str = "") -> Result:
        if not self.armed:
            return OK
        if not force and self.landed not in (LandedState.ON_GROUND, LandedState.UNDEFINED):
            self.say("Disarming denied: not landed", mavlink.MAV_SEVERITY_WARNING)
            return Result(DENIED, "not landed", said=True)
        self.armed = False
        self.landed = LandedState.ON_GROUND if not force or self.landed == LandedState.ON_GROUND else self.landed
        self.task = None
        self.say("Disarmed" + (f" ({reason})" if reason else ""))
        self._changed("armed")
        return OK

    def set_mode(self, mode: Mode, reason: str = "") -> Result:
        problem = self._mode_problem(mode)
        if problem:
            self.say(f"Mode {mode.label} denied: {problem}", mavlink.MAV_SEVERITY_WARNING)
            return Result(DENIED, problem, said=True)
        if mode == self.mode and self.task is not None:
            return OK
        self.mode = mode
        self.task = None
        self.controller.reset()
        if mode == Mode.MISSION and self.mission is not None:
            self.mission.start(self)
        self.say(f"Mode {mode.label}" + (f": {reason}" if reason else ""))
        self._changed("mode")
        return OK

    def _mode_problem(self, mode: Mode) -> str:
        if mode.needs_position and not self.est.position_ok and mode not in (Mode.LAND,):
            return "no position estimate"
        if mode == Mode.MISSION and (self.mission is None or not self.mission.items):
            return "no mission uploaded"
        if mode == Mode.OFFBOARD and self.offboard_setpoint is None:
            return "no offboard setpoint stream"
        if mode in STICK_MODES:
            return ""
        return ""

    def takeoff(self, altitude: float | None = None) -> Result:
        """Take off to `altitude` m above home (default MIS_TAKEOFF_ALT); arms first if needed and allowed."""
        height = self.params["MIS_TAKEOFF_ALT"] if altitude is None or not math.isfinite(altitude) else altitude
        if not 0.3 <= height <= 500:
            return Result(DENIED, f"takeoff height {height:g} m outside 0.3..500 m")
        if self.armed and self.landed != LandedState.ON_GROUND:
            return Result(TEMPORARILY_REJECTED, "already flying")
        if not self.est.position_ok:
            return Result(TEMPORARILY_REJECTED, "no position estimate")
        self.takeoff_height = height
        result = self.set_mode(Mode.TAKEOFF)
        return result

    def land(self) -> Result:
        if not self.armed:
            return Result(DENIED, "not armed")
        return self.set_mode(Mode.LAND)

    def return_to_launch(self) -> Result:
        if not self.armed:
            return Result(DENIED, "not armed")
        if self.home is None:
            return Result(DENIED, "no home position")
        return self.set_mode(Mode.RTL)

    def hold(self) -> Result:
        return self.set_mode(Mode.LOITER)

    def reposition(self, target_ned: tuple[float, float, float], speed: float | None = None,
                   yaw: float = NAN) -> Result:
        """Fly to a local NED point and hold there (DO_REPOSITION, the script's goto)."""
        if not self.armed or self.landed == LandedState.ON_GROUND:
            return Result(TEMPORARILY_REJECTED, "not flying")
        if not all(math.isfinite(v) for v in target_ned):
            return Result(DENIED, "target not finite")
        result = self.set_mode(Mode.LOITER)
        if not result.ok:
            return result
        cruise = speed or self.speed_override or self.params["MPC_XY_CRUISE"]
        self.task = tasks.GoTo(tuple(target_ned), cruise, yaw)
        return OK

    def change_speed(self, speed: float) -> Result:
        fastest = self.params["MPC_XY_VEL_MAX"]
        if not (MIN_SPEED_M_S <= speed <= fastest):
            return Result(DENIED, f"speed {speed:g} m/s outside {MIN_SPEED_M_S:g}..{fastest:g}")
        self.speed_override = speed
        if isinstance(self.task, tasks.GoTo):
            self.task.speed = speed
        return OK

    def set_home(self, ned: tuple[float, float, float]) -> Result:
        self.home = tuple(ned)
        self.home_set_by_user = True
        self.say("Home position set")
        return OK

    # --- the frame update ---------------------------------------------------------------------------------------
    def _task_for_mode(self):
        est, p = self.est, self.params
        here = tuple(est.position)
        yaw = yaw_of(est.q)
        home_down = self.home[2] if self.home else 0.0
        if self.mode == Mode.TAKEOFF:
            height = getattr(self, "takeoff_height", p["MIS_TAKEOFF_ALT"])
            return tasks.Takeoff((here[0], here[1], home_down - height), p["MPC_TKO_SPEED"], yaw)
        if self.mode == Mode.LAND:
            return tasks.Land((here[0], here[1]), home_down, p, yaw)
        if self.mode == Mode.RTL:
            return tasks.ReturnToLaunch(est, self.return_point(here), p)
        if self.mode == Mode.MISSION and self.mission is not None:
            return self.mission.task(self)
        if self.mode == Mode.OFFBOARD:
            return tasks.Offboard(self)
        if self.mode in STICK_MODES:
            return tasks.Sticks(self, self.mode, est)
        return tasks.Hold(here, yaw)

    def _next_after(self, task) -> None:
        """A task finished: what comes next."""
        if isinstance(task, tasks.Takeoff):
            self.set_mode(Mode.LOITER, "takeoff complete")
            self.task = tasks.Hold(task.target, task.yaw)
        elif isinstance(task, tasks.ReturnToLaunch):
            self.set_mode(Mode.LAND, "over home")

    def update(self, t_us: int) -> Demand:
        """Advance the flight logic to t_us; what the motors do this frame (off, idle, or fly a setpoint)."""
        self.now_us = t_us
        est, p = self.est, self.params
        if not self.armed:
            self.landed = LandedState.ON_GROUND
            if self.home is None and est.position_ok:
                self.home = tuple(est.position)  # a first home as soon as we know where we are (PX4 does too)
            return MOTORS_OFF
        # idle on the ground until a mode asks to fly
        if self.landed == LandedState.ON_GROUND:
            stick_mode = self.mode in STICK_MODES
            wants_to_fly = (self.mode in FLYING_MODES and not (stick_mode and self.sticks.z < 0.6)
                            and not (self.mode == Mode.MISSION and (self.mission is None or self.mission.finished))
                            and not (self.mode == Mode.OFFBOARD and self.offboard_setpoint is None))
            if not wants_to_fly:
                disarm_after = p["COM_DISARM_PRFLT"] if not self.took_off else p["COM_DISARM_LAND"]
                since = self.landed_at_us if self.took_off and self.landed_at_us is not None else self.armed_at_us
                if disarm_after >= 0 and t_us - since > disarm_after * 1e6:
                    self.disarm(reason="landed" if self.took_off else "idle on the ground")
                    return MOTORS_OFF
                self.controller.reset()
                return MOTORS_IDLE
            self.landed = LandedState.TAKEOFF
            self.task = None
        if self.task is None:
            self.task = self._task_for_mode()
        sp = self.task.setpoint(est, t_us)
        if getattr(self.task, "done", False):
            finished = self.task
            self._next_after(finished)
        self._update_landed_state(t_us)
        return Demand(Output.FLY, sp)

    def _update_landed_state(self, t_us: int) -> None:
        st = self.controller.status
        height = self.height_above_home()
        if self.landed == LandedState.TAKEOFF and height > 1.0:
            self.landed = LandedState.IN_AIR
            self.took_off = True
        if self.landed == LandedState.IN_AIR and self.mode == Mode.LAND:
            self.landed = LandedState.LANDING
        if self.landed in (LandedState.LANDING, LandedState.IN_AIR, LandedState.TAKEOFF):
            may_be_down = self.landed != LandedState.TAKEOFF or t_us - self.armed_at_us > 5e6
            if may_be_down and self.land_detector.update(self.est, st.collective, st.hover_thrust, t_us):
                self.landed = LandedState.ON_GROUND
                self.landed_at_us = t_us
                self.took_off = True
                self.say("Landing detected")
                if self.mode == Mode.MISSION and self.mission is not None:
                    self.mission.landed()
                self.task = None
                self.mode = Mode.LOITER if self.mode not in (Mode.LAND, Mode.RTL, Mode.MISSION) else self.mode
                self.controller.reset()
