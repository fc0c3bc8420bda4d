"""What the autopilot records each frame: estimate, setpoints, PID terms, modes, events and its MAVLink links, handed
to the logger as bytes (quadsitl/log/pipe.py).

At each frame (`on_frame`, after the answer has left) the recorder appends to the pipe's batch: the MAVLink frames its
link taps saw since the last frame, stamped with this frame's time; when due (--log-rate), the estimate, the cascade's
setpoints and mixer output and the PID terms as one record of doubles, from which the logger builds the three
messages; the status (every 0.1 s and on change), the mission (on change) and events, rare enough to be protobuf
messages serialized here. The batch goes to the logger in one write every 25 frames.

`attach_autopilot_log(autopilot, args)` wires a recorder to an Autopilot and returns the closer to call on the way
out (its `.recorder` taps links made later).
"""

from __future__ import annotations

import math
import struct
import sys
from typing import Callable

from quadsitl.log.pipe import HEADER, LogPipe
from quadsitl.log.recording import closer, nothing_to_record, open_pipe, tap_link
from quadsitl.log.schema import schemas
from quadsitl.log.writer import run_metadata
from quadsitl.options import AUTOPILOT_LOG_RATE_HZ
from quadsitl.schedule import Schedule

STATUS_PERIOD_US = 100_000
STATUS_CHECK_HZ = 50.0  # mode, arming, mission progress: recorded within 20 ms of a change (events: at once)
MAX_PENDING = 1000  # MAVLink frames held for the next frame's time; more (no frames: a paused simulator) go now


