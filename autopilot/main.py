"""`quadsitl autopilot`: the flight software process, the client end of PX4's simulator API.

Its clock is the HIL_SENSOR timestamp: one sensor frame in, one estimator/commander/controller iteration, one
HIL_ACTUATOR_CONTROLS out (stamped with the frame's time, as the lockstep contract wants).
"""

from __future__ import annotations

import argparse
import sys
import time

from quadsitl import options
from quadsitl.mavlink import idle_step
from quadsitl.ports import GCS_PORT, HOST, InstancePorts

GCS_LOCAL_PORT, API_LOCAL_PORT = 18570, 14580  # PX4 SITL's local ports for its GCS and API links (+ instance)
LOCKSTEP_SPIN_S = 0.002  # how long to poll for the next frame in lockstep before sleeping
LOCKSTEP_GAP_S = 0.001  # frames closer than this (wall) mean lockstep
CPU_SAMPLE_FRAMES = 64  # frames between reads of the process CPU time for --stats (it misses at most this many)


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_instance_argument(p)
    p.add_argument("--params", metavar="FILE",
                   help="the vehicle's parameters (QGroundControl .params format: rotor geometry, hover thrust, "
                        "thrust curve, gains), as `quadsitl up` derives them from the plant's airframe; default: "
                        "the defaults, which describe the default airframe")
    p.add_argument("--plant", metavar="HOST:PORT", default=None,
                   help="the simulator to connect to (default 127.0.0.1:4560 + instance)")
    p.add_argument("--estimator", choices=("sensors", "truth"), default="sensors",
                   help="estimate from the sensors (default) or use the simulator's ground truth")
    p.add_argument("--script", metavar="STEPS", help="fly these steps on the sim clock, e.g. 'arm; takeoff 10; land'")
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="set a parameter at start (repeatable)")
    p.add_argument("--gcs-port", type=int, default=None, metavar="PORT",
                   help="send GCS telemetry to 127.0.0.1:PORT (default 14550: QGroundControl, MAVProxy)")
    p.add_argument("--api-port", type=int, default=None, metavar="PORT",
                   help="send API telemetry to 127.0.0.1:PORT (default 14540 + instance: MAVSDK)")
    p.add_argument("--mavlink", metavar="URL", action="append", default=[],
                   help="extra ground link: udpout:HOST:PORT (we send first) or udpin:HOST:PORT (we listen)")
    p.add_argument("--no-gcs", action="store_true", help="no ground links at all")
    p.add_argument("--gcs-loss", metavar="AT:DURATION", default=None,
                   help="fault: the ground links carry nothing from AT for DURATION s of sim time")
    p.add_argument("--param-file", metavar="FILE", help="where changed parameters persist "
                   "(default ~/.local/state/quadsitl/params-instanceI.json, or $QUADSITL_STATE_DIR)")
    p.add_argument("--no-param-file", action="store_true", help="start from defaults and save nothing")
    options.add_log_arguments(p, rate=options.AUTOPILOT_LOG_RATE_HZ)
    p.add_argument("--no-log-hil", action="store_true",
                   help="leave the simulator link out of this log: our plant's log has it, both ways (quadsitl up "
                        "and the Python API pass this when both processes log)")
    p.add_argument("--stats", metavar="FILE", help="write frame and CPU statistics as JSON on exit")
    p.add_argument("--quiet", action="store_true", help="no event lines on stderr")


def parse_param_overrides(items: list[str]) -> dict[str, float]:
    from quadsitl.errors import UserError

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise UserError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UserError(f"--param {item!r}: value must be a number") from None
    return out


