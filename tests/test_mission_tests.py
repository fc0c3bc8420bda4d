"""Mission tests in the style of ArduPilot's autotest, on the `sim` fixture (tools/pytest_plugin.py): each a named
scenario flown by the real plant and autopilot in lockstep, judged on ground truth and on what the autopilot says.

See docs/mission-tests.md. Every wait counts simulated seconds, except the GCS heartbeat timeout, which the autopilot
(like PX4) runs on the wall clock.
"""

import math

import numpy as np
import pytest

from autopilot.modes import Mode
from quadsitl.geodesy import DEFAULT_HOME
from sitl.wind import Gust
from tools import mission_checks as mc
from tools.mission_files import Mission, square_mission
from tools.mission_run import RunOptions, fly
from tools.scenario import Checks, Expectation, MotorFailure, Scenario

pytestmark = pytest.mark.stack


def _max_distance_from_home(sim, since: float = 0.0) -> float:
    s0 = sim.start_position
    return max(math.hypot(s.n - s0.n, s.e - s0.e) for s in sim.truth if s.t >= since)


def test_takeoff_and_land(sim):
    """Arm, take off to 8 m, hold, land: the vehicle climbs to the height and comes back down where it left."""
    assert sim.arm() == 0
    assert sim.takeoff(8.0) == 0
    sim.wait_altitude(8.0, tolerance=0.3, timeout=30)
    sim.sleep(3.0)
    assert abs(sim.height() - 8.0) < 0.3
    assert sim.land() == 0
    sim.wait_landed(timeout=40)
    assert abs(sim.position.d - sim.start_position.d) < 0.05
    assert _max_distance_from_home(sim) < 1.0
    assert not sim.armed


@pytest.mark.sim(seed=4)
def test_square_mission(sim):
    """A 20 m square at 10 m uploaded over the mission protocol: every item reached in order, the track within 3 m
    of the plan, landed at home."""
    mission = square_mission(DEFAULT_HOME, side_m=20.0, alt_m=10.0, speed_m_s=5.0)
    sim.upload_mission(mission)
    assert [i.command for i in sim.download()] == [i.command for i in mission.mission_items()]
    assert sim.arm() == 0
    assert sim.start_mission() == 0
    sim.wait_landed(timeout=90)
    n = len(mission.items)
    assert sim.reached == list(range(n))
    # cross-track from ground truth: the farthest any sample strays from the square's sides
    corners = np.array([(0, 0), (20, 0), (20, 20), (0, 20), (0, 0)], dtype=float)
    track = np.array([(s.n, s.e) for s in sim.truth if sim.start_position.d - s.d > 9.0])
    distance = np.min([np.linalg.norm(track - (a + np.clip((track - a) @ (b - a) / 400.0, 0, 1)[:, None] * (b - a)),
                                      axis=1) for a, b in zip(corners[:-1], corners[1:])], axis=0)
    assert distance.max() < 3.0, f"strayed {distance.max():.2f} m from the square"
    assert _max_distance_from_home(sim, since=sim.truth[-1].t - 1.0) < 1.0


