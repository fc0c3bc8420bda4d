"""`quadsitl mission run` (issue 6): missions as users have them fly and pass; broken missions fail naming the check;
broken files are one line and exit 2; the same seed gives the same report. Plus the judging logic on its own."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadsitl.geodesy import DEFAULT_HOME
from tools import mission_checks as mc
from tools.mission_files import square_mission
from tools.mission_run import result_part
from tools.scenario import Expectation, Scenario
from tools.simulation import Event

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def mission_run(*args, timeout=300):
    proc = subprocess.run([sys.executable, "-m", "tools", "mission", "run", *map(str, args), "--quiet"],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    return proc


def _report(folder: Path) -> dict:
    return json.loads((folder / "report.json").read_text())


def _checks(report: dict) -> dict:
    return {c["name"]: c for c in report["checks"]}


@pytest.fixture(scope="module")
def plan_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    proc = mission_run(EXAMPLES / "square.plan", "--out", out)
    return proc, out


@pytest.mark.stack
def test_qgc_plan_flies_and_passes(plan_run):
    proc, out = plan_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = _report(out)
    assert report["verdict"] == "pass" and report["lockstep"]
    checks = _checks(report)
    for name in ("waypoints", "cross_track", "altitude", "landing", "battery", "failsafe", "tilt", "crash"):
        assert checks[name]["passed"] is True, (name, checks[name])
    assert checks["landing"]["value"] < 1.0
    assert report["flight"]["reached"] and [r[0] for r in report["flight"]["reached"]] == list(range(7))
    # the table on stdout names every check with its measured value
    for name in checks:
        assert any(line.startswith(name) for line in proc.stdout.splitlines()), name
    assert "verdict: PASS" in proc.stdout
    files = {p.name for p in out.iterdir()}
    assert {"track.png", "series.png", "processes.log", "square.plan"} <= files
    assert len([f for f in files if f.endswith(".mcap")]) == 2  # plant and autopilot logs
    assert (out / "track.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.stack
def test_wpl_110_waypoints_fly_the_same_flight(plan_run, tmp_path):
    """square.waypoints is square.plan in QGC WPL 110: same items, same home, seed 0 → the same flight exactly."""
    proc = mission_run(EXAMPLES / "square.waypoints", "--out", tmp_path, "--no-log", "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    a, b = _report(plan_run[1]), _report(tmp_path)
    assert b["verdict"] == "pass"
    assert a["checks"] == b["checks"] and a["crash"] == b["crash"] and a["flight"] == b["flight"]


@pytest.mark.stack
def test_live_view_recording_of_a_mission_run(tmp_path):
    rrd = tmp_path / "square.rrd"
    proc = mission_run(EXAMPLES / "square.waypoints", "--out", tmp_path / "run", "--no-log", "--no-plots",
                       "--rerun-save", rrd)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"quadsitl mission: rerun recording {rrd}" in proc.stdout
    rerun = Path(sys.executable).parent / "rerun"
    verify = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    stats = subprocess.run([str(rerun), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120)
    assert "vehicle" in stats.stdout + stats.stderr


@pytest.mark.stack
def test_waypoint_inside_no_fly_zone_fails_naming_the_geofence(tmp_path):
    proc = mission_run(EXAMPLES / "square_nofly.plan", "--out", tmp_path, "--no-log", "--no-plots")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    report = _report(tmp_path)
    assert report["verdict"] == "fail"
    failsafe = _checks(report)["failsafe"]
    assert failsafe["passed"] is False and failsafe["detail"]["triggered"][0] == "geofence"
    assert "check failsafe failed" in report["reasons"]
    assert "FAIL" in next(line for line in proc.stdout.splitlines() if line.startswith("failsafe"))


@pytest.mark.stack
def test_mission_the_battery_cannot_finish_fails_naming_the_battery(tmp_path):
    proc = mission_run(EXAMPLES / "square_long_battery.toml", "--out", tmp_path, "--no-log", "--no-plots")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    report = _report(tmp_path)
    checks = _checks(report)
    assert checks["battery"]["passed"] is False and checks["battery"]["value"] < 0.15
    assert checks["failsafe"]["detail"]["triggered"] == ["battery_low"]
    assert "check battery failed" in report["reasons"]
    assert report["flight"]["rtl"] and checks["landing"]["passed"]  # it did come home


@pytest.mark.stack
def test_same_seed_gives_identical_reports(tmp_path):
    """square.toml: noise, mean wind, turbulence and a gust, seed 1, flown twice: the reports agree in every measured
    value (only the run section, wall time and folder, differs)."""
    reports = []
    for k in range(2):
        out = tmp_path / str(k)
        proc = mission_run(EXAMPLES / "square.toml", "--out", out, "--no-log", "--no-plots")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        reports.append(_report(out))
    assert reports[0]["run"]["truth_samples_lost"] == reports[1]["run"]["truth_samples_lost"] == 0
    assert result_part(reports[0]) == result_part(reports[1])
    assert reports[0]["run"]["folder"] != reports[1]["run"]["folder"]


@pytest.mark.parametrize("name, text, fragment", [
    ("bad.plan", '{"fileType": "Plan", "version": 1, "mission": ', "not valid JSON"),
    ("cmd.plan", None, "command 31000 is not supported"),
    ("lat.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.39\t8.54\t488\t1\n"
                      "1\t0\t3\t16\t0\t0\t0\t0\t95.0\t8.54\t20\t1\n", "latitude 95"),
    ("nomission.toml", "[scenario]\nname = 'x'\n", "scenario.mission: missing"),
    ("badkey.toml", "[scenario]\nmission = 'square.plan'\nseed = -1\n", "scenario.seed"),
    ("missing.plan", ..., "file not found"),
])
def test_malformed_files_exit_2_with_one_line(tmp_path, name, text, fragment):
    path = tmp_path / name
    if text is None:  # a valid plan with one unsupported command
        plan = json.loads((EXAMPLES / "square.plan").read_text())
        plan["mission"]["items"][2]["command"] = 31000
        path.write_text(json.dumps(plan))
    elif text is not ...:
        path.write_text(text)
    if name.endswith(".toml"):
        (tmp_path / "square.plan").write_text((EXAMPLES / "square.plan").read_text())
    proc = mission_run(path, "--out", tmp_path / "out", timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and name in lines[0], proc.stderr


# --- the judging logic, on made-up records (no processes) -------------------------------------------------------------
def _record(t, height, north=None, east=None, vd=None, events=(), battery=((0.0, 1.0),), tilt_deg=None):
    t = np.asarray(t, dtype=float)
    n = np.zeros_like(t) if north is None else np.asarray(north, dtype=float)
    e = np.zeros_like(t) if east is None else np.asarray(east, dtype=float)
    d = -np.asarray(height, dtype=float)
    vel = np.zeros((len(t), 3))
    vel[:, 2] = np.gradient(d, t) if vd is None else vd
    angle = np.radians(np.zeros_like(t) if tilt_deg is None else np.asarray(tilt_deg, dtype=float))
    quat = np.stack([np.cos(angle / 2), np.sin(angle / 2), np.zeros_like(t), np.zeros_like(t)], axis=1)
    return mc.FlightRecord(t=t, ned=np.stack([n, e, d], axis=1), vel=vel, att_t=t, quat=quat, events=list(events),
                           battery=list(battery), armed_at_s=1.0, cut_s=float(t[-1]))


def test_phases_landing_needs_a_rest_on_the_ground():
    t = np.arange(0, 30, 0.004)
    h = np.interp(t, [0, 2, 5, 15, 18, 30], [0, 0, 10, 10, 0, 0])
    p = mc.flight_phases(t, h)
    assert p.liftoff_s == pytest.approx(2.3, abs=0.01)  # 1 m up at 10 m / 3 s
    assert p.landed_s == pytest.approx(18 - 0.5 * 3 / 10, abs=0.01)  # below 0.5 m
    assert p.end_s == pytest.approx(p.landed_s + mc.REST_WINDOW_S)
    bounce = np.where((t > 19) & (t < 20), 2.0, h)  # back up before the rest window ends: not landed there
    assert mc.flight_phases(t, bounce).landed_s == pytest.approx(20.0, abs=0.01)
    tracker = mc.PhaseTracker()
    from tools.simulation import TruthSample

    tracker.update([TruthSample(ti, 0, 0, -hi, 0, 0, 0) for ti, hi in zip(t, h)])
    assert tracker.end_s == pytest.approx(p.end_s, abs=0.005)


def test_hard_impact_is_a_crash_and_a_gentle_one_is_not():
    t = np.arange(0, 20, 0.004)
    h = np.interp(t, [0, 2, 5, 10, 11.0, 20], [0, 0, 10, 10, 0, 0])
    hard = _record(t, h)  # 10 m in 1 s: 10 m/s into the ground
    phases = mc.flight_phases(t, h)
    crash = mc._crash(hard, hard.height(), phases)
    assert crash["crashed"] and crash["impact_speed_m_s"] == pytest.approx(10.0, rel=0.05)
    t = np.arange(0, 30, 0.004)
    gentle = np.interp(t, [0, 2, 5, 30], [0, 0, 10, 10])
    gentle = np.where(t > 6, np.maximum(10 - 0.7 * (t - 6), 0), gentle)  # lands at 0.7 m/s at t ≈ 20.3 s
    soft = _record(t, gentle)
    crash = mc._crash(soft, soft.height(), mc.flight_phases(t, gentle))
    assert not crash["crashed"] and crash["impact_speed_m_s"] == pytest.approx(0.7, abs=0.02)
    tipped = _record(t, gentle, tilt_deg=np.where(t > 21, 90.0, 0.0))  # ends on its side
    assert mc._crash(tipped, tipped.height(), mc.flight_phases(t, gentle))["crashed"]


def test_checks_measure_cross_track_altitude_and_waypoints():
    """A 40 m leg north at 10 m flown 1.5 m east of the line, 0.6 m high; the waypoint passed 2.5 m off."""
    mission = square_mission(DEFAULT_HOME, side_m=40.0, alt_m=10.0)
    items = mission.mission_items()[:2] + [mission.mission_items()[-1]]  # takeoff, first waypoint, land
    items = [i.with_seq(k) for k, i in enumerate(items)]
    t = np.arange(0, 60, 0.01)
    h = np.interp(t, [0, 2, 10, 40, 50, 60], [0, 0, 10.6, 10.6, 0, 0])
    north = np.interp(t, [0, 10, 30, 40, 60], [0, 0, 40 - 2.5, 0, 0])
    east = np.where((t > 10) & (t < 30), 1.5, 0.0)
    events = [Event(1.0, "mode", "MISSION"), Event(1.0, "current", 0), Event(10.0, "reached", 0),
              Event(10.0, "current", 1), Event(30.0, "reached", 1), Event(30.0, "current", 2),
              Event(55.0, "reached", 2), Event(56.0, "mode", "LOITER")]
    rec = _record(t, h, north, east, events=events, battery=[(0, 1.0), (50.5, 0.9)])
    ev = mc.evaluate(Scenario(name="x", path=None), items, DEFAULT_HOME, rec, nav_acc_rad=2.0, alt_rad=0.8)
    checks = {c.name: c for c in ev.checks}
    assert checks["cross_track"].value == pytest.approx(1.5, abs=0.01)
    assert checks["altitude"].value == pytest.approx(0.6, abs=0.01)
    assert checks["waypoints"].value == pytest.approx(0.5, abs=0.05)  # 2.5 m from it, radius 2 m
    assert checks["waypoints"].passed  # within radius + the estimate tolerance
    assert checks["battery"].value == 0.9 and checks["failsafe"].passed
    assert checks["time"].value == pytest.approx(ev.flight["landed_s"] - 1.0)
    off = _record(t, h, north, east * 4, events=events)  # 6 m off the line
    checks = {c.name: c for c in mc.evaluate(Scenario(name="x", path=None), items, DEFAULT_HOME, off, 2.0, 0.8).checks}
    assert checks["cross_track"].passed is False


def test_verdict_follows_the_expectation():
    ok = mc.Check("battery", True, 0.5, "", "")
    low = mc.Check("battery", False, 0.1, "", "")
    no_crash = {"crashed": False, "impact_speed_m_s": 0.7, "impact_s": 50.0}
    crash = dict(no_crash, crashed=True, impact_speed_m_s=9.0)
    plain = Scenario(name="x", path=None)
    assert mc.verdict(plain, [ok], no_crash) == (True, [])
    assert mc.verdict(plain, [low], no_crash) == (False, ["check battery failed"])
    assert not mc.verdict(plain, [ok], crash)[0]
    expect_fail = Scenario(name="x", path=None, expect=Expectation("fail", failed_checks=("battery",)))
    assert mc.verdict(expect_fail, [low], no_crash)[0] and not mc.verdict(expect_fail, [ok], no_crash)[0]
    expect_crash = Scenario(name="x", path=None, expect=Expectation("crash"))
    assert mc.verdict(expect_crash, [low], crash)[0] and not mc.verdict(expect_crash, [ok], no_crash)[0]


def test_failsafe_texts_map_to_the_autopilots_names():
    from tools.simulation import failsafe_name

    assert failsafe_name("Failsafe: Battery low (14%), returning") == "battery_low"
    assert failsafe_name("Failsafe: Battery critical (6%), landing") == "battery_critical"
    assert failsafe_name("Failsafe: GCS connection lost for 2 s, returning") == "gcs"
    assert failsafe_name("Failsafe: Geofence breached: inside an exclusion circle, returning") == "geofence"
    assert failsafe_name("Mode RTL: gcs") is None


def test_each_failsafe_ends_in_words_of_its_own():
    """A failsafe that ends says so in words that announce nothing (an ended geofence breach used to say "Geofence
    breached" again); the battery failsafes latch and say nothing."""
    from autopilot.failsafe import Action, Failsafe, announcement, failsafe_of
    from tools.simulation import failsafe_name

    assert Failsafe.GEOFENCE.ended == "Geofence: back inside"
    assert Failsafe.GCS.ended == "GCS connection regained"
    assert Failsafe.BATTERY_LOW.ended is None and Failsafe.BATTERY_CRITICAL.ended is None
    for kind in Failsafe:
        for action in Action:
            text = announcement(kind, "", action)
            assert failsafe_of(text) is kind and text.endswith(f", {action.verb}")
        if kind.ended is not None:
            assert failsafe_name(kind.ended) is None and failsafe_of(kind.ended) is None
            assert "lost" not in kind.ended and "breached" not in kind.ended and "critical" not in kind.ended
    assert [a.verb for a in Action] == ["warning only", "holding", "returning", "landing"]
    assert Action(2) is Action.RETURN  # GF_ACTION = 2


def test_truth_stream_decodes_checked_frames_and_drops_corrupt_ones():
    """The plant's truth datagrams, decoded by the shared link (pymavlink's parser or its CRC-checked fast path): the
    values pymavlink packed, zero-trimmed payloads included; a frame with a flipped bit is counted, not taken."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink

    from quadsitl.mavlink import codec
    from tools.simulation import TruthSample
    from tools.simulation.truth import TruthStream

    stream = TruthStream()
    port = stream.open(255)
    pack = codec(1, 51)
    frames = [mavlink.MAVLink_local_position_ned_message(12344, 1.5, -2.25, -10.125, 0.5, -0.25, 3.0).pack(pack),
              mavlink.MAVLink_hil_state_quaternion_message(12_344_000, [0.9, 0.1, -0.2, 0.3], 0.1, 0.2, 0.3, 1, 2, 3,
                                                           4, 5, 6, 7, 8, 9, 10, 11).pack(pack),
              mavlink.MAVLink_local_position_ned_message(12352, 0, 0, 0, 0, 0, 0).pack(pack)]  # zeros: trimmed
    corrupt = bytearray(mavlink.MAVLink_local_position_ned_message(12348, 9, 9, 9, 9, 9, 9).pack(pack))
    corrupt[12] ^= 0x04  # a bit of x flipped on the way: the CRC no longer holds
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for frame in (frames[0], frames[1], bytes(corrupt), frames[2]):
            tx.sendto(frame, ("127.0.0.1", port))
        stream.wait(1.0)
        deadline = time.monotonic() + 2.0
        while len(stream.samples) + len(stream.attitude) + stream.bad < 4 and time.monotonic() < deadline:
            stream.take()
            time.sleep(0.01)
    stream.close()
    assert stream.samples == [TruthSample(12.344, 1.5, -2.25, -10.125, 0.5, -0.25, 3.0),
                              TruthSample(12.352, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
    assert stream.attitude == [(12.344, tuple(np.float32(v).item() for v in (0.9, 0.1, -0.2, 0.3)))]
    assert stream.bad == 1 and stream.sim_time == 12.352
    assert stream.gaps == 1  # 12344 → 12352 ms: the 12348 sample (the corrupt one) is missing