class Autopilot:
    def __init__(self, vehicle, params, make_estimator, plant_address, sysid: int, script=None,
                 quiet: bool = False, param_file=None):
        from pymavlink.dialects.v20 import common as mavlink

        from quadsitl.mavlink import UdpLink

        self.mavlink = mavlink
        self.vehicle, self.params, self.make_estimator = vehicle, params, make_estimator
        self.airframe = vehicle  # the name the log recorder and the ground link's telemetry read it by
        self.sysid = sysid
        self.quiet = quiet
        self.param_file = param_file
        self.hil = UdpLink("hil", sysid, 1, remote=plant_address, learn_peer=False)
        self.script = script
        self.n = vehicle.rotor_count
        self._unused_controls = (0.0,) * (16 - self.n)
        self.gcs = None  # the ground interface attaches itself here
        self.frame_hooks = []  # called after each frame (logging, ...)
        self.idle_hooks = []  # deferred work (logging): hook() does one piece, True if it did any
        self._gcs_due_us = None  # the frame whose ground-link update is still to do
        self.load = 0.0  # share of wall time spent computing frames (SYS_STATUS.load)
        self.first_frame_cpu: float | None = None
        self.last_frame_cpu = 0.0
        self._busy = 0.0
        self._load_wall = time.monotonic()
        self._restart = False
        self._boot()

    def _boot(self) -> None:
        """The flight software's state, fresh (at start and on PREFLIGHT_REBOOT_SHUTDOWN)."""
        from autopilot.commander import Commander
        from autopilot.control.cascade import FlightController
        from autopilot.failsafe import Failsafes

        self.params.forget_listeners()
        self.estimator = self.make_estimator(self.params)
        self.controller = FlightController(self.params, self.n)
        self.commander = Commander(self.params, self.controller, self.estimator, on_event=self._print_event)
        self.failsafes = Failsafes(self)
        self.last_us: int | None = None
        self.last_answer: bytes | None = None
        self.last_frame_wall = None
        self.frame_gap_wall = 1.0  # smoothed wall time between frames: tells lockstep from real-time pacing
        self.link_lost = False
        self.frames = 0
        if self.gcs is not None:
            self.gcs.rebind(self)

    def write_stats(self, path: str) -> None:
        import json

        cpu = (self.last_frame_cpu - self.first_frame_cpu) if self.first_frame_cpu is not None else 0.0
        with open(path, "w") as f:
            json.dump({"frames": self.frames, "sim_s": (self.last_us or 0) * 1e-6, "cpu_s": cpu}, f, indent=2)

    def request_restart(self) -> None:
        self._restart = True

    def save_params(self, names: set[str]) -> None:
        if self.param_file is not None:
            from autopilot.param_store import save

            save(self.params, self.param_file, names)

    def _print_event(self, event) -> None:
        if not self.quiet:
            print(f"autopilot: [{event.time_us / 1e6:9.3f}] {event.text}", file=sys.stderr, flush=True)
        if self.gcs is not None:
            self.gcs.statustext(event)

    # --- the HIL link -------------------------------------------------------------------------------------------
    def _hello(self) -> None:
        """Until frames flow, tell the plant we are here, and ask for its truth every frame if the estimator uses it,
        else not at all (the sensor estimator has no use for it; the plant's own log keeps the truth)."""
        mav = self.mavlink
        self.hil.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0,
                                                    mav.MAV_STATE_STANDBY, 3))
        interval_us = 4000 if self.estimator.wants_truth() else -1
        self.hil.send(mav.MAVLink_command_long_message(0, 0, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, interval_us, 0, 0, 0,
                                                       0, 0))

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            if getattr(msg, "id", 0) == 0:
                self.on_frame(msg)
        elif kind == "HIL_GPS":
            self.estimator.on_gps(msg, self.last_us or 0)
        elif kind == "HIL_STATE_QUATERNION":
            self.estimator.on_truth(msg)
        elif kind == "BATTERY_STATUS":
            b = self.commander.battery
            cells = [v for v in msg.voltages if v != 65535]
            b.voltage_V = sum(cells) / 1000.0
            b.current_A = msg.current_battery / 100.0 if msg.current_battery >= 0 else 0.0
            b.remaining = msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else 1.0
            b.consumed_mAh = float(msg.current_consumed)
            b.known = True

    def on_frame(self, msg) -> None:
        started = time.perf_counter()
        try:
            self._frame(msg)
        finally:
            if self.frames % CPU_SAMPLE_FRAMES == 0:  # a CPU-time read is a real system call on a VM
                self.last_frame_cpu = time.process_time()
            self._busy += time.perf_counter() - started
            now = time.monotonic()
            if now - self._load_wall >= 1.0:
                self.load, self._busy, self._load_wall = self._busy / (now - self._load_wall), 0.0, now

    def _frame(self, msg) -> None:
        t = msg.time_usec
        now = time.monotonic()
        if self.last_frame_wall is not None:
            self.frame_gap_wall += 0.05 * (now - self.last_frame_wall - self.frame_gap_wall)
        self.last_frame_wall = now
        if self.link_lost:
            self.link_lost = False
            self._link_back()
        # the last frame's ground-link update and telemetry, what idle time did not cover, before anything of this
        # frame: a ground station sees the same order of messages at any speed (mission tests time events by it)
        self._update_gcs()
        if self.gcs is not None:
            self.gcs.send_due()
        if self.last_us is not None and t <= self.last_us:
            if self.last_answer:  # a resent frame: answer it again, change nothing
                self.hil.send_bytes(self.last_answer)
            return
        dt = 0.0 if self.last_us is None else (t - self.last_us) * 1e-6
        if self.last_us is None:
            self.first_frame_cpu = self.last_frame_cpu = time.process_time()
        self.last_us = t
        self.estimator.on_sensor(msg)
        if self.script is not None:
            self.script.update(self.commander, t)
        setpoint = self.commander.update(t)
        if setpoint is None:
            motors = [0.0] * self.n
            self.controller.status.motors = motors
        elif setpoint == "idle":
            motors = self.controller.idle()
        else:
            motors = self.controller.update(self.estimator.estimate, setpoint, dt)
        self.send_actuators(t, motors)  # first: the plant waits for this; the rest overlaps with its work
        self.frames += 1
        self.failsafes.update(t)
        if self.gcs is not None:
            self._gcs_due_us = t  # telemetry and the ground links: while the plant steps (see _idle)
        for hook in self.frame_hooks:
            hook(self, t)
        if self._restart:
            self._restart = False
            self.commander.say("Rebooting the autopilot")
            self._boot()

    def send_actuators(self, t: int, motors) -> None:
        mav = self.mavlink
        mode = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.commander.armed else 0)
        # HIL_ACTUATOR_CONTROLS in wire order: time_usec, flags (1: lockstep), controls[16], mode
        self.last_answer = self.hil.send_values(mav.MAVLink_hil_actuator_controls_message,
                                                (t, 1, *motors, *self._unused_controls, mode))

    def _link_back(self) -> None:
        c = self.commander
        self.commander.say("Simulator link regained")
        if c.armed and c.landed.name != "ON_GROUND":
            c.set_mode(c.mode.__class__.LAND, "simulator link was lost")
        elif c.armed:
            c.disarm(force=True, reason="simulator link was lost")

    def _update_gcs(self) -> bool:
        """The ground-link update of the last frame, if it is still to do; True if it was."""
        if self._gcs_due_us is None:
            return False
        t, self._gcs_due_us = self._gcs_due_us, None
        self.gcs.update(t)
        return True

    def _idle(self) -> bool:
        """One piece of deferred work (the frame's ground-link update first, then logging); False when none is left.

        The answer to the plant leaves first; what does not change it waits for the time the plant steps, so in
        lockstep it adds nothing to the frame."""
        if self._update_gcs():
            return True
        if self.gcs is not None and self.gcs.send_next():
            return True
        return idle_step(self.idle_hooks)

    def run(self) -> None:
        hello_at = 0.0
        loss_s = self.params["COM_HIL_LOSS_T"]
        while True:
            now = time.monotonic()
            if self.last_us is None and now >= hello_at:
                self._hello()
                hello_at = now + 0.25
            # in lockstep the next frame follows within microseconds of our answer: poll for it briefly rather than
            # sleep (waking from select costs ~80 µs on a VM); at real-time pace frames are ms apart: just sleep
            spin = LOCKSTEP_SPIN_S if self.frame_gap_wall < LOCKSTEP_GAP_S else 0.0
            if self.hil.wait(0.05, spin=spin, idle=self._idle):
                for msg, _ in self.hil.receive():
                    self.handle(msg)
            elif self.gcs is not None:
                self.gcs.poll()  # keep answering the ground while the simulator is paused
                self.gcs.send_due()
            if (self.last_frame_wall is not None and not self.link_lost
                    and time.monotonic() - self.last_frame_wall > loss_s):
                self.link_lost = True
                self.commander.say(f"Simulator link lost: no sensor frame for {loss_s:g} s",
                                   self.mavlink.MAV_SEVERITY_CRITICAL)


