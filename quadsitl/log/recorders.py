"""What the plant and the autopilot record each frame, into a FlightLog and/or a live rerun view.

Both processes run at 250 Hz in lockstep, so the work here is kept off the critical path:

- at the frame, a recorder only takes a snapshot: the plant copies the frame's state as soon as the frame is sent,
  in the time the autopilot computes its answer (the truth and motors records, the motors one needing that answer,
  are queued at the frame itself, from those copies); the autopilot keeps references to its estimate and setpoints
  (fresh objects each frame), after its answer has left; the link taps queue the MAVLink messages as they pass;
- the rest (MAVLink records, the plant's records, writing to the file) is done one item at a time by `idle()`, which
  the process calls while it waits for its peer (`UdpLink.wait(idle=...)`): the work fills the time the other process
  computes instead of adding to it. The queue is bounded (MAX_QUEUE): a process with no time to spare records in line,
  so a run never holds more than a fraction of a second of unwritten data.

`attach_plant_log(server, args)` and `attach_autopilot_log(autopilot, args)` wire a recorder to a process and return
a closer to call on the way out (it drains the queue and finishes the file). `tap_link(recorder, link)` hooks any
further UdpLink.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections import deque
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from quadsitl import mavlink_fast
from quadsitl.log.flat import FlatEncoder, FoxglovePoseEncoder
from quadsitl.log.schema import schemas
from quadsitl.log.writer import FlightLog, log_path, run_metadata
from quadsitl.options import AUTOPILOT_LOG_RATE_HZ, DEFAULT_LOG_RATE_HZ
from quadsitl.stopping import STOP
from sitl.sensors.base import Schedule  # the sensors' own: a rate in sim time that keeps its phase

POSE_EVERY = 5  # frames between Foxglove poses, battery and wind records (50 Hz at the 250 Hz HIL rate)
STATUS_PERIOD_US = 100_000
STATUS_CHECK_HZ = 50.0  # mode, arming, mission progress: recorded within 20 ms of a change (events: at once)
RUN_STAMP_ENV = "QUADSITL_RUN_STAMP"  # set by `quadsitl up`, so both processes' files share one name
MAX_QUEUE = 512  # queued items (records or MAVLink messages) before a recorder writes in line
# what the simulator link carries all the time: record encoders built before the first frame
HIL_LINK_MESSAGES = (*mavlink_fast.HOT, mavlink.MAVLink_heartbeat_message, mavlink.MAVLink_battery_status_message,
                     mavlink.MAVLink_command_long_message)
RERUN_ENV = "QUADSITL_RERUN"  # set by `quadsitl up --rerun*`: JSON {"url", "recording_id"} of the live view


class Sink:
    """Where recorded messages go: a log file, a live view, or both. Topics not in the log are only viewed."""

    def __init__(self, log: FlightLog | None, view):
        self.log, self.view = log, view

    def channel(self, topic: str, schema) -> Callable[[int, object], None]:
        ch = self.log.channel(topic, schema) if self.log else None
        view = self.view
        if ch and view:
            def emit(t_us, msg):
                ch.write(t_us, msg)
                view.add(topic, t_us, msg)
        elif ch:
            emit = ch.write
        elif view:
            def emit(t_us, msg):
                view.add(topic, t_us, msg)
        else:
            def emit(t_us, msg):
                pass
        return emit

    def idle_hooks(self, work: "WorkQueue") -> list[Callable[[], bool]]:
        """A process's deferred work for this sink, in order: closing the log's last full chunk, then the queue."""
        return ([self.log.idle_step()] if self.log is not None else []) + [work.idle]

    def record(self, topic: str, encoder: FlatEncoder) -> Callable[[int, list], None]:
        """emit(t_us, values): one flat-encoded record (see FlatEncoder) to the log, and decoded to the view."""
        emit_bytes, encode = self.packed(topic, f"quadsitl.{encoder.schema}", encoder.message_class), encoder.encode

        def emit(t_us, values):
            emit_bytes(t_us, encode(values))
        return emit

    def packed(self, topic: str, schema: str | type, message_class) -> Callable[[int, bytes], None]:
        """emit(t_us, data): a message already packed as message_class's wire bytes (schema: as FlightLog.channel
        takes it), to the log, and decoded to the view."""
        ch = self.log.channel(topic, schema) if self.log else None
        view, decode = self.view, message_class.FromString
        write = ch.write_bytes if ch else None
        if not view:  # the log alone: the hot path
            return write or (lambda t_us, data: None)

        def emit(t_us, data):
            if write:
                write(t_us, data)
            view.add(topic, t_us, decode(data))
        return emit


class WorkQueue:
    """A recorder's deferred work: calls done one per idle() call, or all at once when too many wait."""

    def __init__(self):
        self.items: deque = deque()

    def put(self, fn: Callable, *args) -> None:
        """fn(*args), later."""
        self.items.append((fn, args))
        if len(self.items) > MAX_QUEUE:
            self.drain()

    def idle(self) -> bool:
        """Do one item; True if one was done (the caller may call again while it has time)."""
        if not self.items:
            return False
        fn, args = self.items.popleft()
        fn(*args)
        return True

    def drain(self) -> None:
        with STOP.held():  # a stop waits for the queue's end (see quadsitl.stopping)
            while self.idle():
                pass


