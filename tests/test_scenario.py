"""Scenario files: defaults when keys are left out, every override read into the dataclasses, every defect refused in
one line naming file, key and problem."""

import re
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from quadsitl.errors import UserError
from quadsitl.geodesy import GeoPoint
from sitl.wind import Gust
from tools.scenario import (CHECK_NAMES, FAILSAFES, BatterySag, Checks, Expectation, GcsLinkLoss, GpsLoss, MotorFailure,
                            Sensors, Wind, default_scenario, load_scenario)

EXAMPLES = Path(__file__).parent.parent / "examples"
SQUARE_PLAN = EXAMPLES / "square.plan"


@pytest.fixture
def folder(tmp_path):
    """A scenario folder with a mission in it."""
    shutil.copy(SQUARE_PLAN, tmp_path / "square.plan")
    return tmp_path


def scenario_file(folder: Path, text: str, name: str = "test.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_defaults_when_keys_are_left_out(folder, monkeypatch):
    path = scenario_file(folder, '[scenario]\nmission = "square.plan"\n')
    monkeypatch.chdir(folder.parent)  # the mission is found next to the scenario, not in the working directory
    s = load_scenario(path)
    assert s.mission_path == (folder / "square.plan").resolve() and s.mission_path.is_file()
    assert (s.name, s.description, s.airframe, s.seed, s.time_limit_s, s.home) == ("test", "", "default", 0, 600.0,
                                                                                     None)
    assert s.sensors == Sensors(1.0) and s.sensors.noise
    assert s.wind == Wind((0.0, 0.0, 0.0), 0.0, ())
    assert s.initial_soc is None and s.faults == () and s.params == ()
    assert s.expect == Expectation("pass", None, ())
    assert s.checks == Checks() and s.checks.enabled() == ("waypoints", "cross_track", "altitude", "landing",
                                                           "battery", "failsafe", "tilt")
    d = Checks()
    assert (d.max_cross_track_m, d.max_altitude_error_m, d.landing_distance_m, d.min_battery_remaining,
            d.max_tilt_deg, d.max_total_time_s) == (5.0, 3.0, 3.0, 0.15, 40.0, None)
    assert s.path == path and s.text == path.read_text()

    empty = load_scenario(scenario_file(folder, "", "empty.toml"))
    assert empty.mission_path is None and empty.name == "empty" and empty.checks == Checks()
    d = default_scenario("flights/square.plan")
    assert d.name == "square" and d.mission_path == Path("flights/square.plan") and d.path is None
    assert d.checks == Checks() and d.expect.outcome == "pass"


def test_every_override_is_read(folder):
    (folder / "frames").mkdir()
    shutil.copy(Path(__file__).parent.parent / "sitl" / "airframes" / "idrissi2020.toml", folder / "frames" / "x.toml")
    s = load_scenario(scenario_file(folder, """
[scenario]
name = "windy"
description = "gusts and faults"
mission = "square.plan"
airframe = "frames/x.toml"
seed = 42
time_limit_s = 200.0
home = [47.4, 8.55, 500.0]

[sensors]
noise_scale = 0.5

[wind]
mean_ned_m_s = [1.0, -2.0, 0.0]
turbulence_w20_m_s = 7.5
[[wind.gusts]]
start_s = 30.0
duration_s = 4.0
velocity_ned_m_s = [0.0, 5.0, -1.0]
[[wind.gusts]]
start_s = 60.0
duration_s = 10.0
velocity_ned_m_s = [3.0, 0.0, 0.0]
ramp_s = 2.0

[battery]
initial_soc = 0.35

[[faults]]
kind = "motor_failure"
at_s = 50.0
motor = 3
efficiency = 0.25
[[faults]]
kind = "gps_loss"
at_s = 20
duration_s = 8
[[faults]]
kind = "battery_sag"
at_s = 40.0
extra_resistance_ohm = 0.05
[[faults]]
kind = "gcs_link_loss"
at_s = 10.0
duration_s = 15.0

[params]
NAV_DLL_ACT = 2
MPC_XY_CRUISE = 7.5

[expect]
outcome = "fail"
failed_checks = ["battery", "landing"]

[checks]
waypoints = false
max_cross_track_m = 2.5
max_altitude_error_m = false
landing_distance_m = 1
min_battery_remaining = 0.3
failsafe = false
max_tilt_deg = 25.0
max_total_time_s = 180.0
"""))
    assert (s.name, s.description, s.seed, s.time_limit_s) == ("windy", "gusts and faults", 42, 200.0)
    assert s.airframe == str(folder / "frames" / "x.toml") and s.home == GeoPoint(47.4, 8.55, 500.0)
    assert s.sensors == Sensors(0.5)
    assert s.wind == Wind((1.0, -2.0, 0.0), 7.5, (Gust(30.0, 4.0, (0.0, 5.0, -1.0), 0.5),
                                                  Gust(60.0, 10.0, (3.0, 0.0, 0.0), 2.0)))
    assert s.initial_soc == 0.35
    assert s.faults == (MotorFailure(50.0, 3, 0.25), GpsLoss(20.0, 8.0), BatterySag(40.0, 0.05, 0.0),
                        GcsLinkLoss(10.0, 15.0))
    assert s.faults[0].rotor_index == 2
    assert s.param_values == {"NAV_DLL_ACT": 2.0, "MPC_XY_CRUISE": 7.5}
    assert s.expect == Expectation("fail", None, ("battery", "landing"))
    assert s.checks == Checks(False, 2.5, None, 1.0, 0.3, False, 25.0, 180.0)
    assert s.checks.enabled() == ("cross_track", "landing", "battery", "tilt", "time")


def test_noise_switch_and_expected_failsafe(folder):
    s = load_scenario(scenario_file(folder, '[sensors]\nnoise = false\n[expect]\noutcome = "failsafe"\n'
                                            'failsafe = "gcs"\n'))
    assert s.sensors == Sensors(0.0) and not s.sensors.noise
    assert s.expect == Expectation("failsafe", "gcs", ())
    crash = load_scenario(scenario_file(folder, '[expect]\noutcome = "crash"\n'))
    assert crash.expect.outcome == "crash"


def test_shipped_example_scenarios_load():
    square = load_scenario(EXAMPLES / "square.toml")
    assert square.mission_path == SQUARE_PLAN.resolve() and square.seed == 1 and square.initial_soc == 0.9
    assert square.wind.gusts == (Gust(45.0, 4.0, (0.0, 4.0, 0.0), 1.0),)
    assert square.checks.max_total_time_s == 240.0 and square.checks.max_cross_track_m == 4.0
    assert square.expect.outcome == "pass"
    gcs = load_scenario(EXAMPLES / "square_gcs_loss.toml")
    assert gcs.faults == (GcsLinkLoss(40.0, 20.0),) and gcs.param_values["NAV_DLL_ACT"] == 2
    assert gcs.expect == Expectation("failsafe", "gcs") and "waypoints" not in gcs.checks.enabled()
    nofly = load_scenario(EXAMPLES / "square_nofly.toml")
    assert nofly.mission_path.name == "square_nofly.plan" and nofly.expect.failsafe == "geofence"


ERRORS = [
    ("[scenery]\n", "scenery", "unknown key (known: battery, checks, expect, faults, params, scenario, sensors, wind)"),
    ("[scenario]\nmision = 'square.plan'\n", "scenario.mision", "unknown key"),
    ("[scenario]\nmission = 'nowhere.plan'\n", "scenario.mission", "file 'nowhere.plan' not found"),
    ("[scenario]\nmission = 3\n", "scenario.mission", "expected a path"),
    ("[scenario]\nairframe = 'nope'\n", "scenario.airframe", "unknown airframe 'nope' (shipped: default"),
    ("[scenario]\nairframe = 'missing.toml'\n", "scenario.airframe", "not found"),
    ("[scenario]\nseed = -1\n", "scenario.seed", "must be ≥ 0, got -1"),
    ("[scenario]\nseed = 1.5\n", "scenario.seed", "expected an integer"),
    ("[scenario]\ntime_limit_s = 0\n", "scenario.time_limit_s", "must be > 0"),
    ("[scenario]\nhome = [95.0, 8.5, 400.0]\n", "scenario.home", "latitude 95 outside [-90, 90]"),
    ("[scenario]\nhome = [47.0, 8.5]\n", "scenario.home", "expected a list of 3 numbers"),
    ("[sensors]\nnoise = true\nnoise_scale = 2.0\n", "sensors.noise_scale", "either noise (true/false) or noise_scale"),
    ("[sensors]\nnoise_scale = -1\n", "sensors.noise_scale", "must be ≥ 0"),
    ("[sensors]\nnoise = 'yes'\n", "sensors.noise", "expected true or false"),
    ("[wind]\nmean_ned_m_s = 'north'\n", "wind.mean_ned_m_s", "expected a list of 3 numbers"),
    ("[wind]\nmean_ned_m_s = [60.0, 0.0, 0.0]\n", "wind.mean_ned_m_s", "wind of 60.0 m/s is beyond 50 m/s"),
    ("[wind]\nturbulence_w20_m_s = -2\n", "wind.turbulence_w20_m_s", "must be ≥ 0"),
    ("[[wind.gusts]]\nstart_s = 3\nvelocity_ned_m_s = [1, 0, 0]\n", "wind.gusts[0].duration_s", "missing"),
    ("[[wind.gusts]]\nstart_s = 3\nduration_s = 4\nvelocity_ned_m_s = [1, 0, 0]\nramp_s = 3\n", "wind.gusts[0].ramp_s",
     "ramps of 3 s up and down do not fit a gust of duration_s = 4"),
    ("[battery]\ninitial_soc = 1.5\n", "battery.initial_soc", "must be ≤ 1, got 1.5"),
    ("[scenario]\nairframe = 'hossain2010'\n[battery]\ninitial_soc = 0.5\n", "battery.initial_soc",
     "airframe 'hossain2010' has no battery model"),
    ("[[faults]]\nkind = 'lightning'\nat_s = 3\n", "faults[0].kind", "expected one of motor_failure, gps_loss"),
    ("[[faults]]\nat_s = 3\n", "faults[0].kind", "missing"),
    ("[scenario]\ntime_limit_s = 100\n[[faults]]\nkind = 'gps_loss'\nat_s = 150\nduration_s = 5\n", "faults[0].at_s",
     "150 s is not before scenario.time_limit_s = 100 s: it would never happen"),
    ("[[faults]]\nkind = 'motor_failure'\nat_s = 10\nmotor = 5\n", "faults[0].motor", "must be ≤ 4, got 5"),
    ("[[faults]]\nkind = 'motor_failure'\nat_s = 10\nmotor = 0\n", "faults[0].motor", "must be ≥ 1, got 0"),
    ("[[faults]]\nkind = 'motor_failure'\nat_s = 10\nmotor = 1\nefficiency = 1.0\n", "faults[0].efficiency",
     "1 is a healthy motor"),
    ("[[faults]]\nkind = 'motor_failure'\nat_s = 10\nmotor = 1\nduration_s = 3\n", "faults[0].duration_s",
     "unknown key"),
    ("[[faults]]\nkind = 'gps_loss'\nat_s = 10\n", "faults[0].duration_s", "missing"),
    ("[[faults]]\nkind = 'gcs_link_loss'\nat_s = 10\nduration_s = 0\n", "faults[0].duration_s", "must be > 0"),
    ("[[faults]]\nkind = 'battery_sag'\nat_s = 10\n", "faults[0].extra_resistance_ohm",
     "battery_sag needs extra_resistance_ohm > 0 or capacity_loss > 0"),
    ("[[faults]]\nkind = 'battery_sag'\nat_s = 10\ncapacity_loss = 1.0\n", "faults[0].capacity_loss",
     "1 would leave no capacity"),
    ("[scenario]\nairframe = 'hossain2010'\n[[faults]]\nkind = 'battery_sag'\nat_s = 10\ncapacity_loss = 0.5\n",
     "faults[0].kind", "airframe 'hossain2010' has no battery model"),
    ("[faults]\nkind = 'gps_loss'\n", "faults", "expected an array of tables ([[...]])"),
    ("[params]\nNAV_NOPE = 1\n", "params.NAV_NOPE", "unknown parameter 'NAV_NOPE'"),
    ("[params]\nNAV_DLL_ACT = 7\n", "params.NAV_DLL_ACT", "7 outside 0..3"),
    ("[params]\nNAV_DLL_ACT = 1.5\n", "params.NAV_DLL_ACT", "1.5 is not an integer"),
    ("[params]\nMPC_XY_CRUISE = 'fast'\n", "params.MPC_XY_CRUISE", "expected a number"),
    ("[expect]\noutcome = 'maybe'\n", "expect.outcome", "expected one of pass, failsafe, fail, crash"),
    ("[expect]\noutcome = 'failsafe'\n", "expect.failsafe",
     "missing: outcome = \"failsafe\" needs the failsafe's name"),
    ("[expect]\noutcome = 'failsafe'\nfailsafe = 'tornado'\n", "expect.failsafe", "expected one of gcs, battery_low, battery_critical, geofence"),
    ("[expect]\nfailsafe = 'geofence'\n", "expect.failsafe", "only goes with outcome = \"failsafe\""),
    ("[expect]\noutcome = 'failsafe'\nfailsafe = 'geofence'\n[checks]\nfailsafe = false\n", "expect.outcome",
     "judged by the failsafe check, which [checks] turns off"),
    ("[expect]\noutcome = 'fail'\n", "expect.failed_checks", "missing: outcome = \"fail\" needs the checks"),
    ("[expect]\noutcome = 'fail'\nfailed_checks = ['speed']\n", "expect.failed_checks", "'speed' is not one of"),
    ("[expect]\noutcome = 'fail'\nfailed_checks = ['tilt']\n[checks]\nmax_tilt_deg = false\n", "expect.failed_checks",
     "'tilt' is turned off in [checks], so it cannot fail"),
    ("[expect]\nfailed_checks = ['tilt']\n", "expect.failed_checks", "only goes with outcome = \"fail\""),
    ("[checks]\nmax_cross_track_m = true\n", "checks.max_cross_track_m", "expected a number or false, got true"),
    ("[checks]\nmax_cross_track_m = -1\n", "checks.max_cross_track_m", "must be > 0"),
    ("[checks]\nmin_battery_remaining = 15\n", "checks.min_battery_remaining", "must be ≤ 1, got 15"),
    ("[checks]\nwaypoints = 1\n", "checks.waypoints", "expected true or false"),
    ("[checks]\nmax_total_time_s = 900\n", "checks.max_total_time_s",
     "900 s is beyond scenario.time_limit_s = 600 s: the run stops first"),
    ("[checks]\nmax_speed = 3\n", "checks.max_speed", "unknown key"),
]


@pytest.mark.parametrize("text,key,problem", ERRORS, ids=[f"{k}: {p}" for _, k, p in ERRORS])
def test_bad_scenario_refused_naming_file_key_problem(folder, text, key, problem):
    path = scenario_file(folder, text, "bad.toml")
    with pytest.raises(UserError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {key}: "), message
    assert problem in message, message


def test_not_toml_and_missing_file(folder):
    path = scenario_file(folder, "[scenario\nseed = 1\n", "broken.toml")
    with pytest.raises(UserError, match=re.escape(str(path)) + ": not valid TOML"):
        load_scenario(path)
    with pytest.raises(UserError, match=re.escape(str(folder / "none.toml")) + ": file not found"):
        load_scenario(folder / "none.toml")


def test_a_scenario_expects_each_failsafe_by_the_name_the_autopilot_reports(folder):
    """Each failsafe's start, as the autopilot announces it, gives the name a scenario expects it by."""
    from autopilot.failsafe import Action, Failsafe, announcement
    from tools.simulation import failsafe_name

    for kind in Failsafe:
        expected = load_scenario(scenario_file(folder, f'[expect]\noutcome = "failsafe"\nfailsafe = "{kind}"\n'))
        assert failsafe_name(announcement(kind, " (detail: 12%)", Action.RETURN)) == expected.expect.failsafe
    assert len(FAILSAFES) == len(set(FAILSAFES)) == 7


def test_check_names_cover_every_check():
    assert set(Checks().enabled()) | {"time"} == set(CHECK_NAMES)
    every = Checks(max_total_time_s=100.0)
    assert every.enabled() == CHECK_NAMES



def test_the_default_scenario_is_an_empty_scenario_file(folder):
    """`mission run FILE` without a scenario flies what an empty scenario file gives: every default, the same."""
    empty = load_scenario(scenario_file(folder, "", "square.toml"))
    default = default_scenario(folder / "square.plan")
    assert default.name == empty.name == "square"
    assert replace(default, path=empty.path, text=empty.text, mission_path=empty.mission_path) == empty
