"""Script simulated flights from Python: start a vehicle, talk MAVLink to it, wait on the simulation clock.

    from tools.simulation import Simulation
    with Simulation(lockstep=True, seed=1) as sim:
        sim.wait_ready()
        sim.arm(); sim.takeoff(10)
        sim.wait_altitude(10, tolerance=0.5, timeout=60)

The context manager starts the real plant and autopilot processes on free ports and always stops them, even when the
block fails (processes.py). Every `wait_*` timeout counts simulated seconds, read from the plant's ground truth
(truth.py), with a wall-clock guard in case the simulation itself stalls (waits.py). The truth trajectory is kept for
checks afterwards, and so are the autopilot's events (`events`: STATUSTEXT, failsafes, mode, armed and landed changes,
mission items reached), each stamped with the sim time the autopilot's own telemetry carried when it arrived
(ground.py). Commands and mission transfers go as a ground station sends them (commands.py). After the block:
`plant_stats` (the plant's --stats summary: touchdowns, impact speed, battery) and `log_files()` (the MCAP logs, when
`log_dir` is given).

World and fault options (noise scale, battery, faults, gusts, mass/inertia scale, GCS link loss) map onto the plant's
and the autopilot's command-line options; `gcs_heartbeat=True` makes this process send GCS heartbeats (2 Hz of wall
time, as a ground station does at 1 Hz) until `stop_heartbeats()`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.modes import Mode
from tools.launch import free_udp_port
from tools.simulation.commands import Commands
from tools.simulation.ground import GCS_SYSID, Event, GroundLink, failsafe_name
from tools.simulation.processes import VehicleRun
from tools.simulation.truth import TruthSample, TruthStream
from tools.simulation.waits import SimulationTimeout, Waits

__all__ = ["Simulation", "SimulationTimeout", "Event", "TruthSample", "failsafe_name"]

M = mavlink
START_TIMEOUT_S = 60.0  # wall: from starting the processes to the autopilot's first HEARTBEAT


@dataclass
class Simulation(Commands, Waits):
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
    signing_key: str | None = None  # MAVLink 2 signing: the autopilot's --signing-key, and this side signs too
    flavour: str = "px4"  # "ardupilot": ArduCopter on the wire (home CMAC unless given; TCP server on `tcp_port`)

    def __post_init__(self):
        self.ground = GroundLink()
        if self.flavour == "ardupilot":
            from autopilot.gcs.ardupilot import mode_of

            self.ground.mode_of, self.ground.seq_offset = mode_of, 1
        self.truth_stream = TruthStream()
        self.plant_stats: dict = {}
        self._run: VehicleRun | None = None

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
        self.sim_port, self.gcs_port, self.api_port = free_udp_port(), free_udp_port(), free_udp_port()
        # ardupilot: the TCP server, on a number free for UDP in a range TCP rarely uses
        self.tcp_port = free_udp_port() if self.flavour == "ardupilot" else None
        truth_port = self.truth_stream.open(GCS_SYSID)
        self._run = VehicleRun(self, (self.sim_port, self.gcs_port, self.api_port), truth_port)
        self.spec = self._run.spec
        self._run.start()
        self.sysid = self.spec.ports.sysid
        self.ground.connect(self.gcs_port, self.sysid)
        deadline = time.monotonic() + START_TIMEOUT_S
        while "HEARTBEAT" not in self.messages:
            self.pump(0.1)
            exited = self.processes_exited()
            if exited:
                raise SimulationTimeout(f"the {exited[0]} exited ({exited[1]}) while starting:\n" + self.output_text())
            if time.monotonic() > deadline:
                raise SimulationTimeout(f"no HEARTBEAT from the autopilot within {START_TIMEOUT_S:g} s of starting:\n"
                                        + self.output_text())
        if self.tcp_port is not None:
            self._wait_tcp(deadline)
        if self.signing_key:  # now: pymavlink starts a new codec when it first sees MAVLink 2, and the key with it
            from autopilot.gcs.signing import key_from_text

            self.mav.setup_signing(key_from_text(self.signing_key), sign_outgoing=True)

    def _wait_tcp(self, deadline: float) -> None:
        """Until the autopilot's TCP server takes connections (it binds after the herald's first HEARTBEAT)."""
        import socket

        while True:
            try:
                socket.create_connection(("127.0.0.1", self.tcp_port), timeout=1.0).close()
                return
            except OSError:
                self.pump(0.1)
            if self.processes_exited() or time.monotonic() > deadline:
                raise SimulationTimeout(f"the autopilot's TCP server on port {self.tcp_port} did not start:\n"
                                        + self.output_text())

    def stop(self) -> None:
        if self._run is not None:
            self.plant_stats = self._run.stop() or self.plant_stats
        self.ground.close()
        self.truth_stream.close()

    def log_files(self) -> list[Path]:
        """The MCAP logs the two processes wrote (complete after stop(); empty without log_dir)."""
        return sorted(Path(self.log_dir).glob("*.mcap")) if self.log_dir is not None else []

    def stop_heartbeats(self) -> None:
        """Stop sending GCS heartbeats: to the autopilot, the ground station is gone."""
        self.gcs_heartbeat = False

    def output_text(self) -> str:
        """What the plant and autopilot printed (for failure messages)."""
        return self._run.output_text() if self._run is not None else ""

    def processes_exited(self) -> tuple[str, int] | None:
        return self._run.exited() if self._run is not None else None

    # --- receiving ----------------------------------------------------------------------------------------------
    def pump(self, timeout: float = 0.0) -> None:
        """Take in everything that has arrived (waiting up to `timeout` wall seconds for the first of it)."""
        if timeout:
            self.truth_stream.wait(timeout)
        if self.gcs_heartbeat:
            self.ground.heartbeat_if_due()
        # the truth first, again before each ground message: behind a backlog of telemetry, sim_time would otherwise
        # be the time the backlog started, not the time each message came in
        self.ground.on_message = self._on_message
        self.ground.take(before_each=self.truth_stream.take)

    def _on_message(self, msg) -> None:
        """Every message the vehicle sends the ground station, as it arrives: a hook for subclasses."""

    def collect(self, kind: str) -> list:
        """From now on keep every `kind` message in the returned list (not just the latest)."""
        self.collected[kind] = []
        return self.collected[kind]

    # what the ground heard (ground.py) and the truth (truth.py), under the names the API has always had
    mav = property(lambda self: self.ground.mav)
    messages = property(lambda self: self.ground.messages)
    collected = property(lambda self: self.ground.collected)
    statustexts = property(lambda self: self.ground.statustexts)
    reached = property(lambda self: self.ground.reached)
    link_time = property(lambda self: self.ground.link_time)
    truth = property(lambda self: self.truth_stream.samples)
    attitude_truth = property(lambda self: self.truth_stream.attitude)
    sim_time = property(lambda self: self.truth_stream.sim_time)
    truth_gaps = property(lambda self: self.truth_stream.gaps)

    @property
    def events(self) -> list[Event]:
        return self.ground.events

    @events.setter
    def events(self, events: list[Event]) -> None:
        self.ground.events = events

    @property
    def failsafes(self) -> list[str]:
        """The failsafes the autopilot announced, in order (names as autopilot.failsafe.Failsafe)."""
        return [e.value for e in self.events if e.kind == "failsafe"]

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

    def horizontal_distance(self, north: float, east: float) -> float:
        """Truth horizontal distance (m) from the point `north`, `east` m from the start."""
        p, s = self.position, self.start_position
        return math.hypot(p.n - s.n - north, p.e - s.e - east)

    def heartbeat(self):
        return self.messages.get("HEARTBEAT")

    @property
    def armed(self) -> bool:
        hb = self.heartbeat()
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> Mode | None:
        hb = self.heartbeat()
        return self.ground.mode_of(hb.custom_mode) if hb else None
