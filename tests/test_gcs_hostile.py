"""Hostile and broken ground input (issue 16): every handler fed NaN, ±inf, ±1e38, the smallest float and the type
limits directly, and a flood of random bytes, mutated frames and hostile values at the GCS and API ports of a vehicle
that hovers, which must go on hovering."""

import argparse
import math
import random
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot import envelope as env
from autopilot.gcs import telemetry
from autopilot.modes import LandedState, Mode
from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.mavlink import codec
from tools.launch import free_udp_port
from tools.simulation import Simulation

NONSENSE_FLOATS = (math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4028234e38)  # no field means these as numbers
# the smallest float is nonsense as a speed but a legal zero as a position: a DO_REPOSITION to 0 m is obeyed (as PX4
# and ArduPilot obey it), so the flood, whose vehicle must not move, sends NONSENSE_FLOATS only
HOSTILE_FLOATS = NONSENSE_FLOATS + (1.4e-45, -1.4e-45)
INT_LIMITS = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
              "uint32_t": (0, 2 ** 32 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint64_t": (0, 2 ** 64 - 1),
              "int64_t": (-2 ** 63, 2 ** 63 - 1)}
SYSID = 1
NAN = math.nan
# commands whose parameters are all "unchanged" (NaN) or hostile: NAV_LAND and RTL are obeyed with any parameters
# (they have none that matter), so the flood leaves them out; the unit test feeds them too
FLIGHT_ENDING = (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)


def templates(commands) -> list:
    """One sane message of every family the vehicle handles (SETUP_SIGNING aside), for SYSID."""
    t = SYSID
    wp = dict(target_system=t, target_component=1, seq=0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
              command=M.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1, param1=0.0, param2=1.0, param3=0.0,
              param4=NAN, x=474_000_000, y=85_000_000, z=10.0, mission_type=0)
    out = [M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3),
           M.MAVLink_set_mode_message(t, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0xFFFFFFFF),
           M.MAVLink_param_request_list_message(t, 1),
           M.MAVLink_param_request_read_message(t, 1, b"MPC_XY_CRUISE", -1),
           M.MAVLink_param_set_message(t, 1, b"MPC_XY_CRUISE", 5.0, M.MAV_PARAM_TYPE_REAL32),
           M.MAVLink_param_set_message(t, 1, b"NAV_DLL_ACT", 0.0, M.MAV_PARAM_TYPE_INT32),
           M.MAVLink_mission_count_message(t, 1, 1, 0),
           M.MAVLink_mission_item_int_message(**wp),
           M.MAVLink_mission_item_int_message(**dict(wp, command=M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                                                     param1=500.0, mission_type=1)),
           M.MAVLink_mission_item_message(**dict(wp, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=47.4, y=8.5)),
           M.MAVLink_mission_request_list_message(t, 1, 0),
           M.MAVLink_mission_request_int_message(t, 1, 0, 0),
           M.MAVLink_mission_request_message(t, 1, 0, 0),
           M.MAVLink_mission_ack_message(t, 1, 0, 0),
           M.MAVLink_mission_clear_all_message(t, 1, 2),
           M.MAVLink_mission_set_current_message(t, 1, 0),
           M.MAVLink_set_position_target_local_ned_message(0, t, 1, M.MAV_FRAME_LOCAL_NED, 0, 0.0, 0.0, -10.0, 0.0,
                                                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
           M.MAVLink_set_position_target_global_int_message(0, t, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0,
                                                            474_000_000, 85_000_000, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                            0.0, 0.0, 0.0),
           M.MAVLink_set_attitude_target_message(0, t, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5),
           M.MAVLink_set_attitude_target_message(0, t, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.1, 0.1, 0.1, 0.5),
           M.MAVLink_manual_control_message(t, 0, 0, 500, 0, 0),
           M.MAVLink_timesync_message(0, 1),
           M.MAVLink_request_data_stream_message(t, 1, 0, 4, 1)]
    for command in commands:
        out.append(M.MAVLink_command_long_message(t, 1, command, 0, *[NAN] * 7))
        out.append(M.MAVLink_command_int_message(t, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 0,
                                                 *[NAN] * 4, 0, 0, NAN))
    out.append(M.MAVLink_command_long_message(t, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 1e5, *[NAN] * 5))
    out.append(M.MAVLink_command_long_message(t, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 5.0, *[NAN] * 5))
    out.append(M.MAVLink_command_long_message(t, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, NAN, NAN, NAN, 47.4, 8.5, 500.0))
    return out


def _copy(template, **changes):
    fields = {n: getattr(template, f"_{n}_raw", getattr(template, n)) for n in template.fieldnames}
    return type(template)(**{**fields, **changes})


