"""The compiled estimator (autopilot/estimator/fast.py) gives the readable one's estimate, to the last bit."""

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.estimator.complementary import ComplementaryEstimator
from autopilot.estimator.fast import FastComplementaryEstimator
from autopilot.params import Params
from quadsitl.geodesy import DEFAULT_HOME
from quadsitl.rotations import quat_from_euler
from sitl.airframe import load_airframe
from sitl.hil import HilServer
from sitl.sensors import SensorSuite
from sitl.vehicle import Plant

FIELDS = ("position", "velocity", "acceleration", "q", "rates", "specific_force", "imu_ok", "attitude_ok", "baro_ok",
          "mag_ok", "gps_ok", "position_ok")


def _messages(frames: int):
    """HIL_SENSOR and HIL_GPS of a noisy plant thrown about by changing commands, as the plant sends them."""
    airframe = load_airframe("default")
    plant = Plant(airframe)
    plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -40.0), rotor_speeds=np.full(4, 508.0),
                                          attitude=quat_from_euler(0.05, -0.1, 0.7)))
    suite = SensorSuite(airframe.sensors, DEFAULT_HOME, np.random.default_rng(3))
    rng = np.random.default_rng(2)
    out = []
    for k in range(frames):
        f = suite.sample_plant(k * 4000, plant)
        if f.gps is not None:
            out.append(HilServer.gps_message(f.gps))
        out.append(mavlink.MAVLink_hil_sensor_message(*HilServer.sensor_values(f)))
        if k % 50 == 0:
            plant.set_command(rng.uniform(0.42, 0.5, 4))
        plant.step(4)
    return out


def test_the_fast_estimator_gives_the_reference_estimate_every_frame():
    estimators = [ComplementaryEstimator(Params({})), FastComplementaryEstimator(Params({}))]
    last_us = 0
    compared = 0
    for k, msg in enumerate(_messages(3000)):  # 12 s: alignment, baro zeroing, the GPS origin, tilt from GPS
        for est in estimators:
            if msg.get_type() == "HIL_GPS":
                est.on_gps(msg, last_us)
            else:
                est.on_sensor(msg)
        if msg.get_type() == "HIL_SENSOR":
            last_us = msg.time_usec
            reference, fast = (e.estimate for e in estimators)
            assert [getattr(fast, f) for f in FIELDS] == [getattr(reference, f) for f in FIELDS], msg.time_usec
            compared += 1
        if k == 1500:  # a parameter change reaches the compiled state too
            for est in estimators:
                est.params.set("EST_Z_TAU", 1.5)
                est.params.set("EST_ATT_KP", 0.4)
    reference, fast = estimators
    assert compared == 3000 and fast.estimate.position_ok and fast.tilt_error is not None
    assert fast.bias == reference.bias and fast.force_integral == reference.force_integral