def build_autopilot(args: argparse.Namespace) -> Autopilot:
    from autopilot.estimator import ComplementaryEstimator, TruthEstimator
    from autopilot.params import ParamError, Params
    from autopilot.script import ScriptRunner, parse
    from quadsitl.errors import UserError
    from quadsitl.mavlink import parse_endpoint
    from autopilot.vehicle import load_params_file, vehicle_from_params

    from autopilot import param_store
    from pathlib import Path

    ports = InstancePorts(args.instance)
    params = Params()
    name, path, text = "default", "", ""
    if args.params:
        name, text = load_params_file(params, Path(args.params))
        path = args.params
    param_file = Path(args.param_file) if args.param_file else param_store.default_path(args.instance)
    if not args.no_param_file:
        param_store.load_into(params, param_file)
    try:
        for name, value in parse_param_overrides(args.param).items():
            params.set(name, value)
        params.set("MAV_SYS_ID", ports.sysid)
        if args.estimator == "truth":
            params.set("EST_TRUTH", 1)
    except ParamError as exc:
        raise UserError(f"--param: {exc}") from None

    def make_estimator(p):
        if p["EST_TRUTH"]:
            return TruthEstimator()
        return ComplementaryEstimator(p)

    script = ScriptRunner(parse(args.script)) if args.script else None
    plant = parse_endpoint(args.plant) if args.plant else (HOST, ports.simulator)
    vehicle = vehicle_from_params(params, name, path, text)
    autopilot = Autopilot(vehicle, params, make_estimator, plant, ports.sysid, script, quiet=args.quiet,
                          param_file=None if args.no_param_file else param_file)
    if not args.no_gcs:
        from autopilot.gcs import GroundInterface
        from quadsitl.ports import local_port_or_any
        from quadsitl.mavlink import LinkUrl

        links = [("gcs", LinkUrl("udpout", (HOST, args.gcs_port or GCS_PORT)),
                  (HOST, local_port_or_any(GCS_LOCAL_PORT + args.instance))),
                 ("api", LinkUrl("udpout", (HOST, args.api_port or ports.api)),
                  (HOST, local_port_or_any(API_LOCAL_PORT + args.instance)))]
        links += [(f"link{i}", LinkUrl.parse(url), (HOST, 0)) for i, url in enumerate(args.mavlink)]
        autopilot.gcs = GroundInterface(autopilot, links)
        if args.gcs_loss:
            autopilot.gcs.blackout = _window(args.gcs_loss)
    return autopilot