def variants(template, floats=HOSTILE_FLOATS):
    """The template with one field at a time hostile: each float field every value of `floats`, each integer
    field its type's limits, each array element likewise, char fields random bytes."""
    rng = random.Random(template.get_msgId())
    for name, kind in zip(template.fieldnames, template.fieldtypes):
        if name in ("target_system",):
            continue
        value = getattr(template, name)
        if kind == "char":
            candidates = [bytes(rng.randrange(256) for _ in range(16)), b"\xff" * 16, b""]
        elif kind in ("float", "double"):
            candidates = floats
        else:
            candidates = INT_LIMITS[kind]
        for bad in candidates:
            if isinstance(value, list) and kind != "char":
                for k in range(len(value)):
                    yield _copy(template, **{name: value[:k] + [bad] + value[k + 1:]})
            else:
                yield _copy(template, **{name: bad})


def packs(msg) -> bool:
    """The message survives pymavlink's packing (a value outside its type's range does not)."""
    try:
        msg.pack(codec(255, 190))
        return True
    except (struct.error, OverflowError, TypeError, ValueError):
        return False


def _frame(msg, mav) -> bytes:
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return data


# --- unit level: every handler, in-process ----------------------------------------------------------------------
def _autopilot():
    from autopilot.main import add_arguments, build_autopilot

    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["--no-param-file", "--quiet", "--no-log", "--gcs-port", str(free_udp_port()),
                         "--api-port", str(free_udp_port()), "--estimator", "truth"])
    ap = build_autopilot(args)
    est = ap.estimator.estimate
    est.origin = GeoPoint(47.4, 8.5, 500.0)
    est.frame = LocalFrame(est.origin)
    est.position[:] = [1.0, 2.0, -10.0]
    est.attitude_ok = est.position_ok = est.gps_ok = est.imu_ok = True
    ap.last_us = 20_000_000
    c = ap.commander
    c.home, c.armed, c.landed, c.mode = (0.0, 0.0, 0.0), True, LandedState.IN_AIR, Mode.LOITER
    return ap


def _finite_state(ap) -> list[str]:
    """What in the autopilot's state is not finite or beyond the envelope (should be nothing)."""
    c, bad = ap.commander, []
    if c.home is not None and (not all(math.isfinite(v) for v in c.home) or
                               abs(c.home[2]) > env.MAX_ALTITUDE_M + 1000 or math.hypot(*c.home[:2]) > 2e5):
        bad.append(f"home {c.home}")
    target = getattr(c.task, "target", None)
    if target is not None and not all(math.isfinite(v) and abs(v) < 2e5 for v in target):
        bad.append(f"task target {target}")
    speed = getattr(c.task, "speed", None)
    if speed is not None and not env.MIN_SPEED_M_S <= speed <= env.MAX_SPEED_M_S:
        bad.append(f"task speed {speed}")
    if c.speed_override is not None and not env.MIN_SPEED_M_S <= c.speed_override <= env.MAX_SPEED_M_S:
        bad.append(f"speed override {c.speed_override}")
    sp = c.offboard_setpoint
    if sp is not None:
        for name in ("position", "velocity", "acceleration", "q", "body_rates"):
            for v in getattr(sp, name, None) or ():
                if math.isinf(v) or abs(v) > 2e5:
                    bad.append(f"offboard {name} {v}")
        for name in ("yaw", "yaw_rate", "thrust"):
            v = getattr(sp, name, 0.0)
            if math.isinf(v) or abs(v) > 100:
                bad.append(f"offboard {name} {v}")
    for name in ap.params.names():
        if not math.isfinite(ap.params[name]):
            bad.append(f"param {name}")
    for name, (builder, _) in telemetry.STREAMS.items():
        msg = builder(ap)
        if msg is not None:
            try:
                msg.pack(codec(1, 1))
            except Exception as exc:
                bad.append(f"{name} does not pack: {exc}")
    return bad


