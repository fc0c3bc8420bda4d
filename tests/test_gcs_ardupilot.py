"""The ArduPilot flavour at the message level (issue 15), over its TCP server with pymavlink's ArduPilot dialect, as
a pymavlink script from ArduPilot's docs talks to ArduCopter SITL: identity, refused modes, PreArm, stream groups
(REQUEST_DATA_STREAM, SRn_*), ArduCopter parameter names, units and their persistence, missions with home at item 0
(float MISSION_ITEM both ways), GUIDED targets outside GUIDED refused; and `mission run --flavour ardupilot` flying a
Mission Planner file around ArduPilot SITL's home."""

import json
import math
import time
from pathlib import Path

import pytest

from quadsitl.geodesy import GeoPoint
from tools.mission_files import save_waypoints, square_mission
from tools.simulation import Simulation

pytestmark = pytest.mark.stack
CMAC = GeoPoint(-35.363261, 149.165230, 584.0)


class Client:
    """A pymavlink TCP client (ArduPilot dialect) that keeps the Simulation's truth flowing while it waits."""

    def __init__(self, sim):
        from pymavlink import mavutil

        self.sim = sim
        self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{sim.tcp_port}", dialect="ardupilotmega",
                                            source_system=245)
        self.m.wait_heartbeat(timeout=10)
        self.mav = self.m.mav
        self.texts = []
        self.seen = {}  # the latest of each type

    def recv(self, kind, condition=lambda m: True, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.m.recv_match(blocking=True, timeout=0.05)
            self.sim.pump()
            if msg is None:
                continue
            self.seen[msg.get_type()] = msg
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(msg.text)
            if msg.get_type() == kind and condition(msg):
                return msg
        raise AssertionError(f"no {kind} within {timeout:g} s (STATUSTEXTs: {self.texts[-5:]})")

    def said(self, fragment):
        """Whether a STATUSTEXT said `fragment` (long ones come in 50-character chunks)."""
        return fragment in "".join(self.texts)

    def wait_text(self, fragment, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not self.said(fragment):
            assert time.monotonic() < deadline, f"no STATUSTEXT {fragment!r} (got {self.texts[-5:]})"
            try:
                self.recv("STATUSTEXT", timeout=0.5)
            except AssertionError:
                pass

    def command(self, command, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.sim.sysid, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", lambda a: a.command == command).result

    def param(self, name):
        self.mav.param_request_read_send(self.sim.sysid, 1, name.encode(), -1)
        return self.recv("PARAM_VALUE", lambda m: m.param_id == name)

    def set_param(self, name, value):
        self.mav.param_set_send(self.sim.sysid, 1, name.encode(), value, 9)
        return self.recv("PARAM_VALUE", lambda m: m.param_id == name)

    def rate_hz(self, kind, seconds=2.0, settle_s=0.5):
        """The rate of `kind` in sim time (its time_boot_ms) over `seconds` of sim time, from `settle_s` after the
        first one that arrives (those sent before a rate request took effect may still be on their way)."""
        start = self.recv(kind).time_boot_ms + settle_s * 1000
        first = self.recv(kind)
        while first.time_boot_ms < start:
            first = self.recv(kind)
        last, n = first, 0
        while last.time_boot_ms - first.time_boot_ms < seconds * 1000:
            last, n = self.recv(kind), n + 1
        return n / ((last.time_boot_ms - first.time_boot_ms) / 1000.0)


def test_identity_modes_streams_params_and_missions_over_tcp():
    from pymavlink import mavutil

    with Simulation(flavour="ardupilot", instance=45, lockstep=True, seed=6, battery_soc=0.15) as sim:
        c = Client(sim)
        M = mavutil.mavlink
        hb = c.recv("HEARTBEAT", lambda h: h.get_srcSystem() == sim.sysid)
        assert (hb.autopilot, hb.type, hb.custom_mode) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR, 0)
        assert c.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
        version = c.seen.get("AUTOPILOT_VERSION") or c.recv("AUTOPILOT_VERSION")  # (it comes before the ACK)
        assert version.flight_sw_version >> 24 == 4
        assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        ekf = c.recv("EKF_STATUS_REPORT", lambda e: e.flags & M.EKF_PRED_POS_HORIZ_ABS, timeout=30)
        assert ekf.flags & M.EKF_ATTITUDE and not ekf.flags & M.EKF_CONST_POS_MODE

        # modes: ArduCopter's numbers; one we cannot fly refused with a clear line
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 13) == M.MAV_RESULT_DENIED  # SPORT
        assert c.said("Mode SPORT (13) not available")
        c.mav.set_mode_send(sim.sysid, 1, 7)  # CIRCLE, the SET_MODE message
        c.wait_text("Mode CIRCLE (7) not available")
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
        c.recv("HEARTBEAT", lambda h: h.custom_mode == 4 and h.get_srcSystem() == sim.sysid)
        assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_DENIED  # not armed
        # PreArm: the battery (15 %) is below the arming minimum; ARMING_CHECK 0 arms anyway, as ArduCopter does
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_DENIED
        assert any(t.startswith("PreArm: Battery 1") and t.endswith("% below 20%") for t in c.texts), c.texts[-5:]
        assert c.set_param("ARMING_CHECK", 0).param_value == 0
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
        # a GUIDED target in another mode: refused
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 5) == M.MAV_RESULT_ACCEPTED  # LOITER
        c.mav.mission_item_send(sim.sysid, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0,
                                0, 0, CMAC.lat_deg, CMAC.lon_deg, 10)
        assert c.recv("MISSION_ACK").type == M.MAV_MISSION_ERROR

        # streams: REQUEST_DATA_STREAM for one group (EXTRA1: ATTITUDE) at 2 Hz, POSITION off, for this client only
        c.mav.request_data_stream_send(sim.sysid, 1, M.MAV_DATA_STREAM_EXTRA1, 2, 1)
        c.mav.request_data_stream_send(sim.sysid, 1, M.MAV_DATA_STREAM_POSITION, 0, 0)
        assert c.rate_hz("ATTITUDE") == pytest.approx(2.0, rel=0.2)
        sim.sleep(0.5)
        t0 = sim.sim_time
        while sim.sim_time < t0 + 2.0:
            msg = c.m.recv_match(blocking=True, timeout=0.05)
            sim.pump()
            assert msg is None or msg.get_type() != "GLOBAL_POSITION_INT"
        assert sim.global_position() is not None  # the UDP link's rates are its own
        assert c.set_param("SR0_EXTRA1", 5).param_value == 5

        # parameters: ArduCopter names and units, C-cast floats, ranges in ArduPilot's units, kept per instance
        assert c.param("RTL_ALT").param_value == 3000 and c.param("WPNAV_SPEED").param_value == 500
        assert c.param("ANGLE_MAX").param_value == pytest.approx(3495, abs=1)
        assert c.param("FENCE_ACTION").param_value == 1 and c.param("FRAME_CLASS").param_value == 1
        assert c.set_param("WPNAV_SPEED", 700).param_value == 700
        assert c.set_param("WPNAV_SPEED", 99999).param_value == 700  # refused: the value in force echoed
        assert c.said("WPNAV_SPEED: 99999 outside 10..3000 cm/s")
        assert c.set_param("FENCE_ACTION", 9).param_value == 1
        c.mav.param_request_read_send(sim.sysid, 1, b"MPC_XY_CRUISE", -1)  # mapped: not there under its own name
        c.wait_text("unknown parameter 'MPC_XY_CRUISE'")
        assert c.param("EST_ATT_KP").param_value == pytest.approx(0.3)  # no ArduCopter name: its own
        state = Path(sim._run.state_dir)
        assert json.loads((state / "params.json").read_text())["MPC_XY_CRUISE"] == pytest.approx(7.0)
        assert json.loads((state / "params-ardupilot.json").read_text()) == {"ARMING_CHECK": 0.0, "SR0_EXTRA1": 5.0}

        # missions: home is item 0, both ways; float MISSION_ITEM requested with MISSION_REQUEST
        corners = [(20.0, 0.0), (20.0, 20.0)]
        items = [(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0)]
        items.append((1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_TAKEOFF, CMAC.lat_deg, CMAC.lon_deg, 10.0))
        for k, (north, east) in enumerate(corners):
            items.append((k + 2, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                          CMAC.lat_deg + north / 111_320.0,
                          CMAC.lon_deg + east / (111_320.0 * math.cos(math.radians(CMAC.lat_deg))), 10.0))
        c.mav.mission_count_send(sim.sysid, 1, len(items), 0)
        for _ in items:
            request = c.recv("MISSION_REQUEST")
            seq, frame, command, lat, lon, alt = items[request.seq]
            c.mav.mission_item_send(sim.sysid, 1, seq, frame, command, 0, 1, 0, 0, 0, 0, lat, lon, alt)
        assert c.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        assert c.said("Mission uploaded: 3 items")
        c.mav.mission_request_list_send(sim.sysid, 1, 0)
        assert c.recv("MISSION_COUNT").count == 4
        c.mav.mission_request_send(sim.sysid, 1, 0)
        home = c.recv("MISSION_ITEM", lambda m: m.seq == 0)
        assert abs(home.x - CMAC.lat_deg) < 1e-5 and abs(home.y - CMAC.lon_deg) < 1e-5 and abs(home.z - 584) < 1.0
        c.mav.mission_request_int_send(sim.sysid, 1, 3, 0)
        last = c.recv("MISSION_ITEM_INT", lambda m: m.seq == 3)
        assert last.command == M.MAV_CMD_NAV_WAYPOINT and abs(last.x - items[3][3] * 1e7) <= 40  # float32 degrees
        c.mav.mission_set_current_send(sim.sysid, 1, 2)
        assert c.recv("MISSION_CURRENT", lambda m: m.seq == 2).total == 3  # home not counted in the total

        # a burst of 40 requests in one write, then silence: more than a frame's share (16), all answered
        burst = bytearray()
        for index in range(40):
            burst += c.mav.param_request_read_encode(sim.sysid, 1, b"", index).pack(c.mav)
            c.mav.seq = (c.mav.seq + 1) % 256
        c.m.port.sendall(bytes(burst))
        answered = set()
        while len(answered) < 40:
            answered.add(c.recv("PARAM_VALUE", lambda m: m.param_index < 40, timeout=5).param_index)
        c.m.close()