def _window(text: str) -> tuple[int, int]:
    from quadsitl.errors import UserError

    try:
        at, duration = (float(v) for v in text.split(":"))
    except ValueError:
        raise UserError(f"--gcs-loss {text!r}: expected AT:DURATION in seconds of sim time") from None
    if not (at >= 0 and duration > 0):
        raise UserError(f"--gcs-loss {text!r}: expected AT ≥ 0 and DURATION > 0")
    return int(at * 1e6), int((at + duration) * 1e6)



def run(args: argparse.Namespace) -> int:
    from quadsitl.process import settle_heap
    from quadsitl.stopping import stop_on_signals

    from quadsitl.log.recorders import attach_autopilot_log

    autopilot = build_autopilot(args)
    stop_on_signals()
    close_log = attach_autopilot_log(autopilot, args)
    if not args.quiet:
        print(f"autopilot: vehicle {autopilot.vehicle.name}, estimator {autopilot.estimator.name}, simulator at "
              f"udp {autopilot.hil.remote[0]}:{autopilot.hil.remote[1]}", file=sys.stderr, flush=True)
    settle_heap()
    try:
        autopilot.run()
    except KeyboardInterrupt:
        pass
    finally:
        close_log()
        if args.stats:
            autopilot.write_stats(args.stats)
    return 0