@pytest.mark.sim(gcs_heartbeat=True, params={"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 2.0})
def test_rtl_on_gcs_heartbeat_loss(sim):
    """The ground station goes quiet while the vehicle is 25 m out: after COM_DL_LOSS_T (wall clock) it returns and
    lands at home."""
    sim.arm()
    sim.takeoff(10.0)
    sim.wait_altitude(10.0, tolerance=0.5, timeout=30)
    sim.goto(25.0, 0.0, 10.0)
    sim.wait_position(25.0, 0.0, tolerance=1.0, timeout=30)
    assert sim.failsafes == []  # heartbeats flowing: no failsafe so far
    sim.stop_heartbeats()
    sim.wait_failsafe("gcs", timeout=120)
    sim.wait_mode(Mode.RTL, timeout=5)
    sim.wait_landed(timeout=120)
    assert sim.horizontal_distance(0.0, 0.0) < 1.5
    assert any("GCS connection lost" in t and "returning" in t for t in sim.statustexts)


@pytest.mark.sim(battery_soc=0.5, faults=["battery:25:0:0.38"])
def test_low_battery_return(sim):
    """At t = 25 s the pack loses 38 % of its capacity (≈ 49 % → 11 %: below BAT_LOW_THR, above BAT_CRIT_THR): the
    vehicle announces low battery and returns home (COM_LOW_BAT_ACT = 2)."""
    sim.arm()
    sim.takeoff(10.0)
    sim.wait_altitude(10.0, tolerance=0.5, timeout=30)
    sim.goto(20.0, 0.0, 10.0)
    sim.wait_failsafe("battery_low", timeout=40)
    # not before the fault: the announcement's time on the autopilot's clock (its telemetry, at 20 Hz, before it)
    announced = next(e.t for e in sim.events if e.kind == "failsafe" and e.value == "battery_low")
    assert announced >= 25.0 - 0.06 and sim.sim_time >= 25.0
    sim.wait_mode(Mode.RTL, timeout=5)
    sim.wait_landed(timeout=120)
    assert sim.horizontal_distance(0.0, 0.0) < 1.5
    assert "battery_critical" not in sim.failsafes


def test_geofence_breach(sim):
    """An inclusion circle of 30 m around home; a goto 60 m north breaches it: the vehicle returns (GF_ACTION = 2)
    without getting much beyond the fence."""
    fenced = Mission(home=DEFAULT_HOME)
    fenced.takeoff(10.0)
    fenced.land()
    fenced.add_fence_circle(DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, 30.0)
    sim.upload_mission(fenced)
    sim.arm()
    sim.takeoff(10.0)
    sim.wait_altitude(10.0, tolerance=0.5, timeout=30)
    sim.goto(60.0, 0.0, 10.0)
    sim.wait_failsafe("geofence", timeout=40)
    sim.wait_mode(Mode.RTL, timeout=5)
    sim.wait_landed(timeout=120)
    farthest = _max_distance_from_home(sim)
    assert 30.0 < farthest < 40.0, f"went {farthest:.1f} m from home with a 30 m fence"
    assert sim.horizontal_distance(0.0, 0.0) < 1.5
    # back inside on the way home: said once, in words that announce no second breach
    assert sum("Geofence breached" in t for t in sim.statustexts) == 1, sim.statustexts
    assert "Geofence: back inside" in sim.statustexts


@pytest.mark.sim(seed=2, gusts=[Gust(start_s=20.0, duration_s=4.0, velocity_ned=(0.0, 8.0, 0.0), ramp_s=0.5)])
def test_wind_gust_rejection(sim):
    """Hovering at 10 m, an 8 m/s gust towards the east for 4 s: the vehicle is pushed east (measurably more than it
    wanders in calm air, ~0.1 m) but less than 2 m, and is back within 0.5 m of its spot 5 s after the gust."""
    sim.arm()
    sim.takeoff(10.0)
    sim.wait_altitude(10.0, tolerance=0.3, timeout=30)
    sim.wait_until(lambda: sim.sim_time >= 18.0, 20, "t = 18 s")
    here = sim.position
    sim.wait_until(lambda: sim.sim_time >= 29.0, 15, "5 s after the gust")
    during = [s for s in sim.truth if 19.0 <= s.t <= 29.0]
    push = max(math.hypot(s.n - here.n, s.e - here.e) for s in during)
    east = max(s.e - here.e for s in during)
    assert east > 0.25, f"pushed only {east:.2f} m east"  # the way the gust blows
    assert push < 2.0, f"pushed {push:.2f} m by the gust"
    assert math.hypot(sim.position.n - here.n, sim.position.e - here.e) < 0.5
    assert abs(sim.height() - 10.0) < 0.5


def test_motor_failure_is_a_crash(tmp_path):
    """Motor 1 dies at t = 30 s in the middle of a square: the run must be reported as a crash (ground impact speed
    and attitude recorded), not pass."""
    mission = square_mission(DEFAULT_HOME, side_m=30.0, alt_m=15.0, speed_m_s=5.0)
    crash = Scenario(name="motor-failure", path=None, seed=1, time_limit_s=120.0,
                     faults=(MotorFailure(at_s=30.0, motor=1),), expect=Expectation("crash"))
    report = fly(crash, mission, tmp_path, RunOptions(log=False, plots=False, quiet=True))
    assert report["verdict"] == "pass", report["reasons"]  # a crash was expected and detected
    impact = report["crash"]
    assert impact["crashed"]
    assert impact["impact_speed_m_s"] > mc.CRASH_IMPACT_M_S
    assert impact["impact_s"] > 30.0
    assert len(impact["impact_attitude_deg"]) == 3
    assert report["flight"]["stop_reason"] == "at rest on the ground"  # not the time limit
    by_name = {c["name"]: c for c in report["checks"]}
    assert by_name["crash"]["passed"] is False and "CRASH" in by_name["crash"]["measured"]
    assert by_name["tilt"]["passed"] is False  # it tumbled on the way down
    # the same flight judged as a normal mission test fails, naming the crash
    plain = Scenario(name="motor-failure", path=None, checks=Checks())
    checks = [mc.Check(**{k: c[k] for k in ("name", "passed", "value", "limit", "enabled")}, text=c["measured"])
              for c in report["checks"]]
    passed, reasons = mc.verdict(plain, checks, impact)
    assert not passed and any(r.startswith("crashed") for r in reasons)
