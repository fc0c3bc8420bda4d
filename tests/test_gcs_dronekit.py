"""DroneKit-Python (dronekit2) flies the ArduPilot flavour as it flies ArduCopter SITL (issue 15): a script in the
style of DroneKit's own examples (examples/dronekit_flight.py), run as its users run it, in its own process, connected
to the vehicle's MAVLink TCP server. What it reports is checked against the plant's ground truth."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tools.simulation import Simulation

pytest.importorskip("dronekit")  # the test extra installs dronekit2
pytestmark = pytest.mark.stack
SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "dronekit_flight.py"
CMAC = (-35.363261, 149.165230, 584.0)


def run_client(sim, command: list[str], timeout: float = 400.0) -> str:
    """Run a ground client's own process to its end while the Simulation takes in the truth; its output (stdout)."""
    import tempfile
    import time

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(command, stdout=out, stderr=err, text=True)
        deadline = time.monotonic() + timeout
        try:
            while proc.poll() is None and time.monotonic() < deadline:
                sim.pump(0.05)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        out.seek(0)
        err.seek(0)
        text = out.read()
        assert proc.returncode == 0, text[-3000:] + err.read()[-3000:] + sim.output_text()
        return text


def test_dronekit_flies_guided_mission_and_rtl_over_tcp():
    with Simulation(flavour="ardupilot", instance=42, lockstep=True, seed=3) as sim:
        out = run_client(sim, [sys.executable, str(SCRIPT), f"tcp:127.0.0.1:{sim.tcp_port}"])
        steps = {}
        for line in out.splitlines():
            if line.startswith("{"):
                record = json.loads(line)
                steps[record.pop("step")] = record
        assert steps["connected"]["autopilot"] == 3 and steps["connected"]["mode"] == "STABILIZE"  # ARDUPILOTMEGA
        assert steps["armable"]["ekf_ok"] and steps["armable"]["fix"] >= 3  # EKF_STATUS_REPORT and GPS
        # ArduCopter names and units: RTL_ALT cm, WPNAV_SPEED cm/s, ANGLE_MAX centidegrees
        assert steps["params"]["RTL_ALT"] == pytest.approx(3000)
        assert steps["params"]["WPNAV_SPEED"] == pytest.approx(500)
        assert steps["params"]["ANGLE_MAX"] == pytest.approx(3500, abs=10)
        # home at CMAC (no --home given), from item 0 of the downloaded mission
        assert abs(steps["home"]["lat"] - CMAC[0]) < 1e-5 and abs(steps["home"]["lon"] - CMAC[1]) < 1e-5
        assert abs(steps["home"]["alt"] - CMAC[2]) < 1.0
        assert steps["armed"]["mode"] == "GUIDED" and steps["took_off"]["alt"] >= 9.5
        assert steps["goto"]["distance"] < 1.5
        assert steps["mission"] == {"count": 5, "commands": [22, 16, 16, 16, 16]}  # home (item 0) not counted
        assert steps["next_reached"]["next"] >= 3 and steps["next_set"]["next"] == 5
        assert steps["rtl_climb"]["alt"] >= 19.0  # RTL_ALT set to 2000 cm
        assert steps["landed"]["mode"] == "RTL" and steps["landed"]["distance_home"] < 2.0
        # the truth: it flew, climbed to RTL_ALT, and came down at home
        heights = [sim.start_position.d - s.d for s in sim.truth]
        assert max(heights) > 18.0
        end = sim.position
        assert math.hypot(end.n - sim.start_position.n, end.e - sim.start_position.e) < 2.0
        assert abs(end.d - sim.start_position.d) < 0.3
        assert not sim.armed
