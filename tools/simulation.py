"""Script simulated flights from Python: start a vehicle, talk MAVLink to it, wait on the simulation clock.

    from tools.simulation import Simulation
    with Simulation(lockstep=True, seed=1) as sim:
        sim.wait_ready()
        sim.arm(); sim.takeoff(10)
        sim.wait_altitude(10, tolerance=0.5, timeout=60)

The context manager starts the real plant and autopilot processes on free ports and always stops them, even when the
block fails. Every `wait_*` timeout counts simulated seconds (read from the plant's ground truth), with a wall-clock
guard in case the simulation itself stalls. The truth trajectory is kept for checks afterwards, and so are the
autopilot's events (`events`: STATUSTEXT, failsafes, mode, armed and landed changes, mission items reached), each
stamped with the sim time the autopilot's own telemetry carried when it arrived, so the record does not depend on how
fast this process happened to read it. After the block: `plant_stats` (the plant's --stats summary: touchdowns, impact
speed, battery) and `log_files()` (the MCAP logs, when `log_dir` is given).

World and fault options (noise scale, battery, faults, gusts, mass/inertia scale, GCS link loss) map onto the plant's
and the autopilot's command-line options; `gcs_heartbeat=True` makes this process send GCS heartbeats (2 Hz of wall
time, as a ground station does at 1 Hz) until `stop_heartbeats()`.
"""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.modes import Mode
from tools.launch import VehicleProcesses, VehicleSpec, free_udp_port
from quadsitl.mavlink import UdpLink
from quadsitl.mission_items import MISSION, MissionItem

M = mavlink
GCS_SYSID, GCS_COMPID = 255, 190
WALL_GUARD_S = 120.0  # beyond the sim-time timeout, how long a stalled simulation may take
TRUTH_PERIOD_MS = 4  # the plant sends truth every HIL frame (250 Hz)
TELEMETRY_GAP_S = 1.0  # sim s without timestamped telemetry (ATTITUDE alone is 20 Hz): the ground link was down
GCS_HEARTBEAT_PERIOD_S = 0.5  # wall: twice QGroundControl's rate, so COM_DL_LOSS_T of 1-2 s stays clear of jitter
# The truth stream is 500 datagrams per simulated second: decoded here with struct (a microsecond each) rather than
# pymavlink's generic parser (tens of µs), since this process shares the CPU with the two it watches.
TRUTH_LAYOUTS = {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: struct.Struct("<I6f"),  # time_boot_ms, x y z, vx vy vz
                 M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: struct.Struct("<Q4f")}  # time_usec, attitude quaternion
RECEIVE_BUFFER = 1 << 23  # bytes: a few seconds of truth and telemetry if this process falls behind for a moment
# STATUSTEXT "Failsafe: <what>, <action>" → the failsafe's name in autopilot/failsafe.py
FAILSAFE_TEXTS = (("GCS connection lost", "gcs"), ("Battery critical", "battery_critical"),
                  ("Battery low", "battery_low"), ("Geofence breached", "geofence"),
                  ("Position estimate lost", "position"), ("Offboard setpoints lost", "offboard"),
                  ("Manual control lost", "sticks"))


class SimulationTimeout(AssertionError):
    """A wait_* ran out of simulated time (or the simulation stalled)."""


@dataclass
class TruthSample:
    t: float  # sim time, s
    n: float
    e: float
    d: float
    vn: float
    ve: float
    vd: float


@dataclass(frozen=True)
class Event:
    """Something the autopilot told the ground, at the sim time (s) of its telemetry when it arrived.

    kind: "statustext" (value: the text), "failsafe" (its name), "reached" (mission seq), "current" (mission seq),
    "mode" (Mode name), "armed" (bool), "landed" (MAV_LANDED_STATE value), "battery" (remaining fraction, 1 Hz),
    "link_lost" / "link_back" (the telemetry stopped, and resumed: what happened in between was not heard).
    """

    t: float
    kind: str
    value: object


