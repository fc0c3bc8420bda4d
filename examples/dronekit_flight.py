"""A DroneKit-Python flight in the style of DroneKit's own examples (simple_goto.py, mission_basic.py), against
`quadsitl up --flavour ardupilot`: connect, wait until armable, GUIDED, arm, take off, go to a point, read and set
parameters, fly a mission through vehicle.commands (upload, download, AUTO, next), then RTL home and land.

    quadsitl up --flavour ardupilot --lockstep &
    python examples/dronekit_flight.py tcp:127.0.0.1:5760

Each step prints one JSON line (tests/test_gcs_dronekit.py reads them); exit 0 when the vehicle is home, disarmed.
"""

import json
import math
import sys
import time

from dronekit import Command, LocationGlobalRelative, VehicleMode, connect
from pymavlink import mavutil


def say(step, **values):
    print(json.dumps({"step": step, **values}), flush=True)


def distance_m(a, b):
    dlat, dlon = b.lat - a.lat, b.lon - a.lon
    return math.hypot(dlat * 111_320.0, dlon * 111_320.0 * math.cos(math.radians(a.lat)))


def offset(origin, north, east, alt):
    lat = origin.lat + north / 111_320.0
    lon = origin.lon + east / (111_320.0 * math.cos(math.radians(origin.lat)))
    return LocationGlobalRelative(lat, lon, alt)


def wait(what, predicate, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            say("timeout", waiting_for=what)
            sys.exit(1)
        time.sleep(0.2)


def main(url):
    vehicle = connect(url, wait_ready=True, timeout=60)
    say("connected", version=str(vehicle.version), mode=vehicle.mode.name, autopilot=vehicle._autopilot_type)
    wait("is_armable", lambda: vehicle.is_armable)
    say("armable", ekf_ok=vehicle.ekf_ok, fix=vehicle.gps_0.fix_type)

    say("params", RTL_ALT=vehicle.parameters["RTL_ALT"], WPNAV_SPEED=vehicle.parameters["WPNAV_SPEED"],
        ANGLE_MAX=vehicle.parameters["ANGLE_MAX"])
    vehicle.parameters["WPNAV_SPEED"] = 800  # cm/s
    vehicle.parameters["RTL_ALT"] = 2000  # cm
    wait("parameter set", lambda: vehicle.parameters["WPNAV_SPEED"] == 800 and vehicle.parameters["RTL_ALT"] == 2000)
    say("params_set", WPNAV_SPEED=vehicle.parameters["WPNAV_SPEED"], RTL_ALT=vehicle.parameters["RTL_ALT"])

    cmds = vehicle.commands
    cmds.download()
    cmds.wait_ready()
    home = vehicle.home_location
    say("home", lat=home.lat, lon=home.lon, alt=home.alt)

    vehicle.mode = VehicleMode("GUIDED")
    wait("GUIDED", lambda: vehicle.mode.name == "GUIDED")
    vehicle.armed = True
    wait("armed", lambda: vehicle.armed)
    say("armed", mode=vehicle.mode.name)
    vehicle.simple_takeoff(10)
    wait("10 m", lambda: vehicle.location.global_relative_frame.alt >= 9.5)
    say("took_off", alt=vehicle.location.global_relative_frame.alt, mode=vehicle.mode.name)

    target = offset(home, 30.0, 20.0, 15.0)
    vehicle.simple_goto(target)
    wait("goto target", lambda: distance_m(vehicle.location.global_frame, target) < 1.5
         and abs(vehicle.location.global_relative_frame.alt - 15.0) < 1.0)
    say("goto", distance=distance_m(vehicle.location.global_frame, target),
        alt=vehicle.location.global_relative_frame.alt)

    # a mission, as mission_basic.py builds it: a takeoff (ignored in flight), then a square
    cmds.clear()
    frame = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    cmds.add(Command(0, 0, 0, frame, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, 12))
    corners = [(-20.0, -20.0), (-20.0, 20.0), (20.0, 20.0), (20.0, -20.0)]
    for north, east in corners:
        point = offset(home, north, east, 12.0)
        cmds.add(Command(0, 0, 0, frame, mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0,
                         point.lat, point.lon, point.alt))
    cmds.upload()
    cmds.download()
    cmds.wait_ready()
    say("mission", count=cmds.count, commands=[c.command for c in cmds])

    vehicle.mode = VehicleMode("AUTO")
    wait("AUTO", lambda: vehicle.mode.name == "AUTO")
    wait("waypoint 3", lambda: cmds.next >= 3)
    say("next_reached", next=cmds.next)
    cmds.next = 5  # skip to the last corner
    wait("next set to 5", lambda: cmds.next == 5, timeout=20)
    last = offset(home, *corners[-1], 12.0)
    wait("last corner", lambda: distance_m(vehicle.location.global_frame, last) < 3.0)
    say("next_set", next=cmds.next, distance=distance_m(vehicle.location.global_frame, last))

    vehicle.mode = VehicleMode("RTL")
    wait("RTL", lambda: vehicle.mode.name == "RTL")
    wait("climb to RTL_ALT", lambda: vehicle.location.global_relative_frame.alt >= 19.0)
    say("rtl_climb", alt=vehicle.location.global_relative_frame.alt)
    wait("landed and disarmed", lambda: not vehicle.armed, timeout=240)
    say("landed", distance_home=distance_m(vehicle.location.global_frame, home), mode=vehicle.mode.name,
        alt=vehicle.location.global_relative_frame.alt)
    vehicle.close()


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tcp:127.0.0.1:5760")
