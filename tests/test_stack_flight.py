"""The two processes over UDP in lockstep: the vehicle flies itself under its own estimation and control (issue 3)."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tools.simulation import Simulation

pytestmark = pytest.mark.stack


def _after(sim, start_time):
    return [s for s in sim.truth if s.t >= start_time]


def test_takeoff_hold_goto_land_with_sensor_noise():
    script = "arm; takeoff 10; hold 32; goto 20 0 -10; hold 3; land"
    with Simulation(lockstep=True, seed=3, script=script) as sim:
        sim.wait_statustext("script: takeoff 10 done", timeout=60)
        t0 = sim.sim_time
        sim.wait_statustext("script: hold 32 done", timeout=40)
        hover = [s for s in _after(sim, t0 + 1.0) if s.t <= t0 + 31.0]
        heights = np.array([sim.start_position.d - s.d for s in hover])
        assert hover[-1].t - hover[0].t >= 29.9
        assert np.abs(heights - 10.0).max() < 0.3, f"height range {heights.min():.3f}..{heights.max():.3f}"

        sim.wait_statustext("script: goto 20 0 -10 done", timeout=60)
        sim.sleep(2.0)
        arrival = sim.horizontal_distance(20.0, 0.0)
        assert arrival < 0.5, f"arrived {arrival:.2f} m from the point"

        sim.wait_statustext("script: land", timeout=10)
        land_start = sim.position
        sim.wait_landed(timeout=60)
        sim.sleep(1.0)
        end = sim.position
        assert math.hypot(end.n - land_start.n, end.e - land_start.e) < 0.5
        assert abs(end.d - sim.start_position.d) < 0.05  # back on the ground
        assert not sim.armed


def _trajectory(seed):
    with Simulation(lockstep=True, seed=seed, script="arm; takeoff 5; goto 5 3 -5; land", turbulence=6.0,
                    wind=(2.0, 1.0, 0.0)) as sim:
        sim.wait_statustext("script: goto 5 3 -5 done", timeout=60)
        sim.sleep(2.0)
        stop = sim.sim_time
        return np.array([(s.t, s.n, s.e, s.d, s.vn, s.ve, s.vd) for s in sim.truth if s.t <= stop - 1.0])


def test_lockstep_is_deterministic_bit_for_bit():
    a, b, c = _trajectory(11), _trajectory(11), _trajectory(12)
    n = min(len(a), len(b))
    assert n > 2000
    np.testing.assert_array_equal(a[:n], b[:n])
    m = min(len(a), len(c))
    assert not np.array_equal(a[:m, 1:], c[:m, 1:])  # a different seed is a different flight


def test_paced_lockstep_keeps_to_the_wall_clock_and_reports_its_factor(tmp_path):
    stats = tmp_path / "stats.json"
    with Simulation(lockstep=False, speed=2.0, seed=1, duration=4.0, plant_args=["--stats", str(stats)]) as sim:
        sim.wait_until(lambda: sim.processes_exited() is not None, 8.0, "the plant to end after --duration")
    figures = json.loads(stats.read_text())
    assert figures["frames"] == 1000 and figures["sim_s"] == pytest.approx(4.0, abs=1e-9)
    # every frame answered (lockstep), paced to the wall clock ×2: never ahead of it
    assert figures["link_losses"] == 0 and figures["dropped_actuator_messages"] == 0
    assert 0.0 < figures["realtime_factor"] <= 2.0 * 1.02
    assert figures["paired_wall_s"] >= figures["paired_sim_s"] / 2.0 * 0.98
    assert figures["lateness_p50_ms"] <= figures["lateness_p99_ms"] <= figures["lateness_max_ms"]


@pytest.mark.parametrize("airframe", ["hossain2010", "idrissi2020"])
def test_seed_airframes_fly_through_hil(airframe):
    with Simulation(airframe=airframe, lockstep=True, seed=2, script="arm; takeoff 4; hold 5; land") as sim:
        sim.wait_statustext("script: hold 5 done", timeout=60)
        # the hold as flown, by the sim clock (not the truth this process happens to have read by now: on a busy
        # machine that is already the descent)
        done = next(e.t for e in sim.events if e.kind == "statustext" and e.value == "script: hold 5 done")
        heights = [sim.start_position.d - s.d for s in sim.truth if done - 4.0 <= s.t <= done]
        assert len(heights) > 100 and max(abs(h - 4.0) for h in heights) < 0.5, (min(heights), max(heights))
        sim.wait_landed(timeout=60)


@pytest.mark.parametrize("estimator", ["truth", "sensors"])
def test_the_plant_sends_truth_only_to_an_autopilot_that_estimates_with_it(estimator, tmp_path):
    from quadsitl.log.reader import FlightLogs

    with Simulation(lockstep=True, seed=2, estimator=estimator, script="arm; takeoff 4; hold 2",
                    log_dir=str(tmp_path)) as sim:
        sim.wait_statustext("script: hold 2 done", timeout=60)
        assert abs(sim.height() - 4.0) < 0.3
    logs = FlightLogs(sorted(tmp_path.glob("*_plant.mcap")))
    frames = sum(1 for _ in logs.records({"/mavlink/hil/out/HIL_SENSOR"}))
    truth = sum(1 for _ in logs.records({"/mavlink/hil/out/HIL_STATE_QUATERNION"}))
    # the flight took ~4 s of sim time (~1000 frames; how many more the log holds depends on how soon the harness
    # stopped the processes): at least 2 s of frames
    if estimator == "truth":  # asked for with SET_MESSAGE_INTERVAL 4000 µs: every frame
        assert frames > 500 and abs(truth - frames) <= 2
    else:  # asked for none: the plant's log has the truth anyway
        assert frames > 500 and truth <= 2


def test_up_names_the_dead_process_and_stops_the_rest(tmp_path):
    up = subprocess.Popen([sys.executable, "-m", "tools", "up", "--instance", "9", "--no-log", "--speed", "2",
                           "--script", "arm; takeoff 6; hold 100"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # find the autopilot child, wait for it to be flying, then kill it hard
        deadline = time.monotonic() + 90
        lines = []
        while time.monotonic() < deadline:
            line = up.stdout.readline()
            lines.append(line)
            if "script: hold 100" in line:
                break
        else:
            pytest.fail("never took off:\n" + "".join(lines))
        children = subprocess.run(["pgrep", "-P", str(up.pid)], capture_output=True, text=True).stdout.split()
        autopilot = subprocess.run(["pgrep", "-P", str(up.pid), "-f", " -m autopilot "], capture_output=True,
                                   text=True).stdout.split()
        assert autopilot and len(children) == 2, (children, autopilot)
        os.kill(int(autopilot[0]), signal.SIGKILL)
        out, _ = up.communicate(timeout=30)
        lines.append(out)
    finally:
        if up.poll() is None:
            up.kill()
    text = "".join(lines)
    assert up.returncode == 1
    assert "vehicle instance 9: the autopilot died (killed by SIGKILL); stopping the rest" in text
    assert "plant: stopped: frames" in text  # the plant was stopped, not left waiting
    for pid in children:
        assert not os.path.exists(f"/proc/{pid}") or "zombie" in open(f"/proc/{pid}/status").read().lower()


def test_bad_arguments_one_line_exit_2_nothing_started(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a directory")
    for args, fragment in ((["--airframe", "nope"], "unknown airframe 'nope'"),
                           (["--home", "91,0,0"], "latitude 91"),
                           (["--speed", "-3"], "expected a positive number"),
                           (["--gcs-port", "70000"], "expected a port number 1..65535, got 70000"),
                           (["--param", "NOPE=1"], "unknown parameter 'NOPE'"),
                           (["--param", "MIS_TAKEOFF_ALT=1e9"], "MIS_TAKEOFF_ALT: 1e+09 outside"),
                           (["--script", "fly to mars"], "unknown step 'fly'"),
                           (["--log-dir", str(blocked / "logs")], "not a directory we can write logs to"),
                           (["--instance", "95", "--instances", "8"], "instances go up to 99")):
        proc = subprocess.run([sys.executable, "-m", "tools", "up", *args], capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert fragment in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, (args, proc.stderr)
        assert proc.stdout == "", (args, proc.stdout)  # no banner: nothing started


def test_port_in_use_is_refused():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 4560 + 11))
        proc = subprocess.run([sys.executable, "-m", "tools", "up", "--instance", "11"], capture_output=True,
                              text=True, timeout=60)
    assert proc.returncode == 2
    assert "UDP port 4571" in proc.stderr and "in use" in proc.stderr
