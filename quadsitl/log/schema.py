"""Every channel of a flight log and its protobuf schema, defined once here as a table.

The table builds the protobuf descriptors at import (no protoc step), the message classes the logger fills, the
FileDescriptorSet stored with each channel (so Foxglove, rerun and `mcap` readers decode it with no other file), and the
channel reference in docs/log-format.md (`python -m quadsitl.log.schema --markdown`).

Conventions: the MCAP log time of every message is simulation time in ns; every message also carries `time_us`,
simulation time in µs. Positions are local NED around home (m), body axes FRD, quaternions (w, x, y, z) rotate body
vectors into NED; SI units unless a field's name says otherwise. Integers of our own messages are fixed-width
(fixed64, fixed32, sfixed32), as earlier logs have them. A list field `[n]`
has one entry per rotor, in airframe order. MAVLink messages get a schema each, generated from pymavlink's definitions
(see `mavlink_schema`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "quadsitl"
F = descriptor_pb2.FieldDescriptorProto
SCALARS = {
    "double": F.TYPE_DOUBLE, "float": F.TYPE_FLOAT, "uint64": F.TYPE_UINT64, "int64": F.TYPE_INT64,
    "uint32": F.TYPE_UINT32, "int32": F.TYPE_INT32, "bool": F.TYPE_BOOL, "string": F.TYPE_STRING,
    "bytes": F.TYPE_BYTES, "fixed64": F.TYPE_FIXED64, "fixed32": F.TYPE_FIXED32, "sfixed32": F.TYPE_SFIXED32,
}


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # a SCALARS key or another message of this table; "[]" at the end: repeated
    doc: str


@dataclass(frozen=True)
class MessageDef:
    name: str
    doc: str
    fields: tuple[Field, ...]


def _m(name: str, doc: str, *fields: tuple[str, str, str]) -> MessageDef:
    return MessageDef(name, doc, tuple(Field(*f) for f in fields))


T = ("time_us", "fixed64", "simulation time, µs")

MESSAGES: tuple[MessageDef, ...] = (
    _m("PlantTruth", "The plant's true state after the frame's actuator command is applied (before the physics step).",
       T,
       ("position_ned", "double[]", "[3] position, m, NED from home"),
       ("velocity_ned", "double[]", "[3] velocity, m/s, NED"),
       ("attitude_q", "double[]", "[4] attitude quaternion (w, x, y, z), body FRD → NED"),
       ("body_rates", "double[]", "[3] angular velocity, rad/s, body FRD"),
       ("acceleration_ned", "double[]", "[3] kinematic acceleration, m/s², NED"),
       ("specific_force_body", "double[]", "[3] specific force (what an ideal accelerometer reads), m/s², FRD"),
       ("on_ground", "bool", "in contact with the ground")),
    _m("Motors", "Per rotor, airframe order: what the ESC was told and what the motor and rotor did.",
       T,
       ("command", "double[]", "[n] actuator command 0..1 from HIL_ACTUATOR_CONTROLS (0 when disarmed)"),
       ("voltage_V", "double[]", "[n] motor terminal voltage, V"),
       ("current_A", "double[]", "[n] motor current, A"),
       ("speed_rad_s", "double[]", "[n] rotor speed, rad/s"),
       ("thrust_N", "double[]", "[n] rotor thrust, N"),
       ("torque_N_m", "double[]", "[n] rotor drag torque, N·m")),
    _m("Battery", "The pack, as the plant simulates it.",
       T,
       ("voltage_V", "double", "terminal voltage, V"),
       ("current_A", "double", "current drawn, A"),
       ("state_of_charge", "double", "state of charge, 0..1"),
       ("consumed_Ah", "double", "charge drawn since start, Ah")),
    _m("Wind", "The air's velocity at the vehicle over the physics step that follows the frame.",
       T, ("wind_ned", "double[]", "[3] wind velocity (where it blows towards), m/s, NED")),
    _m("SensorFrame", "One HIL_SENSOR's readings as sent to the autopilot (every frame).",
       T,
       ("accel", "double[]", "[3] accelerometer, m/s², FRD"),
       ("gyro", "double[]", "[3] gyroscope, rad/s, FRD"),
       ("mag", "double[]", "[3] magnetometer, gauss, FRD"),
       ("pressure_Pa", "double", "static pressure, Pa"),
       ("pressure_alt_m", "double", "pressure altitude, m"),
       ("temperature_C", "double", "temperature, °C"),
       ("fields_updated", "fixed32", "HIL_SENSOR.fields_updated bits: which readings are new this frame")),
    _m("GpsSample", "A GPS fix as sent in HIL_GPS (10 Hz by default; its time is when it was true).",
       T,
       ("time_usec", "fixed64", "when the position was true, µs (the fix is sent one latency later)"),
       ("lat_deg", "double", "latitude, degrees WGS-84"),
       ("lon_deg", "double", "longitude, degrees"),
       ("alt_m", "double", "altitude, m MSL"),
       ("vel_ned", "double[]", "[3] velocity, m/s, NED"),
       ("fix_type", "fixed32", "GPS_FIX_TYPE (3 = 3-D fix, 0 = none)"),
       ("satellites", "fixed32", "satellites visible"),
       ("eph_m", "double", "reported horizontal accuracy, m"),
       ("epv_m", "double", "reported vertical accuracy, m")),
    _m("Estimate", "The autopilot's state estimate after the frame (autopilot.estimator.base.Estimate).",
       T,
       ("position", "double[]", "[3] position, m, NED"),
       ("velocity", "double[]", "[3] velocity, m/s, NED"),
       ("acceleration", "double[]", "[3] kinematic acceleration, m/s², NED"),
       ("q", "double[]", "[4] attitude (w, x, y, z), FRD → NED"),
       ("rates", "double[]", "[3] bias-corrected body rates, rad/s"),
       ("specific_force", "double[]", "[3] specific force, m/s², FRD"),
       ("imu_ok", "bool", "IMU healthy"), ("attitude_ok", "bool", "attitude converged"),
       ("baro_ok", "bool", "barometer healthy"), ("mag_ok", "bool", "magnetometer healthy"),
       ("gps_ok", "bool", "GPS healthy"), ("position_ok", "bool", "position estimate valid"),
       ("gps_fix", "fixed32", "GPS fix type"), ("gps_satellites", "fixed32", "satellites"),
       ("baro_alt_m", "double", "barometric altitude, m")),
    _m("ControlStatus", "Setpoints at every level of the cascade and the mixer's output, after the frame.",
       T,
       ("position_sp", "double[]", "[3] position setpoint, m, NED (NaN: not position-controlled)"),
       ("velocity_sp", "double[]", "[3] velocity setpoint, m/s, NED"),
       ("acceleration_sp", "double[]", "[3] acceleration setpoint, m/s², NED"),
       ("q_sp", "double[]", "[4] attitude setpoint (w, x, y, z)"),
       ("rates_sp", "double[]", "[3] body-rate setpoint, rad/s"),
       ("torque", "double[]", "[3] torque demand, N·m, FRD"),
       ("collective", "double", "collective thrust demand, fraction of full thrust"),
       ("hover_thrust", "double", "estimated hover thrust, fraction"),
       ("rotor_thrust", "double[]", "[n] mixer output: thrust per rotor, fraction of its maximum"),
       ("motors", "double[]", "[n] motor commands 0..1 sent in HIL_ACTUATOR_CONTROLS")),
    _m("PidTerm", "One PID loop's terms.",
       ("name", "string", "rate_roll, rate_pitch, rate_yaw, vel_n, vel_e, vel_d"),
       ("p", "double", "proportional term"), ("i", "double", "integral term"), ("d", "double", "derivative term")),
    _m("PidTerms", "The P, I and D terms of every PID in the cascade (FlightController.pid_terms()).",
       T, ("terms", "PidTerm[]", "one per loop")),
    _m("Status", "Mode, arming and the flight's state: every 0.1 s and whenever one of them changes.",
       T,
       ("mode", "string", "flight mode (HOLD, TAKEOFF, MISSION, RTL, LAND, POSCTL, ...)"),
       ("custom_mode", "fixed32", "the mode as PX4's custom_mode in HEARTBEAT"),
       ("armed", "bool", "armed"),
       ("landed_state", "string", "ON_GROUND, TAKEOFF, IN_AIR, LANDING"),
       ("failsafe", "string", "active failsafe, empty if none"),
       ("home_ned", "double[]", "[3] home, m, NED (empty before it is set)"),
       ("battery_remaining", "double", "battery remaining as the autopilot knows it, 0..1"),
       ("mission_count", "fixed32", "mission items uploaded"),
       ("mission_current", "sfixed32", "mission item being flown (-1: none)")),
    _m("MissionItem", "One mission item.",
       ("seq", "fixed32", "index"), ("command", "fixed32", "MAV_CMD"), ("frame", "fixed32", "MAV_FRAME"),
       ("lat_deg", "double", "latitude, degrees (global frames)"), ("lon_deg", "double", "longitude, degrees"),
       ("alt_m", "double", "altitude, m, in the item's frame"),
       ("position_ned", "double[]", "[3] the item's position, m, NED from home (empty if it has none)")),
    _m("Mission", "The uploaded mission and its progress: whenever either changes.",
       T, ("items", "MissionItem[]", "the items"), ("current", "sfixed32", "item being flown (-1: none)"),
       ("reached", "sfixed32", "highest item reached (-1: none)"),
       ("reached_count", "fixed32", "how many items have been reached")),
    _m("Event", "An autopilot event: mode changes, arming, failsafes, ... (also sent as STATUSTEXT).",
       T, ("severity", "fixed32", "MAV_SEVERITY (0 emergency … 7 debug)"), ("text", "string", "what happened")),
)

# The channels each process writes: topic → (schema, rate, what).
CHANNELS: dict[str, tuple[str, str, str]] = {
    "/plant/truth": ("quadsitl.PlantTruth", "125 Hz by default (`--log-rate`; the HIL rate: every frame)", "plant"),
    "/plant/tf": ("foxglove.FrameTransform", "every 5th frame (50 Hz)", "plant: parent `ned`, child `base_link`"),
    "/plant/pose": ("foxglove.PoseInFrame", "every 5th frame (50 Hz)", "plant: the vehicle pose in frame `ned`"),
    "/plant/motors": ("quadsitl.Motors", "with /plant/truth", "plant"),
    "/plant/battery": ("quadsitl.Battery", "every 5th frame (50 Hz)", "plant"),
    "/plant/wind": ("quadsitl.Wind", "every 5th frame (50 Hz)", "plant"),
    "/plant/sensors": ("quadsitl.SensorFrame", "every frame (250 Hz)", "plant"),
    "/plant/gps": ("quadsitl.GpsSample", "each fix sent (10 Hz)", "plant"),
    "/autopilot/estimate": ("quadsitl.Estimate", "50 Hz by default (`--log-rate`)", "autopilot"),
    "/autopilot/control": ("quadsitl.ControlStatus", "with /autopilot/estimate", "autopilot"),
    "/autopilot/pid": ("quadsitl.PidTerms", "with /autopilot/estimate", "autopilot"),
    "/autopilot/status": ("quadsitl.Status", "10 Hz and on change", "autopilot"),
    "/autopilot/mission": ("quadsitl.Mission", "on change", "autopilot"),
    "/autopilot/events": ("quadsitl.Event", "as they happen", "autopilot"),
    "/autopilot/log": ("foxglove.Log", "as they happen", "autopilot: the events again, for Foxglove's and rerun's log views"),
    "/mavlink/LINK/DIR/NAME": ("mavlink.NAME", "every message",
                               "both: LINK is hil (in the plant's log), gcs, api, ...; DIR in or out"),
}


def _file_proto(name: str, package: str, messages: list[MessageDef]) -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(name=name, package=package, syntax="proto3")
    for m in messages:
        mp = fdp.message_type.add(name=m.name)
        for number, f in enumerate(m.fields, start=1):
            repeated = f.type.endswith("[]")
            base = f.type[:-2] if repeated else f.type
            label = F.LABEL_REPEATED if repeated else F.LABEL_OPTIONAL
            if base in SCALARS:
                mp.field.add(name=f.name, number=number, type=SCALARS[base], label=label)
            else:
                mp.field.add(name=f.name, number=number, type=F.TYPE_MESSAGE, type_name=f".{package}.{base}",
                             label=label)
    return fdp


class SchemaSet:
    """Message classes and their self-contained FileDescriptorSets, for our table and for MAVLink messages."""

    def __init__(self):
        self.pool = descriptor_pool.DescriptorPool()
        self._fdp = _file_proto("quadsitl/log.proto", PACKAGE, list(MESSAGES))
        self.pool.Add(self._fdp)
        self._mavlink_files: dict[str, descriptor_pb2.FileDescriptorProto] = {}

    def message_class(self, full_name: str):
        return message_factory.GetMessageClass(self.pool.FindMessageTypeByName(full_name))

    def descriptor_set(self, full_name: str) -> bytes:
        """The serialized FileDescriptorSet that defines full_name (what an MCAP protobuf schema record holds)."""
        fds = descriptor_pb2.FileDescriptorSet()
        if full_name.startswith(PACKAGE + "."):
            fds.file.append(self._fdp)
        elif full_name.startswith("mavlink."):
            fds.file.append(self._mavlink_files[full_name])
        else:
            raise KeyError(full_name)
        return fds.SerializeToString()

    def mavlink_class(self, msg_class):
        """The protobuf class for a pymavlink message class (built on first use)."""
        full_name = f"mavlink.{msg_class.msgname}"
        if full_name not in self._mavlink_files:
            fdp = mavlink_file_proto(msg_class)
            self.pool.Add(fdp)
            self._mavlink_files[full_name] = fdp
        return self.message_class(full_name)


# --- MAVLink messages ------------------------------------------------------------------------------------------
MAVLINK_TYPES = {"float": "float", "double": "double", "uint64_t": "uint64", "int64_t": "int64",
                 "uint32_t": "uint32", "uint16_t": "uint32", "uint8_t": "uint32", "int32_t": "int32",
                 "int16_t": "int32", "int8_t": "int32", "char": "string"}
MAVLINK_HEADER = (("raw_frame", "bytes", "the whole MAVLink frame as it went over the wire"),
                  ("src_system", "uint32", "sender's system id"), ("src_component", "uint32", "sender's component id"),
                  ("packet_seq", "uint32", "the frame's sequence number"))


def mavlink_fields(msg_class) -> list[tuple[str, str, str]]:
    """(name, kind, protobuf type) of a pymavlink message's fields; kind is scalar, array or string."""
    lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths))
    out = []
    for name, ctype in zip(msg_class.fieldnames, msg_class.fieldtypes):
        ptype = MAVLINK_TYPES[ctype]
        if ctype == "char":
            out.append((name, "string", "string"))
        elif lengths.get(name, 0):
            out.append((name, "array", ptype + "[]"))
        else:
            out.append((name, "scalar", ptype))
    return out


