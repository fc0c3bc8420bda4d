"""Sensors: noise-free readings equal the truth in MAVLink's units; noisy ones have the stated statistics and seeds."""

import math

import numpy as np
import pytest

from quadsitl.geodesy import DEFAULT_HOME, GeoPoint, LocalFrame
from quadsitl.magfield import field_ned_gauss
from quadsitl.rotations import quat_from_euler, quat_to_dcm
from quadsitl import atmosphere
from sitl.sensors import SensorSuite, Truth
from sitl.sensors.suite import ACCEL_BITS, BARO_BITS, GYRO_BITS, MAG_BITS


def _truth(t_us, pos=(0, 0, 0), vel=(0, 0, 0), q=(1, 0, 0, 0), rates=(0, 0, 0), f=(0, 0, -9.80665)):
    return Truth(t_us, np.array(pos, float), np.array(vel, float), np.array(q, float), np.array(rates, float),
                 np.array(f, float))


def test_noise_free_readings_are_the_truth():
    s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(0), noise=False)
    q = quat_from_euler(0.0, 0.0, math.pi / 2)  # facing east
    frame = s.sample(_truth(0, pos=(10.0, -5.0, -20.0), q=q, rates=(0.1, 0.2, 0.3), f=(0.5, 0.0, -9.8)))
    np.testing.assert_allclose(frame.accel, [0.5, 0.0, -9.8])
    np.testing.assert_allclose(frame.gyro, [0.1, 0.2, 0.3])
    field = field_ned_gauss(DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_m)
    np.testing.assert_allclose(frame.mag, [field[1], -field[0], field[2]], atol=1e-12)  # east along body x
    assert math.isclose(frame.pressure_Pa, atmosphere.pressure_Pa(DEFAULT_HOME.alt_m + 20.0))
    assert math.isclose(frame.pressure_alt_m, DEFAULT_HOME.alt_m + 20.0, abs_tol=1e-6)
    assert frame.fields_updated == ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS


def test_rates_follow_the_configuration_and_gps_latency():
    s = SensorSuite({"gps": {"latency_s": 0.1, "rate_Hz": 5.0}}, DEFAULT_HOME, np.random.default_rng(0), noise=False)
    baro = mag = 0
    gps_times = []
    for k in range(250):  # one second at 250 Hz
        t = k * 4000
        frame = s.sample(_truth(t, pos=(100.0, 0.0, 0.0)))
        baro += (frame.fields_updated & BARO_BITS) == BARO_BITS
        mag += (frame.fields_updated & MAG_BITS) == MAG_BITS
        if frame.gps:
            gps_times.append((t, frame.gps.time_usec))
            assert frame.gps.fix_type == 3
            assert math.isclose(frame.gps.lat_deg - DEFAULT_HOME.lat_deg, 100.0 / 111_200, rel_tol=0.01)
    assert baro == 50 and mag == 100
    assert [g for _, g in gps_times] == [0, 200000, 400000, 600000, 800000]
    assert all(sent - measured == 100_000 for sent, measured in gps_times)


def test_noise_has_the_stated_density_and_one_seed_fixes_everything():
    def run(seed):
        s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(seed))
        return np.array([np.r_[f.accel, f.gyro] for f in (s.sample(_truth(k * 4000)) for k in range(5000))])

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(7))
    expected = s.imu_config.accel_noise_density * math.sqrt(250.0)
    detrended = np.diff(a[:, 0]) / math.sqrt(2)  # differences remove the slowly drifting bias
    assert math.isclose(detrended.std(), expected, rel_tol=0.1)
    assert math.isclose(np.diff(a[:, 3]).std() / math.sqrt(2), s.imu_config.gyro_noise_density * math.sqrt(250),
                        rel_tol=0.1)


def test_bias_walk_and_mag_baro_noise_have_the_stated_densities():
    s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(3))
    biases, mag, baro = [], [], []
    for k in range(20_000):  # 80 s
        frame = s.sample(_truth(k * 4000))
        biases.append([*s.accel_bias, *s.gyro_bias])
        if frame.fields_updated & MAG_BITS == MAG_BITS:
            mag.append(frame.mag)
        if frame.fields_updated & BARO_BITS == BARO_BITS:
            baro.append(frame.pressure_Pa)
    steps = np.diff(np.array(biases), axis=0)  # bias walk: N(0, rw²·Δt) per 4 ms step
    c = s.imu_config
    assert math.isclose(steps[:, :3].std(), c.accel_random_walk * math.sqrt(0.004), rel_tol=0.05)
    assert math.isclose(steps[:, 3:].std(), c.gyro_random_walk * math.sqrt(0.004), rel_tol=0.05)
    white = np.diff(np.array(mag), axis=0).std() / math.sqrt(2)
    assert math.isclose(white, s.mag_config.noise_density * math.sqrt(s.mag_config.rate_Hz), rel_tol=0.05)
    white = np.diff(np.array(baro)).std() / math.sqrt(2)
    b = s.baro_config
    assert math.isclose(white, b.pressure_noise_density * math.sqrt(b.rate_Hz), rel_tol=0.05)


