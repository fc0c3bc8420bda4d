"""The earth's field (quadsitl/magfield.py, the World Magnetic Model through pygeomag) against NOAA's published test
values, and the simulation date reaching the plant's magnetometer."""

import datetime as dt
import math
import subprocess
import sys

import numpy as np
import pytest

from quadsitl import magfield
from quadsitl.geodesy import GeoPoint
from sitl.sensors.suite import SensorSuite

# NOAA/BGS, WMM2025 test values (WMM2025_TEST_VALUES.txt, released with the model in December 2024): decimal year,
# height above the ellipsoid (km), geodetic latitude and longitude (deg), declination (deg), X, Y, Z, F (nT).
# The rows whose decimal year is a whole day (the plant's --date is a day).
WMM2025 = [
    (2025.0, 28, 89, -121, -99.77, -255.388723, -1482.460628, 56194.288771, 56214.419888),
    (2025.0, 65, 43, 93, 0.50, 24299.852822, 210.517066, 50037.923998, 55626.621348),
    (2025.0, 51, -33, 109, -5.49, 21737.778822, -2090.274098, -52710.003920, 57054.752538),
    (2025.0, 3, -50, -103, 27.96, 19526.532799, 10362.990980, -31437.562789, 38431.724126),
    (2025.0, 18, 0, 21, 1.29, 29274.811882, 659.800118, -14316.722540, 32594.761714),
    (2026.0, 46, -24, -122, 14.01, 25846.118652, 6448.863284, -18080.399376, 32194.883578),
    (2026.0, 83, 86, -46, -30.61, 2582.099403, -1527.839829, 54279.308437, 54362.163830),
    (2026.0, 34, -19, 43, -14.98, 19525.694050, -5224.017527, -26182.862330, 33076.961273),
    (2027.0, 67, 72, -115, 13.73, 4883.287833, 1192.857435, 55689.615237, 55916.032175),
    (2027.0, 54, 54, 178, 0.63, 20615.871559, 225.041793, 45149.631876, 49634.202547),
    (2028.0, 71, 5, -13, -6.47, 28142.647915, -3192.970202, -9017.928693, 29724.177504),
    (2028.0, 75, 79, 125, -18.59, 2447.595900, -823.235047, 57308.751756, 57366.902212),
    (2028.5, 11, 34, 0, 1.57, 29078.234597, 798.434048, 30945.577813, 42471.284539),
    (2028.5, 65, 48, 148, -9.55, 23365.167010, -3931.047029, 44177.553125, 50130.233993),
    (2029.0, 57, 34, -13, -1.89, 28241.863242, -933.225495, 28997.458189, 40488.595068),
    (2029.0, 19, 46, -22, -5.65, 22522.142232, -2227.393290, 40651.688191, 46527.066578),
]
# NOAA, WMM2020 report's test values (WMM2020testvalues.pdf), epoch 2020.0: the model before, for dates in 2020-2024
WMM2020 = [
    (2020.0, 0, 80, 0, -1.28, 6570.4, -146.3, 54606.0, 55000.1),
    (2020.0, 0, 0, 120, 0.16, 39624.3, 109.9, -10932.5, 41104.9),
    (2020.0, 0, -80, -120, 69.36, 5940.6, 15772.1, -52480.8, 55120.6),
    (2020.0, 100, 80, 0, -1.70, 6261.8, -185.5, 52429.1, 52802.0),
    (2020.0, 100, 0, 120, 0.16, 37636.7, 104.9, -10474.8, 39067.3),
    (2020.0, 100, -80, -120, 68.78, 5744.9, 14799.5, -49969.4, 52430.6),
]


def _day(year: float) -> dt.date:
    whole = int(year)
    days = (dt.date(whole + 1, 1, 1) - dt.date(whole, 1, 1)).days
    day = dt.date(whole, 1, 1) + dt.timedelta(days=round((year - whole) * days))
    assert magfield.decimal_year(day) == pytest.approx(year, abs=1e-12)
    return day


@pytest.mark.parametrize("row", WMM2025 + WMM2020, ids=lambda r: f"{r[0]}_{r[2]}_{r[3]}_{r[1]}km")
def test_field_and_declination_match_noaa_test_values(row):
    year, alt_km, lat, lon, declination_deg, *xyz, total = row
    day = _day(year)
    b_nT = magfield.field_ned_gauss(lat, lon, alt_km * 1000.0, day) * 1e5
    assert math.degrees(magfield.declination_rad(lat, lon, alt_km * 1000.0, day)) == pytest.approx(
        declination_deg, abs=0.01)  # the tables give two decimals
    assert b_nT == pytest.approx(np.array(xyz), abs=1.0)  # nT (the WMM2020 table gives tenths)
    assert np.linalg.norm(b_nT) == pytest.approx(total, rel=1e-4)


