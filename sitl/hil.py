"""The plant's side of PX4's simulator API: serve sensor frames, take actuator commands, advance physics.

One frame = HIL_SENSOR (+ HIL_GPS when a fix is due, + HIL_STATE_QUATERNION at the truth rate), then the command for
that frame, then `physics_rate / hil_rate` physics steps. Time is kept as PX4's lockstep keeps it:

- paced lockstep (the default, `speed` = X): each frame waits for the HIL_ACTUATOR_CONTROLS that answers it (its
  time_usec equals the frame's), and frames are paced to the wall clock times X. When the pair cannot keep up,
  simulation time falls behind the wall clock, never the control loop behind the physics: the flight is the same at
  any speed, only the achieved factor drops (said once, and in the stop line).
- lockstep as fast as possible (`speed` None): the same without the pacing.
- free-run (`free_run`, only when asked): frames leave on the wall-clock schedule whether answered or not and the
  newest command is used, for an autopilot that does not answer every frame. There, a peer silent for
  `link_timeout_s` of sim time is lost: the last command is held for `hold_s`, then the motors spin down.

Waiting blocks in the kernel after at most a brief poll, and no poll at all while polling does not pay (quadsitl.mavlink
Spin): a busy machine needs the CPU for the autopilot. A frame whose answer does not come
within RESEND_S of wall time is sent again, with backoff: the autopilot answers a repeated frame with its last answer
and changes nothing, so a lost datagram costs milliseconds, and no wall-clock timer changes the flight. Before the
first answer frame 0 is resent unchanged, so when the autopilot joins changes nothing either.

The plant is a UDP server. It pairs with the first peer that sends it a valid (CRC-checked) message of the simulator
API, or with a configured address, takes actuators only from it, ignores and counts everyone else, and never lets a
non-finite or out-of-range actuator value reach the physics.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from array import array
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadsitl.atmosphere import STANDARD_GRAVITY
from quadsitl.geodesy import GeoPoint
from quadsitl.mavlink import Address, Spin, UdpLink
from quadsitl.process import stop_requested
from quadsitl.rotations import quat_to_dcm
from sitl.sensors import SensorSuite
from sitl.vehicle import Plant
from sitl.wind import WindModel

PLANT_COMPID = 51  # no standard component id for a simulator; PX4 ignores the plant's ids
HANDSHAKE_RESEND_S = 0.02  # frame 0 again this often until an autopilot answers
# A frame unanswered for longer than the answers usually take (TCP's retransmission timeout: smoothed wait + 4 × its
# variation, within these bounds) is sent again: its datagram or the answer's was lost; then again after twice as
# long each time, up to RESEND_MAX_S. Answers come in ~0.1 ms on a quiet machine: a lost datagram costs about that.
RESEND_MIN_S, RESEND_START_S, RESEND_MAX_S = 0.0003, 0.004, 0.25
SILENCE_SAY_S = 30.0  # lockstep: an autopilot silent this long (wall) is said to be silent, and waited for
LATE_REBASE_S = 0.05  # paced: a frame this late (wall) moves the schedule instead of rushing to catch up
ACHIEVED_WINDOW_S = 2.0  # paced: the achieved speed factor is judged over this much wall time
MOTOR_CONTROL_RANGE = (0.0, 1.0)  # PX4 pwm_out_sim: non-reversible motors are 0..1


@dataclass
class HilConfig:
    host: str = "127.0.0.1"
    port: int = 4560
    sysid: int = 1
    hil_rate_hz: float = 250.0
    speed: float | None = 1.0  # wall-clock pace (real-time factor); None: as fast as the autopilot answers
    free_run: bool = False  # frames on the wall clock whether answered or not; the newest command is used
    peer: Address | None = None  # the autopilot to pair with; None = the first simulator-API peer that writes
    link_timeout_s: float = 1.0  # free-run: sim time without an answer before the link is lost
    hold_s: float = 0.5
    duration_s: float | None = None  # stop after this much sim time
    truth_rate_hz: float = 50.0  # HIL_STATE_QUATERNION to the autopilot (it may ask for more)
    observers: list[Address] = field(default_factory=list)  # get a truth copy every frame (tests, tools)
    quiet: bool = False

    @property
    def lockstep(self) -> bool:
        """Each frame waits for its answer (paced or not)."""
        return not self.free_run

    @property
    def mode(self) -> str:
        pace = "as fast as possible" if self.speed is None else f"paced ×{self.speed:g}"
        return f"free-run ×{self.speed or 1:g}" if self.free_run else f"lockstep, {pace}"


@dataclass
class HilStats:
    frames: int = 0
    ignored_peers: int = 0  # messages from addresses other than the paired autopilot
    dropped_actuators: int = 0  # HIL_ACTUATOR_CONTROLS with non-finite values
    clamped_actuators: int = 0  # ... with values outside 0..1, clamped
    link_losses: int = 0
    stale_actuators: int = 0  # answers to frames already past (repeats of a resent frame's answer)
    resends: int = 0  # lockstep frames sent again for want of an answer
    silences: int = 0  # lockstep waits longer than SILENCE_SAY_S
    lateness_s: array = field(default_factory=lambda: array("d"))
    wall_s: float = 0.0
    sim_s: float = 0.0
    paired_wall: float | None = None  # wall clock at the first answered frame
    paired_sim_s: float = 0.0
    end_wall: float = 0.0
    paired_cpu: float = 0.0  # process CPU time at the first answered frame
    end_cpu: float = 0.0
    waiting_s: float = 0.0  # lockstep: wall time spent waiting for the autopilot's answers
    waits: array = field(default_factory=lambda: array("d"))
    achieved_below: float | None = None  # paced: the achieved factor, if it fell below 90 % of the asked one

    def summary(self) -> dict:
        late = np.frombuffer(self.lateness_s, dtype=float) if len(self.lateness_s) else np.zeros(1)
        paired_wall = self.end_wall - self.paired_wall if self.paired_wall is not None else 0.0
        paired_sim = self.sim_s - self.paired_sim_s
        return {
            "frames": self.frames,
            "sim_s": self.sim_s,
            "wall_s": self.wall_s,
            # from the first frame the autopilot answered: start-up waits do not count
            "realtime_factor": paired_sim / paired_wall if paired_wall > 0 else 0.0,
            "paired_wall_s": paired_wall,
            "paired_sim_s": paired_sim,
            # the same interval on the system's monotonic clock, for a benchmark that pauses the processes
            "paired_monotonic_s": self.paired_wall if self.paired_wall is not None else 0.0,
            "end_monotonic_s": self.end_wall,
            "cpu_s": self.end_cpu - self.paired_cpu if self.paired_wall is not None else 0.0,
            "waiting_for_autopilot_s": self.waiting_s,
            "answer_wait_p50_us": float(np.percentile(np.frombuffer(self.waits), 50) * 1e6) if self.waits else 0.0,
            "answer_wait_p90_us": float(np.percentile(np.frombuffer(self.waits), 90) * 1e6) if self.waits else 0.0,
            "answer_wait_p99_us": float(np.percentile(np.frombuffer(self.waits), 99) * 1e6) if self.waits else 0.0,
            "lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
            "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "lateness_max_ms": float(late.max() * 1e3),
            "ignored_peer_messages": self.ignored_peers,
            "dropped_actuator_messages": self.dropped_actuators,
            "clamped_actuator_messages": self.clamped_actuators,
            "link_losses": self.link_losses,
            "stale_actuator_messages": self.stale_actuators,
            "resent_frames": self.resends,
            "silences": self.silences,
        }


class HilServer:
    def __init__(self, plant: Plant, sensors: SensorSuite, wind: WindModel, home: GeoPoint, config: HilConfig,
                 tap=None):
        self.plant, self.sensors, self.wind, self.home, self.c = plant, sensors, wind, home, config
        self.link = UdpLink("hil", config.sysid, PLANT_COMPID, local=(config.host, config.port),
                            remote=config.peer, learn_peer=False, tap=tap)
        self.observers = UdpLink("truth", config.sysid, PLANT_COMPID) if config.observers else None
        self.frame_hooks: list = []  # called once per frame as hook(server, sensor frame), before the physics step
        self.sent_us: int | None = None  # the time of the last frame sent (see run)
        physics_rate = 1.0 / plant.dt
        ratio = physics_rate / config.hil_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError(f"physics rate {physics_rate:g} Hz must be a whole multiple of the HIL rate "
                             f"{config.hil_rate_hz:g} Hz")
        self.steps_per_frame = int(round(ratio))
        self.frame_us = int(round(1e6 / config.hil_rate_hz))
        self.truth_period_us = int(round(1e6 / config.truth_rate_hz)) if config.truth_rate_hz > 0 else 0
        self.stats = HilStats()
        self._resend = ResendTimer()
        self._spin = Spin()
        self.command = np.zeros(plant.model.airframe.rotor_count)
        self.armed = False
        self.answered_us = -1  # time_usec of the newest actuator message from the peer
        self.last_answer_wall = None
        self.last_answer_sim_us = 0
        self.lost = False
        self._warned: set[str] = set()
        self.wind_ned = np.zeros(3)
        self.frame = None  # the sensor frame of the current state (sampled at the end of the previous step)
        self._step_frame = sensors.frame_stepper(plant, self.steps_per_frame)
        self.time_us = 0
        self._heartbeat_due_us = 0
        self._truth_due_us = 0
        self._battery_due_us = 0

    # --- messages ------------------------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        if not self.c.quiet:
            print(f"plant: {text}", file=sys.stderr, flush=True)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.say(text)

    @staticmethod
    def sensor_values(f) -> tuple:
        """The HIL_SENSOR of a sensor frame, as its wire values (UdpLink.send_values): hPa, no differential
        pressure, sensor id 0."""
        r = f.readings
        return (f.time_us, *r[0:9], r[9] / 100.0, 0.0, r[10], r[11], int(r[12]), 0)

    @staticmethod
    def gps_message(g):
        vn, ve, vd = g.vel_ned
        ground = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) if ground > 0.2 else 65535
        return mavlink.MAVLink_hil_gps_message(
            g.time_usec, g.fix_type, int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
            int(round(g.alt_m * 1000)), int(round(g.eph_m * 100)), int(round(g.epv_m * 100)),
            min(int(round(ground * 100)), 65534), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), cog,
            g.satellites, 0, 0)

    def truth_message(self):
        p = self.plant
        lat, lon, alt = self.sensors.frame.to_geodetic(p.position_ned)
        x = p.x.tolist()  # Python floats: numpy scalars cost a microsecond a field here
        vn, ve, vd = x[3:6]
        an, ae, ad = p.specific_force_body.tolist()
        wn, we, wd = self.wind_ned.tolist()
        airspeed = math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2)
        mg = 1000.0 / STANDARD_GRAVITY
        return mavlink.MAVLink_hil_state_quaternion_message(
            self.time_us, x[6:10], *x[10:13], int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), min(int(airspeed * 100), 65535),
            min(int(airspeed * 100), 65535), _i16(an * mg), _i16(ae * mg), _i16(ad * mg))

    def battery_message(self):
        p = self.plant
        battery = p.model.battery
        cells = battery.cells
        cell_mv = min(int(round(p.battery_voltage / cells * 1000)), 65534)
        voltages = [cell_mv] * min(cells, 10) + [65535] * (10 - min(cells, 10))
        consumed_mAh = int(round(p.charge_drawn_Ah * 1000))
        remaining = int(round(max(0.0, min(1.0, p.state_of_charge)) * 100))
        return mavlink.MAVLink_battery_status_message(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
            _i16(p.battery_current * 100), consumed_mAh, int(p.charge_drawn_Ah * 3600 * p.battery_voltage / 100),
            remaining)

    def _send_frame(self) -> bytes:
        """Send this frame's messages (its sensor frame was sampled with the last physics step); return the
        HIL_SENSOR bytes.

        HIL_GPS goes before HIL_SENSOR, the message an autopilot answers, so the fix is in by then. What follows the
        sensor frame (truth, battery, heartbeat, observers) is sent while the autopilot computes its answer; it still
        reaches the autopilot before the next frame, in the same order every time.
        """
        f = self.frame
        if f.gps is not None:
            self.link.send(self.gps_message(f.gps))
        data = self.link.send_values(mavlink.MAVLink_hil_sensor_message, self.sensor_values(f))
        truth = None
        if self.truth_period_us and self.time_us >= self._truth_due_us:
            self._truth_due_us = self.time_us + self.truth_period_us
            truth = self.truth_message()
            self.link.send(truth)
        if self.time_us >= self._battery_due_us:
            self._battery_due_us = self.time_us + 100_000
            self.link.send(self.battery_message())
        if self.time_us >= self._heartbeat_due_us:
            self._heartbeat_due_us = self.time_us + 1_000_000
            self.link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID,
                                                             0, 0, mavlink.MAV_STATE_ACTIVE, 3))
        if self.observers:
            truth = truth or self.truth_message()
            local = mavlink.MAVLink_local_position_ned_message(self.time_us // 1000, *self.plant.x[0:6].tolist())
            frames = (self.observers.pack(truth), self.observers.pack(local))  # one numbering for all observers
            for addr in self.c.observers:
                for data in frames:
                    self.observers.send_bytes(data, addr)
        return data

    def _take_messages(self) -> bool:
        """Read everything waiting; apply actuator messages from the peer. True if one answered the current frame."""
        answered = False
        for msg, addr in self.link.receive():
            kind = msg.get_type()
            if self.link.remote is None:
                if not _speaks_simulator_api(msg):
                    self.stats.ignored_peers += 1
                    self._warn_once(f"unpaired{addr}", f"ignoring {kind} from {addr[0]}:{addr[1]}: not a message of "
                                                       "the simulator API (expected HIL_ACTUATOR_CONTROLS or HEARTBEAT)")
                    continue
                self.link.remote = addr
                self.say(f"paired with the autopilot at {addr[0]}:{addr[1]}")
            elif addr != self.link.remote:
                self.stats.ignored_peers += 1
                self._warn_once(f"peer{addr}", f"ignoring MAVLink from {addr[0]}:{addr[1]} (paired with "
                                               f"{self.link.remote[0]}:{self.link.remote[1]})")
                continue
            if kind == "HIL_ACTUATOR_CONTROLS":
                if self._apply_actuators(msg):
                    answered = True
            elif kind == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                self._set_interval(msg)
        return answered

    def _set_interval(self, msg) -> None:
        if int(msg.param1) == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            interval = msg.param2
            self.truth_period_us = 0 if interval < 0 else int(interval) if interval > 0 else int(1e6 / 50)

    def _apply_actuators(self, msg) -> bool:
        """Take a command; True if it answers the current frame. An answer to a frame already past (the repeat of a
        resent frame's answer, or one overtaken in free-run) changes nothing."""
        if msg.time_usec < (self.time_us if self.c.lockstep else self.answered_us):
            self.stats.stale_actuators += 1
            return False
        n = len(self.command)
        values = msg.controls[:n]
        if not all(map(math.isfinite, values)):
            self.stats.dropped_actuators += 1
            self._warn_once("nonfinite", f"dropped HIL_ACTUATOR_CONTROLS with non-finite motor values {values} "
                                         "(expected numbers in 0..1); keeping the previous command")
            return False
        lo, hi = MOTOR_CONTROL_RANGE
        if min(values) < lo or max(values) > hi:
            self.stats.clamped_actuators += 1
            self._warn_once("range", f"clamped HIL_ACTUATOR_CONTROLS motor values {values} to {lo}..{hi}")
        self.armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.command = np.array([min(hi, max(lo, v)) for v in values] if self.armed else [0.0] * n)
        if self.stats.paired_wall is None:
            self.stats.paired_wall, self.stats.paired_sim_s = time.monotonic(), self.time_us * 1e-6
            self.stats.paired_cpu = time.process_time()
        self.answered_us = max(self.answered_us, int(msg.time_usec))
        self.last_answer_wall = time.monotonic()
        self.last_answer_sim_us = self.time_us
        if self.lost:
            self.lost = False
            self.say(f"autopilot link back at t={self.time_us / 1e6:.2f} s")
        return True

    # --- the loop ------------------------------------------------------------------------------------------------
    def _lose_link(self, why: str) -> None:
        if not self.lost:
            self.lost = True
            self.stats.link_losses += 1
            self.say(f"autopilot link lost at t={self.time_us / 1e6:.2f} s ({why}); holding the last command for "
                     f"{self.c.hold_s:g} s, then spinning the motors down")

    def _effective_command(self) -> np.ndarray:
        if self.lost and self.time_us - self.last_answer_sim_us > self.c.hold_s * 1e6:
            return np.zeros_like(self.command)
        return self.command

    def _wait_for_answer(self, frame_bytes: bytes) -> None:
        """Lockstep: block until the actuator message for this frame arrives, sending the frame again while it
        does not (with backoff). Only the wall time it took is recorded: nothing here changes the flight."""
        waited_since = time.monotonic()
        interval = self._resend.timeout() if self.answered_us >= 0 else HANDSHAKE_RESEND_S
        resend_at, silent_said, resent = waited_since + interval, False, False
        try:
            while True:  # waits first: the answer cannot be in before the autopilot has seen the frame
                if self.link.wait(max(0.0, resend_at - time.monotonic()), self._spin) and self._take_messages():
                    break
                now = time.monotonic()
                if now >= resend_at:
                    self.link.send_bytes(frame_bytes)
                    resent = True
                    if self.answered_us >= 0:
                        self.stats.resends += 1
                        interval = min(2 * interval, RESEND_MAX_S)
                    resend_at = now + interval
                if not silent_said and now - waited_since > SILENCE_SAY_S:
                    silent_said = True
                    self.stats.silences += 1
                    whom = "no autopilot has answered yet" if self.answered_us < 0 else \
                        f"the autopilot has not answered the frame at t={self.time_us / 1e6:.3f} s"
                    self.say(f"{whom} for {SILENCE_SAY_S:g} s of wall time; still waiting (lockstep: simulation "
                             "time stands still until it does)")
            if silent_said:
                self.say(f"the autopilot answered after {time.monotonic() - waited_since:.1f} s; going on")
            if not resent:  # a clean sample of how long answers take
                self._resend.sample(time.monotonic() - waited_since)
        finally:
            waited = time.monotonic() - waited_since
            self.stats.waiting_s += waited
            self.stats.waits.append(waited)

    def _wait_for_peer(self) -> None:
        """Before pairing: block until someone writes (lockstep serves no frames to nobody)."""
        self.link.wait(0.25)
        self._take_messages()

    def _check_free_run_link(self) -> None:
        self._take_messages()
        if not self.lost and self.link.remote is not None and self.last_answer_wall is not None:
            if self.time_us - self.last_answer_sim_us > self.c.link_timeout_s * 1e6:
                self._lose_link(f"nothing for {self.c.link_timeout_s:g} s of sim time")

    def prepare(self) -> None:
        """Compile (or load) the physics and sensor kernels before serving: a throwaway frame on a copy of the
        vehicle, so that the first frame an autopilot sees is not seconds late and nothing of the flight changes."""
        if self.frame is None:
            self.frame = self.sensors.sample_plant(self.time_us, self.plant)
        plant, sensors = copy.deepcopy((self.plant, self.sensors))
        sensors.frame_stepper(plant, self.steps_per_frame)(self.wind_ned, self.time_us + self.frame_us)

    def run(self) -> HilStats:
        c, stats = self.c, self.stats
        end_us = None if c.duration_s is None else int(round(c.duration_s * 1e6))
        wall0 = time.monotonic()
        pace = Pace(c.speed, self.say)
        if self.frame is None:
            self.frame = self.sensors.sample_plant(self.time_us, self.plant)
        try:
            while end_us is None or self.time_us < end_us:
                if stop_requested():  # a stop whose KeyboardInterrupt a callback swallowed
                    raise KeyboardInterrupt
                if self.link.remote is None and c.lockstep:
                    self._wait_for_peer()
                    pace.restart(self.time_us)
                    continue
                frame_bytes = self._send_frame() if self.link.remote is not None else b""
                # the air over the coming step depends on time and height only: work it out while the autopilot does
                self.wind_ned = self.wind.velocity(self.time_us * 1e-6, -float(self.plant.position_ned[2]))
                self.sent_us = self.time_us
                if c.lockstep:
                    self._wait_for_answer(frame_bytes)
                else:
                    self._check_free_run_link()
                for hook in self.frame_hooks:
                    hook(self, self.frame)
                self.plant.set_command(self._effective_command())
                self.time_us += self.frame_us
                self.frame = self._step_frame(self.wind_ned, self.time_us)  # the physics, and the next frame's sensors
                stats.frames += 1
                late = pace.wait_until(self.time_us)
                if late is not None:
                    stats.lateness_s.append(late)
        finally:
            stats.end_wall = time.monotonic()
            stats.end_cpu = time.process_time()
            stats.wall_s = stats.end_wall - wall0
            stats.sim_s = self.time_us * 1e-6
            stats.achieved_below = pace.fell_below
        return stats

    def vehicle_summary(self) -> dict:
        """How the flight ended, in truth: touchdowns and their speeds, final tilt, battery (for mission checks)."""
        p = self.plant
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(quat_to_dcm(p.attitude)[2, 2])))))
        return {
            "touchdowns": int(p.contact[2]),
            "max_touchdown_speed_m_s": float(p.contact[3]),
            "last_touchdown_speed_m_s": float(p.contact[1]),
            "last_touchdown_time_s": float(p.contact[4]),
            "final_tilt_deg": tilt,
            "final_position_ned_m": [float(v) for v in p.position_ned],
            "final_state_of_charge": p.state_of_charge,
            "charge_drawn_Ah": p.charge_drawn_Ah,
        }

    def close(self) -> None:
        self.link.close()
        if self.observers:
            self.observers.close()