def test_every_handler_refuses_hostile_values_without_raising():
    ap = _autopilot()
    gcs = ap.gcs
    source = (gcs.links[0], ("127.0.0.1", free_udp_port()))
    fed = 0
    for template in templates(_autopilot_commands()):
        assert packs(template), template
        gcs.dispatch(template, source)
        for msg in variants(template):
            if not packs(msg):
                continue  # a value its type cannot carry never arrives
            if msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM"):
                gcs.dispatch(M.MAVLink_mission_count_message(SYSID, 1, 1, msg.mission_type), source)
            gcs.dispatch(msg, source)
            fed += 1
            assert gcs.handler_errors == 0, f"{msg} raised (see the STATUSTEXT): {ap.commander.events[-1].text}"
            problems = _finite_state(ap)
            assert not problems, f"after {msg}: {problems}"
            ap.commander.mode, ap.commander.armed = Mode.LOITER, True  # keep every path reachable
            ap.commander.landed = LandedState.IN_AIR
        gcs.service(ap.last_us)
        gcs.send_due()
        ap.last_us += 4000
    assert fed > 1500
    # SETUP_SIGNING with hostile timestamps: taken (no key yet, as ArduPilot), never a crash
    from autopilot.gcs.signing import Signing

    Signing().attach(gcs)
    for ts in INT_LIMITS["uint64_t"]:
        gcs.dispatch(M.MAVLink_setup_signing_message(SYSID, 1, list(range(32)), ts), source)
    assert gcs.handler_errors == 0
    gcs.close()
    ap.hil.close()


def test_refusals_are_rate_limited_and_the_rest_counted():
    ap = _autopilot()
    gcs = ap.gcs
    source = (gcs.links[0], ("127.0.0.1", free_udp_port()))
    before = len(ap.commander.events)
    for _ in range(500):
        gcs.dispatch(M.MAVLink_param_set_message(SYSID, 1, b"MPC_XY_CRUISE", math.nan, M.MAV_PARAM_TYPE_REAL32),
                     source)
    said = [e.text for e in ap.commander.events[before:]]
    assert 1 <= len(said) <= 5 and all("PARAM_SET refused" in t for t in said)
    # what the commander says itself about a refused command (here: no mission to fly) is held to the limit too
    before_modes = len(ap.commander.events)
    for _ in range(500):
        gcs.dispatch(M.MAVLink_command_long_message(SYSID, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 4, 0, 0, 0, 0),
                     source)
    assert 1 <= len(ap.commander.events) - before_modes <= 5
    gcs._refusals.kinds["PARAM_SET"][0] -= 1.0  # a second later
    gcs._say_suppressed(time.monotonic() + 1.0)
    assert any("more STATUSTEXTs about PARAM_SET not shown" in e.text for e in ap.commander.events[before:])
    gcs.close()
    ap.hil.close()


def test_a_refusal_reads_whole_in_pymavlink():
    # pymavlink (MAVProxy, DroneKit) decodes STATUSTEXT as ASCII: "±360 °" arrived as "��360 ��", and a
    # chunk cut at 50 characters but sent as its first 50 bytes lost the rest ("otside")
    from autopilot.commander import Event
    from tools.simulation.ground import GroundLink

    ap = _autopilot()
    sent, ground, wire = [], GroundLink(), codec(1, 1)
    ap.gcs.send = lambda msg, *args, **kwargs: sent.append(msg)
    said = {"DO_REPOSITION refused: param5 latitude 214.748° outside -90..90°, yaw ±360 °":
            "DO_REPOSITION refused: param5 latitude 214.748 deg outside -90..90 deg, yaw +/-360 deg",
            "x" * 100: "x" * 100,  # two full chunks, then an empty one that ends it
            "ok → 2 m/s² ✓": "ok -> 2 m/s^2 ?"}
    for text in said:
        ap.gcs.statustext(Event(0, M.MAV_SEVERITY_WARNING, text))
    for msg in sent:
        ground._note("STATUSTEXT", wire.parse_buffer(msg.pack(codec(1, 1)))[0])
    assert ground.statustexts == list(said.values())
    assert [len(m._text_raw) for m in sent[1:5]] == [36, 50, 50, 0]
    ap.gcs.close()
    ap.hil.close()


# --- the flood, against the real processes ----------------------------------------------------------------------
def _broken_frames(valid: list[bytes], rng: random.Random, count: int) -> list[bytes]:
    """Valid frames with one to three bytes changed, kept only where the checksum catches it. One in ~65,000
    survives its 16-bit CRC; that one is a valid message with random values, which a vehicle obeys (a mutated
    altitude is still an altitude), so it does not belong in a flood that the vehicle must hover through."""
    out = []
    while len(out) < count:
        frame = bytearray(rng.choice(valid))
        for _ in range(rng.randrange(1, 4)):
            frame[rng.randrange(len(frame))] = rng.randrange(256)
        try:
            decoded = codec(1, 1).parse_buffer(bytes(frame)) or []
        except Exception:  # pymavlink raises for some broken headers: broken it is
            decoded = []
        if not any(type(m).__name__ not in ("MAVLink_bad_data", "MAVLink_unknown") for m in decoded):
            out.append(bytes(frame))
    return out


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


