"""FlatEncoder's one-struct records decode to the same message as the protobuf path (quadsitl.log.flat)."""

import math
import random

import pytest

from quadsitl.log.flat import FlatEncoder
from quadsitl.log.schema import MESSAGES

LENGTHS = {"PlantTruth": {"position_ned": 3, "velocity_ned": 3, "attitude_q": 4, "body_rates": 3,
                          "acceleration_ned": 3, "specific_force_body": 3},
           "Motors": dict.fromkeys(("command", "voltage_V", "current_A", "speed_rad_s", "thrust_N", "torque_N_m"), 6),
           "Battery": {}, "Wind": {"wind_ned": 3},
           "SensorFrame": {"accel": 3, "gyro": 3, "mag": 3}, "GpsSample": {"vel_ned": 3},
           "Estimate": dict.fromkeys(("position", "velocity", "acceleration", "rates", "specific_force"), 3) | {"q": 4},
           "ControlStatus": dict.fromkeys(("position_sp", "velocity_sp", "acceleration_sp", "rates_sp", "torque"), 3)
           | {"q_sp": 4, "rotor_thrust": 4, "motors": 4}}
DEFS = {m.name: m for m in MESSAGES}


def _values(schema: str, rng: random.Random) -> list:
    values = []
    for field in DEFS[schema].fields:
        base = field.type.removesuffix("[]")
        n = LENGTHS[schema].get(field.name, 1)
        for _ in range(n):
            if base == "double":
                values.append(rng.choice([0.0, -0.0, 1e-300, -3.5, rng.uniform(-1e6, 1e6), math.inf]))
            elif base == "bool":
                values.append(rng.random() < 0.5)
            elif base == "fixed64":
                values.append(rng.choice([0, 1, 2**40 + 7, 2**64 - 1]))
            elif base == "fixed32":
                values.append(rng.choice([0, 3, 2**32 - 1]))
            else:
                raise AssertionError(f"{schema}.{field.name}: {field.type} not covered")
    return values


@pytest.mark.parametrize("schema", sorted(LENGTHS))
def test_flat_record_decodes_to_the_protobuf_fill(schema):
    rng = random.Random(schema)
    encoder = FlatEncoder(schema, LENGTHS[schema])
    for _ in range(50):
        values = _values(schema, rng)
        assert encoder.message_class.FromString(encoder.encode(values)) == encoder.reference(values)


def test_nested_pid_terms_keep_their_names_and_values():
    names = ["rate_roll", "rate_pitch", "vel_d"]
    encoder = FlatEncoder("PidTerms", nested={"terms": names})
    m = encoder.message_class.FromString(encoder.encode([123, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -7.0, 8.0, 9.5]))
    assert m.time_us == 123
    assert [(t.name, t.p, t.i, t.d) for t in m.terms] == [("rate_roll", 1, 2, 3), ("rate_pitch", 4, 5, 6),
                                                          ("vel_d", -7, 8, 9.5)]


def test_a_record_of_the_wrong_size_is_an_error_not_a_silent_cut():
    encoder = FlatEncoder("Wind", {"wind_ned": 3})
    with pytest.raises(ValueError, match="Wind: 5 values for a record of 4"):
        encoder.encode([1, 1.0, 2.0, 3.0, 4.0])


@pytest.mark.parametrize("t_us", [0, 4000, 999_999, 1_000_000, 12_345_678_901, 2**40 + 3])
def test_foxglove_pose_bytes_decode_to_what_protobuf_builds(t_us):
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    from quadsitl.log.flat import FoxglovePoseEncoder

    rng = random.Random(t_us)
    encoder = FoxglovePoseEncoder("ned", "base_link", "map")
    position = [rng.uniform(-1e3, 1e3), 0.0, -rng.uniform(0, 50)]
    q = [rng.uniform(-1, 1) for _ in range(4)]
    seconds, nanos = divmod(t_us * 1000, 1_000_000_000)
    tf = FrameTransform(parent_frame_id="ned", child_frame_id="base_link")
    tf.timestamp.seconds, tf.timestamp.nanos = seconds, nanos
    tf.translation.x, tf.translation.y, tf.translation.z = position
    tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = q
    pose = PoseInFrame(frame_id="map")
    pose.timestamp.CopyFrom(tf.timestamp)
    pose.pose.position.CopyFrom(tf.translation)
    pose.pose.orientation.CopyFrom(tf.rotation)
    for packed, reference in ((encoder.transform(t_us, position, q), tf), (encoder.pose(t_us, position, q), pose)):
        decoded = type(reference).FromString(packed)
        assert decoded == reference
        assert decoded.SerializeToString() == reference.SerializeToString()