def test_mission_run_flies_a_mission_planner_file_as_arducopter(tmp_path):
    from tools.mission_run import RunOptions, fly, format_report, load_test

    plan = tmp_path / "cmac.waypoints"
    save_waypoints(square_mission(CMAC, side_m=20.0, alt_m=10.0), plan)
    lines = plan.read_text().splitlines()
    lines[1] = "\t".join(lines[1].split("\t")[:8] + ["0", "0", "0", "1"])  # home unknown: Mission Planner's 0, 0, 0
    plan.write_text("\n".join(lines) + "\n")
    scenario, mission = load_test(plan)
    assert mission.home is None
    report = fly(scenario, mission, tmp_path / "run", RunOptions(flavour="ardupilot", log=False, plots=False,
                                                               quiet=True))
    assert report["flavour"] == "ardupilot" and report["passed"], format_report(report)
    assert "flown as ArduCopter (--flavour ardupilot)" in format_report(report)
    waypoints = next(ch for ch in report["checks"] if ch["name"] == "waypoints")
    assert waypoints["passed"] and waypoints["measured"].startswith("4/4 reached")


@pytest.mark.sim(flavour="ardupilot", instance=46)
def test_the_pytest_fixture_flies_the_ardupilot_flavour(sim):
    """The `sim` fixture with flavour="ardupilot": the Python API's commands go the ArduCopter way."""
    from pymavlink.dialects.v20 import common as M

    from autopilot.modes import Mode

    assert sim.mode == Mode.STABILIZED and sim.heartbeat().autopilot == 3
    assert sim.set_param("RTL_ALT", 1500) == 1500
    assert sim.set_mode(Mode.LOITER) == 0 and sim.heartbeat().custom_mode == 4  # GUIDED
    assert sim.takeoff(6.0) == M.MAV_RESULT_DENIED  # ArduCopter takes off armed only
    assert sim.arm() == 0 and sim.takeoff(6.0) == 0
    sim.wait_altitude(6.0, tolerance=0.4, timeout=30)

    # GUIDED position target (SET_POSITION_TARGET_LOCAL_NED, position only): flown to and held without a stream
    position_only = 0b0000_1111_1111_1000  # ignore velocity, acceleration, yaw, yaw rate
    here = sim.wait_message("LOCAL_POSITION_NED", timeout=5)
    sim.mav.mav.set_position_target_local_ned_send(0, sim.sysid, 1, M.MAV_FRAME_LOCAL_NED, position_only,
                                                   here.x + 12.0, here.y + 5.0, here.z, 0, 0, 0, 0, 0, 0, 0, 0)
    sim.wait_until(lambda: sim.horizontal_distance(12.0, 5.0) < 1.0, 40, "the position target")
    sim.sleep(4.0)  # past COM_OF_LOSS_T: a stream would have been lost by now; a GUIDED target is held
    assert sim.horizontal_distance(12.0, 5.0) < 1.0 and sim.heartbeat().custom_mode == 4
    # velocity targets: a stream (flown while it lasts, then the vehicle stops and holds, still in GUIDED)
    velocity_only = 0b0000_1111_1100_0111
    for _ in range(30):
        sim.mav.mav.set_position_target_local_ned_send(0, sim.sysid, 1, M.MAV_FRAME_LOCAL_NED, velocity_only,
                                                       0, 0, 0, 0.0, 2.0, 0, 0, 0, 0, 0, 0)
        sim.sleep(0.1)
    assert abs(sim.position.ve - 2.0) < 0.3 and abs(sim.position.vn) < 0.5
    silence = time.monotonic()  # the stream's loss is judged in wall time (COM_OF_LOSS_T, 1 s), as PX4 does
    sim.wait_until(lambda: time.monotonic() - silence > 1.5, 120, "1.5 s of wall time without setpoints")
    sim.sleep(3.0)
    assert math.hypot(sim.position.vn, sim.position.ve) < 0.3 and sim.heartbeat().custom_mode == 4

    assert sim.return_to_launch() == 0
    sim.wait_until(lambda: sim.height() > 14.5, 30, "the climb to RTL_ALT, 15 m")
    sim.wait_landed(timeout=90)
    assert sim.heartbeat().custom_mode == 6  # RTL through the landing