def test_geodesy_round_trip_and_scale():
    frame = LocalFrame(GeoPoint(-33.87, 151.2, 20.0))
    for ned in ([0, 0, 0], [1000.0, -2000.0, -50.0], [-15_000.0, 30_000.0, 100.0]):
        np.testing.assert_allclose(frame.to_ned(*frame.to_geodetic(np.array(ned))), ned, atol=1e-4)
    lat, lon, alt = frame.to_geodetic(np.array([0.0, 0.0, -10.0]))
    assert math.isclose(alt, 30.0, abs_tol=1e-6)


@pytest.mark.parametrize("text,problem", [("1,2", "expected LAT,LON,ALT"), ("91,0,0", "latitude"),
                                          ("a,b,c", "must be numbers"), ("0,200,0", "longitude")])
def test_home_parse_errors(text, problem):
    from quadsitl.errors import UserError

    with pytest.raises(UserError, match=problem):
        GeoPoint.parse(text)


def _tumbling_plant():
    from sitl.airframe import load_airframe
    from sitl.environment import Environment
    from sitl.vehicle import Plant

    plant = Plant(load_airframe("default"), Environment(ground=False))
    plant.reset(plant.model.initial_state(position_ned=(3.0, -2.0, -30.0), rotor_speeds=np.full(4, 500.0),
                                          attitude=quat_from_euler(0.1, -0.2, 1.0), body_rates=(0.3, -0.2, 0.5)))
    plant.set_command(np.array([0.5, 0.4, 0.45, 0.42]))
    return plant


def test_the_plants_frame_reads_its_truth_without_noise():
    """Through the plant process's one compiled call (physics steps, then the sensors of the new state)."""
    plant = _tumbling_plant()
    s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(0), noise=False)
    step_frame = s.frame_stepper(plant, 4)
    field = np.array(field_ned_gauss(DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_m))
    for k in range(1, 60):
        frame = step_frame(np.array([2.0, -1.0, 0.3]), k * 4000)
        assert frame.time_us == k * 4000 and plant.steps == 4 * k
        np.testing.assert_allclose(frame.accel, plant.specific_force_body, rtol=0, atol=1e-12)
        np.testing.assert_allclose(frame.gyro, plant.body_rates, rtol=0, atol=1e-12)
        if frame.fields_updated & MAG_BITS:
            np.testing.assert_allclose(frame.mag, quat_to_dcm(plant.attitude).T @ field, atol=1e-12)
        if frame.fields_updated & BARO_BITS:
            alt = DEFAULT_HOME.alt_m - plant.position_ned[2]
            assert math.isclose(frame.pressure_Pa, atmosphere.pressure_Pa(alt), rel_tol=1e-12)
            assert math.isclose(frame.pressure_alt_m, alt, abs_tol=1e-6)
    assert np.linalg.norm(plant.body_rates) > 0.1 and abs(plant.specific_force_body[2]) > 1.0  # it really moved


def test_the_plants_frame_has_the_stated_noise():
    plant = _tumbling_plant()
    plant.set_command(np.full(4, 0.46))
    s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(5))
    step_frame = s.frame_stepper(plant, 4)
    errors = []
    for k in range(1, 3000):  # twelve noise blocks: the refills are crossed
        frame = step_frame(np.zeros(3), k * 4000)
        errors.append(np.r_[frame.accel, frame.gyro] - np.r_[plant.specific_force_body, plant.body_rates])
    white = np.diff(np.array(errors), axis=0).std(axis=0) / math.sqrt(2)
    c = s.imu_config
    np.testing.assert_allclose(white[:3], c.accel_noise_density * math.sqrt(c.rate_Hz), rtol=0.1)
    np.testing.assert_allclose(white[3:], c.gyro_noise_density * math.sqrt(c.rate_Hz), rtol=0.1)


def test_a_copy_of_the_plant_and_its_sensors_flies_on_its_own():
    """sitl.hil's prepare() compiles on a deep copy: the copy's views are into its own buffers, the original is
    untouched."""
    import copy

    plant = _tumbling_plant()
    s = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(0), noise=False)
    x0 = plant.x.copy()
    plant2, s2 = copy.deepcopy((plant, s))
    frame = s2.frame_stepper(plant2, 4)(np.zeros(3), 4000)
    assert plant.steps == 0 and plant2.steps == 4
    np.testing.assert_array_equal(plant.x, x0)
    assert not np.array_equal(plant2.x, x0)
    np.testing.assert_allclose(frame.gyro, plant2.body_rates, atol=1e-12)
    np.testing.assert_allclose(frame.accel, plant2.specific_force_body, atol=1e-12)
    assert s2.field_ned == s.field_ned