def _truth_messages(sock: socket.socket):
    """Decode the plant's truth datagrams (MAVLink 2, one message each) waiting on sock: (msgid, field values)."""
    while True:
        try:
            data = sock.recv(65535)
        except (BlockingIOError, InterruptedError):
            return
        except ConnectionRefusedError:
            continue
        while len(data) >= 12 and data[0] == 0xFD:
            length = data[1]
            msgid = data[7] | data[8] << 8 | data[9] << 16
            layout = TRUTH_LAYOUTS.get(msgid)
            if layout is not None:
                payload = data[10:10 + length]  # MAVLink 2 drops trailing zero bytes: put them back
                yield msgid, layout.unpack_from(payload + bytes(max(0, layout.size - len(payload))))
            data = data[12 + length + (13 if data[2] & 1 else 0):]


def failsafe_name(text: str) -> str | None:
    """The failsafe a STATUSTEXT announces ("Failsafe: Battery low (14%), returning" → "battery_low"), or None."""
    if not text.startswith("Failsafe:"):
        return None
    for fragment, name in FAILSAFE_TEXTS:
        if fragment in text:
            return name
    return "unknown"


@dataclass
class Simulation:
    airframe: str = "default"
    lockstep: bool = True
    speed: float = 1.0
    seed: int = 0
    noise: bool = True
    wind: tuple[float, float, float] | None = None
    turbulence: float = 0.0
    home: str | None = None
    estimator: str = "sensors"
    script: str | None = None
    params: dict[str, float] = field(default_factory=dict)
    duration: float | None = None
    log_dir: str | None = None  # None: no logs
    plant_args: list[str] = field(default_factory=list)
    autopilot_args: list[str] = field(default_factory=list)
    instance: int = 0
    output: str | None = None  # a file for the processes' stderr (default: a temporary file, shown on failure)
    # the world and its faults (plant options; see `quadsitl plant --help`)
    noise_scale: float = 1.0  # multiplies every sensor noise density (0: noise-free)
    battery_soc: float | None = None  # state of charge at start, 0..1 (None: the airframe's)
    faults: list[str] = field(default_factory=list)  # plant --fault specs: motor:M:AT[:EFF], gps:AT:DUR, battery:...
    gusts: list = field(default_factory=list)  # sitl.wind.Gust
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    gcs_loss: tuple[float, float] | None = None  # (at, duration) s of sim time: the ground link carries nothing
    gcs_heartbeat: bool = False  # send GCS heartbeats (2 Hz wall) as a ground station does
    quiet: bool = False  # True: the processes print no status lines (to `output`)

    def __post_init__(self):
        self.mav = None
        self.truth: list[TruthSample] = []
        self.attitude_truth: list[tuple[float, tuple[float, float, float, float]]] = []
        self.messages: dict[str, object] = {}  # the latest of each type
        self.collected: dict[str, list] = {}  # every message of the types being collected (see collect())
        self.statustexts: list[str] = []
        self._chunks: dict[int, list[str]] = {}
        self.reached: list[int] = []
        self.events: list[Event] = []
        self.sim_time = 0.0
        self.link_time = 0.0  # sim time of the newest timestamped telemetry from the autopilot, s
        self.truth_gaps = 0  # truth samples lost on the way (0 unless this process fell far behind)
        self.plant_stats: dict = {}
        self._procs: VehicleProcesses | None = None
        self._heartbeat_due = 0.0
        self._seen: dict[str, object] = {}

    # --- lifetime -----------------------------------------------------------------------------------------------
    def __enter__(self) -> "Simulation":
        try:
            self.start()
        except BaseException:  # a process that died while starting must not leave its partner running
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        self.sim_port = free_udp_port()
        self.gcs_port, self.api_port = free_udp_port(), free_udp_port()
        self._truth_link = UdpLink("truth", GCS_SYSID, 1, local=("127.0.0.1", 0))
        self._truth_link.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self._state = tempfile.mkdtemp(prefix="quadsitl-state-")
        self._stats_path = os.path.join(self._state, "plant-stats.json")
        if self.log_dir is not None:
            os.makedirs(self.log_dir, exist_ok=True)
        spec = VehicleSpec(instance=self.instance, airframe=self.airframe, lockstep=self.lockstep, speed=self.speed,
                           seed=self.seed, home=self.home, wind=self.wind, turbulence=self.turbulence,
                           noise=self.noise, duration=self.duration, estimator=self.estimator, script=self.script,
                           params=dict(self.params), simulator_port=self.sim_port, gcs_port=self.gcs_port,
                           api_port=self.api_port, truth_out=[f"127.0.0.1:{self._truth_link.local[1]}"],
                           log_dir=self.log_dir, no_log=self.log_dir is None, plant_args=self._plant_args(),
                           autopilot_args=self._autopilot_args(), stats_file=self._stats_path, quiet=self.quiet,
                           run_dir=self._state)
        self.spec = spec
        self._out = open(self.output, "w") if self.output else tempfile.TemporaryFile("w+")
        self._procs = VehicleProcesses(spec, stdout=self._out, stderr=self._out).start()
        self.mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.gcs_port}", source_system=GCS_SYSID,
                                              source_component=GCS_COMPID, dialect="common")
        self.mav.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self.sysid = spec.ports.sysid
        deadline = time.monotonic() + 60.0
        while "HEARTBEAT" not in self.messages:
            self.pump(0.1)
            exited = self.processes_exited()
            if exited:
                raise SimulationTimeout(f"the {exited[0]} exited ({exited[1]}) while starting:\n" + self.output_text())
            if time.monotonic() > deadline:
                raise SimulationTimeout("no HEARTBEAT from the autopilot within 60 s of starting:\n" + self.output_text())

    def _plant_args(self) -> list[str]:
        args = []
        if self.noise_scale != 1.0:
            args += ["--noise-scale", repr(float(self.noise_scale))]
        if self.battery_soc is not None:
            args += ["--battery-soc", repr(float(self.battery_soc))]
        for fault in self.faults:
            args += ["--fault", fault]
        for g in self.gusts:
            velocity = ",".join(repr(float(v)) for v in g.velocity_ned)
            args += ["--gust", f"{g.start_s!r}:{g.duration_s!r}:{velocity}:{g.ramp_s!r}"]
        if self.mass_scale != 1.0:
            args += ["--mass-scale", repr(float(self.mass_scale))]
        if self.inertia_scale != 1.0:
            args += ["--inertia-scale", repr(float(self.inertia_scale))]
        return args + list(self.plant_args)

    def _autopilot_args(self) -> list[str]:
        args = list(self.autopilot_args)
        if "--param-file" not in args and "--no-param-file" not in args:
            args += ["--param-file", os.path.join(self._state, "params.json")]  # each simulation its own
        if self.gcs_loss is not None:
            args += ["--gcs-loss", f"{self.gcs_loss[0]!r}:{self.gcs_loss[1]!r}"]
        return args

    def stop(self) -> None:
        if self._procs is not None:
            self._procs.stop()
            self._procs = None
            try:
                self.plant_stats = json.loads(Path(self._stats_path).read_text())
            except (OSError, ValueError):
                self.plant_stats = {}
        for closer in (getattr(self.mav, "close", None), getattr(getattr(self, "_truth_link", None), "close", None)):
            if closer:
                closer()

    def log_files(self) -> list[Path]:
        """The MCAP logs the two processes wrote (complete after stop(); empty without log_dir)."""
        return sorted(Path(self.log_dir).glob("*.mcap")) if self.log_dir is not None else []

    def stop_heartbeats(self) -> None:
        """Stop sending GCS heartbeats: to the autopilot, the ground station is gone."""
        self.gcs_heartbeat = False

    def output_text(self) -> str:
        """What the plant and autopilot printed (for failure messages)."""
        self._out.flush()
        if hasattr(self._out, "seek"):
            try:
                self._out.seek(0)
                return self._out.read()[-6000:]
            except OSError:
                return ""
        return ""

    def processes_exited(self):
        return self._procs.poll() if self._procs else None

    # --- receiving ----------------------------------------------------------------------------------------------
    def pump(self, timeout: float = 0.0) -> None:
        """Take in everything that has arrived (waiting up to `timeout` wall seconds for the first of it)."""
        if timeout:
            self._truth_link.wait(timeout)
        if self.gcs_heartbeat and self.mav is not None and time.monotonic() >= self._heartbeat_due:
            self._heartbeat_due = time.monotonic() + GCS_HEARTBEAT_PERIOD_S
            self.mav.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        while True:
            # the truth first, again before each ground message: behind a backlog of telemetry, sim_time would
            # otherwise be the time the backlog started, not the time each message came in
            self._take_truth()
            msg = self.mav.recv_match(blocking=False)
            if msg is None:
                break
            kind = msg.get_type()
            if msg.get_srcSystem() != self.sysid and kind != "BAD_DATA":
                continue
            self.messages[kind] = msg
            if kind in self.collected:
                self.collected[kind].append(msg)
            stamp = getattr(msg, "time_boot_ms", None)
            if stamp is not None:
                if stamp / 1000.0 - self.link_time > TELEMETRY_GAP_S and self.link_time > 0:
                    self._event("link_lost", None)  # at the last telemetry before the silence
                    self.link_time = stamp / 1000.0
                    self._event("link_back", None)
                    for kind in ("mode", "current", "landed"):  # unknown since: the next report counts as a change
                        self._seen.pop(kind, None)
                self.link_time = max(self.link_time, stamp / 1000.0)
            if kind == "STATUSTEXT":
                self._statustext(msg)
            elif kind == "MISSION_ITEM_REACHED":
                self.reached.append(msg.seq)
                self._event("reached", msg.seq)
            elif kind == "MISSION_CURRENT":
                self._change("current", msg.seq)
            elif kind == "HEARTBEAT":
                self._change("armed", bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED))
                mode = Mode.from_custom_mode(msg.custom_mode)
                self._change("mode", mode.name if mode else str(msg.custom_mode))
            elif kind == "EXTENDED_SYS_STATE":
                self._change("landed", msg.landed_state)
            elif kind == "BATTERY_STATUS" and msg.battery_remaining >= 0:
                self._event("battery", msg.battery_remaining / 100.0)
            self._on_message(msg)

    def _take_truth(self) -> None:
        for msgid, values in _truth_messages(self._truth_link.sock):
            if msgid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                ms = values[0]
                if self.truth:
                    step = ms - round(self.truth[-1].t * 1000)
                    self.truth_gaps += max(0, step // TRUTH_PERIOD_MS - 1)
                t = ms / 1000.0
                self.sim_time = max(self.sim_time, t)
                self.truth.append(TruthSample(t, *values[1:]))
            else:
                self.attitude_truth.append((values[0] / 1e6, values[1:5]))

    def _event(self, kind: str, value) -> None:
        self.events.append(Event(self.link_time, kind, value))

    def _change(self, kind: str, value) -> None:
        if self._seen.get(kind, Ellipsis) != value:
            self._seen[kind] = value
            self._event(kind, value)

    def _statustext_done(self, text: str) -> None:
        self.statustexts.append(text)
        self._event("statustext", text)
        name = failsafe_name(text)
        if name:
            self._event("failsafe", name)

    @property
    def failsafes(self) -> list[str]:
        """The failsafes the autopilot announced, in order (names as in autopilot/failsafe.py)."""
        return [e.value for e in self.events if e.kind == "failsafe"]

    def _statustext(self, msg) -> None:
        """Reassemble MAVLink 2 chunked STATUSTEXT (id ≠ 0: pieces of 50 characters until a shorter one)."""
        if not msg.id:
            self._statustext_done(msg.text)
            return
        parts = self._chunks.setdefault(msg.id, [])
        parts.append(msg.text)
        if len(msg.text) < 50:
            self._statustext_done("".join(parts))
            del self._chunks[msg.id]

    def _on_message(self, msg) -> None:
        pass

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Pump until predicate() holds; `timeout` in simulated seconds from now."""
        start_sim, start_wall = self.sim_time, time.monotonic()
        while not predicate():
            self.pump(0.02)
            if predicate():
                return
            if self.sim_time - start_sim > timeout:
                raise SimulationTimeout(f"{what}: not within {timeout:g} s of sim time (t = {self.sim_time:.1f} s)")
            stalled = time.monotonic() - start_wall > timeout * (1.0 if self.lockstep else 1.0 / self.speed) + WALL_GUARD_S
            exited = self.processes_exited()
            if exited or stalled:
                why = f"the {exited[0]} exited ({exited[1]})" if exited else "the simulation stalled"
                raise SimulationTimeout(f"{what}: {why} at t = {self.sim_time:.1f} s\n" + self.output_text())

    def collect(self, kind: str) -> list:
        """From now on keep every `kind` message in the returned list (not just the latest)."""
        self.collected[kind] = []
        return self.collected[kind]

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

    # --- state helpers ------------------------------------------------------------------------------------------
    @property
    def position(self) -> TruthSample:
        """The latest ground truth."""
        return self.truth[-1]

    @property
    def start_position(self) -> TruthSample:
        return self.truth[0]

    def height(self) -> float:
        """Truth height gained since the start (m)."""
        return self.start_position.d - self.position.d

    def heartbeat(self):
        return self.messages.get("HEARTBEAT")

    @property
    def armed(self) -> bool:
        hb = self.heartbeat()
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> Mode | None:
        hb = self.heartbeat()
        return Mode.from_custom_mode(hb.custom_mode) if hb else None

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Until the autopilot reports itself armable (pre-arm checks pass)."""
        self.wait_until(lambda: "SYS_STATUS" in self.messages and self.messages["SYS_STATUS"]
                        .onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, timeout, "armable")

    def wait_altitude(self, height: float, tolerance: float = 0.5, timeout: float = 60.0) -> None:
        self.wait_until(lambda: self.truth and abs(self.height() - height) < tolerance, timeout,
                        f"height {height:g} ± {tolerance:g} m")

    def wait_position(self, north: float, east: float, tolerance: float = 0.5, timeout: float = 60.0) -> None:
        """Truth horizontal position relative to the start."""
        self.wait_until(lambda: self.truth and self.horizontal_distance(north, east) < tolerance, timeout,
                        f"position {north:g}, {east:g} ± {tolerance:g} m")

    def horizontal_distance(self, north: float, east: float) -> float:
        p, s = self.position, self.start_position
        return math.hypot(p.n - s.n - north, p.e - s.e - east)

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

    # --- commands -----------------------------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout: float = 5.0) -> int:
        """COMMAND_LONG; returns the COMMAND_ACK result (retries like a GCS, in wall time)."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(3):
            self.messages.pop("COMMAND_ACK", None)
            self.mav.mav.command_long_send(self.sysid, 1, command, 0, *p)
            deadline = time.monotonic() + max(1.0, timeout / 3)
            while time.monotonic() < deadline:
                self.pump(0.02)
                ack = self.messages.get("COMMAND_ACK")
                if ack is not None and ack.command == command:
                    return ack.result
        raise SimulationTimeout(f"no COMMAND_ACK for command {command}")

    def arm(self, force: bool = False) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET; returns the value the vehicle answers with."""
        from autopilot.gcs.telemetry import param_set_value, param_value_float
        from autopilot.params import BY_NAME, INT

        is_int = BY_NAME[name].kind == INT if name in BY_NAME else False
        kind = M.MAV_PARAM_TYPE_INT32 if is_int else M.MAV_PARAM_TYPE_REAL32
        self.mav.mav.param_set_send(self.sysid, 1, name.encode(), param_value_float(value, is_int), kind)
        msg = self.wait_message("PARAM_VALUE", lambda m: m.param_id == name, timeout=5.0)
        return param_set_value(msg.param_value, msg.param_type, is_int)

    def takeoff(self, height: float | None = None) -> int:
        if height is not None:
            self.set_param("MIS_TAKEOFF_ALT", height)
        return self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))

    def land(self) -> int:
        return self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))

    def return_to_launch(self) -> int:
        return self.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def set_mode(self, mode: Mode) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub)

    def request(self, kind: str, timeout: float = 10.0):
        """REQUEST_MESSAGE for `kind`; returns the message (raises if the command is refused)."""
        self.messages.pop(kind, None)
        result = self.command(M.MAV_CMD_REQUEST_MESSAGE, getattr(M, f"MAVLINK_MSG_ID_{kind}"))
        if result != M.MAV_RESULT_ACCEPTED:
            raise AssertionError(f"REQUEST_MESSAGE {kind} refused ({result})")
        return self.wait_message(kind, timeout=timeout, fresh=False)

    def global_position(self):
        return self.wait_message("GLOBAL_POSITION_INT", timeout=5.0)

    def home_position(self):
        return self.wait_message("HOME_POSITION", timeout=5.0, fresh=False)

    def offset_to_global(self, north: float, east: float) -> tuple[float, float]:
        """A point `north`, `east` metres from home, in degrees."""
        home = self.home_position()
        lat, lon = home.latitude * 1e-7, home.longitude * 1e-7
        return lat + north / 111_320.0, lon + east / (111_320.0 * math.cos(math.radians(lat)))

    def goto(self, north: float, east: float, height: float, speed: float = -1) -> int:
        """DO_REPOSITION to a point relative to home (m), at `height` above home."""
        home = self.home_position()
        lat, lon = self.offset_to_global(north, east)
        return self.command(M.MAV_CMD_DO_REPOSITION, speed, 0, 0, float("nan"), lat, lon,
                            home.altitude / 1000.0 + height)

    # --- missions -----------------------------------------------------------------------------------------------
    def upload(self, items: list[MissionItem], mission_type: int = MISSION, timeout: float = 10.0) -> int:
        """The MAVLink mission upload, as a GCS does it; returns the MISSION_ACK type."""
        self.messages.pop("MISSION_ACK", None)
        self.mav.mav.mission_count_send(self.sysid, 1, len(items), mission_type)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump(0.01)
            ack = self.messages.pop("MISSION_ACK", None)
            if ack is not None and ack.mission_type == mission_type:
                return ack.type
            request = self.messages.pop("MISSION_REQUEST_INT", None)
            if request is not None and request.mission_type == mission_type and request.seq < len(items):
                item = items[request.seq].with_seq(request.seq)
                self.mav.mav.send(item.to_message(self.sysid, 1))
        raise SimulationTimeout("mission upload: no MISSION_ACK")

    def download(self, mission_type: int = MISSION, timeout: float = 10.0) -> list[MissionItem]:
        self.messages.pop("MISSION_COUNT", None)
        self.mav.mav.mission_request_list_send(self.sysid, 1, mission_type)
        count = self.wait_message("MISSION_COUNT", timeout=timeout).count
        items = []
        for seq in range(count):
            self.messages.pop("MISSION_ITEM_INT", None)
            self.mav.mav.mission_request_int_send(self.sysid, 1, seq, mission_type)
            msg = self.wait_message("MISSION_ITEM_INT", lambda m: m.seq == seq, timeout=timeout)
            items.append(MissionItem.from_message(msg))
        self.mav.mav.mission_ack_send(self.sysid, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        return items

    def upload_mission(self, mission) -> None:
        """Upload a tools.mission_files.Mission as a ground station does: fence, rally points, then the items."""
        from quadsitl.mission_items import FENCE, RALLY

        for kind, items in ((FENCE, mission.fence_items()), (RALLY, mission.rally_items()),
                            (MISSION, mission.mission_items())):
            if items or kind == MISSION:
                result = self.upload(items, kind)
                if result != M.MAV_MISSION_ACCEPTED:
                    raise AssertionError(f"upload of mission_type {kind} refused: "
                                         f"{M.enums['MAV_MISSION_RESULT'][result].name}")

    def start_mission(self) -> int:
        return self.command(M.MAV_CMD_MISSION_START, 0, 0)
