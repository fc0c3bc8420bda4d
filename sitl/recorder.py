"""What the plant records each frame: its state, sensors and the simulator link, handed to the logger as bytes.

At each frame (`on_frame`, before the physics step, with the autopilot's answer in) the recorder appends the
frame's records to the pipe's batch (quadsitl/log/pipe.py; written every 25 frames): the sensor readings, a GPS fix
when one went out, and, when due, the state: the state and output vectors, the command, the wind and the contact
record as they are (numpy's bytes, no copy into lists), with flags saying which messages the logger builds from them
(truth and motors at --log-rate; the Foxglove transform and pose, battery and wind every POSE_EVERY frames). The
simulator link's tap appends every MAVLink frame as it passed. The logger process decodes, encodes and writes.

`attach_plant_log(server, args)` wires a recorder to a HilServer and returns the closer to call on the way out.
"""

from __future__ import annotations

import json
import struct
from typing import Callable

import numpy as np

from quadsitl.log.pipe import HEADER, LogPipe
from quadsitl.log.recording import closer, nothing_to_record, open_pipe, tap_link
from quadsitl.log.writer import run_metadata
from quadsitl.options import DEFAULT_LOG_RATE_HZ
from quadsitl.schedule import Schedule
from sitl.state import POS, QUAT, RATE, VEL

POSE_EVERY = 5  # frames between Foxglove poses, battery and wind records (50 Hz at the 250 Hz HIL rate)
STATE, POSE = 1, 2  # the state record's flags: truth and motors due; pose, battery and wind due
SENSORS = struct.Struct("<13d")  # SensorFrame.readings as they are: accel, gyro, mag, pressure, altitude, °C, fields
GPS = struct.Struct("<11d")  # time_usec, lat, lon, alt, velocity NED, fix type, satellites, eph, epv


def _indices(part: slice, offset: int = 0) -> list[int]:
    return list(range(part.start + offset, part.stop + offset))