def test_signing_holds_on_the_tcp_link():
    """MAVLink 2 signing covers the TCP server as every ground link: unsigned requests ignored, signed ones obeyed,
    and what the vehicle sends there signed."""
    from autopilot.gcs.signing import key_from_text

    with Simulation(flavour="ardupilot", instance=48, lockstep=True, seed=2, signing_key="tcp secret") as sim:
        c = Client(sim)  # HEARTBEAT is accepted unsigned (ArduPilot's rule), so the client finds the vehicle
        c.mav.param_request_read_send(sim.sysid, 1, b"RTL_ALT", -1)
        c.wait_text("Unsigned or badly signed PARAM_REQUEST_READ ignored")
        assert "PARAM_VALUE" not in c.seen
        c.m.setup_signing(key_from_text("tcp secret"), sign_outgoing=True)
        assert c.param("RTL_ALT").param_value == 3000
        for _ in range(20):
            c.recv("ATTITUDE")
        signing = c.m.mav.signing  # counts since the key was set here
        assert signing.goodsig_count > 20 and signing.badsig_count == 0 and signing.unsigned_count == 0
        c.m.close()


def test_mission_run_judges_a_fenced_scenario_alike_as_arducopter(tmp_path):
    """The no-fly scenario (an exclusion circle on the route): as ArduCopter the fence is enabled for the uploaded
    fence only, a breach switches AUTO to RTL, and the checks see the same flight as with PX4."""
    from tools.mission_run import RunOptions, fly, format_report, load_test

    examples = Path(__file__).resolve().parents[1] / "examples"
    scenario, mission = load_test(examples / "square_nofly.toml")
    report = fly(scenario, mission, tmp_path / "run", RunOptions(flavour="ardupilot", log=False, plots=False,
                                                               quiet=True))
    assert report["passed"] and report["flight"]["failsafes"] == ["geofence"], format_report(report)
    altitude = next(ch for ch in report["checks"] if ch["name"] == "altitude")
    assert altitude["passed"]  # the RTL climb is not judged as a mission leg: it is RTL, not AUTO
