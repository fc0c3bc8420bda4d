"""MAVProxy, driven headless through its prompt: vehicle detected, mode shown by name, parameters fetched and set,
arm, waypoints uploaded from a WPL 110 file (issue 4)."""

import shutil
import sys

import pytest

from quadsitl.geodesy import GeoPoint
from tools.launch import free_udp_port
from tools.mission_files import save_waypoints, square_mission
from tools.simulation import Simulation

pexpect = pytest.importorskip("pexpect")
pytestmark = pytest.mark.stack


def _mavproxy():
    exe = shutil.which("mavproxy.py") or str(__import__("pathlib").Path(sys.executable).parent / "mavproxy.py")
    return exe


def test_mavproxy_connects_sets_params_arms_and_uploads_waypoints(tmp_path):
    port = free_udp_port()
    with Simulation(lockstep=False, speed=2.0, seed=4, autopilot_args=["--mavlink", f"udpout:127.0.0.1:{port}"]) as sim:
        child = pexpect.spawn(sys.executable, [_mavproxy(), f"--master=udpin:127.0.0.1:{port}", "--no-state",
                                               "--default-modules=mode,arm,param,cmdlong,misc,wp", "--cmd=",
                                               "--target-system", str(sim.sysid)],
                              encoding="utf-8", timeout=60, cwd=str(tmp_path), env={"HOME": str(tmp_path),
                                                                                   "PATH": "/usr/bin:/bin"})
        try:
            child.expect(f"Detected vehicle {sim.sysid}:1")
            child.expect(r"(LOITER|HOLD)>")  # the prompt shows the mode decoded from our PX4-style heartbeat
            child.expect(r"Received \d+ parameters", timeout=60)
            child.sendline("param show MIS_TAKEOFF_ALT")
            child.expect(r"MIS_TAKEOFF_ALT\s+2\.5")
            child.sendline("param set MIS_TAKEOFF_ALT 6.5")
            sim.wait_until(lambda: "PARAM_VALUE" in sim.messages and sim.messages["PARAM_VALUE"].param_id ==
                           "MIS_TAKEOFF_ALT" and abs(sim.messages["PARAM_VALUE"].param_value - 6.5) < 1e-6, 20.0,
                           "MAVProxy's PARAM_SET")
            sim.wait_ready()
            child.sendline("arm throttle")
            child.expect("ARMED", timeout=30)
            sim.wait_armed(timeout=10)
            home = sim.home_position()
            mission = square_mission(GeoPoint(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude / 1000.0),
                                     side_m=20.0, alt_m=10.0)
            plan = tmp_path / "square.waypoints"
            save_waypoints(mission, plan)
            child.sendline(f"wp load {plan}")
            child.expect(r"Sent all \d+ waypoints|Loaded \d+ waypoints", timeout=30)
            sim.wait_statustext("Mission uploaded", timeout=30)
            uploaded = sim.download()
            # MAVProxy sends every line of the file, the home line 0 too (the ArduPilot convention); a PX4-style
            # vehicle takes it as a first waypoint at home, as PX4 does
            assert len(uploaded) == len(mission.items) + 1
            assert abs(uploaded[0].x - mission.items[0].x) <= 2 and abs(uploaded[0].y - mission.items[0].y) <= 2
            assert [a.command for a in uploaded[1:]] == [b.command for b in mission.items]
            child.sendline("disarm")
            child.expect("DISARMED", timeout=30)
        finally:
            child.sendeof()
            child.close(force=True)
