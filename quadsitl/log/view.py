"""The rerun view of a flight: entities, the default layout (blueprint), and the feed from log messages.

`FlightView.add(topic, t_us, message)` takes the same protobuf messages the log holds, whether they come live from a
recorder or from a file (`quadsitl replay`), so both show the same thing. Rows are decimated to PLOT_PERIOD_US of
simulation time and sent in batches (`send_columns`) every `flush_period_us`, which keeps a live view cheap enough
for the simulation to stay in real time.

Entities (time line `sim_time`):
  /world                         NED, x north, y east, z down (static view coordinates)
  /world/vehicle                 the vehicle's pose (truth); /world/vehicle/{body,arms,rotors} its shape, the rotors
                                 coloured by speed (blue slow … red fast)
  /world/trail                   the path flown so far; /world/setpoint the position setpoint; /world/home home;
  /world/mission/{path,waypoints} the uploaded mission
  /plots/attitude/{roll,pitch,yaw}/{truth,estimate,setpoint}   degrees
  /plots/altitude/{truth,setpoint} m above home; /plots/vertical_speed/{truth,setpoint} m/s up
  /plots/position_error/{north,east,down}   setpoint − estimate, m
  /plots/motors/{speed,voltage,current}/<i>; /plots/battery/{voltage,soc}
  /events                        mode changes, arming and every autopilot event
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from quadsitl.rotations import quat_to_euler_deg

TIMELINE = "sim_time"
PLOT_PERIOD_US = 20_000  # 50 Hz in the plots and the 3-D pose
TRAIL_PERIOD_US = 200_000
TRAIL_MAX_POINTS = 5000
LIVE_FLUSH_US = 100_000




def _speed_colour(fraction: float) -> int:
    """Blue (stopped) → green → red (full speed), as 0xRRGGBBAA."""
    f = max(0.0, min(1.0, fraction))
    r, g, b = int(255 * min(1.0, 2 * f)), int(255 * (1 - abs(2 * f - 1))), int(255 * max(0.0, 1 - 2 * f))
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def blueprint(rotors: int) -> rrb.Blueprint:
    plots = [rrb.TimeSeriesView(origin=f"/plots/attitude/{axis}", name=f"{axis} (deg): truth, estimate, setpoint")
             for axis in ("roll", "pitch", "yaw")]
    plots += [rrb.TimeSeriesView(origin="/plots/altitude", name="altitude above home (m)"),
              rrb.TimeSeriesView(origin="/plots/vertical_speed", name="vertical speed, up (m/s)"),
              rrb.TimeSeriesView(origin="/plots/position_error", name="position error, setpoint − estimate (m)"),
              rrb.TimeSeriesView(origin="/plots/motors/speed", name="rotor speed (rad/s)"),
              rrb.TimeSeriesView(origin="/plots/motors/voltage", name="motor voltage (V)"),
              rrb.TimeSeriesView(origin="/plots/motors/current", name="motor current (A)"),
              rrb.TimeSeriesView(origin="/plots/battery/voltage", name="battery voltage (V)"),
              rrb.TimeSeriesView(origin="/plots/battery/soc", name="battery state of charge")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="/world", name="vehicle (NED)"),
                         rrb.TextLogView(origin="/events", name="mode and events"), row_shares=[3, 1]),
            rrb.Grid(*plots, grid_columns=3),
            column_shares=[2, 3]),
        rrb.TimePanel(state="collapsed"), collapse_panels=True)


class _Rows:
    """Buffered rows of one entity: times (s) and columns of values."""

    __slots__ = ("times", "values")

    def __init__(self):
        self.times: list[float] = []
        self.values: list = []


class FlightView:
    def __init__(self, rec: rr.RecordingStream, rotor_positions: list, max_speed_rad_s: float,
                 flush_period_us: int = LIVE_FLUSH_US, viewer=None):
        self.rec = rec
        self.viewer = viewer
        self.rotor_positions = [list(map(float, p)) for p in rotor_positions]
        self.max_speed = max_speed_rad_s if max_speed_rad_s > 0 else 1000.0
        self.flush_period_us = flush_period_us
        self.scalars: dict[str, _Rows] = defaultdict(_Rows)
        self.pose, self.rotors, self.setpoint = _Rows(), _Rows(), _Rows()
        self.texts = _Rows()
        self.trail: list[list[float]] = []
        self.trail_dirty = False
        self.next_us: dict[str, int] = defaultdict(int)
        self.next_trail_us = 0
        self.flush_due_us: int | None = None
        self.last_t_us = 0
        self.estimate = None
        self.last_status = None
        self.handlers = {"/plant/truth": self._truth, "/plant/motors": self._motors, "/plant/battery": self._battery,
                         "/autopilot/estimate": self._estimate, "/autopilot/control": self._control,
                         "/autopilot/status": self._status, "/autopilot/events": self._event,
                         "/autopilot/mission": self._mission}
        self._static()

    # --- construction -----------------------------------------------------------------------------------------
    @classmethod
    def open(cls, options, rotor_positions: list, max_speed_rad_s: float, viewer=None, process: str = "",
             flush_period_us: int = LIVE_FLUSH_US) -> "FlightView":
        """A view streaming to options.connect and/or saving to options.save (quadsitl.log.live.LiveOptions)."""
        rec = rr.RecordingStream("quadsitl", recording_id=options.recording_id)
        sinks = []
        if options.connect:
            sinks.append(rr.GrpcSink(options.connect))
        if options.save_path(process):
            sinks.append(rr.FileSink(options.save_path(process)))
        rec.set_sinks(*sinks)
        return cls(rec, rotor_positions, max_speed_rad_s, flush_period_us, viewer)

    @classmethod
    def live(cls, options, airframe, process: str, viewer=None) -> "FlightView":
        """The view of a running process."""
        return cls.open(options, [r.position_m for r in airframe.rotors], airframe.propulsion.max_speed_rad_s,
                        viewer, process)

    def _static(self) -> None:
        rec = self.rec
        rec.send_blueprint(blueprint(len(self.rotor_positions)))
        rec.log("/world", rr.ViewCoordinates.FRD, static=True)  # NED: x north (forward), y east (right), z down
        arms = [[[0.0, 0.0, 0.0], p] for p in self.rotor_positions]
        span = max((math.hypot(p[0], p[1]) for p in self.rotor_positions), default=0.2)
        rec.log("/world/vehicle/arms", rr.LineStrips3D(arms, colors=[0x404040FF], radii=[span * 0.04]), static=True)
        rec.log("/world/vehicle/body", rr.Boxes3D(half_sizes=[[span * 0.3, span * 0.2, span * 0.08]],
                                                  colors=[0x2060A0FF]), static=True)
        rec.log("/world/vehicle/rotors", rr.Points3D(self.rotor_positions, radii=[span * 0.35] * len(arms)),
                static=True)  # the colours (speed) are temporal
        rec.log("/world/origin", rr.Points3D([[0.0, 0.0, 0.0]], radii=[0.05], colors=[0x808080FF]), static=True)
        for axis in ("roll", "pitch", "yaw"):
            for kind, colour in (("truth", 0x3070FFFF), ("estimate", 0x30B030FF), ("setpoint", 0xFF6020FF)):
                rec.log(f"/plots/attitude/{axis}/{kind}", rr.SeriesLines(colors=[colour], names=[kind]), static=True)

    # --- input --------------------------------------------------------------------------------------------------
    def add(self, topic: str, t_us: int, msg) -> None:
        handler = self.handlers.get(topic)
        if handler is None:
            return
        handler(t_us, msg)
        self.last_t_us = max(self.last_t_us, t_us)
        if self.flush_due_us is None:
            self.flush_due_us = t_us + self.flush_period_us
        elif t_us >= self.flush_due_us:
            self.flush()
            self.flush_due_us = t_us + self.flush_period_us

    def _due(self, key: str, t_us: int) -> bool:
        if t_us < self.next_us[key]:
            return False
        # keep the phase: 50 Hz on average from records at any rate (125 Hz truth gives 24, 16, 24, 16 ms steps)
        self.next_us[key] = max(self.next_us[key] + PLOT_PERIOD_US, t_us + PLOT_PERIOD_US / 2)
        return True

    def _scalar(self, path: str, t_s: float, value: float) -> None:
        if math.isfinite(value):
            rows = self.scalars[path]
            rows.times.append(t_s)
            rows.values.append(value)

    def _truth(self, t_us: int, m) -> None:
        if not self._due("truth", t_us):
            return
        t = t_us * 1e-6
        pos, q = list(m.position_ned), list(m.attitude_q)
        self.pose.times.append(t)
        self.pose.values.append((pos, [q[1], q[2], q[3], q[0]]))
        for axis, value in zip(("roll", "pitch", "yaw"), quat_to_euler_deg(q)):
            self._scalar(f"/plots/attitude/{axis}/truth", t, value)
        self._scalar("/plots/altitude/truth", t, -pos[2])
        self._scalar("/plots/vertical_speed/truth", t, -m.velocity_ned[2])
        if t_us >= self.next_trail_us:
            self.next_trail_us = t_us + TRAIL_PERIOD_US
            self.trail.append(pos)
            del self.trail[:-TRAIL_MAX_POINTS]
            self.trail_dirty = True

    def _motors(self, t_us: int, m) -> None:
        if not self._due("motors", t_us):
            return
        t = t_us * 1e-6
        for i, (w, v, a) in enumerate(zip(m.speed_rad_s, m.voltage_V, m.current_A)):
            self._scalar(f"/plots/motors/speed/{i}", t, w)
            self._scalar(f"/plots/motors/voltage/{i}", t, v)
            self._scalar(f"/plots/motors/current/{i}", t, a)
        self.rotors.times.append(t)
        self.rotors.values.append([_speed_colour(w / self.max_speed) for w in m.speed_rad_s])

    def _battery(self, t_us: int, m) -> None:
        if self._due("battery", t_us):
            t = t_us * 1e-6
            self._scalar("/plots/battery/voltage", t, m.voltage_V)
            self._scalar("/plots/battery/soc", t, m.state_of_charge)

    def _estimate(self, t_us: int, m) -> None:
        self.estimate = m
        if self._due("estimate", t_us):
            t = t_us * 1e-6
            for axis, value in zip(("roll", "pitch", "yaw"), quat_to_euler_deg(m.q)):
                self._scalar(f"/plots/attitude/{axis}/estimate", t, value)

    def _control(self, t_us: int, m) -> None:
        if not self._due("control", t_us):
            return
        t = t_us * 1e-6
        if len(m.q_sp) == 4:
            for axis, value in zip(("roll", "pitch", "yaw"), quat_to_euler_deg(m.q_sp)):
                self._scalar(f"/plots/attitude/{axis}/setpoint", t, value)
        sp = list(m.position_sp)
        if len(sp) == 3:
            self._scalar("/plots/altitude/setpoint", t, -sp[2])
            est = self.estimate
            if est is not None and len(est.position) == 3:
                for name, s, e in zip(("north", "east", "down"), sp, est.position):
                    self._scalar(f"/plots/position_error/{name}", t, s - e)
            if all(math.isfinite(c) for c in sp):
                self.setpoint.times.append(t)
                self.setpoint.values.append(sp)
        if len(m.velocity_sp) == 3:
            self._scalar("/plots/vertical_speed/setpoint", t, -m.velocity_sp[2])

    def _status(self, t_us: int, m) -> None:
        state = (m.mode, m.armed, m.landed_state, m.failsafe)
        if state != self.last_status:
            if self.last_status is None or state[:2] != self.last_status[:2] or state[3] != self.last_status[3]:
                text = f"{'ARMED' if m.armed else 'disarmed'} · {m.mode} · {m.landed_state}"
                if m.failsafe:
                    text += f" · failsafe {m.failsafe}"
                self._text(t_us, text, "INFO")
            self.last_status = state
            if len(m.home_ned) == 3:
                self.rec.set_time(TIMELINE, duration=t_us * 1e-6)
                self.rec.log("/world/home", rr.Points3D([list(m.home_ned)], radii=[0.15], colors=[0x00C000FF],
                                                        labels=["home"]))

    def _event(self, t_us: int, m) -> None:
        level = "ERROR" if m.severity <= 3 else "WARN" if m.severity == 4 else "INFO" if m.severity <= 6 else "DEBUG"
        self._text(t_us, m.text, level)

    def _text(self, t_us: int, text: str, level: str) -> None:
        self.texts.times.append(t_us * 1e-6)
        self.texts.values.append((text, level))

    def _mission(self, t_us: int, m) -> None:
        points = [list(item.position_ned) for item in m.items if len(item.position_ned) == 3]
        self.rec.set_time(TIMELINE, duration=t_us * 1e-6)
        labels = [str(item.seq) for item in m.items if len(item.position_ned) == 3]
        colours = [0xFFC000FF if i == m.current else 0xC0C0C0FF for i in range(len(points))]
        self.rec.log("/world/mission/waypoints", rr.Points3D(points, radii=[0.2] * len(points), labels=labels,
                                                             colors=colours))
        self.rec.log("/world/mission/path", rr.LineStrips3D([points] if len(points) > 1 else [],
                                                            colors=[0xFFC000FF]))

    # --- output -------------------------------------------------------------------------------------------------
    def flush(self) -> None:
        """Send every buffered row."""
        rec = self.rec

        def index(times):
            return [rr.TimeColumn(TIMELINE, duration=np.asarray(times))]

        for path, rows in self.scalars.items():
            if rows.times:
                rec.send_columns(path, index(rows.times), rr.Scalars.columns(scalars=np.asarray(rows.values)))
                rows.times.clear()
                rows.values.clear()
        if self.pose.times:
            translation = np.array([p for p, _ in self.pose.values])
            quaternion = np.array([q for _, q in self.pose.values])
            rec.send_columns("/world/vehicle", index(self.pose.times),
                             rr.Transform3D.columns(translation=translation, quaternion=quaternion))
            self.pose.times.clear()
            self.pose.values.clear()
        if self.rotors.times:
            n = len(self.rotor_positions)
            colours = np.array([c for row in self.rotors.values for c in row], dtype=np.uint32)
            rec.send_columns("/world/vehicle/rotors", index(self.rotors.times),
                             rr.Points3D.columns(colors=colours).partition([n] * len(self.rotors.times)))
            self.rotors.times.clear()
            self.rotors.values.clear()
        if self.setpoint.times:
            rec.send_columns("/world/setpoint", index(self.setpoint.times),
                             rr.Points3D.columns(positions=np.array(self.setpoint.values)))
            self.setpoint.times.clear()
            self.setpoint.values.clear()
        if self.texts.times:
            rec.send_columns("/events", index(self.texts.times),
                             rr.TextLog.columns(text=[t for t, _ in self.texts.values],
                                                level=[lv for _, lv in self.texts.values]))
            self.texts.times.clear()
            self.texts.values.clear()
        if self.trail_dirty:
            rec.set_time(TIMELINE, duration=self.last_t_us * 1e-6)
            rec.log("/world/trail", rr.LineStrips3D([self.trail], colors=[0x3070FFFF], radii=[0.03]))
            self.trail_dirty = False

    def close(self, keep_viewer: bool = False) -> None:
        """Send what is buffered and end the stream; stop a web server we started unless keep_viewer."""
        self.flush()
        self.rec.flush(timeout_sec=10.0)
        self.rec.disconnect()
        if self.viewer is not None and not keep_viewer:
            self.viewer.close(linger=self.viewer.web_url is None)