def _foxglove(name: str):
    from importlib import import_module

    return getattr(import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


class AutopilotRecorder:
    def __init__(self, autopilot, pipe: LogPipe, log_rate: float = AUTOPILOT_LOG_RATE_HZ, log_hil: bool = True):
        self.ap, self.pipe, self.add = autopilot, pipe, pipe.add
        s = schemas()
        self.status, self.event = s.message_class("quadsitl.Status")(), s.message_class("quadsitl.Event")()
        self.mission_msg = s.message_class("quadsitl.Mission")()
        Log = _foxglove("Log")
        self.log_msg = Log(name="autopilot")
        self.levels = {0: Log.FATAL, 1: Log.FATAL, 2: Log.FATAL, 3: Log.ERROR, 4: Log.WARNING, 5: Log.INFO,
                       6: Log.INFO, 7: Log.DEBUG}
        n = autopilot.n
        self.n = n
        self.no_rotor_values = [math.nan] * n  # the mixer's outputs before its first update
        self.pid_names = list(autopilot.controller.pid_terms())
        self.k_state, self.state = self._declare_state(pipe, n, self.pid_names)
        self.k_status = pipe.bytes_channel("/autopilot/status", "quadsitl.Status")
        self.k_mission = pipe.bytes_channel("/autopilot/mission", "quadsitl.Mission")
        self.k_event = pipe.bytes_channel("/autopilot/events", "quadsitl.Event")
        self.k_log = pipe.bytes_channel("/autopilot/log", "foxglove.Log")
        self.pending_mavlink: list[tuple[int, bytes]] = []
        self.state_due = Schedule(log_rate)  # estimate, control and PID terms
        self.status_check_due = Schedule(STATUS_CHECK_HZ)  # status and mission: looked at for changes this often
        self.events_seen = 0
        self.status_due_us = 0
        self.last_status = None
        self.last_mission = None
        self.bad_state_said = False
        autopilot.frame_hooks.append(self.on_frame)
        if log_hil and pipe.path is not None:  # else the plant's log holds the simulator link (see --no-log-hil)
            tap_link(self, autopilot.hil)

    @staticmethod
    def _declare_state(pipe: LogPipe, n: int, pid_names: list[str]) -> tuple[int, struct.Struct]:
        """The record of estimate, control and PID terms: its kind and its struct (doubles, in the order below)."""
        k = 0

        def vector(size: int) -> list[int]:
            """The next size doubles' indices."""
            nonlocal k
            k += size
            return list(range(k - size, k))

        def take() -> int:
            return vector(1)[0]

        t = "@t"
        estimate = {"time_us": t, "position": vector(3), "velocity": vector(3), "acceleration": vector(3),
                    "q": vector(4), "rates": vector(3), "specific_force": vector(3)}
        for name in ("imu_ok", "attitude_ok", "baro_ok", "mag_ok", "gps_ok", "position_ok", "gps_fix",
                     "gps_satellites", "baro_alt_m"):
            estimate[name] = take()
        control = {"time_us": t, "position_sp": vector(3), "velocity_sp": vector(3), "acceleration_sp": vector(3),
                   "q_sp": vector(4), "rates_sp": vector(3), "torque": vector(3), "collective": take(),
                   "hover_thrust": take(), "rotor_thrust": vector(n), "motors": vector(n)}
        terms = [{"name": name, "p": take(), "i": take(), "d": take()} for name in pid_names]
        kind = pipe.doubles_record(k, [
            {"topic": "/autopilot/estimate", "schema": "quadsitl.Estimate", "fields": estimate},
            {"topic": "/autopilot/control", "schema": "quadsitl.ControlStatus", "fields": control},
            {"topic": "/autopilot/pid", "schema": "quadsitl.PidTerms", "fields": {"time_us": t, "terms": terms}}])
        return kind, struct.Struct(f"<{k}d")

    def on_mavlink(self, link: str, direction: str, raw: bytes, msg) -> None:
        """A link tap: held for the next frame's time."""
        self.pending_mavlink.append((self.pipe.mavlink_link(link, direction), raw))
        if len(self.pending_mavlink) > MAX_PENDING:
            self._mavlink_records(self.ap.last_us or 0)
            self.pipe.send()

    def _mavlink_records(self, t: int) -> None:
        """The MAVLink frames since the last frame, stamped with this frame's time."""
        add, header = self.add, HEADER.pack
        for kind, raw in self.pending_mavlink:
            add(header(len(raw), kind, t) + raw)
        self.pending_mavlink.clear()

    def on_frame(self, autopilot, t: int) -> None:
        """After the frame's answer has left: the frame's records, then the frame's end (pipe.send)."""
        if self.pending_mavlink:
            self._mavlink_records(t)
        if self.state_due.due(t):
            self._state(autopilot, t)
        c = autopilot.commander
        self._events(c.events)
        if self.status_check_due.due(t):
            mission = self._mission_state(c, autopilot.estimator.estimate)
            status = (c.mode, c.armed, c.landed, c.failsafe, mission[1], len(mission[0]), c.home)
            if status != self.last_status or t >= self.status_due_us:
                self._status(t, c, mission)
                self.last_status = status
                self.status_due_us = t + STATUS_PERIOD_US
            if mission[3] != self.last_mission:
                self.last_mission = mission[3]
                self._mission(t, mission)
        self.pipe.send()

    def _state(self, autopilot, t: int) -> None:
        """Estimate, cascade setpoints and mixer output, PID terms: this frame's values, as doubles."""
        e, st = autopilot.estimator.estimate, autopilot.controller.status
        n = self.n
        rotor_thrust = st.rotor_thrust if len(st.rotor_thrust) == n else self.no_rotor_values
        motors = st.motors if len(st.motors) == n else self.no_rotor_values
        values = [*e.position, *e.velocity, *e.acceleration, *e.q, *e.rates, *e.specific_force, e.imu_ok,
                  e.attitude_ok, e.baro_ok, e.mag_ok, e.gps_ok, e.position_ok, e.gps_fix, e.gps_satellites,
                  e.baro_alt_m, *st.position_sp, *st.velocity_sp, *st.acceleration_sp, *st.q_sp, *st.rates_sp,
                  *st.torque, st.collective, st.hover_thrust, *rotor_thrust, *motors]
        for terms in autopilot.controller.pid_terms().values():  # in self.pid_names' order: the controller's own
            values += terms
        try:
            data = self.state.pack(*values)
        except struct.error:  # a vector of another length: the record is left out, once said
            if not self.bad_state_said:
                self.bad_state_said = True
                print(f"autopilot: state record of {len(values)} values, expected {self.state.size // 8}; not "
                      "logged", file=sys.stderr, flush=True)
            return
        self.add(HEADER.pack(len(data), self.k_state, t) + data)

    def _message(self, kind: int, t: int, msg) -> None:
        data = msg.SerializeToString()
        self.add(HEADER.pack(len(data), kind, t) + data)

    def _status(self, t: int, c, mission) -> None:
        s = self.status
        s.time_us, s.mode, s.custom_mode, s.armed = t, c.mode.label, c.mode.custom_mode, c.armed
        s.landed_state, s.failsafe = c.landed.name, c.failsafe or ""
        s.home_ned[:] = list(c.home) if c.home else []
        s.battery_remaining = c.battery.remaining
        s.mission_count, s.mission_current = len(mission[0]), mission[1]
        self._message(self.k_status, t, s)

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
        self._message(self.k_mission, t, m)

    def _events(self, events) -> None:
        """Each new event at its own time, also as a Foxglove log line."""
        while self.events_seen < len(events):
            event = events[self.events_seen]
            self.events_seen += 1
            e = self.event
            e.time_us, e.severity, e.text = event.time_us, event.severity, event.text
            self._message(self.k_event, event.time_us, e)
            g = self.log_msg
            g.timestamp.seconds, g.timestamp.nanos = divmod(event.time_us * 1000, 1_000_000_000)
            g.level, g.message = self.levels.get(event.severity, 2), event.text
            self._message(self.k_log, event.time_us, g)

    def close(self) -> None:
        """The last records: MAVLink since the last frame, events since (the pipe's close sends them)."""
        self._mavlink_records(self.ap.last_us or 0)
        self._events(self.ap.commander.events)


def _first_int(obj, names: tuple[str, ...]) -> int:
    for name in names:
        value = getattr(obj, name, None)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return int(value)
    return -1


def attach_autopilot_log(autopilot, args) -> Callable[[], None]:
    """Record the autopilot process and its ground links; returns the closer (its .recorder taps more links)."""
    airframe = autopilot.airframe

    def metadata() -> dict[str, str]:
        extra = {"estimator": autopilot.estimator.name, "script": getattr(args, "script", None) or "",
                 "instance": str(getattr(args, "instance", 0))}
        return run_metadata(airframe, dict(autopilot.params.values), getattr(args, "seed", None), "autopilot", extra)

    pipe = open_pipe(args, airframe, "autopilot", metadata)
    if pipe is None:
        return nothing_to_record()
    recorder = AutopilotRecorder(autopilot, pipe, getattr(args, "log_rate", None) or AUTOPILOT_LOG_RATE_HZ,
                                 log_hil=not getattr(args, "no_log_hil", False))
    gcs = getattr(autopilot, "gcs", None)
    if pipe.path is not None:
        for link in getattr(gcs, "links", ()) or ():
            tap_link(recorder, getattr(link, "udp", link))
    return closer(recorder, pipe, getattr(args, "quiet", False))
