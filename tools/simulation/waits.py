"""Waiting on the simulation clock: every timeout counts simulated seconds (the plant's ground truth), with a
wall-clock guard in case the simulation itself stalls, and a process that exits ends the wait with its output."""

from __future__ import annotations

import time
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.modes import Mode

M = mavlink
WALL_GUARD_S = 120.0  # beyond the sim-time timeout, how long a stalled simulation may take


class SimulationTimeout(AssertionError):
    """A wait_* ran out of simulated time (or the simulation stalled)."""


class Waits:
    """The wait_* of a Simulation (which gives pump, sim_time, truth, messages, events and the process state)."""

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Pump until predicate() holds; `timeout` in simulated seconds from now."""
        start_sim, start_wall = self.sim_time, time.monotonic()
        wall_limit = timeout * (1.0 if self.lockstep else 1.0 / self.speed) + WALL_GUARD_S
        while not predicate():
            self.pump(0.02)
            if predicate():
                return
            if self.sim_time - start_sim > timeout:
                raise SimulationTimeout(f"{what}: not within {timeout:g} s of sim time (t = {self.sim_time:.1f} s)")
            exited = self.processes_exited()
            if exited or time.monotonic() - start_wall > wall_limit:
                why = f"the {exited[0]} exited ({exited[1]})" if exited else "the simulation stalled"
                raise SimulationTimeout(f"{what}: {why} at t = {self.sim_time:.1f} s\n" + self.output_text())

    def wait_message(self, kind: str, condition: Callable[[object], bool] = lambda m: True, timeout: float = 10.0,
                     fresh: bool = True):
        """The next `kind` message that satisfies condition (fresh: one arriving after now; else the latest will do)."""
        if fresh:
            self.messages.pop(kind, None)
        self.wait_until(lambda: kind in self.messages and condition(self.messages[kind]), timeout,
                        f"{kind} satisfying the condition")
        return self.messages[kind]

    def sleep(self, seconds: float) -> None:
        """Let `seconds` of simulated time pass."""
        end = self.sim_time + seconds
        self.wait_until(lambda: self.sim_time >= end, seconds + 1.0, f"{seconds:g} s of sim time")

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Until the autopilot reports itself armable (pre-arm checks pass)."""
        self.wait_until(lambda: "SYS_STATUS" in self.messages and self.messages["SYS_STATUS"]
                        .onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, timeout, "armable")

    def wait_altitude(self, height: float, tolerance: float = 0.5, timeout: float = 60.0) -> None:
        """Until the truth height above the start is within `tolerance` m of `height`."""
        self.wait_until(lambda: self.truth and abs(self.height() - height) < tolerance, timeout,
                        f"height {height:g} ± {tolerance:g} m")

    def wait_position(self, north: float, east: float, tolerance: float = 0.5, timeout: float = 60.0) -> None:
        """Truth horizontal position relative to the start."""
        self.wait_until(lambda: self.truth and self.horizontal_distance(north, east) < tolerance, timeout,
                        f"position {north:g}, {east:g} ± {tolerance:g} m")

    def wait_mode(self, mode: Mode, timeout: float = 30.0) -> None:
        self.wait_until(lambda: self.mode == mode, timeout, f"mode {mode.name}")

    def wait_armed(self, armed: bool = True, timeout: float = 30.0) -> None:
        self.wait_until(lambda: self.armed == armed, timeout, "armed" if armed else "disarmed")

    def wait_landed(self, timeout: float = 120.0) -> None:
        self.wait_until(lambda: "EXTENDED_SYS_STATE" in self.messages and self.messages["EXTENDED_SYS_STATE"]
                        .landed_state == M.MAV_LANDED_STATE_ON_GROUND and not self.armed, timeout, "landed and disarmed")

    def wait_mission_item(self, seq: int, timeout: float = 120.0) -> None:
        self.wait_until(lambda: seq in self.reached, timeout, f"mission item {seq} reached")

    def wait_failsafe(self, name: str, timeout: float = 60.0) -> None:
        """Until the autopilot announces failsafe `name` (gcs, battery_low, geofence, ...)."""
        self.wait_until(lambda: name in self.failsafes, timeout, f"failsafe {name!r}")

    def wait_statustext(self, fragment: str, timeout: float = 30.0) -> str:
        self.wait_until(lambda: any(fragment in t for t in self.statustexts), timeout, f"STATUSTEXT {fragment!r}")
        return next(t for t in self.statustexts if fragment in t)