def test_the_field_changes_with_the_date_as_the_model_says():
    # Anchorage's declination drifts west by about 0.25°/year (WMM2025's dD/dt there): a fixed epoch is off by degrees
    then, now = (math.degrees(magfield.declination_rad(61.2181, -149.9003, 0.0, dt.date(y, 1, 1)))
                 for y in (2015, 2027))
    assert -0.5 < (now - then) / 12 < -0.1
    assert magfield.field_ned_gauss(47.3769, 8.5417, 400.0) == pytest.approx(
        magfield.field_ned_gauss(47.3769, 8.5417, 400.0, magfield.today_utc()))  # the default: today, UTC


@pytest.mark.parametrize("day", [dt.date(2009, 12, 31), dt.date(2030, 1, 1)])
def test_a_date_outside_the_models_is_refused(day):
    with pytest.raises(ValueError, match="outside the World Magnetic Model's span"):
        magfield.field_ned_gauss(47.0, 8.0, 0.0, day)


def test_the_autopilots_date_is_never_outside_the_models():
    assert magfield.within_span(dt.date(2041, 5, 1)) == magfield.LAST_DAY
    assert magfield.within_span(dt.date(2026, 5, 1)) == dt.date(2026, 5, 1)


def test_the_plants_magnetometer_sees_the_field_of_the_simulation_date():
    home = GeoPoint(61.2181, -149.9003, 40.0)
    for day in (dt.date(2012, 6, 1), dt.date(2027, 3, 1)):
        suite = SensorSuite({}, home, np.random.default_rng(0), noise=False, date=day)
        assert suite.field_ned == pytest.approx(tuple(magfield.field_ned_gauss(61.2181, -149.9003, 40.0, day)))


@pytest.mark.parametrize("text, expected", [("2031-01-01", "outside the World Magnetic Model's span"),
                                            ("2026-13-01", "expected a date YYYY-MM-DD")])
def test_plant_date_option_refuses_bad_dates_in_one_line(text, expected):
    done = subprocess.run([sys.executable, "-m", "tools", "plant", "--date", text, "--duration", "1"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and expected in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) <= 2  # argparse: the usage line and the error line


def _heading_on_the_ground(home: GeoPoint, yaw: float, plant_date=None, noise: bool = True):
    """(estimator, last GPS fix) after 10 s on the ground facing `yaw`: alignment, baro zeroing, the GPS origin."""
    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.estimator.complementary import ComplementaryEstimator
    from autopilot.params import Params
    from quadsitl.rotations import quat_from_euler
    from sitl.airframe import load_airframe
    from sitl.hil import HilServer
    from sitl.vehicle import Plant

    airframe = load_airframe("default")
    plant = Plant(airframe)
    plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, 0.0), attitude=quat_from_euler(0.0, 0.0, yaw)))
    suite = SensorSuite(airframe.sensors, home, np.random.default_rng(3), noise=noise, date=plant_date)
    estimator = ComplementaryEstimator(Params({}))
    last_us, fix = 0, None
    for k in range(2500):
        frame = suite.sample_plant(k * 4000, plant)
        if frame.gps is not None:
            fix = HilServer.gps_message(frame.gps)
            estimator.on_gps(fix, last_us)
        estimator.on_sensor(mavlink.MAVLink_hil_sensor_message(*HilServer.sensor_values(frame)))
        last_us = k * 4000
        plant.step(4)
    assert estimator.estimate.position_ok
    return estimator, fix


def test_the_autopilots_heading_has_no_bias_where_the_declination_is_large():
    """At Anchorage (declination ≈ 14° E) the plant's magnetometer and the autopilot's declination come from the same
    model for the same (default) date: the estimated heading is the true one."""
    from quadsitl.rotations import quat_to_euler

    home, yaw = GeoPoint(61.2181, -149.9003, 40.0), 0.7
    estimator, fix = _heading_on_the_ground(home, yaw, noise=False)
    lat, lon, alt = fix.lat * 1e-7, fix.lon * 1e-7, fix.alt * 1e-3
    assert estimator.declination == pytest.approx(magfield.declination_rad(lat, lon, alt, magfield.today_utc()),
                                                  abs=1e-5)
    assert math.degrees(estimator.declination) > 10
    heading_error = math.degrees(quat_to_euler(np.array(estimator.estimate.q))[2] - yaw)
    print(f"heading error {heading_error:.3f}°")
    assert abs(heading_error) < 0.1, heading_error


def test_a_plant_dated_years_away_shows_the_secular_change_as_a_heading_bias():
    from quadsitl.rotations import quat_to_euler

    home, yaw, then = GeoPoint(61.2181, -149.9003, 40.0), 0.7, dt.date(2012, 1, 1)
    estimator, _ = _heading_on_the_ground(home, yaw, plant_date=then, noise=False)
    heading_error = quat_to_euler(np.array(estimator.estimate.q))[2] - yaw
    drift = (magfield.declination_rad(home.lat_deg, home.lon_deg, home.alt_m, then)
             - magfield.declination_rad(home.lat_deg, home.lon_deg, home.alt_m, magfield.today_utc()))
    assert math.degrees(drift) > 2  # Anchorage: ~0.3° a year westward
    assert heading_error == pytest.approx(-drift, abs=math.radians(0.1))
