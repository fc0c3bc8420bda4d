"""The core loop on a hostile machine and link: clean stops, pairing, refused frames, loss, a cold first start."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from tools.launch import VehicleProcesses, VehicleSpec, free_udp_port
from tools.lossy_link import LossyLink

pytestmark = pytest.mark.stack
M = mavlink


def _codec(sysid=1, compid=1):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def _receive(sock, timeout):
    """Messages arriving on sock within timeout s (wall): [(msg, addr)]."""
    parsers, out, end = {}, [], time.monotonic() + timeout
    while True:
        left = end - time.monotonic()
        if left <= 0:
            return out
        sock.settimeout(left)
        try:
            data, addr = sock.recvfrom(65535)
        except (socket.timeout, ConnectionRefusedError):
            continue
        parser = parsers.setdefault(addr, _codec(255, 190))
        out += [(m, addr) for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def _udp(port=0):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    return s


def _finished(path: Path) -> bool:
    """An MCAP file with its summary and footer: closed by its writer, not cut off."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:
            return False
    return summary is not None and summary.statistics is not None and summary.statistics.message_count > 0


def _stop_line_figures(text: str) -> dict:
    line = next(l for l in text.splitlines() if l.startswith("plant: stopped:"))
    return {k: float(v) for k, v in re.findall(r"(\w+) (-?[\d.]+(?:e[-+]?\d+)?)(?=,|$)", line)}