class WatchedSimulation(Simulation):
    """Keeps the wall time of every HEARTBEAT and every non-finite float the vehicle sends."""

    UNKNOWN_IS_NAN = {("ALTITUDE", "altitude_terrain"), ("ALTITUDE", "bottom_clearance")}  # MAVLink: NaN = unknown

    def _on_message(self, msg):
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.heartbeats.append(time.monotonic())
        for name, ftype in zip(msg.fieldnames, msg.fieldtypes):
            if ftype in ("float", "double") and (kind, name) not in self.UNKNOWN_IS_NAN:
                value = getattr(msg, name)
                for v in value if isinstance(value, list) else (value,):
                    if not math.isfinite(v):
                        self.non_finite.append((kind, name, v))


@pytest.mark.stack
def test_a_hovering_vehicle_survives_a_flood_of_hostile_ground_input():
    api_listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sim = WatchedSimulation(lockstep=True, seed=11, estimator="truth",
                            params={"NAV_DLL_ACT": 0, "GF_ACTION": 0})
    sim.heartbeats, sim.non_finite = [], []
    with sim:
        api_listener.bind(("127.0.0.1", sim.api_port))
        api_listener.settimeout(10.0)
        sim.wait_ready()
        sim.set_param("MIS_TAKEOFF_ALT", 10.0)
        assert sim.takeoff() == M.MAV_RESULT_ACCEPTED and sim.arm() == M.MAV_RESULT_ACCEPTED
        sim.wait_altitude(10.0, tolerance=0.3, timeout=40)
        sim.sleep(3.0)
        hover = sim.position
        gcs_port = next(iter(sim.mav.clients))
        api_port = api_listener.recvfrom(65535)[1]
        rss_before = _rss_kib(sim._run.processes.autopilot.pid)
        sim.heartbeats.clear()
        rng = random.Random(16)
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(64)]  # many strangers
        for s in senders:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        mav = codec(200, 1)
        commands = [c for c in _autopilot_commands() if c not in FLIGHT_ENDING]
        families = {}
        for template in templates(commands):
            families.setdefault(template.get_type(), []).extend(
                _frame(m, mav) for m in [template, *variants(template, NONSENSE_FLOATS)] if packs(m))
        valid = [f for frames in families.values() for f in frames]
        broken = _broken_frames(valid, rng, 20_000)

        def random_bytes():
            return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))

        sent, deviation = 0, 0.0
        plan = [("random bytes", random_bytes), ("mutated frames", lambda: rng.choice(broken))] + [
            (kind, (lambda frames=frames: rng.choice(frames))) for kind, frames in families.items()]
        for kind, make in plan:
            end = time.monotonic() + (2.0 if kind in ("random bytes", "mutated frames") else 0.4)
            while time.monotonic() < end:
                for _ in range(200):
                    data = make()
                    for port in (gcs_port, api_port):
                        try:
                            rng.choice(senders).sendto(data, port)
                            sent += 1
                        except (BlockingIOError, OSError):
                            pass
                sim.pump(0.002)
                p = sim.position
                deviation = max(deviation, math.dist((p.n, p.e, p.d), (hover.n, hover.e, hover.d)))
                exited = sim.processes_exited()
                assert not exited, f"{kind}: the {exited[0]} exited\n{sim.output_text()}"
        sim.sleep(2.0)
        rss_after = _rss_kib(sim._run.processes.autopilot.pid)
        p = sim.position
        deviation = max(deviation, math.dist((p.n, p.e, p.d), (hover.n, hover.e, hover.d)))
        gaps = [b - a for a, b in zip(sim.heartbeats, sim.heartbeats[1:])]
        print(f"flood: {sent} datagrams, {len(plan)} families, deviation {deviation:.3f} m, heartbeat gap "
              f"{max(gaps, default=0):.2f} s, RSS {rss_before / 1024:.1f} → {rss_after / 1024:.1f} MiB")
        assert not sim.processes_exited()
        assert sent > 20_000
        assert deviation < 1.0, f"left the hover point by {deviation:.2f} m"
        assert sim.non_finite == [], sim.non_finite[:10]
        assert all(math.isfinite(v) for s in sim.truth for v in (s.n, s.e, s.d, s.vn, s.ve, s.vd))
        assert gaps and max(gaps) < 1.5, f"heartbeats {max(gaps):.2f} s apart"
        assert rss_after - rss_before < 20 * 1024, f"RSS grew {(rss_after - rss_before) / 1024:.1f} MiB"
        assert sim.mode == Mode.LOITER and sim.armed
        for s in senders:
            s.close()
    api_listener.close()


def _autopilot_commands() -> list[int]:
    from autopilot.gcs.commands import CommandService

    class _Gcs:
        ap = None

    return list(CommandService(_Gcs()).handlers)
