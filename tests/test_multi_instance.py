"""`quadsitl up --instances N`: N vehicles, each with its own processes, ports and system id, in one ground station."""

import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from tools.launch import free_udp_port

pytestmark = pytest.mark.stack


def test_two_vehicles_appear_separately_and_stop_cleanly():
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    up = subprocess.Popen([sys.executable, "-m", "tools", "up", "--instances", "2", "--instance", "20",
                           "--lockstep", "--no-log", "--gcs-port", str(port), "--script", "arm; takeoff 3; hold 1000"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen: dict[int, set[int]] = {}
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (len(seen) == 2 and all(len(v) > 1 for v in seen.values())):
            msg = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
            if msg is not None and msg.relative_alt > 2500:
                seen.setdefault(msg.get_srcSystem(), set()).add(msg.time_boot_ms)
        assert set(seen) == {21, 22}, seen  # instance 20 → sysid 21, instance 21 → sysid 22
        up.send_signal(signal.SIGTERM)
        out, _ = up.communicate(timeout=30)
    finally:
        if up.poll() is None:
            up.kill()
        gcs.close()
    assert up.returncode == 0, out
    assert "simulator udp 127.0.0.1:4580" in out and "simulator udp 127.0.0.1:4581" in out
    leftover = subprocess.run(["pgrep", "-f", " -m (sitl --airframe default|autopilot --params [^ ]+) --instance 2[01]"],
                              capture_output=True, text=True).stdout
    assert not leftover.strip(), f"processes left behind: {leftover}"


def test_free_ports_stay_out_of_the_ephemeral_range_and_are_not_handed_out_twice():
    # A port the OS picked (bind to 0) can be handed to another bind-to-0 before the child binds it; CI saw a plant
    # refuse its port that way. Ports from below the ephemeral range cannot be taken so.
    low, _ = (int(v) for v in open("/proc/sys/net/ipv4/ip_local_port_range").read().split())
    ports = [free_udp_port() for _ in range(200)]
    assert len(set(ports)) == len(ports)
    assert all(1024 < p < low for p in ports), [p for p in ports if not 1024 < p < low]
