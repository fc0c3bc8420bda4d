"""The ground interface as QGroundControl drives it, with pymavlink: identity, parameters, missions, modes, commands,
and every refusal (issue 4)."""

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.modes import Mode
from autopilot.params import BY_NAME, DEFINITIONS, INT
from quadsitl.mission_items import FENCE, MISSION, MissionItem, global_waypoint
from tools.simulation import Simulation

pytestmark = pytest.mark.stack


@pytest.fixture(scope="module")
def sim():
    with Simulation(lockstep=True, seed=5) as s:
        yield s


def _square(sim, side=15.0, height=10.0):
    corners = [sim.offset_to_global(n, e) for n, e in ((side, 0.0), (side, side), (0.0, side), (0.0, 0.0))]
    items = [MissionItem(M.MAV_CMD_NAV_TAKEOFF, z=height)]
    items += [global_waypoint(lat, lon, height, acceptance_m=1.0) for lat, lon in corners]
    return items


def test_frames_are_numbered_so_a_ground_station_sees_no_packet_loss(sim):
    # pymavlink (MAVProxy's link statistics) and QGC count lost packets from gaps in each sender's sequence number
    sim.sleep(1.0)
    first = sim.mav.mav_count
    sim.sleep(2.0)
    assert sim.mav.mav_count - first > 100
    assert sim.mav.packet_loss() < 1.0, f"{sim.mav.mav_loss} lost of {sim.mav.mav_count}"


def test_identity_heartbeat_and_autopilot_version(sim):
    hb = sim.heartbeat()
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.get_srcComponent() == 1 and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert Mode.from_custom_mode(hb.custom_mode) is not None
    version = sim.request("AUTOPILOT_VERSION")
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE):
        assert version.capabilities & bit
    assert version.flight_sw_version >> 24 >= 1  # PX4 ≥ 1.x, so QGC's PX4 plugin takes it


def test_full_parameter_list_is_consistent_and_bytewise(sim):
    values = sim.collect("PARAM_VALUE")
    sim.mav.mav.param_request_list_send(sim.sysid, 1)
    sim.wait_until(lambda: len(values) >= len(DEFINITIONS), 10.0, "all parameters")
    got = {m.param_index: (m.param_id, m.param_value, m.param_type, m.param_count) for m in values}
    assert len(values) == len(DEFINITIONS)
    assert sorted(got) == list(range(len(DEFINITIONS)))
    counts = {count for _, _, _, count in got.values()}
    assert counts == {len(DEFINITIONS)}
    for index, (name, value, kind, _) in got.items():
        d = BY_NAME[name]
        assert DEFINITIONS[index].name == name and len(name) <= 16
        if d.kind == INT:
            assert kind == M.MAV_PARAM_TYPE_INT32
            assert struct.unpack("<i", struct.pack("<f", value))[0] == int(d.default) or name == "MAV_SYS_ID"
        else:
            assert kind == M.MAV_PARAM_TYPE_REAL32 and value == pytest.approx(d.default, rel=1e-6)


