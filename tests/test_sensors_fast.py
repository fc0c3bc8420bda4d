"""The compiled sensor path (sitl/sensors/fast.py) gives the reference suite's frames: same readings, same noise."""

import numpy as np
import pytest

from quadsitl.geodesy import DEFAULT_HOME
from quadsitl.rotations import quat_from_euler
from sitl.airframe import load_airframe
from sitl.sensors import SensorSuite
from sitl.sensors.fast import FastSensorSuite
from sitl.vehicle import Plant


def _flight(suite_class, noise: bool, noise_scale: float, frames: int, tables=None):
    """A plant thrown about by changing commands, sampled each 250 Hz frame: the frames as tuples."""
    airframe = load_airframe("default")
    plant = Plant(airframe)
    plant.reset(plant.model.initial_state(position_ned=(3.0, -2.0, -30.0), rotor_speeds=np.full(4, 500.0),
                                          attitude=quat_from_euler(0.1, -0.2, 1.0)))
    suite = suite_class(airframe.sensors if tables is None else tables, DEFAULT_HOME, np.random.default_rng(7),
                        noise=noise, noise_scale=noise_scale)
    rng = np.random.default_rng(1)
    out = []
    for k in range(frames):
        f = suite.sample_plant(k * 4000, plant)
        gps = None if f.gps is None else (f.gps.time_usec, f.gps.lat_deg, f.gps.lon_deg, f.gps.alt_m, f.gps.vel_ned)
        out.append((f.time_us, f.accel, f.gyro, f.mag, f.pressure_Pa, f.pressure_alt_m, f.temperature_C,
                    f.fields_updated, gps))
        if k % 25 == 0:
            plant.set_command(rng.uniform(0.3, 0.7, 4))
        plant.step(4)
    return out


@pytest.mark.parametrize("noise, scale", [(True, 1.0), (True, 3.0), (False, 1.0)])
def test_fast_sensors_give_the_reference_frames(noise, scale):
    frames = 1300  # five noise blocks and more: every refill is crossed
    reference = _flight(SensorSuite, noise, scale, frames)
    fast = _flight(FastSensorSuite, noise, scale, frames)
    assert len({f[7] for f in fast}) > 2  # frames with and without mag and baro updates
    for k, (a, b) in enumerate(zip(reference, fast)):
        assert a == b, f"frame {k}: reference {a} vs compiled {b}"


def test_fast_sensors_follow_configured_rates():
    tables = {"imu": {"rate_Hz": 250.0}, "mag": {"rate_Hz": 50.0}, "baro": {"rate_Hz": 20.0}, "gps": {"rate_Hz": 5.0}}
    reference = _flight(SensorSuite, True, 1.0, 500, tables)
    fast = _flight(FastSensorSuite, True, 1.0, 500, tables)
    assert reference == fast


def test_the_fast_suite_has_one_way_in():
    suite = FastSensorSuite({}, DEFAULT_HOME, np.random.default_rng(0))
    with pytest.raises(TypeError, match="sample_plant"):
        suite.sample(None)


def _stepped_flight(suite_class, frames: int):
    """As _flight, through frame_stepper: the physics and the next frame's sensors in one call per frame."""
    airframe = load_airframe("default")
    plant = Plant(airframe)
    plant.reset(plant.model.initial_state(position_ned=(3.0, -2.0, -30.0), rotor_speeds=np.full(4, 500.0),
                                          attitude=quat_from_euler(0.1, -0.2, 1.0)))
    suite = suite_class(airframe.sensors, DEFAULT_HOME, np.random.default_rng(7))
    step_frame = suite.frame_stepper(plant, 4)
    rng = np.random.default_rng(1)
    wind = np.array([2.0, -1.0, 0.3])
    f = suite.sample_plant(0, plant)
    out = []
    for k in range(frames):
        gps = None if f.gps is None else (f.gps.time_usec, f.gps.lat_deg, f.gps.lon_deg, f.gps.alt_m, f.gps.vel_ned)
        out.append((f.time_us, f.accel, f.gyro, f.mag, f.pressure_Pa, f.pressure_alt_m, f.temperature_C,
                    f.fields_updated, gps))
        if k % 25 == 0:
            plant.set_command(rng.uniform(0.3, 0.7, 4))
        f = step_frame(wind, (k + 1) * 4000)
    return out, plant


def test_one_compiled_call_per_frame_gives_the_reference_frames():
    """FastSensorSuite.frame_stepper (physics and sensors in one compiled call, the GPS schedule inside it) against
    the reference suite's plant.step then sample_plant, over noise refills and GPS samples."""
    reference, ref_plant = _stepped_flight(SensorSuite, 700)
    fast, fast_plant = _stepped_flight(FastSensorSuite, 700)
    assert sum(f[8] is not None for f in fast) >= 25  # GPS samples came through
    for k, (a, b) in enumerate(zip(reference, fast)):
        assert a == b, f"frame {k}: reference {a} vs compiled {b}"
    np.testing.assert_array_equal(fast_plant.x, ref_plant.x)
    assert fast_plant.steps == ref_plant.steps == 700 * 4
