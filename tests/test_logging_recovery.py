"""A flying process killed with SIGKILL leaves a whole log: its logger outlives it, reads what was handed over and
finishes the file, within a few frames of the kill (at most WRITE_FRAMES, 0.1 s); Ctrl-C on a terminal (SIGINT to the
whole process group) finishes both logs."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsitl.log.pipe import WRITE_FRAMES
from quadsitl.log.reader import FlightLogs
from tools.launch import VehicleProcesses, VehicleSpec, child_pids, free_udp_port

pytestmark = pytest.mark.stack
SCRIPT = "arm; takeoff 3; goto 5 0 -3; hold 1000"


def _wait_gone(pids, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    for pid in pids:
        while os.path.exists(f"/proc/{pid}") and open(f"/proc/{pid}/stat").read().split()[2] != "Z":
            assert time.monotonic() < deadline, f"process {pid} did not finish"
            time.sleep(0.05)


def _last_us(logs: FlightLogs, topic: str) -> int:
    last = None
    for rec in logs.records({topic}):
        last = rec.t_us
    assert last is not None, topic
    return last


def _fly_until(procs: VehicleProcesses, log_dir: Path, sim_s: float) -> None:
    """Until the autopilot's log holds sim_s of flight (read as the logger flushes it: every 0.5 s of sim time)."""
    deadline = time.monotonic() + 120
    while True:
        assert procs.poll() is None, "the vehicle did not run"
        assert time.monotonic() < deadline, "no flight in the log"
        files = list(log_dir.glob("*_autopilot.mcap"))
        if files and files[0].stat().st_size > 0:
            try:
                if _last_us(FlightLogs(files), "/autopilot/estimate") >= sim_s * 1e6:
                    return
            except AssertionError:
                pass
        time.sleep(0.2)


@pytest.mark.parametrize("killed", ["plant", "autopilot"])
def test_a_sigkill_in_lockstep_loses_at_most_a_few_frames_of_the_log(tmp_path, killed):
    spec = VehicleSpec(lockstep=True, seed=2, script=SCRIPT, simulator_port=free_udp_port(),
                       gcs_port=free_udp_port(), api_port=free_udp_port(), log_dir=str(tmp_path), quiet=True,
                       autopilot_args=["--no-param-file"])
    procs = VehicleProcesses(spec, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).start()
    try:
        _fly_until(procs, tmp_path, 6.0)
        victim = procs.plant if killed == "plant" else procs.autopilot
        loggers = child_pids(victim.pid)
        assert len(loggers) == 1
        victim.send_signal(signal.SIGKILL)
        assert victim.wait(10) == -signal.SIGKILL
        _wait_gone(loggers)  # the killed process's logger finishes its file
        time.sleep(0.5)
    finally:
        procs.stop(timeout=30)
    files = {p.name.rsplit("_", 1)[1][:-5]: p for p in tmp_path.glob("*.mcap")}
    logs = {name: FlightLogs([path]) for name, path in files.items()}
    sensors = _last_us(logs["plant"], "/plant/sensors")
    answered = _last_us(logs["plant"], "/mavlink/hil/in/HIL_ACTUATOR_CONTROLS")
    estimate = _last_us(logs["autopilot"], "/autopilot/estimate")  # 50 Hz
    for name, log in logs.items():
        assert log.files[0].complete and not log.problems(), (name, log.problems())  # summary and index there
    # what the process had not yet handed over: at most WRITE_FRAMES frames (and the witness's 50 Hz granularity)
    unsent_us = WRITE_FRAMES * 4000 + 20_000 + 4000
    if killed == "plant":
        # the plant was at most a frame ahead of the last frame the autopilot answered when it died
        lost_us = estimate - sensors
        assert sensors >= answered - unsent_us and lost_us <= unsent_us, (sensors, answered, estimate)
    else:
        # the autopilot's last frame: the last answer the plant received (then it ran on alone, link lost)
        lost_us = answered - estimate
        assert sensors >= answered and lost_us <= unsent_us, (answered, estimate)
    print(f"{killed} killed at t≈{max(estimate, answered) / 1e6:.3f} s; its log lost {max(lost_us, 0) / 1e3:.0f} ms "
          "(the other's 50 Hz records are the witness)")
    assert lost_us <= 1_000_000


def test_ctrl_c_on_a_terminal_finishes_both_logs(tmp_path):
    """SIGINT to the whole process group (as a terminal sends it), `up`'s SIGTERM on top: both files whole."""
    up = subprocess.Popen([sys.executable, "-m", "tools", "up", "--lockstep", "--instance", "13",
                           "--gcs-port", str(free_udp_port()), "--log-dir", str(tmp_path), "--script", SCRIPT],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = up.stdout.readline()
            lines.append(line)
            if "script: hold 1000" in line or not line:
                break
        assert "script: hold 1000" in lines[-1], "".join(lines)
        os.killpg(up.pid, signal.SIGINT)
        out, _ = up.communicate(timeout=60)
        lines.append(out)
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
    text = "".join(lines)
    assert up.returncode == 0 and "Traceback" not in text, text
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2, text
    logs = FlightLogs(files)
    flown = [_last_us(logs, topic) for topic in ("/plant/truth", "/autopilot/estimate")]
    assert all(f.complete for f in logs.files) and not logs.problems(), logs.problems()
    assert min(flown) > 3e6 and abs(flown[0] - flown[1]) < 100_000, flown
    for path in files:
        assert f"log {path}" in text