def test_param_set_read_and_refusals(sim):
    assert sim.set_param("MPC_XY_CRUISE", 4.5) == pytest.approx(4.5)
    sim.mav.mav.param_request_read_send(sim.sysid, 1, b"MPC_XY_CRUISE", -1)
    assert sim.wait_message("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE").param_value == pytest.approx(4.5)
    # out of range and not finite: refused, the current value echoed, the reason in a STATUSTEXT
    assert sim.set_param("MPC_XY_CRUISE", 1000.0) == pytest.approx(4.5)
    sim.wait_statustext("MPC_XY_CRUISE: 1000 outside")
    assert sim.set_param("MPC_XY_CRUISE", float("nan")) == pytest.approx(4.5)
    sim.wait_statustext("is not finite")
    assert sim.set_param("NAV_DLL_ACT", 2) == 2 and sim.set_param("NAV_DLL_ACT", 0) == 0  # integers, bytewise
    sim.mav.mav.param_set_send(sim.sysid, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    sim.wait_statustext("unknown parameter 'NO_SUCH_PARAM'")


def test_refusals_of_unknown_commands_and_impossible_modes(sim):
    sim.wait_ready()
    assert sim.command(12345) == M.MAV_RESULT_UNSUPPORTED
    assert sim.command(M.MAV_CMD_REQUEST_MESSAGE, 9999) == M.MAV_RESULT_UNSUPPORTED
    assert sim.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9, 0) == M.MAV_RESULT_DENIED
    assert sim.command(M.MAV_CMD_DO_SET_MODE, 0, 4, 3) == M.MAV_RESULT_DENIED  # not a custom mode
    assert sim.set_mode(Mode.MISSION) == M.MAV_RESULT_DENIED
    sim.wait_statustext("no mission uploaded")
    assert sim.set_mode(Mode.OFFBOARD) == M.MAV_RESULT_DENIED
    sim.wait_statustext("no offboard setpoint stream")
    assert sim.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, float("nan"), 47.0, 8.0, 500.0) == \
        M.MAV_RESULT_TEMPORARILY_REJECTED  # not flying
    sim.wait_statustext("DO_REPOSITION refused: not flying")


