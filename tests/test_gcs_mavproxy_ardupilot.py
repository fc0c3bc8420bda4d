"""MAVProxy with its ArduPilot command set (it picks it from the HEARTBEAT's autopilot field) against the ArduPilot
flavour, connected as sim_vehicle.py users connect it, to the TCP server (issue 15): mode GUIDED, arm throttle,
takeoff 10, wp load of a Mission Planner file (line 0 home), fence load and enable, rally load, mode AUTO, mode RTL,
landed and disarmed."""

import math
import sys

import pytest

from quadsitl.geodesy import GeoPoint, LocalFrame
from tools.mission_files import save_waypoints, square_mission
from tools.simulation import Simulation

pexpect = pytest.importorskip("pexpect")
pytestmark = pytest.mark.stack
CMAC = GeoPoint(-35.363261, 149.165230, 584.0)


def _mavproxy():
    import shutil
    from pathlib import Path

    return shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


def _wpl(path, rows):
    """A QGC WPL 110 file of (command, param1, lat, lon, alt) rows, numbered from 0, frame GLOBAL_RELATIVE_ALT."""
    lines = ["QGC WPL 110"] + ["\t".join(map(str, (seq, 0, 3, cmd, p1, 0, 0, 0, lat, lon, alt, 1)))
                               for seq, (cmd, p1, lat, lon, alt) in enumerate(rows)]
    path.write_text("\n".join(lines) + "\n")


def test_mavproxy_flies_the_ardupilot_flavour_with_its_ardupilot_commands(tmp_path):
    with Simulation(flavour="ardupilot", instance=43, lockstep=False, speed=3.0, seed=5) as sim:
        child = pexpect.spawn(sys.executable, [_mavproxy(), f"--master=tcp:127.0.0.1:{sim.tcp_port}", "--no-state",
                                               "--default-modules=mode,arm,param,cmdlong,misc,wp,fence,rally",
                                               "--cmd=", "--target-system", str(sim.sysid)],
                              encoding="utf-8", timeout=60, cwd=str(tmp_path),
                              env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
        sim_wait = sim.wait_until
        try:
            child.expect(f"Detected vehicle {sim.sysid}:1")
            child.expect("STABILIZE>")  # ArduCopter's boot mode, decoded from its number by MAVProxy
            child.expect(r"Received \d+ parameters", timeout=60)
            child.sendline("param show RTL_ALT")
            child.expect(r"RTL_ALT\s+3000")  # ArduCopter's name and unit (cm)
            sim.wait_ready()

            mission = square_mission(CMAC, side_m=30.0, alt_m=12.0)
            plan = tmp_path / "square.waypoints"  # Mission Planner's format: line 0 is home
            save_waypoints(mission, plan)
            child.sendline(f"wp load {plan}")
            sim.wait_statustext(f"Mission uploaded: {len(mission.items)} items", timeout=30)
            fence = tmp_path / "fence.txt"
            _wpl(fence, [(5003, 150.0, CMAC.lat_deg, CMAC.lon_deg, 0)])  # a circle of 150 m around home
            child.sendline(f"fence load {fence}")
            sim.wait_statustext("Geofence uploaded: 1 items", timeout=30)
            rally = tmp_path / "rally.txt"
            _wpl(rally, [(5100, 0, CMAC.lat_deg + 0.0002, CMAC.lon_deg, 20)])
            child.sendline(f"rally load {rally}")
            sim.wait_statustext("Rally points uploaded: 1 items", timeout=30)
            child.sendline("fence enable")
            child.expect("fence enabled", timeout=30)  # MAVProxy's own reading of SYS_STATUS's geofence bits
            child.sendline("param show FENCE_ENABLE")
            child.expect(r"FENCE_ENABLE\s+1")

            child.sendline("mode GUIDED")
            child.expect("GUIDED>", timeout=30)
            child.sendline("arm throttle")
            child.expect("ARMED", timeout=30)
            child.sendline("takeoff 10")
            sim_wait(lambda: sim.height() > 9.5, 60.0, "takeoff to 10 m")
            child.sendline("mode AUTO")
            child.expect("AUTO>", timeout=30)
            sim_wait(lambda: sim.messages.get("MISSION_CURRENT") is not None and
                     sim.messages["MISSION_CURRENT"].seq >= 3, 120.0, "the mission under way")
            assert sim.messages["MISSION_CURRENT"].seq >= 3  # counted with home at 0
            child.sendline("mode RTL")
            child.expect("RTL>", timeout=30)
            sim_wait(lambda: sim.height() > 19.0, 60.0, "the climb to RTL_ALT (30 m)")
            sim_wait(lambda: not sim.armed, 240.0, "landed and disarmed")
            child.expect("DISARMED", timeout=30)
            sim.sleep(1.0)
            end = sim.position
            # ArduCopter's RTL (RALLY_INCL_HOME 1) lands at the nearest of home and the rally points: the rally point
            # is ~22 m north of home, and which is nearer depends on where on the square MAVProxy's RTL came
            rally_n, rally_e, _ = LocalFrame(CMAC).to_ned(CMAC.lat_deg + 0.0002, CMAC.lon_deg, CMAC.alt_m)
            landed = min(math.hypot(end.n - n, end.e - e) for n, e in ((sim.start_position.n, sim.start_position.e),
                                                                          (rally_n, rally_e)))
            assert landed < 2.0, (end, rally_n, rally_e)
            assert abs(end.d - sim.start_position.d) < 0.3
            assert "geofence" not in sim.failsafes
        finally:
            child.sendeof()
            child.close(force=True)
