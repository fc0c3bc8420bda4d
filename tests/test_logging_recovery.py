"""A run killed with SIGKILL leaves logs our reader recovers up to about a second before the kill (issue 5)."""

import json
import signal
import subprocess
import sys
import time

import pytest

from tools.launch import VehicleProcesses, VehicleSpec, free_udp_port
from quadsitl.log.reader import FlightLogs
from quadsitl.mavlink import UdpLink

pytestmark = pytest.mark.stack


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    observer = UdpLink("truth", 255, 1, local=("127.0.0.1", 0))
    spec = VehicleSpec(speed=1.0, seed=2, script="arm; takeoff 3", simulator_port=free_udp_port(),
                       gcs_port=free_udp_port(), api_port=free_udp_port(), log_dir=str(tmp_path), quiet=True,
                       truth_out=[f"127.0.0.1:{observer.local[1]}"], log_rate=250.0)  # every frame
    procs = VehicleProcesses(spec, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).start()
    last_us = 0
    try:
        deadline = time.monotonic() + 30
        while last_us < 6_000_000:  # six seconds of flight at 1×, then the kill
            assert time.monotonic() < deadline and procs.poll() is None, "the vehicle did not run"
            if observer.wait(0.1):
                for msg, _ in observer.receive():
                    if msg.get_type() == "HIL_STATE_QUATERNION":
                        last_us = max(last_us, msg.time_usec)
        for _, proc in procs.processes:
            proc.send_signal(signal.SIGKILL)
        for _, proc in procs.processes:
            proc.wait(5)
    finally:
        procs.stop()
        observer.close()
    assert [proc.returncode for _, proc in procs.processes] == [-signal.SIGKILL] * 2

    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2
    logs = FlightLogs(files)
    truth_times = [rec.t_us for rec in logs.records({"/plant/truth"})]
    estimate_times = [rec.t_us for rec in logs.records({"/autopilot/estimate"})]
    assert all(not f.complete for f in logs.files) and len(logs.problems()) == 2
    assert "recovered" in logs.problems()[0]
    # every frame up to the end of what was recovered, and that end within a second of the kill
    assert truth_times == list(range(0, truth_times[-1] + 1, 4000))
    print(f"recovered truth up to {truth_times[-1] / 1e6:.3f} s, estimate {estimate_times[-1] / 1e6:.3f} s; "
          f"seen before the kill {last_us / 1e6:.3f} s")
    assert truth_times[-1] >= last_us - 1_000_000, (truth_times[-1], last_us)
    assert estimate_times[-1] >= last_us - 1_000_000, (estimate_times[-1], last_us)

    # the tools read the killed run, with a one-line warning per file
    done = subprocess.run([sys.executable, "-m", "tools", "log", "info", "--json", *map(str, files)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert len(done.stderr.strip().splitlines()) == 2 and "Traceback" not in done.stderr
    info = json.loads(done.stdout)
    assert info["channels"]["/plant/truth"] == len(truth_times)
