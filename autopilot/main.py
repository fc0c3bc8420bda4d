"""`quadsitl autopilot`: the flight software process, the client end of PX4's simulator API.

Its clock is the HIL_SENSOR timestamp: one sensor frame in, one estimator/commander/controller iteration, one
HIL_ACTUATOR_CONTROLS out (stamped with the frame's time, as the lockstep contract wants), then the ground links.

It waits for frames blocked in the kernel, on the simulator and ground sockets at once. It takes frames only from its
plant, flies the newest one when several wait (and says that it fell behind), answers a repeated frame with its last
answer, and refuses frames whose time goes back or leaps, or whose values are not finite. While the simulator is
silent it keeps answering the ground and sending HEARTBEAT (system status critical); simulation time stood still
meanwhile, so nothing in the flight changes unless the frames resume with a leap in time.
"""

from __future__ import annotations

import argparse
import math
import operator
import select
import sys
import time

from autopilot.commander import MOTORS_OFF, Output
from quadsitl import options
from quadsitl.mavlink import Spin
from quadsitl.process import stop_requested
from quadsitl.ports import GCS_PORT, HOST, InstancePorts

GCS_LOCAL_PORT, API_LOCAL_PORT = 18570, 14580  # PX4 SITL's local ports for its GCS and API links (+ instance)
MAX_FRAME_LEAP_US = 5_000_000  # a sensor frame this far ahead of the last is refused (a stranger's, or garbage)
KEEP_ALIVE_S = 0.25  # wall time between looks at the links while the simulator is silent
HELLO_S = 0.05  # between hellos until the frames flow (a hello sent before the plant has bound its socket is lost)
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
    p.add_argument("--gcs-port", type=options.port_value, default=None, metavar="PORT",
                   help="send GCS telemetry to 127.0.0.1:PORT (default 14550: QGroundControl, MAVProxy)")
    p.add_argument("--api-port", type=options.port_value, default=None, metavar="PORT",
                   help="send API telemetry to 127.0.0.1:PORT (default 14540 + instance: MAVSDK)")
    p.add_argument("--mavlink", metavar="URL", action="append", default=[],
                   help="extra ground link: udpout:HOST:PORT (we send first) or udpin:HOST:PORT (we listen)")
    p.add_argument("--no-gcs", action="store_true", help="no ground links at all")
    p.add_argument("--gcs-loss", metavar="AT:DURATION", default=None,
                   help="fault: the ground links carry nothing from AT for DURATION s of sim time")
    p.add_argument("--param-file", metavar="FILE", help="where changed parameters persist "
                   "(default ~/.local/state/quadsitl/params-instanceI.json, or $QUADSITL_STATE_DIR)")
    p.add_argument("--no-param-file", action="store_true", help="start from defaults and save nothing")
    options.add_signing_argument(p)
    options.add_flavour_argument(p)
    p.add_argument("--tcp-port", type=options.port_value, default=None, metavar="PORT",
                   help="with --flavour ardupilot: the MAVLink TCP server's port (default 5760 + 10 × instance)")
    options.add_log_arguments(p, rate=options.AUTOPILOT_LOG_RATE_HZ)
    p.add_argument("--no-log-hil", action="store_true",
                   help="leave the simulator link out of this log: our plant's log has it, both ways (quadsitl up "
                        "and the Python API pass this when both processes log)")
    p.add_argument("--stats", metavar="FILE", help="write frame and CPU statistics as JSON on exit")
    p.add_argument("--exit-when-done", action="store_true",
                   help="with --script: exit (code 0) once the script has finished and the vehicle is disarmed")
    p.add_argument("--quiet", action="store_true", help="no event lines on stderr")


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
        self.hil = UdpLink("hil", sysid, 1, remote=plant_address, learn_peer=False, only_remote=True)
        self.script = script
        self.n = vehicle.rotor_count
        self._unused_controls = (0.0,) * (16 - self.n)
        self.gcs = None  # the ground interface attaches itself here
        self.frame_hooks = []  # called after each frame (logging, ...)
        self.refused_frames = 0  # sensor frames refused: time back or leaping, non-finite values, not from the plant
        self.skipped_frames = 0  # sensor frames not flown because a newer one was waiting
        self._said: set[str] = set()
        self.load = 0.0  # share of wall time spent computing frames (SYS_STATUS.load)
        self.first_frame_cpu: float | None = None
        self.last_frame_cpu = 0.0
        self._busy = 0.0
        self._load_wall = time.monotonic()
        self._restart = False
        self.exit_when_done = False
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
        self.demand = MOTORS_OFF  # what the motors do in the next frame (the commander's, after each answer)
        self.last_us: int | None = None
        self.last_answer: bytes | None = None
        self.last_frame_wall = None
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
        else not at all (the sensor estimator has no use for it; the plant's own log keeps the truth). The request
        goes first: the plant pairs with its sender, and serves the first frame already as asked."""
        mav = self.mavlink
        interval_us = 4000 if self.estimator.wants_truth() else -1
        self.hil.send(mav.MAVLink_command_long_message(0, 0, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, interval_us, 0, 0, 0,
                                                       0, 0))
        self.hil.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0,
                                                    mav.MAV_STATE_STANDBY, 3))

    def take_frames(self) -> None:
        """Everything waiting on the simulator link (its socket is connected to the plant: the kernel drops anyone
        else's datagrams); of several sensor frames, only the newest is flown (the others are counted and said once:
        the autopilot fell behind)."""
        batch = [msg for msg, _ in self.hil.receive()]
        newest = max((i for i, m in enumerate(batch) if _is_sensor_frame(m)), default=None)
        for i, msg in enumerate(batch):
            if i != newest and _is_sensor_frame(msg):  # older, or the same frame twice (resent)
                if (self.last_us or -1) < msg.time_usec < batch[newest].time_usec:
                    self.skipped_frames += 1
                    self._say_once("behind", "Autopilot fell behind the simulator: flying the newest sensor frame, "
                                             "skipping older ones", self.mavlink.MAV_SEVERITY_WARNING)
                continue
            self.handle(msg)

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            if getattr(msg, "id", 0) == 0:
                self.on_frame(msg)
        elif kind == "HIL_GPS":
            self.estimator.on_gps(msg, self.last_us or 0)
        elif kind == "HIL_STATE_QUATERNION":
            if all(map(math.isfinite, (*msg.attitude_quaternion, msg.rollspeed, msg.pitchspeed, msg.yawspeed))):
                self.estimator.on_truth(msg)
            else:
                self._refuse("truth", "Refused a ground-truth frame with non-finite values")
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
        if self.last_us is not None and t <= self.last_us:
            if t == self.last_us and self.last_answer:  # a resent frame: answer it again, change nothing
                self.hil.send_bytes(self.last_answer)
            else:
                self._refuse("back", f"Refused a sensor frame whose time goes back ({t / 1e6:.3f} s after "
                                     f"{self.last_us / 1e6:.3f} s)")
            return
        if self.last_us is not None and t - self.last_us > MAX_FRAME_LEAP_US:
            self._refuse("leap", f"Refused a sensor frame whose time leaps {(t - self.last_us) / 1e6:.3g} s ahead")
            return
        if not all(map(math.isfinite, _sensor_values(msg))):
            self._refuse("nonfinite", "Refused a sensor frame with non-finite values; holding the last command")
            if self.last_answer:
                self.hil.send_bytes(self.last_answer)
            return
        self.last_frame_wall = time.monotonic()
        if self.link_lost:
            self._link_back(t)
        dt = 0.0 if self.last_us is None else (t - self.last_us) * 1e-6
        if self.last_us is None:
            self.first_frame_cpu = self.last_frame_cpu = time.process_time()
        self.last_us = t
        self.estimator.on_sensor(msg)
        demand = self.demand
        if demand.output is Output.FLY:
            motors = self.controller.update(self.estimator.estimate, demand.setpoint, dt)
        elif demand.output is Output.IDLE:
            motors = self.controller.idle()
        else:
            motors = [0.0] * self.n
            self.controller.status.motors = motors
        self.send_actuators(t, motors)  # first: the plant waits for this; the rest overlaps with its work
        self.frames += 1
        self.failsafes.update(t)
        if self.gcs is not None:
            self.gcs.service(t)  # bounded: a flood on the ground links cannot hold up the next frame
            self.gcs.send_due()
        # The flight logic, after the answer, for the next frame: as PX4's commander and flight tasks run beside its
        # rate loop, which flies the newest setpoint. What the failsafes and the ground asked in this frame is in it.
        if self.script is not None:
            self.script.update(self.commander, t)
        self.demand = self.commander.update(t)
        for hook in self.frame_hooks:
            hook(self, t)
        if self._restart:
            self._restart = False
            self.commander.say("Rebooting the autopilot")
            self._boot()
        if self.exit_when_done and self.script is not None and self.script.finished and not self.commander.armed:
            raise ScriptDone

    def _refuse(self, key: str, text: str) -> None:
        self.refused_frames += 1
        self._say_once(key, text, self.mavlink.MAV_SEVERITY_WARNING)

    def _say_once(self, key: str, text: str, severity: int) -> None:
        if key not in self._said and len(self._said) < 64:
            self._said.add(key)
            self.commander.say(text, severity)

    def send_actuators(self, t: int, motors) -> None:
        mav = self.mavlink
        mode = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.commander.armed else 0)
        # HIL_ACTUATOR_CONTROLS in wire order: time_usec, flags (1: lockstep), controls[16], mode
        self.last_answer = self.hil.send_values(mav.MAVLink_hil_actuator_controls_message,
                                                (t, 1, *motors, *self._unused_controls, mode))

    def _link_back(self, t: int) -> None:
        """Frames again after a wall-clock silence. In lockstep simulation time stood still with them: nothing was
        missed. Only a leap in simulation time (a free-running plant) means the vehicle flew blind meanwhile."""
        self.link_lost = False
        c, gap_s = self.commander, (t - (self.last_us or t)) * 1e-6
        if gap_s <= self.params["COM_HIL_LOSS_T"]:
            c.say(f"Simulator link regained (simulation time paused with it: {gap_s * 1e3:.0f} ms)")
            return
        c.say(f"Simulator link regained after {gap_s:.2f} s of simulation time", self.mavlink.MAV_SEVERITY_CRITICAL)
        if c.armed and c.landed.name != "ON_GROUND":
            c.set_mode(c.mode.__class__.LAND, "simulator link was lost")
        elif c.armed:
            c.disarm(force=True, reason="simulator link was lost")

    def run(self) -> None:
        """Wait for frames and ground messages, blocked in the kernel; fly each frame as it comes."""
        poller = select.poll()
        hil_fd = self.hil.fileno()
        poller.register(hil_fd, select.POLLIN)
        for sock in (self.gcs.sockets() if self.gcs is not None else ()):
            poller.register(sock, select.POLLIN)
        hello_at = 0.0
        spin = Spin()  # the next frame follows our answer within microseconds in lockstep
        while True:
            if stop_requested():  # a stop whose KeyboardInterrupt a callback swallowed
                raise KeyboardInterrupt
            now = time.monotonic()
            timeout = KEEP_ALIVE_S
            if self.last_us is None:
                if now >= hello_at:
                    self._hello()
                    hello_at = now + HELLO_S
                timeout = min(timeout, hello_at - now)
            ready = poller.poll(0) if spin.wait(poller.poll, timeout) else poller.poll(timeout * 1e3)
            if any(fd == hil_fd for fd, _ in ready):
                self.take_frames()
            now = time.monotonic()
            silent = self.last_frame_wall is None or now - self.last_frame_wall > KEEP_ALIVE_S
            if self.gcs is not None and silent:  # no frames to carry the ground work: do it here
                self.gcs.poll()
                self.gcs.keep_alive()
                self.gcs.send_due()
            loss_s = self.params["COM_HIL_LOSS_T"]
            if self.last_frame_wall is not None and not self.link_lost and now - self.last_frame_wall > loss_s:
                self.link_lost = True
                self.commander.say(f"Simulator link lost: no sensor frame for {loss_s:g} s (wall); waiting for it",
                                   self.mavlink.MAV_SEVERITY_CRITICAL)


class ScriptDone(Exception):
    """The flight script has finished and the vehicle is disarmed (--exit-when-done)."""


def _is_sensor_frame(msg) -> bool:
    return msg.get_type() == "HIL_SENSOR" and getattr(msg, "id", 0) == 0


_sensor_values = operator.attrgetter("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag",
                                     "abs_pressure", "diff_pressure", "pressure_alt", "temperature")


def build_autopilot(args: argparse.Namespace, links: list | None = None, before_ground=None) -> Autopilot:
    """The autopilot of these arguments; links: ground_links(args) if computed already; before_ground(): called
    just before the ground links bind."""
    from autopilot.estimator import ComplementaryEstimator, TruthEstimator
    from autopilot.params import ParamError, Params, parse_overrides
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
        for param, value in parse_overrides(args.param).items():
            params.set(param, value)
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
    autopilot.exit_when_done = args.exit_when_done
    if before_ground is not None:
        before_ground()
    if not args.no_gcs:
        from autopilot.gcs import GroundInterface

        from autopilot.gcs.signing import Signing

        signing = Signing.for_instance(args.signing_key, None if args.no_param_file else param_file, args.instance)
        flavour = None
        if args.flavour == "ardupilot":
            from autopilot.gcs.ardupilot import ArduPilotFlavour

            flavour = ArduPilotFlavour(None if args.no_param_file else param_file)
        autopilot.gcs = GroundInterface(autopilot, links if links is not None else ground_links(args), signing,
                                        flavour)
        if args.gcs_loss:
            autopilot.gcs.blackout = _window(args.gcs_loss)
    return autopilot


def ground_links(args: argparse.Namespace) -> list:
    """(name, url, local address) of each ground link: GCS and API as PX4 SITL has them, then --mavlink ones."""
    from quadsitl.mavlink import LinkUrl
    from quadsitl.ports import local_port_or_any

    ports = InstancePorts(args.instance)
    links = []
    if getattr(args, "flavour", "px4") == "ardupilot":  # ArduPilot SITL's SERIAL0: a TCP server, first (SR0_*)
        from autopilot.gcs.ardupilot import default_tcp_port

        links.append(("tcp", LinkUrl("tcpin", (HOST, args.tcp_port or default_tcp_port(args.instance))), None))
    links += [("gcs", LinkUrl("udpout", (HOST, args.gcs_port or GCS_PORT)),
              (HOST, local_port_or_any(GCS_LOCAL_PORT + args.instance))),
             ("api", LinkUrl("udpout", (HOST, args.api_port or ports.api)),
              (HOST, local_port_or_any(API_LOCAL_PORT + args.instance)))]
    return links + [(f"link{i}", LinkUrl.parse(url), (HOST, 0)) for i, url in enumerate(args.mavlink)]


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
    from autopilot.herald import Herald
    from autopilot.recorder import attach_autopilot_log
    from quadsitl.log.recording import prestart_logger
    from quadsitl.process import preparing, settle_heap, stop_on_signals

    def say(text: str) -> None:
        if not args.quiet:
            print(f"autopilot: {text}", file=sys.stderr, flush=True)

    stop_on_signals()
    prestart_logger(args)  # its start-up overlaps ours
    links = [] if args.no_gcs else ground_links(args)
    # the vehicle shows while it prepares
    herald = Herald(links, InstancePorts(args.instance).sysid, args.flavour).start()
    try:
        with preparing(say, "preparing the flight software: compiling the estimator and control kernels"):
            autopilot = build_autopilot(args, links, before_ground=lambda: herald.stop(links))
            if autopilot.gcs is not None:
                herald.hand_over(gl.udp for gl in autopilot.gcs.links)
    except KeyboardInterrupt:
        return 0
    finally:
        herald.stop()
    close_log = attach_autopilot_log(autopilot, args)
    say(f"vehicle {autopilot.vehicle.name}, estimator {autopilot.estimator.name}, simulator at "
        f"udp {autopilot.hil.remote[0]}:{autopilot.hil.remote[1]}")
    settle_heap()
    try:
        autopilot.run()
    except KeyboardInterrupt:
        pass  # Ctrl-C or SIGTERM: a clean stop
    except ScriptDone:
        say("script finished and disarmed: exiting")
    finally:
        close_log()
        if args.stats:
            autopilot.write_stats(args.stats)
        if autopilot.refused_frames or autopilot.skipped_frames:
            say(f"sensor frames refused {autopilot.refused_frames}, skipped {autopilot.skipped_frames}")
    return 0