def mavlink_file_proto(msg_class) -> descriptor_pb2.FileDescriptorProto:
    header = [Field(*h) for h in MAVLINK_HEADER]
    fields = [Field(name, ptype, "") for name, _, ptype in mavlink_fields(msg_class)]
    clash = {h.name for h in header} & {f.name for f in fields}
    if clash:
        raise ValueError(f"MAVLink {msg_class.msgname}: field {sorted(clash)[0]} clashes with the log header")
    doc = f"MAVLink {msg_class.msgname} (id {msg_class.id})"
    return _file_proto(f"mavlink/{msg_class.msgname}.proto", "mavlink",
                       [MessageDef(msg_class.msgname, doc, tuple(header + fields))])


@lru_cache(maxsize=1)
def schemas() -> SchemaSet:
    """The process's one SchemaSet (descriptor pools are not cheap to build twice)."""
    return SchemaSet()


def markdown() -> str:
    """The channel and schema reference for docs/log-format.md."""
    lines = ["| topic | schema | rate | written by |", "|---|---|---|---|"]
    for topic, (schema, rate, who) in CHANNELS.items():
        lines.append(f"| `{topic}` | `{schema}` | {rate} | {who} |")
    for m in MESSAGES:
        lines += ["", f"### `{PACKAGE}.{m.name}`", "", m.doc, "", "| field | type | meaning |", "|---|---|---|"]
        for f in m.fields:
            lines.append(f"| `{f.name}` | {f.type} | {f.doc} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    if "--markdown" in sys.argv:
        print(markdown(), end="")