# --- clean stops ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("how", ["ctrl-c", "ctrl-c twice", "sigterm to up", "sigint to up"])
def test_a_stop_finishes_both_logs_with_a_true_stop_line(tmp_path, how):
    """As a terminal does it (SIGINT to the whole process group, perhaps twice), or a signal to `up` alone."""
    up = subprocess.Popen([sys.executable, "-m", "tools", "up", "--instance", "21", "--speed", "3",
                           "--log-dir", str(tmp_path), "--script", "arm; takeoff 5; hold 1000"],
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
        if how.startswith("ctrl-c"):
            os.killpg(up.pid, signal.SIGINT)
            if how == "ctrl-c twice":
                time.sleep(0.05)
                os.killpg(up.pid, signal.SIGINT)
        else:
            up.send_signal(signal.SIGTERM if how == "sigterm to up" else signal.SIGINT)
        out, _ = up.communicate(timeout=60)
        lines.append(out)
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
    text = "".join(lines)
    assert up.returncode == 0, text
    assert "Traceback" not in text and "Exception ignored" not in text, text
    logs = sorted(tmp_path.glob("*.mcap"))
    assert {p.name.rsplit("_", 1)[1] for p in logs} == {"plant.mcap", "autopilot.mcap"}, logs
    assert all(_finished(p) for p in logs), [(p.name, _finished(p)) for p in logs]
    figures = _stop_line_figures(text)
    for key in ("frames", "sim_s", "wall_s", "realtime_factor", "paired_wall_s", "cpu_s"):
        assert figures[key] > 0, (key, figures)
    assert all(v >= 0 for v in figures.values()), figures


def test_up_with_a_script_stops_by_itself_when_it_is_done():
    proc = subprocess.run([sys.executable, "-m", "tools", "up", "--instance", "22", "--lockstep", "--no-log",
                           "--script", "arm; takeoff 3; land"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "vehicle instance 22: script finished, stopped" in proc.stdout
    assert "Disarmed" in proc.stderr


# --- the simulator link ---------------------------------------------------------------------------------------

def _plant(port, *extra):
    return subprocess.Popen([sys.executable, "-m", "sitl", "--port", str(port), "--no-log", "--lockstep",
                             "--stats", extra[0], *extra[1:]],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_the_plant_pairs_only_with_a_simulator_api_peer(tmp_path):
    """Garbage and other messages sent before the autopilot starts pair with nothing; a stranger's full-throttle
    actuators after it has paired are ignored and counted."""
    port = free_udp_port()
    stats = tmp_path / "stats.json"
    spec = VehicleSpec(instance=23, lockstep=True, seed=1, simulator_port=port, gcs_port=free_udp_port(),
                       api_port=free_udp_port(), no_log=True, stats_file=str(stats),
                       script="arm; takeoff 4; hold 4; land", autopilot_args=["--exit-when-done", "--no-param-file"])
    stranger = _udp()
    mav = _codec(200, 1)
    out = tempfile.TemporaryFile("w+")
    procs = VehicleProcesses(spec, stdout=out, stderr=out)
    procs.plant = subprocess.Popen(spec.plant_command(), stdout=out, stderr=out)
    try:
        deadline = time.monotonic() + 120
        while "serving the simulator API" not in _text(out) and time.monotonic() < deadline:
            time.sleep(0.05)
        full = M.MAVLink_hil_actuator_controls_message(2**62, [1.0] * 16, M.MAV_MODE_FLAG_SAFETY_ARMED, 1)
        for data in (b"\x00", b"\xfd" + bytes(40), M.MAVLink_param_set_message(1, 1, b"X", 1, 9).pack(mav)):
            stranger.sendto(data, ("127.0.0.1", port))
        procs.autopilot = subprocess.Popen(spec.autopilot_command(), stdout=out, stderr=out)
        deadline = time.monotonic() + 120
        while "paired with" not in _text(out) and time.monotonic() < deadline:
            time.sleep(0.05)
        while procs.autopilot.poll() is None and time.monotonic() < deadline:
            stranger.sendto(full.pack(mav), ("127.0.0.1", port))  # after pairing: a stranger, ignored
            time.sleep(0.01)
        assert procs.autopilot.poll() == 0
    finally:
        procs.stop()
        stranger.close()
    out.seek(0)
    text = out.read()
    figures = json.loads(stats.read_text())
    assert "paired with the autopilot" in text and "ignoring PARAM_SET" in text, text
    assert figures["ignored_peer_messages"] >= 10, figures
    # flew the script and landed softly: the stranger's throttle never reached the motors
    assert figures["max_touchdown_speed_m_s"] < 1.5 and figures["final_tilt_deg"] < 10, figures


def _text(file) -> str:
    file.flush()
    return Path(f"/proc/self/fd/{file.fileno()}").read_text()


def _hil_sensor(t_us, zacc=-9.81, nan=False):
    v = float("nan") if nan else 0.0
    return M.MAVLink_hil_sensor_message(t_us, v, 0.0, zacc, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0, 20.0,
                                        0x1FFF, 0)


def test_the_autopilot_refuses_bad_frames_and_keeps_its_heartbeat(tmp_path):
    """The test is the plant: frames whose time goes back or leaps, non-finite frames and a stranger's frames are
    refused (the stranger's silently: the autopilot's simulator socket is connected to its plant); a repeated frame gets the same answer; while no frames come, HEARTBEAT goes on with a critical status."""
    sim, gcs, stranger = _udp(), _udp(), _udp()
    mav = _codec(1, 51)
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "--plant", f"127.0.0.1:{sim.getsockname()[1]}",
                           "--gcs-port", str(gcs.getsockname()[1]), "--api-port", str(free_udp_port()),
                           "--no-log", "--no-param-file", "--instance", "24", "--param", "COM_HIL_LOSS_T=0.5"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        autopilot = None
        while autopilot is None and time.monotonic() < deadline:
            got = _receive(sim, 1.0)
            autopilot = next((a for m, a in got if m.get_type() == "HEARTBEAT"), None)
        assert autopilot, "no hello from the autopilot"

        def frame(msg, source=sim):
            source.sendto(msg.pack(mav), autopilot)
            return [m for m, _ in _receive(sim, 0.3) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]

        answers = {}
        for k in range(1, 26):
            got = frame(_hil_sensor(k * 4000))
            assert got and got[-1].time_usec == k * 4000
            answers[k] = got[-1]
        assert frame(_hil_sensor(25 * 4000))[-1].get_msgbuf() == answers[25].get_msgbuf()  # repeated: same answer
        assert frame(_hil_sensor(10 * 4000)) == []  # back in time
        assert frame(_hil_sensor(10**12)) == []  # a leap
        assert frame(_hil_sensor(26 * 4000), source=stranger) == []  # not our plant: the kernel drops it
        nan = frame(_hil_sensor(26 * 4000, nan=True))  # non-finite: the last answer again
        assert nan and nan[-1].time_usec == 25 * 4000
        assert frame(_hil_sensor(26 * 4000))[-1].time_usec == 26 * 4000  # and on it goes

        heartbeats = [(time.monotonic(), m) for m, _ in _receive(gcs, 4.0) if m.get_type() == "HEARTBEAT"]
        assert len(heartbeats) >= 3, heartbeats
        assert heartbeats[-1][1].system_status == M.MAV_STATE_CRITICAL
        assert ap.poll() is None
    finally:
        ap.send_signal(signal.SIGINT)
        out, _ = ap.communicate(timeout=30)
        for s in (sim, gcs, stranger):
            s.close()
    assert ap.returncode == 0 and "Traceback" not in out, out
    for fragment in ("time goes back", "leaps", "non-finite", "Simulator link lost"):
        assert fragment in out, (fragment, out)


def test_lockstep_survives_datagram_loss(tmp_path):
    """10 % of the datagrams between the processes lost, both ways: frames are resent, the flight goes on."""
    port = free_udp_port()
    proxy = LossyLink(port, 0.10)
    stats = tmp_path / "stats.json"
    spec = VehicleSpec(instance=25, lockstep=True, seed=1, simulator_port=port, gcs_port=free_udp_port(),
                       api_port=free_udp_port(), no_log=True, stats_file=str(stats), script="arm; takeoff 3; land",
                       autopilot_args=["--exit-when-done", "--no-param-file", "--plant", f"127.0.0.1:{proxy.port}"])
    out = tempfile.TemporaryFile("w+")
    procs = VehicleProcesses(spec, stdout=out, stderr=out).start()
    try:
        procs.autopilot.wait(300)
    finally:
        procs.stop()
        proxy.close()
    out.seek(0)
    text = out.read()
    figures = json.loads(stats.read_text())
    assert procs.autopilot.returncode == 0, text
    assert proxy.dropped > 100 and figures["resent_frames"] > 100, (proxy.dropped, figures)
    assert figures["link_losses"] == 0 and figures["max_touchdown_speed_m_s"] < 1.5, figures
    print(f"10 % loss: {proxy.dropped} datagrams dropped, {figures['resent_frames']} frames resent, "
          f"×{figures['realtime_factor']:.1f} real time")


# --- start-up -------------------------------------------------------------------------------------------------

def test_a_cold_start_shows_the_vehicle_at_once_and_says_it_is_compiling(tmp_path):
    """An empty compile cache (a fresh clone): the first HEARTBEAT reaches a ground station while the kernels
    compile, and both processes say what they are doing."""
    gcs = _udp()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    started = time.monotonic()
    up = subprocess.Popen([sys.executable, "-m", "tools", "up", "--instance", "26", "--no-log", "--gcs-port",
                           str(gcs.getsockname()[1])], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          env=env)
    try:
        first = ready = None
        deadline = started + 300
        while ready is None and time.monotonic() < deadline:
            for msg, _ in _receive(gcs, 0.5):
                if msg.get_type() == "HEARTBEAT":
                    first = first or time.monotonic() - started
                    if msg.system_status != M.MAV_STATE_BOOT:
                        ready = time.monotonic() - started
        assert first is not None and ready is not None, (first, ready)
    finally:
        up.send_signal(signal.SIGINT)
        out, _ = up.communicate(timeout=60)
        gcs.close()
    print(f"cold start: first HEARTBEAT after {first:.1f} s, vehicle ready after {ready:.1f} s")
    assert first < ready and first < 20.0, (first, ready)
    assert "compiling the physics kernels" in out and "compiling the estimator and control kernels" in out, out
    assert up.returncode == 0 and "Traceback" not in out, out


def test_a_starved_autopilot_slows_the_simulation_and_the_vehicle_holds(tmp_path):
    """At ×1, the autopilot gets 40 ms of CPU in every 240 (SIGSTOP/SIGCONT) for 6 s: the frames wait for it, so the
    vehicle holds its hover point, and the plant says it fell behind the wall clock."""
    from tools.simulation import Simulation

    with Simulation(lockstep=False, speed=1.0, seed=4, script="arm; takeoff 5; hold 1000") as sim:
        sim.wait_statustext("script: hold 1000", timeout=60)
        sim.sleep(2.0)
        hover, t0 = sim.position, sim.sim_time
        autopilot = sim._run.processes.autopilot
        end = time.monotonic() + 6.0
        try:
            while time.monotonic() < end:
                time.sleep(0.04)
                autopilot.send_signal(signal.SIGSTOP)
                time.sleep(0.2)
                autopilot.send_signal(signal.SIGCONT)
                sim.pump(0.0)
        finally:
            autopilot.send_signal(signal.SIGCONT)
        sim.sleep(1.0)
        starved = [s for s in sim.truth if s.t >= t0]
        worst = max(((s.n - hover.n) ** 2 + (s.e - hover.e) ** 2 + (s.d - hover.d) ** 2) ** 0.5 for s in starved)
        text = sim.output_text()
    assert worst < 1.0, worst
    assert "cannot keep up, so simulation time falls behind the wall clock" in text, text
    assert sim.plant_stats["link_losses"] == 0, sim.plant_stats
