"""The commander's answer for a frame is one typed result: motors off (disarmed), idle (armed on the ground, no mode
asking to fly), or a setpoint to fly."""

import pytest

from autopilot.commander import MOTORS_IDLE, MOTORS_OFF, Commander, Demand, Output
from autopilot.control.cascade import FlightController, TrajectorySetpoint
from autopilot.estimator import TruthEstimator
from autopilot.modes import LandedState, Mode
from autopilot.params import Params

FRAME_US = 4000


@pytest.fixture
def commander():
    params = Params()
    estimator = TruthEstimator()
    est = estimator.estimate
    est.imu_ok = est.attitude_ok = est.baro_ok = est.gps_ok = est.position_ok = True
    est.gps_fix, est.position = 3, [0.0, 0.0, -0.1]  # on the ground, 0.1 m above the origin
    return Commander(params, FlightController(params, 4), estimator)


def test_disarmed_the_motors_are_off(commander):
    assert commander.update(0) is MOTORS_OFF
    assert MOTORS_OFF.output is Output.OFF and MOTORS_OFF.setpoint is None
    assert commander.home == (0.0, 0.0, -0.1)  # a first home once the position is known


def test_armed_on_the_ground_idles_until_a_mode_flies_then_times_out(commander):
    commander.update(0)
    assert commander.arm().ok
    assert commander.update(FRAME_US) is MOTORS_IDLE  # LOITER on the ground: nothing asks to fly
    assert commander.takeoff(5.0).ok and commander.mode == Mode.TAKEOFF
    demand = commander.update(2 * FRAME_US)
    assert demand.output is Output.FLY and isinstance(demand.setpoint, TrajectorySetpoint)
    assert demand.setpoint.position[2] == pytest.approx(-0.1 - 5.0)  # 5 m above home, NED
    assert commander.landed == LandedState.TAKEOFF


def test_idle_on_the_ground_disarms_after_com_disarm_prflt(commander):
    commander.update(0)
    commander.arm()
    limit_us = int(commander.params["COM_DISARM_PRFLT"] * 1e6)
    assert commander.update(limit_us) is MOTORS_IDLE
    assert commander.update(limit_us + FRAME_US) == Demand(Output.OFF)
    assert not commander.armed


def test_rtl_goes_to_the_nearest_of_home_and_the_rally_points(commander):
    from quadsitl.geodesy import DEFAULT_HOME, LocalFrame
    from quadsitl.mission_items import MissionItem, RALLY

    frame = LocalFrame(DEFAULT_HOME)
    commander.est.frame = frame
    commander.update(0)
    assert commander.return_point((50.0, 0.0, -10.0)) == commander.home  # no rally points: home
    lat, lon, _ = frame.to_geodetic((60.0, 5.0, 0.0))
    near = MissionItem(16, x=round(lat * 1e7), y=round(lon * 1e7), z=20.0, mission_type=RALLY)
    lat, lon, _ = frame.to_geodetic((-300.0, 0.0, 0.0))
    far = MissionItem(16, x=round(lat * 1e7), y=round(lon * 1e7), z=20.0, mission_type=RALLY)
    commander.rally_points = [far, near]
    n, e, d = commander.return_point((50.0, 0.0, -10.0))
    assert (n, e) == pytest.approx((60.0, 5.0), abs=0.05) and d == commander.home[2]  # at home's ground height
    assert commander.return_point((-5.0, 0.0, -10.0)) == commander.home  # home is nearer


def test_a_fence_breach_ends_only_well_inside_and_then_for_a_second(commander):
    """A vehicle that holds where its breach began (RTL climbs there first) hovers on the fence line: wobbling across
    it is the same breach. It ends FENCE_CLEAR_M inside for FENCE_CLEAR_US, said once; a later crossing is new."""
    from types import SimpleNamespace

    from autopilot.failsafe import CHECK_PERIOD_US, FENCE_CLEAR_M, FENCE_CLEAR_US, Failsafes

    said = []
    commander.on_event = lambda event: said.append(event.text)
    commander.params.set("GF_MAX_HOR_DIST", 30.0)
    commander.params.set("GF_ACTION", 2)  # return
    failsafes = Failsafes(SimpleNamespace(commander=commander, params=commander.params, gcs=None))
    commander.update(0)
    assert commander.arm().ok
    commander.landed = LandedState.IN_AIR
    t = 0

    def fly(north_m: float, seconds: float) -> None:
        nonlocal t
        commander.est.position = [north_m, 0.0, -10.0]
        for _ in range(int(seconds * 1e6 / CHECK_PERIOD_US)):
            t += CHECK_PERIOD_US
            failsafes.update(t)

    fly(29.0, 1.0)
    assert not failsafes.active
    fly(30.5, 0.1)
    assert commander.mode == Mode.RTL and failsafes.fence_breached
    fly(30.0 - FENCE_CLEAR_M / 2, 3 * FENCE_CLEAR_US / 1e6)  # inside, but on the line
    assert failsafes.fence_breached and not any("back inside" in text for text in said)
    fly(30.05, 0.05)  # a wobble out: no new breach
    fly(30.0 - 2 * FENCE_CLEAR_M, FENCE_CLEAR_US / 1e6 + 0.05)
    assert not failsafes.fence_breached
    assert sum("Geofence breached" in text for text in said) == 1 and said.count("Geofence: back inside") == 1
    fly(31.0, 0.05)
    assert sum("Geofence breached" in text for text in said) == 2  # out again after the end: a new breach