def _speaks_simulator_api(msg) -> bool:
    """What an autopilot sends the plant (CRC-checked by the parser): its HIL_ACTUATOR_CONTROLS, or the HEARTBEAT and
    SET_MESSAGE_INTERVAL it sends before its first frame. A stranger's bytes pair with nothing."""
    kind = msg.get_type()
    return kind in ("HIL_ACTUATOR_CONTROLS", "HEARTBEAT") or (
        kind == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)


class ResendTimer:
    """When to send an unanswered lockstep frame again (RFC 6298's estimator, on the answers' wall-clock waits)."""

    def __init__(self):
        self.srtt, self.rttvar = RESEND_START_S / 3, RESEND_START_S / 3

    def sample(self, wait_s: float) -> None:
        self.rttvar += 0.25 * (abs(self.srtt - wait_s) - self.rttvar)
        self.srtt += 0.125 * (wait_s - self.srtt)

    def timeout(self) -> float:
        return min(RESEND_MAX_S, max(RESEND_MIN_S, self.srtt + 4 * self.rttvar))


class Pace:
    """Frames to the wall clock times `speed` (None: no pacing). A frame later than LATE_REBASE_S moves the schedule
    on instead of rushing to catch up: simulation time falls behind the wall clock, and the achieved factor, judged
    over ACHIEVED_WINDOW_S, is said once when it first drops below 90 % of the asked one."""

    def __init__(self, speed: float | None, say):
        self.speed, self.say = speed, say
        self.fell_below: float | None = None  # the achieved factor when it was said, if it was
        self.restart(0)

    def restart(self, t_us: int) -> None:
        now = time.monotonic()
        self.origin = (now, t_us)
        self.window = (now, t_us)

    def wait_until(self, t_us: int) -> float | None:
        """Sleep until frame t_us is due; how late it was (s), None when not paced."""
        if self.speed is None:
            return None
        target = self.origin[0] + (t_us - self.origin[1]) * 1e-6 / self.speed
        now = time.monotonic()
        if target > now:
            time.sleep(target - now)
            return 0.0
        late = now - target
        if late > LATE_REBASE_S:
            self.origin = (now, t_us)
        if now - self.window[0] >= ACHIEVED_WINDOW_S:
            achieved = (t_us - self.window[1]) * 1e-6 / (now - self.window[0])
            self.window = (now, t_us)
            if achieved < 0.9 * self.speed and self.fell_below is None:
                self.fell_below = achieved
                self.say(f"running at ×{achieved:.2f} of the ×{self.speed:g} asked: the autopilot or this machine "
                         "cannot keep up, so simulation time falls behind the wall clock (the flight is unchanged)")
        return late


def _i16(value: float) -> int:
    return int(max(-32768, min(32767, round(value))))