def _foxglove(name: str):
    from importlib import import_module

    return getattr(import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


class PlantRecorder:
    def __init__(self, server, sink: Sink, log_rate: float = DEFAULT_LOG_RATE_HZ):
        from sitl.state import POS, QUAT, RATE, VEL

        self.server, self.sink = server, sink
        plant = server.plant
        layout = plant.layout
        n = plant.model.airframe.rotor_count
        self._x_slices = (POS, VEL, QUAT, RATE, layout.rotor_speeds)
        self._y_slices = (layout.motor_voltage(), layout.motor_current(), layout.rotor_thrust(),
                          layout.rotor_torque())
        self._charge = layout.charge
        three = dict.fromkeys(("position_ned", "velocity_ned", "body_rates", "acceleration_ned",
                               "specific_force_body", "accel", "gyro", "mag", "vel_ned", "wind_ned"), 3)
        rotors = dict.fromkeys(("command", "voltage_V", "current_A", "speed_rad_s", "thrust_N", "torque_N_m"), n)
        rec = sink.record
        self.w_truth = rec("/plant/truth", FlatEncoder("PlantTruth", {**three, "attitude_q": 4}))
        self.w_motors = rec("/plant/motors", FlatEncoder("Motors", rotors))
        self.w_battery = rec("/plant/battery", FlatEncoder("Battery"))
        self.w_wind = rec("/plant/wind", FlatEncoder("Wind", three))
        self.w_sensors = rec("/plant/sensors", FlatEncoder("SensorFrame", three))
        self.w_gps = rec("/plant/gps", FlatEncoder("GpsSample", three))
        FrameTransform, PoseInFrame = _foxglove("FrameTransform"), _foxglove("PoseInFrame")
        self.poses = FoxglovePoseEncoder(parent_frame_id="ned", child_frame_id="base_link", frame_id="ned")
        self.w_tf = sink.packed("/plant/tf", FrameTransform, FrameTransform)
        self.w_pose = sink.packed("/plant/pose", PoseInFrame, PoseInFrame)
        self.work = WorkQueue()
        if sink.log is not None:
            sink.log.prepare_mavlink(HIL_LINK_MESSAGES)
        self.frames = 0
        self.state_due = Schedule(log_rate)  # truth and motors (sensors: every frame)
        self._snapshot_us: int | None = None  # the frame time of the last snapshot
        self._state_copy = None  # (t, x as a list, y as a list, on ground) of it, when the state is due
        server.frame_hooks.append(self.on_frame)
        server.idle_hooks.extend([self.snapshot, *sink.idle_hooks(self.work)])
        tap_link(self, server.link)

    # --- hooks: snapshots only (see the module doc) --------------------------------------------------------------
    def snapshot(self) -> bool:
        """The idle hook that comes first: the frame just sent, while the autopilot computes its answer (in lockstep
        nothing changes the state until the answer is in, so this is what the frame hook would see, but off the
        critical path). True if it took one; the frame hook takes it itself if no idle time came first."""
        server = self.server
        t = server.time_us
        if t == self._snapshot_us or t != server.sent_us:  # taken, or the frame not out yet (paced runs)
            return False
        self._snapshot_us = t
        p = server.plant
        state, pose = self.state_due.due(t), self.frames % POSE_EVERY == 0
        self.frames += 1
        # one small item per record group, so that an answer arriving mid-way waits for little
        put = self.work.put
        put(self._sensor_records, t, server.frame)
        self._state_copy = None
        if state or pose:
            xs, ys = p.x.tolist(), p.y.tolist()  # copies (the physics rewrites both in place), as the records take them
            if state:  # truth and motors wait for the answer: both for the frames that are stepped, as one pair
                self._state_copy = (t, xs, ys, p.on_ground)
            if pose:
                put(self._pose_records, t, xs)
                put(self._battery_wind_records, t, xs, ys, server.wind_ned)
        return True

    def on_frame(self, server, frame) -> None:
        """Before the physics step, with the autopilot's answer in: the truth and motors records (the motors one
        with the command), from the snapshot's copies."""
        if server.time_us != self._snapshot_us:
            self.snapshot()
        if self._state_copy is not None:  # the command: a new array each answer, so a reference will do
            self.work.put(self._state_records, *self._state_copy, server.command)

    def on_mavlink(self, link: str, direction: str, raw: bytes, msg) -> None:
        log, t = self.sink.log, self.server.time_us
        if log is not None:
            self.work.put(log.mavlink, t, link, direction, raw, msg)

    # --- encoding -----------------------------------------------------------------------------------------------
    def _sensor_records(self, t: int, frame) -> None:
        readings = frame.readings
        self.w_sensors(t, [t, *readings[0:12], int(readings[12])])
        if frame.gps is not None:
            g = frame.gps
            self.w_gps(t, [t, g.time_usec, g.lat_deg, g.lon_deg, g.alt_m, *g.vel_ned, g.fix_type, g.satellites,
                           g.eph_m, g.epv_m])

    def _state_records(self, t: int, xs: list, ys: list, on_ground: bool, command) -> None:
        """Truth and motors, from the state lists x and y."""
        pos_s, vel_s, quat_s, rate_s, speed_s = self._x_slices
        self.w_truth(t, [t, *xs[pos_s], *xs[vel_s], *xs[quat_s], *xs[rate_s], *ys[3:6], *ys[0:3], on_ground])
        v_s, i_s, thrust_s, torque_s = self._y_slices
        self.w_motors(t, [t, *command.tolist(), *ys[v_s], *ys[i_s], *xs[speed_s], *ys[thrust_s], *ys[torque_s]])

    def _pose_records(self, t: int, xs: list) -> None:
        """The Foxglove transform and pose of the state list x."""
        position, q = xs[self._x_slices[0]], xs[self._x_slices[2]]
        self.w_tf(t, self.poses.transform(t, position, q))
        self.w_pose(t, self.poses.pose(t, position, q))

    def _battery_wind_records(self, t: int, xs: list, ys: list, wind) -> None:
        self.w_battery(t, [t, ys[6], ys[7], ys[8], xs[self._charge] / 3600.0])
        self.w_wind(t, [t, *wind.tolist()])

    def close(self) -> None:
        self.work.drain()


class AutopilotRecorder:
    def __init__(self, autopilot, sink: Sink, log_rate: float = AUTOPILOT_LOG_RATE_HZ, log_hil: bool = True):
        self.ap, self.sink = autopilot, sink
        s = schemas()
        self.status, self.event = s.message_class("quadsitl.Status")(), s.message_class("quadsitl.Event")()
        self.mission_msg = s.message_class("quadsitl.Mission")()
        self.mission_item_class = s.message_class("quadsitl.MissionItem")
        Log = _foxglove("Log")
        self.log_msg = Log(name="autopilot")
        self.levels = {0: Log.FATAL, 1: Log.FATAL, 2: Log.FATAL, 3: Log.ERROR, 4: Log.WARNING, 5: Log.INFO,
                       6: Log.INFO, 7: Log.DEBUG}
        n = autopilot.n
        self.no_rotor_values = [math.nan] * n  # the mixer's outputs before its first update
        three = dict.fromkeys(("position", "velocity", "acceleration", "rates", "specific_force", "position_sp",
                               "velocity_sp", "acceleration_sp", "rates_sp", "torque"), 3)
        self.pid_names = list(autopilot.controller.pid_terms())
        self.work = WorkQueue()
        ch = sink.channel
        self.w_est = sink.record("/autopilot/estimate", FlatEncoder("Estimate", {**three, "q": 4}))
        self.w_ctl = sink.record("/autopilot/control", FlatEncoder("ControlStatus", {
            **three, "q_sp": 4, "rotor_thrust": n, "motors": n}))
        self.w_pid = sink.record("/autopilot/pid", FlatEncoder("PidTerms", nested={"terms": self.pid_names}))
        self.w_status, self.w_mission = ch("/autopilot/status", "quadsitl.Status"), ch("/autopilot/mission",
                                                                                      "quadsitl.Mission")
        self.w_event, self.w_log = ch("/autopilot/events", "quadsitl.Event"), ch("/autopilot/log", Log)
        self.pending_mavlink: list = []
        self.state_due = Schedule(log_rate)  # estimate, control and PID terms
        self.status_check_due = Schedule(STATUS_CHECK_HZ)  # status and mission: looked at for changes this often
        self.events_seen = 0
        self.status_due_us = 0
        self.last_status = None
        self.last_mission = None
        autopilot.frame_hooks.append(self.on_frame)
        autopilot.idle_hooks.extend(sink.idle_hooks(self.work))
        if log_hil:  # else the plant's log holds the simulator link, both ways (see --no-log-hil)
            tap_link(self, autopilot.hil)
            if sink.log is not None:
                sink.log.prepare_mavlink(HIL_LINK_MESSAGES)

    def on_mavlink(self, link: str, direction: str, raw: bytes, msg) -> None:
        if self.sink.log is not None:
            self.pending_mavlink.append((link, direction, raw, msg))

    def _queue_mavlink(self, t: int) -> None:
        """The messages since the last frame, stamped with this frame's time, to be written when there is time."""
        log = self.sink.log
        if log is None:
            return
        put, write = self.work.put, log.mavlink
        for link, direction, raw, msg in self.pending_mavlink:
            put(write, t, link, direction, raw, msg)
        self.pending_mavlink.clear()

    def on_frame(self, autopilot, t: int) -> None:
        """After the frame's answer has left: the frame's records (written later, see the module doc)."""
        self._queue_mavlink(t)
        if self.state_due.due(t):
            self._state(autopilot, t)
        c = autopilot.commander
        events = c.events
        while self.events_seen < len(events):  # each at its own time
            self._event(events[self.events_seen])
            self.events_seen += 1
        if not self.status_check_due.due(t):
            return
        mission = self._mission_state(c, autopilot.estimator.estimate)
        status = (c.mode, c.armed, c.landed, c.failsafe, mission[1], len(mission[0]), c.home)
        if status != self.last_status or t >= self.status_due_us:
            self._status(t, c, mission)
            self.last_status = status
            self.status_due_us = t + STATUS_PERIOD_US
        if mission[3] != self.last_mission:
            self.last_mission = mission[3]
            self._mission(t, mission)

    def _state(self, autopilot, t: int) -> None:
        """Estimate, cascade setpoints and mixer output, PID terms: this frame's values now, as references (the
        estimator and the controller give every field a fresh object each frame, never change one in place), packed
        and written later; the PID terms are read off the controller's state now."""
        e, st = autopilot.estimator.estimate, autopilot.controller.status
        # one item per record, as the plant's: a frame arriving mid-way waits for one record's encoding, not three
        put = self.work.put
        put(self._estimate_record, t, (e.position, e.velocity, e.acceleration, e.q, e.rates, e.specific_force,
                                       e.imu_ok, e.attitude_ok, e.baro_ok, e.mag_ok, e.gps_ok, e.position_ok,
                                       e.gps_fix, e.gps_satellites, e.baro_alt_m))
        put(self._control_record, t, (st.position_sp, st.velocity_sp, st.acceleration_sp, st.q_sp, st.rates_sp,
                                      st.torque, st.collective, st.hover_thrust, st.rotor_thrust, st.motors))
        put(self._pid_record, t, autopilot.controller.pid_terms())

    def _estimate_record(self, t: int, est: tuple) -> None:
        position, velocity, acceleration, q, rates, force, *scalars = est
        self.w_est(t, [t, *position, *velocity, *acceleration, *q, *rates, *force, *scalars])

    def _control_record(self, t: int, control: tuple) -> None:
        *vectors, collective, hover, rotor_thrust, motors = control
        n = len(self.no_rotor_values)
        rotor_thrust = rotor_thrust if len(rotor_thrust) == n else self.no_rotor_values
        motors = motors if len(motors) == n else self.no_rotor_values
        flat = [t]
        for vector in vectors:
            flat += vector
        self.w_ctl(t, flat + [collective, hover, *rotor_thrust, *motors])

    def _pid_record(self, t: int, pid_terms: dict) -> None:
        pid = [t]
        for terms in pid_terms.values():  # in self.pid_names' order: the controller's own
            pid += terms
        self.w_pid(t, pid)

    def _status(self, t: int, c, mission) -> None:
        s = self.status
        s.time_us, s.mode, s.custom_mode, s.armed = t, c.mode.label, c.mode.custom_mode, c.armed
        s.landed_state, s.failsafe = c.landed.name, c.failsafe or ""
        s.home_ned[:] = list(c.home) if c.home else []
        s.battery_remaining = c.battery.remaining
        s.mission_count, s.mission_current = len(mission[0]), mission[1]
        self.w_status(t, s)

    @staticmethod
    def _mission_state(c, est) -> tuple:
        """(items, current, reached, key) of the commander's mission, whatever shape the runner has; key changes
        whenever something worth recording does."""
        mission = c.mission
        if mission is None:
            return (), -1, -1, None
        items = tuple(getattr(mission, "items", None) or ())
        current = _first_int(mission, ("current", "current_seq", "index", "seq"))
        reached = getattr(mission, "reached", None)  # MissionRunner: the seqs reached, in order
        reached = tuple(reached) if isinstance(reached, (list, tuple)) else ((reached,) if isinstance(reached, int)
                                                                            and reached >= 0 else ())
        return items, current, reached, (id(mission), len(items), items[:1], current, reached, est.frame is None)

    def _mission(self, t: int, mission) -> None:
        items, current, reached, _ = mission
        m = self.mission_msg
        del m.items[:]
        frame = self.ap.estimator.estimate.frame
        home_down = self.ap.commander.home[2] if self.ap.commander.home else 0.0
        for i, item in enumerate(items):
            pb = m.items.add(seq=int(getattr(item, "seq", i)), command=int(getattr(item, "command", 0)),
                             frame=int(getattr(item, "frame", 0)))
            lat, lon = getattr(item, "x", 0) * 1e-7, getattr(item, "y", 0) * 1e-7
            pb.lat_deg, pb.lon_deg, pb.alt_m = lat, lon, float(getattr(item, "z", 0.0))
            if frame is not None and (lat or lon):
                north, east, _ = frame.to_ned(lat, lon, frame.home.alt_m)
                pb.position_ned[:] = [float(north), float(east), home_down - pb.alt_m]
        m.time_us, m.current = t, current
        m.reached = max(reached) if reached else -1
        m.reached_count = len(set(reached))
        self.w_mission(t, m)

    def _event(self, event) -> None:
        e = self.event
        e.time_us, e.severity, e.text = event.time_us, event.severity, event.text
        self.w_event(event.time_us, e)
        g = self.log_msg
        g.timestamp.seconds, g.timestamp.nanos = divmod(event.time_us * 1000, 1_000_000_000)
        g.level, g.message = self.levels.get(event.severity, 2), event.text
        self.w_log(event.time_us, g)

    def close(self) -> None:
        self._queue_mavlink(self.ap.last_us or 0)
        self.work.drain()
        events = self.ap.commander.events
        while self.events_seen < len(events):
            self._event(events[self.events_seen])
            self.events_seen += 1


def _first_int(obj, names: tuple[str, ...]) -> int:
    for name in names:
        value = getattr(obj, name, None)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return int(value)
    return -1


def tap_link(recorder, link) -> None:
    """Record every message on `link` (a quadsitl.mavlink.UdpLink), both directions, keeping any tap it had."""
    previous = link.tap
    if previous is None:
        link.tap = recorder.on_mavlink
    else:
        def both(name, direction, raw, msg):
            previous(name, direction, raw, msg)
            recorder.on_mavlink(name, direction, raw, msg)
        link.tap = both


# --- wiring into the processes -------------------------------------------------------------------------------
def _open_log(args, airframe, process: str, metadata: dict[str, str]) -> FlightLog | None:
    from quadsitl.runs import log_dir, utc_stamp

    if getattr(args, "no_log", False):
        return None
    directory = log_dir(getattr(args, "log_dir", None))
    stamp = os.environ.get(RUN_STAMP_ENV) or utc_stamp()
    path = log_path(directory, stamp, airframe.name, getattr(args, "instance", 0), process)
    return FlightLog(path, metadata)


def _live_view(args, airframe, process: str):
    """The rerun view this process should feed: from its own --rerun* options, or the one `quadsitl up` set up."""
    from quadsitl.log.live import LiveOptions, open_view_target

    options, viewer = open_view_target(args, process)
    if options is None:
        options = LiveOptions.from_env(os.environ.get(RERUN_ENV))
    if options is None:
        return None
    from quadsitl.log.view import FlightView

    return FlightView.live(options, airframe, process, viewer)


def _closer(recorder, sink: Sink, process: str, quiet: bool) -> Callable[[], None]:
    def close() -> None:
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the file's summary short
            signal.signal(sig, signal.SIG_IGN)
        try:
            recorder.close()
        finally:
            if sink.log is not None:
                sink.log.close()
                if not quiet:
                    print(f"{process}: log {sink.log.path}", file=sys.stderr, flush=True)
            if sink.view is not None:
                sink.view.close()
    close.recorder = recorder  # for tap_link(close.recorder, link) on links made later
    return close


def _nothing_to_record() -> Callable[[], None]:
    """The closer when there is neither a log nor a live view (--no-log): no recorder costs the frames anything."""
    def close() -> None:
        pass
    close.recorder = None
    return close


def attach_plant_log(server, args) -> Callable[[], None]:
    """Record the plant process (log and/or live view, as its arguments say); returns the closer."""
    airframe = server.plant.model.airframe
    view = _live_view(args, airframe, "plant")
    if getattr(args, "no_log", False) and view is None:
        return _nothing_to_record()
    c = server.c
    extra = {"physics_rate_hz": repr(1.0 / server.plant.dt), "hil_rate_hz": repr(c.hil_rate_hz),
             "lockstep": str(c.lockstep), "speed": repr(c.speed), "home": str(server.home),
             "wind_ned": json.dumps(list(getattr(args, "wind", ()) or ())),
             "turbulence_w20": repr(getattr(args, "turbulence", 0.0)), "noise": str(not getattr(args, "no_noise", False)),
             "instance": str(getattr(args, "instance", 0))}
    metadata = run_metadata(airframe, None, getattr(args, "seed", None), "plant", extra)
    sink = Sink(_open_log(args, airframe, "plant", metadata), view)
    recorder = PlantRecorder(server, sink, getattr(args, "log_rate", None) or DEFAULT_LOG_RATE_HZ)
    return _closer(recorder, sink, "plant", getattr(args, "quiet", False))


def attach_autopilot_log(autopilot, args) -> Callable[[], None]:
    """Record the autopilot process and its ground links; returns the closer (its .recorder taps more links)."""
    airframe = autopilot.airframe
    view = _live_view(args, airframe, "autopilot")
    if getattr(args, "no_log", False) and view is None:
        return _nothing_to_record()
    extra = {"estimator": autopilot.estimator.name, "script": getattr(args, "script", None) or "",
             "instance": str(getattr(args, "instance", 0))}
    metadata = run_metadata(airframe, dict(autopilot.params.values), getattr(args, "seed", None), "autopilot", extra)
    sink = Sink(_open_log(args, airframe, "autopilot", metadata), view)
    recorder = AutopilotRecorder(autopilot, sink, getattr(args, "log_rate", None) or AUTOPILOT_LOG_RATE_HZ,
                                 log_hil=not getattr(args, "no_log_hil", False))
    gcs = getattr(autopilot, "gcs", None)
    for link in getattr(gcs, "links", ()) or ():
        tap_link(recorder, getattr(link, "udp", link))
    if gcs is not None and sink.log is not None:
        from autopilot.gcs import telemetry

        sink.log.prepare_mavlink(telemetry.message_classes())
    return _closer(recorder, sink, "autopilot", getattr(args, "quiet", False))