def test_mission_upload_errors_keep_the_previous_mission(sim):
    sim.wait_ready()
    good = _square(sim)
    assert sim.upload(good) == M.MAV_MISSION_ACCEPTED
    assert [i.command for i in sim.download()] == [i.command for i in good]
    bad_cases = [
        (good[:2] + [MissionItem(31000, x=good[1].x, y=good[1].y, z=10)], M.MAV_MISSION_UNSUPPORTED),
        (good[:2] + [MissionItem(M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_LOCAL_NED, x=1, y=1, z=-10)],
         M.MAV_MISSION_UNSUPPORTED_FRAME),
        (good[:2] + [global_waypoint(95.0, 8.5, 10)], M.MAV_MISSION_INVALID_PARAM5_X),
        (good[:2] + [global_waypoint(47.0, 200.0, 10)], M.MAV_MISSION_INVALID_PARAM6_Y),
        (good[:1] + [MissionItem(M.MAV_CMD_DO_JUMP, frame=M.MAV_FRAME_MISSION, param1=7, param2=1)],
         M.MAV_MISSION_INVALID_PARAM1),
    ]
    for items, expected in bad_cases:
        assert sim.upload(items) == expected
    # an item out of sequence
    sim.messages.pop("MISSION_ACK", None)
    sim.mav.mav.mission_count_send(sim.sysid, 1, 3, MISSION)
    sim.wait_message("MISSION_REQUEST_INT", lambda m: m.seq == 0)
    sim.mav.mav.send(good[2].with_seq(2).to_message(sim.sysid, 1))
    assert sim.wait_message("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    # too many items
    sim.mav.mav.mission_count_send(sim.sysid, 1, 60000, MISSION)
    assert sim.wait_message("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    assert [i.command for i in sim.download()] == [i.command for i in good]  # unchanged
    downloaded = sim.download()
    assert all(a.matches(b.with_seq(k)) for k, (a, b) in enumerate(zip(downloaded, good)))


def test_geofence_upload_and_unsupported_list(sim):
    lat, lon = sim.offset_to_global(0, 0)
    fence = [MissionItem(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=M.MAV_FRAME_GLOBAL, x=int(lat * 1e7),
                         y=int(lon * 1e7), param1=300.0, mission_type=FENCE)]
    assert sim.upload(fence, FENCE) == M.MAV_MISSION_ACCEPTED
    assert len(sim.download(FENCE)) == 1
    bad = [MissionItem(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=M.MAV_FRAME_GLOBAL, x=int(lat * 1e7),
                       y=int(lon * 1e7), param1=-5.0, mission_type=FENCE)]
    assert sim.upload(bad, FENCE) == M.MAV_MISSION_INVALID_PARAM1
    assert sim.upload([], FENCE) == M.MAV_MISSION_ACCEPTED  # cleared


def test_set_mode_message_arm_takeoff_mission_rtl(sim):
    sim.wait_ready()
    # QGC's PX4 plugin sends the SET_MODE message (no ACK) and watches the heartbeat
    sim.mav.mav.set_mode_send(sim.sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.LOITER.custom_mode)
    sim.wait_mode(Mode.LOITER)
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    sim.wait_armed()
    home = sim.home_position()
    # QGC's takeoff: NAV_TAKEOFF with param7 = AMSL altitude
    assert sim.command(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, float("nan"), float("nan"), float("nan"),
                       home.altitude / 1000.0 + 6.0) == M.MAV_RESULT_ACCEPTED
    sim.wait_altitude(6.0, tolerance=0.4, timeout=30)
    assert sim.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert sim.disarm() == M.MAV_RESULT_DENIED  # in the air, not forced
    assert sim.upload(_square(sim, side=12.0, height=8.0)) == M.MAV_MISSION_ACCEPTED
    sim.reached.clear()
    assert sim.start_mission() == M.MAV_RESULT_ACCEPTED
    sim.wait_mode(Mode.MISSION)
    sim.wait_mission_item(4, timeout=90)
    assert sim.reached[-5:] == [0, 1, 2, 3, 4]
    current = sim.wait_message("MISSION_CURRENT")
    assert current.total == 5
    assert sim.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    sim.wait_mode(Mode.RTL)
    sim.wait_landed(timeout=120)
    end = sim.position
    assert math.hypot(end.n - sim.start_position.n, end.e - sim.start_position.e) < 1.0
    assert sim.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2) == M.MAV_RESULT_UNSUPPORTED


def test_timesync_and_message_interval(sim):
    sim.wait_until(lambda: sim.sim_time > 0.1, 5.0, "the simulation clock running")
    sim.mav.mav.timesync_send(0, 123456789)
    reply = sim.wait_message("TIMESYNC", lambda m: m.ts1 == 123456789)
    assert reply.tc1 >= 100_000_000  # our clock: simulation time, in ns
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 10_000) == M.MAV_RESULT_ACCEPTED
    attitudes = sim.collect("ATTITUDE")
    sim.wait_until(lambda: len(attitudes) >= 100, 5.0, "100 ATTITUDE messages")
    times = [m.time_boot_ms for m in attitudes[20:]]
    rate = (len(times) - 1) / ((times[-1] - times[0]) / 1000.0)
    assert rate == pytest.approx(100.0, rel=0.1)  # 100 Hz of sim time, from the messages' own timestamps
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0) == M.MAV_RESULT_ACCEPTED
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_UNSUPPORTED


def test_reboot_when_disarmed_keeps_parameters(sim):
    sim.wait_armed(False, timeout=30)
    cruise = sim.set_param("MPC_XY_CRUISE", 6.5)
    assert sim.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == M.MAV_RESULT_ACCEPTED
    sim.wait_statustext("Rebooting the autopilot")
    sim.wait_ready(timeout=60)
    sim.mav.mav.param_request_read_send(sim.sysid, 1, b"MPC_XY_CRUISE", -1)
    assert sim.wait_message("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE").param_value == pytest.approx(
        cruise)


def test_force_arm_and_arming_denied_reason():
    with Simulation(lockstep=True, seed=6) as sim:
        assert sim.arm() == M.MAV_RESULT_DENIED  # at t ≈ 0: the estimator has not converged
        sim.wait_statustext("Arming denied:")
        assert sim.arm(force=True) == M.MAV_RESULT_ACCEPTED
        sim.wait_armed()
        assert sim.disarm(force=True) == M.MAV_RESULT_ACCEPTED
