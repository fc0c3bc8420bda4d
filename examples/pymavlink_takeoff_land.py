"""Take off and land a `quadsitl up` vehicle with plain pymavlink, optionally beside CPU hogs (a busy laptop).

    python examples/pymavlink_takeoff_land.py --speed 2 --hogs 2

Starts `quadsitl up --speed S --no-log` with its GCS telemetry on a free port, waits for the vehicle, takes off to
MIS_TAKEOFF_ALT, lands, stops `up` with Ctrl-C's SIGINT, and prints the plant's stop line (factor achieved, link
losses, touchdown speed). Exit 0 when it took off, landed and disarmed with no simulator-link loss.
"""

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import time

from pymavlink import mavutil

M = mavutil.mavlink


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", default="2", help="up's --speed (default 2)")
    p.add_argument("--hogs", type=int, default=0, help="busy-loop processes beside the vehicle (default 0)")
    args = p.parse_args()
    port = free_port()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hogs)]
    up = subprocess.Popen([sys.executable, "-m", "tools", "up", "--speed", args.speed, "--no-log", "--instance", "61",
                           "--gcs-port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          start_new_session=True)
    started, flew = time.monotonic(), False
    try:
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        m.wait_heartbeat(timeout=120)
        print(f"first HEARTBEAT after {time.monotonic() - started:.1f} s", flush=True)
        while m.recv_match(type="HEARTBEAT", blocking=True, timeout=120).system_status == M.MAV_STATE_BOOT:
            pass
        print(f"vehicle ready after {time.monotonic() - started:.1f} s", flush=True)
        m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=60)  # sent once the position is valid
        print(f"position valid after {time.monotonic() - started:.1f} s", flush=True)

        def command(cmd, *params):
            m.mav.command_long_send(m.target_system, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
            return ack.result if ack else None

        def heartbeat():
            m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)

        heartbeat()
        nan = float("nan")
        print("takeoff:", command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan),
              "arm:", command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        top, deadline = 0.0, time.monotonic() + 60
        while time.monotonic() < deadline and top < 2.3:
            heartbeat()
            g = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
            top = max(top, g.relative_alt / 1000 if g else 0.0)
        print(f"climbed to {top:.2f} m", flush=True)
        time.sleep(2)
        print("land:", command(M.MAV_CMD_NAV_LAND))
        armed, deadline = True, time.monotonic() + 90
        while armed and time.monotonic() < deadline:
            heartbeat()
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            if hb and hb.get_srcSystem() == m.target_system:
                armed = bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        flew = top > 2.0 and not armed
        print("landed and disarmed" if not armed else "still armed", flush=True)
    finally:
        os.killpg(up.pid, signal.SIGINT)
        out, _ = up.communicate(timeout=60)
        for hog in hogs:
            hog.kill()
    stop = [line for line in out.splitlines() if "stopped:" in line]
    print(stop[-1] if stop else out[-2000:])
    losses = re.search(r"link_losses (\d+)", stop[-1]) if stop else None
    return 0 if flew and losses and losses.group(1) == "0" and up.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