class PlantRecorder:
    def __init__(self, server, pipe: LogPipe, log_rate: float = DEFAULT_LOG_RATE_HZ):
        self.server, self.pipe, self.add = server, pipe, pipe.add
        p = server.plant
        layout, n = p.layout, p.model.airframe.rotor_count
        parts = (p.x, p.y, server.command, server.wind_ned, p.contact)
        if any(a.dtype != np.float64 for a in parts):
            raise TypeError("the plant's state, outputs, command, wind and contact must be float64 arrays")
        # the state record: x | y | command | wind | contact | flags, all doubles
        y0 = p.x.size
        c0 = y0 + p.y.size
        w0, k0 = c0 + n, c0 + n + 3
        flags = k0 + p.contact.size
        t = "@t"

        def y(part: slice) -> list[int]:
            return _indices(part, y0)
        truth = {"time_us": t, "position_ned": _indices(POS), "velocity_ned": _indices(VEL),
                 "attitude_q": _indices(QUAT), "body_rates": _indices(RATE), "acceleration_ned": y(slice(3, 6)),
                 "specific_force_body": y(slice(0, 3)), "on_ground": k0}
        motors = {"time_us": t, "command": list(range(c0, c0 + n)), "voltage_V": y(layout.motor_voltage()),
                  "current_A": y(layout.motor_current()), "speed_rad_s": _indices(layout.rotor_speeds),
                  "thrust_N": y(layout.rotor_thrust()), "torque_N_m": y(layout.rotor_torque())}
        battery = {"time_us": t, "voltage_V": y0 + 6, "current_A": y0 + 7, "state_of_charge": y0 + 8,
                   "consumed_Ah": {"@": layout.charge, "scale": 1 / 3600}}
        x_, y_, z_ = _indices(POS)
        w, qx, qy, qz = _indices(QUAT)
        position, orientation = {"x": x_, "y": y_, "z": z_}, {"x": qx, "y": qy, "z": qz, "w": w}
        tf = {"timestamp": t, "parent_frame_id": "ned", "child_frame_id": "base_link", "translation": position,
              "rotation": orientation}
        pose = {"timestamp": t, "frame_id": "ned", "pose": {"position": position, "orientation": orientation}}
        self.k_state = pipe.doubles_record(flags + 1, [
            {"topic": "/plant/truth", "schema": "quadsitl.PlantTruth", "when": STATE, "fields": truth},
            {"topic": "/plant/motors", "schema": "quadsitl.Motors", "when": STATE, "fields": motors},
            {"topic": "/plant/tf", "schema": "foxglove.FrameTransform", "when": POSE, "fields": tf},
            {"topic": "/plant/pose", "schema": "foxglove.PoseInFrame", "when": POSE, "fields": pose},
            {"topic": "/plant/battery", "schema": "quadsitl.Battery", "when": POSE, "fields": battery},
            {"topic": "/plant/wind", "schema": "quadsitl.Wind", "when": POSE,
             "fields": {"time_us": t, "wind_ned": [w0, w0 + 1, w0 + 2]}}], flags=flags)
        self.state_bytes = 8 * (flags + 1)
        self.flag_bytes = [struct.pack("<d", bits) for bits in range(4)]
        self.k_sensors = pipe.doubles_record(SENSORS.size // 8, [{
            "topic": "/plant/sensors", "schema": "quadsitl.SensorFrame", "fields": {
                "time_us": t, "accel": [0, 1, 2], "gyro": [3, 4, 5], "mag": [6, 7, 8], "pressure_Pa": 9,
                "pressure_alt_m": 10, "temperature_C": 11, "fields_updated": 12}}])
        self.k_gps = pipe.doubles_record(GPS.size // 8, [{
            "topic": "/plant/gps", "schema": "quadsitl.GpsSample", "fields": {
                "time_us": t, "time_usec": 0, "lat_deg": 1, "lon_deg": 2, "alt_m": 3, "vel_ned": [4, 5, 6],
                "fix_type": 7, "satellites": 8, "eph_m": 9, "epv_m": 10}}])
        self.frames = 0
        self.state_due = Schedule(log_rate)  # truth and motors (sensors: every frame)
        server.frame_hooks.append(self.on_frame)
        if pipe.path is not None:  # the live view shows no MAVLink
            tap_link(self, server.link)

    def on_frame(self, server, frame) -> None:
        """The frame's records, before the physics step, then the frame's end (pipe.send)."""
        t = server.time_us
        add, header = self.add, HEADER.pack
        add(header(SENSORS.size, self.k_sensors, t) + SENSORS.pack(*frame.readings))
        gps = frame.gps
        if gps is not None:
            add(header(GPS.size, self.k_gps, t) + GPS.pack(gps.time_usec, gps.lat_deg, gps.lon_deg, gps.alt_m,
                                                           *gps.vel_ned, gps.fix_type, gps.satellites, gps.eph_m,
                                                           gps.epv_m))
        state, pose = self.state_due.due(t), self.frames % POSE_EVERY == 0
        self.frames += 1
        if state or pose:
            p = server.plant
            add(b"".join((header(self.state_bytes, self.k_state, t), p.x.tobytes(), p.y.tobytes(),
                          server.command.tobytes(), server.wind_ned.tobytes(), p.contact.tobytes(),
                          self.flag_bytes[state * STATE | pose * POSE])))
        self.pipe.send()

    def on_mavlink(self, link: str, direction: str, raw: bytes, msg) -> None:
        """A link tap: the frame as it went, at the current frame's time."""
        self.add(HEADER.pack(len(raw), self.pipe.mavlink_link(link, direction), self.server.time_us) + raw)

    def close(self) -> None:
        pass  # what the last frame and the taps since added goes out with the pipe's close


def attach_plant_log(server, args) -> Callable[[], None]:
    """Record the plant process (log and/or live view, as its arguments say); returns the closer."""
    airframe = server.plant.model.airframe
    c = server.c

    def metadata() -> dict[str, str]:
        extra = {"physics_rate_hz": repr(1.0 / server.plant.dt), "hil_rate_hz": repr(c.hil_rate_hz),
                 "lockstep": str(c.lockstep), "speed": repr(c.speed), "home": str(server.home),
                 "wind_ned": json.dumps(list(getattr(args, "wind", ()) or ())),
                 "turbulence_w20": repr(getattr(args, "turbulence", 0.0)),
                 "noise": str(not getattr(args, "no_noise", False)), "instance": str(getattr(args, "instance", 0))}
        return run_metadata(airframe, None, getattr(args, "seed", None), "plant", extra)

    pipe = open_pipe(args, airframe, "plant", metadata, lossless=c.lockstep)
    if pipe is None:
        return nothing_to_record()
    recorder = PlantRecorder(server, pipe, getattr(args, "log_rate", None) or DEFAULT_LOG_RATE_HZ)
    return closer(recorder, pipe, getattr(args, "quiet", False))
