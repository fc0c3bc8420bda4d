"""Flight logs from a real lockstep flight (both processes over UDP), read back by mcap, rerun, pymavlink and our tools.

One flight (takeoff 5 m, goto 10 m north, land) is flown once for the module; each test checks one use of its logs
against physics or protocol truth.
"""

import csv
import json
import math
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from tools.launch import free_udp_port
from sitl.airframe import load_airframe
from tools.vehicle_params import KEY_PREFIX, params_text
from tools.simulation import Simulation

pytestmark = pytest.mark.stack
RERUN = str(Path(sys.executable).with_name("rerun"))
FRAME_HZ = 250.0
STATE_HZ = 125.0  # truth and motors: quadsitl.options.DEFAULT_LOG_RATE_HZ
AUTOPILOT_STATE_HZ = 50.0  # estimate, control, PID: quadsitl.options.AUTOPILOT_LOG_RATE_HZ


def quadsitl(*args, check=True, timeout=120):
    done = subprocess.run([sys.executable, "-m", "tools", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)
    if check and done.returncode != 0:
        raise AssertionError(f"quadsitl {' '.join(map(str, args))} failed ({done.returncode}):\n{done.stderr}")
    return done


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    logs = tmp_path_factory.mktemp("logs")
    with Simulation(lockstep=True, seed=5, script="arm; takeoff 5; goto 10 0 -5; land", log_dir=str(logs)) as sim:
        for _ in range(3):  # a ground station says hello: the log must hold what came in too
            sim.mav.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        sim.wait_statustext("script: land done", timeout=90)
        sim.sleep(1.0)
    plant, autopilot = sorted(logs.glob("*_plant.mcap")), sorted(logs.glob("*_autopilot.mcap"))
    assert len(plant) == 1 and len(autopilot) == 1, sorted(p.name for p in logs.iterdir())
    return {"dir": logs, "plant": plant[0], "autopilot": autopilot[0]}


def read(path):
    """(summary, {topic: [(log_time_us, decoded)]}) with mcap's own reader, decoding with the schemas in the file."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        out = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time // 1000, decoded))
        return summary, out


@pytest.fixture(scope="module")
def plant_log(flight):
    return read(flight["plant"])


@pytest.fixture(scope="module")
def autopilot_log(flight):
    return read(flight["autopilot"])


def _rate(samples) -> float:
    times = [t for t, _ in samples]
    return (len(times) - 1) / ((times[-1] - times[0]) * 1e-6)


def test_plant_channels_have_their_rates_and_decode(plant_log):
    summary, topics = plant_log
    assert summary is not None and summary.statistics.message_count == sum(len(v) for v in topics.values())
    frames = len(topics["/mavlink/hil/out/HIL_SENSOR"])
    assert frames - 1 <= len(topics["/plant/sensors"]) <= frames  # every frame (the last may be cut by the stop)
    assert _rate(topics["/plant/sensors"]) == pytest.approx(FRAME_HZ, rel=1e-3)
    for topic in ("/plant/truth", "/plant/motors"):  # every second frame, the same ones
        assert abs(len(topics[topic]) - frames / 2) <= 1, topic
        assert _rate(topics[topic]) == pytest.approx(STATE_HZ, rel=1e-3), topic
    assert [t for t, _ in topics["/plant/truth"]] == [t for t, _ in topics["/plant/motors"]]
    for topic in ("/plant/battery", "/plant/wind", "/plant/tf", "/plant/pose"):
        assert _rate(topics[topic]) == pytest.approx(FRAME_HZ / 5, rel=1e-3), topic
    assert _rate(topics["/plant/gps"]) == pytest.approx(10.0, rel=0.02)
    assert len(topics["/mavlink/hil/in/HIL_ACTUATOR_CONTROLS"]) >= frames - 2


def test_plant_truth_is_physics(plant_log):
    _, topics = plant_log
    airframe = load_airframe("default")
    truth = [m for _, m in topics["/plant/truth"]]
    assert all(abs(sum(c * c for c in m.attitude_q) - 1.0) < 1e-9 for m in truth)
    heights = np.array([-m.position_ned[2] for m in truth])
    assert 4.7 < heights.max() < 5.5  # takeoff 5
    assert truth[0].on_ground and truth[-1].on_ground and not all(m.on_ground for m in truth)
    # in the air, Newton: m·a_down = m·g − Σthrust·R33 (drag is small below 1 m/s)
    motors = {t: m for t, m in topics["/plant/motors"]}
    g, mass = 9.80665, airframe.body.mass_kg
    residuals = []
    for t, m in topics["/plant/truth"]:
        if m.on_ground or math.dist(m.velocity_ned, (0, 0, 0)) > 1.0 or t not in motors:
            continue
        w, x, y, z = m.attitude_q
        predicted = g - sum(motors[t].thrust_N) * (1 - 2 * (x * x + y * y)) / mass
        residuals.append(m.acceleration_ned[2] - predicted)
    assert len(residuals) > 1000
    assert abs(np.median(residuals)) < 0.05 and np.percentile(np.abs(residuals), 90) < 0.3
    # the charge drawn is the integral of the current
    battery = [m for _, m in topics["/plant/battery"]]
    drawn = sum(m.current_A for m in battery[1:]) * (5 / FRAME_HZ) / 3600
    assert battery[-1].consumed_Ah == pytest.approx(drawn, rel=0.02) and drawn > 0


def test_sensor_frames_are_what_the_mavlink_frames_carried(plant_log):
    _, topics = plant_log
    sent = topics["/mavlink/hil/out/HIL_SENSOR"]
    sensors = dict(topics["/plant/sensors"])
    parser = mavlink.MAVLink(None)
    for t, logged in sent[::500]:
        msg = parser.decode(bytearray(logged.raw_frame))  # the raw bytes decode to the logged fields
        assert msg.get_type() == "HIL_SENSOR" and msg.time_usec == logged.time_usec == t
        assert (msg.xacc, msg.zacc, msg.abs_pressure) == (logged.xacc, logged.zacc, logged.abs_pressure)
        frame = sensors[t]
        assert msg.xacc == pytest.approx(frame.accel[0], abs=1e-5) and msg.zgyro == pytest.approx(frame.gyro[2], abs=1e-6)
        assert msg.abs_pressure == pytest.approx(frame.pressure_Pa / 100.0, rel=1e-6)


def test_foxglove_pose_follows_the_truth(plant_log):
    _, topics = plant_log
    truth = dict(topics["/plant/truth"])
    for t, tf in [(t, tf) for t, tf in topics["/plant/tf"] if t in truth][::20]:
        assert tf.parent_frame_id == "ned" and tf.child_frame_id == "base_link"
        assert tf.timestamp.seconds * 1_000_000 + tf.timestamp.nanos // 1000 == t
        assert [tf.translation.x, tf.translation.y, tf.translation.z] == list(truth[t].position_ned)
        assert [tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z] == list(truth[t].attitude_q)


def test_autopilot_channels(autopilot_log, plant_log):
    summary, topics = autopilot_log
    frames = len(plant_log[1]["/plant/sensors"])
    # the simulator link is in the plant's log, both ways, once per vehicle (the autopilot runs with --no-log-hil)
    assert not [topic for topic in topics if topic.startswith("/mavlink/hil/")]
    plant_topics = plant_log[1]
    for topic in ("/mavlink/hil/out/HIL_SENSOR", "/mavlink/hil/in/HIL_ACTUATOR_CONTROLS", "/mavlink/hil/in/HEARTBEAT"):
        assert topic in plant_topics, topic
    for topic in ("/autopilot/estimate", "/autopilot/control", "/autopilot/pid"):
        assert abs(len(topics[topic]) - frames / 5) <= 2, topic
        assert _rate(topics[topic]) == pytest.approx(AUTOPILOT_STATE_HZ, rel=2e-3), topic
    assert 10.0 <= _rate(topics["/autopilot/status"]) < 12.0
    texts = [m.text for _, m in topics["/autopilot/events"]]
    assert "Armed" in texts and "Landing detected" in texts and "Mode LAND" in texts
    assert [m.message for _, m in topics["/autopilot/log"]] == texts
    modes = [m.mode for _, m in topics["/autopilot/status"]]
    assert {"TAKEOFF", "HOLD", "LAND"} <= set(modes)
    # the estimate tracks the truth, the setpoint is where the script sent the vehicle
    truth = dict(plant_log[1]["/plant/truth"])
    errors = [math.dist(m.position, truth[t].position_ned) for t, m in topics["/autopilot/estimate"][800::3]
              if t in truth]
    assert max(errors) < 1.0
    setpoints = [m.position_sp for _, m in topics["/autopilot/control"] if not math.isnan(m.position_sp[0])]
    assert any(abs(sp[0] - 10.0) < 1e-6 and abs(sp[2] + 5.0) < 0.3 for sp in setpoints)
    names = [t.name for t in topics["/autopilot/pid"][-1][1].terms]
    assert names == ["rate_roll", "rate_pitch", "rate_yaw", "vel_n", "vel_e", "vel_d"]
    # every ground-link message both ways, raw bytes that decode to the logged fields
    gpi = topics["/mavlink/gcs/out/GLOBAL_POSITION_INT"]
    assert _rate(gpi) == pytest.approx(10.0, rel=0.05)
    parser = mavlink.MAVLink(None)
    msg = parser.decode(bytearray(gpi[-1][1].raw_frame))
    assert (msg.lat, msg.relative_alt) == (gpi[-1][1].lat, gpi[-1][1].relative_alt)
    # the control records hold the frame's own values: the motor commands that frame sent the plant (float32)
    sent = {m.time_usec: m.controls[:4] for _, m in plant_topics["/mavlink/hil/in/HIL_ACTUATOR_CONTROLS"]}
    same = [(list(m.motors), sent[t]) for t, m in topics["/autopilot/control"] if t in sent and m.motors[0] > 0]
    assert len(same) > 500  # the ~20 s flown, at 50 Hz
    for logged, commanded in same:
        assert logged == pytest.approx(list(commanded), abs=1e-6)
    for link in ("gcs", "api"):  # one message sent on both links: each record has its own link's frame and number
        for _, m in topics[f"/mavlink/{link}/out/ATTITUDE"][::25]:
            assert m.packet_seq == m.raw_frame[4] and m.src_system == m.raw_frame[5]
    hello = topics["/mavlink/gcs/in/HEARTBEAT"]  # what the test's ground station sent
    assert len(hello) == 3 and all(m.type == mavlink.MAV_TYPE_GCS and m.src_system == 255 for _, m in hello)


def test_an_autopilot_started_alone_logs_its_simulator_link_too(tmp_path):
    # against a simulator that is not ours, nobody else would log the link
    port = free_udp_port()
    common = ["--log-dir", str(tmp_path), "--quiet"]
    plant = subprocess.Popen([sys.executable, "-m", "tools", "plant", "--port", str(port), "--lockstep",
                              "--duration", "3", "--no-log", "--quiet"])
    autopilot = subprocess.Popen([sys.executable, "-m", "tools", "autopilot", "--plant", f"127.0.0.1:{port}",
                                  "--gcs-port", str(free_udp_port()), "--api-port", str(free_udp_port()),
                                  "--no-param-file", *common])
    try:
        assert plant.wait(60) == 0
        autopilot.terminate()
        assert autopilot.wait(30) == 0
    finally:
        for proc in (plant, autopilot):
            if proc.poll() is None:
                proc.kill()
    (path,) = tmp_path.glob("*_autopilot.mcap")
    _, topics = read(path)
    for topic in ("/mavlink/hil/in/HIL_SENSOR", "/mavlink/hil/out/HIL_ACTUATOR_CONTROLS"):
        # every frame and answer as it went over the link: a frame the plant resent (its answer was late), and the
        # answer repeated for it, are there twice, byte for byte the same but for the sequence number
        records, once = topics[topic], {}
        for t, m in records:
            once.setdefault(m.time_usec, (t, m))
        assert all(m.raw_frame[10:] == once[m.time_usec][1].raw_frame[10:] for _, m in records), topic
        assert abs(len(once) - 3 * FRAME_HZ) <= 3, topic
        assert _rate(sorted(once.values(), key=lambda r: r[0])) == pytest.approx(FRAME_HZ, rel=2e-3), topic


def test_metadata_record(flight):
    airframe = load_airframe("default")
    for path, process in ((flight["plant"], "plant"), (flight["autopilot"], "autopilot")):
        with open(path, "rb") as f:
            meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}["quadsitl"]
        # the plant's log keeps its airframe; the autopilot's, the parameter file it knew the vehicle by
        vehicle, kept = airframe.text if process == "plant" else params_text(airframe), meta["airframe_toml"]
        if process == "autopilot":  # the file as up wrote it: the derived parameters and the key it is reused by
            kept = "".join(line for line in kept.splitlines(keepends=True) if not line.startswith(KEY_PREFIX))
        assert meta["process"] == process and kept == vehicle and meta["airframe_name"] == "default"
        assert "quadsitl" in json.loads(meta["command_line"])[0] or json.loads(meta["command_line"])
        assert meta["quadsitl_version"]
    with open(flight["autopilot"], "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}["quadsitl"]
    params = json.loads(meta["parameters"])
    assert params["MPC_XY_CRUISE"] > 0 and params["MAV_SYS_ID"] == 1


def test_rerun_reads_the_vehicle_transforms_straight_from_the_mcap(flight, tmp_path, plant_log):
    from rerun.chunk import RrdReader

    out = tmp_path / "plant.rrd"
    done = subprocess.run([RERUN, "mcap", "convert", str(flight["plant"]), "-o", str(out)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    translations, poses = [], []
    for chunk in RrdReader(str(out)).stream():
        table = chunk.to_record_batch()
        if str(chunk.entity_path) == "/plant/tf" and "Transform3D:translation" in table.schema.names:
            translations += [row[0] for row in table.column("Transform3D:translation").to_pylist() if row]
        if str(chunk.entity_path) == "/plant/pose" and "InstancePoses3D:translations" in table.schema.names:
            poses += [row[0] for row in table.column("InstancePoses3D:translations").to_pylist() if row]
    logged = [[m.translation.x, m.translation.y, m.translation.z] for _, m in plant_log[1]["/plant/tf"]]
    assert len(translations) == len(poses) == len(logged)
    np.testing.assert_allclose(translations, logged, atol=1e-5)  # rerun keeps float32
    assert min(v[2] for v in translations) < -4.7  # the climb to 5 m, as 3-D transforms


def test_replay_to_a_rerun_recording(flight, tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "replay.rrd"
    quadsitl("replay", flight["plant"], flight["autopilot"], "--rerun-save", out)
    verify = subprocess.run([RERUN, "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    rows = Counter()
    for chunk in RrdReader(str(out)).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    for entity in ("/world/vehicle", "/plots/attitude/roll/truth", "/plots/attitude/roll/setpoint",
                   "/plots/altitude/truth", "/plots/motors/speed/0", "/plots/battery/voltage"):
        assert rows[entity] > 1000, entity  # 50 Hz for the ~35 s flown
    for entity in ("/events", "/world/trail", "/world/home", "/world/vehicle/arms", "/world/vehicle/rotors"):
        assert rows[entity] >= 1, entity
    partial = tmp_path / "partial.rrd"
    quadsitl("replay", flight["plant"], "--rerun-save", partial, "--from", 10, "--to", 12)
    rows = Counter()
    for chunk in RrdReader(str(partial)).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    assert 95 <= rows["/world/vehicle"] <= 101  # 2 s at 50 Hz


def test_replay_mavlink_resends_the_telemetry_at_the_recorded_pace(flight, autopilot_log):
    port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.5)
    received: list[tuple[float, bytes]] = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            try:
                received.append((time.monotonic(), sock.recv(65535)))
            except socket.timeout:
                pass

    thread = threading.Thread(target=listen)
    thread.start()
    try:
        started = time.monotonic()
        quadsitl("replay", flight["autopilot"], "--mavlink", f"udpout:127.0.0.1:{port}", "--speed", 10)
        wall = time.monotonic() - started
        time.sleep(0.3)
    finally:
        stop.set()
        thread.join()
        sock.close()
    parser = mavutil.mavlink.MAVLink(None)  # the pymavlink listener
    got = []
    for _, data in received:
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "GLOBAL_POSITION_INT":
                got.append((msg.time_boot_ms, msg.lat, msg.lon, msg.relative_alt, msg.vx))
    logged = [(m.time_boot_ms, m.lat, m.lon, m.relative_alt, m.vx)
              for _, m in autopilot_log[1]["/mavlink/gcs/out/GLOBAL_POSITION_INT"]]
    assert got == logged
    span = (autopilot_log[1]["/mavlink/gcs/out/GLOBAL_POSITION_INT"][-1][0]
            - autopilot_log[1]["/mavlink/gcs/out/GLOBAL_POSITION_INT"][0][0]) * 1e-6
    assert wall >= span / 10 * 0.9  # paced: ten times the recorded speed, not faster


def test_tlog_export_reads_back_in_pymavlink(flight, autopilot_log, tmp_path):
    tlog = tmp_path / "flight.tlog"
    quadsitl("log", "export", flight["autopilot"], "--tlog", tlog, "--link", "gcs")
    expected = Counter()
    for topic, v in autopilot_log[1].items():
        if topic.startswith("/mavlink/gcs/"):  # both directions
            expected[topic.split("/")[4]] += len(v)
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    counts, stamps = Counter(), []
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] += 1
        stamps.append(msg._timestamp)
    assert counts == expected
    assert stamps == sorted(stamps) and stamps[0] > 1.6e9  # UTC seconds, in order


def test_csv_export_has_one_file_per_channel(flight, plant_log, tmp_path):
    out = tmp_path / "csv"
    quadsitl("log", "export", flight["plant"], "--csv", out)
    files = {p.name for p in out.iterdir()}
    assert files == {t.strip("/").replace("/", ".") + ".csv" for t in plant_log[1]}
    with open(out / "plant.truth.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(plant_log[1]["/plant/truth"])
    last = plant_log[1]["/plant/truth"][-1][1]
    assert float(rows[-1]["position_ned[2]"]) == last.position_ned[2]


def test_log_info_summarizes_the_flight(flight, plant_log):
    done = quadsitl("log", "info", flight["plant"], flight["autopilot"], "--json")
    info = json.loads(done.stdout)
    truth = [m for _, m in plant_log[1]["/plant/truth"]]
    assert info["max_altitude_m"] == pytest.approx(max(-m.position_ned[2] for m in truth))
    assert 10.0 < info["distance_m"] < 25.0  # 5 up, 10 across, 5 down, and the settling
    in_air = sum(not m.on_ground for m in truth) / STATE_HZ
    assert info["flight_time_s"] == pytest.approx(in_air, abs=0.05)
    assert info["channels"]["/plant/truth"] == len(truth)
    assert info["battery_used_mAh"] > 0 and info["failsafes"] == []
    assert all(f["complete"] for f in info["files"])


def test_log_info_into_a_reader_that_stops_early_ends_quietly(flight):
    """`quadsitl log info LOG | head -1`: the reader has closed the pipe when it writes; no traceback, SIGPIPE's
    code."""
    proc = subprocess.Popen([sys.executable, "-m", "tools", "log", "info", flight["plant"]], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # gone before the first line: a summary fits in the pipe's buffer, closing after is too late
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141 and "Traceback" not in stderr and "Error" not in stderr, stderr


def test_bad_files_get_one_line_errors(flight, tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a log\n")
    done = quadsitl("log", "info", text, check=False)
    assert done.returncode == 2 and "not an MCAP file" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    done = quadsitl("log", "info", tmp_path / "missing.mcap", check=False)
    assert done.returncode == 2 and "no such file" in done.stderr
    # a file cut in the middle: what is there is recovered, with a one-line warning saying how much
    data = flight["plant"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    done = quadsitl("log", "info", cut, "--json", check=False)
    assert done.returncode == 0 and "Traceback" not in done.stderr
    assert "recovered" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    info = json.loads(done.stdout)
    assert 0 < info["channels"]["/plant/truth"] < len(data)
    # garbage in the middle of a chunk: the checksum catches it, the chunks before it are kept
    from mcap.reader import make_reader

    with open(flight["plant"], "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    target = chunks[len(chunks) // 2]
    bad = bytearray(data)
    middle = target.chunk_start_offset + target.chunk_length // 2  # inside that chunk's compressed records
    bad[middle:middle + 64] = bytes(64)
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(bad))
    done = quadsitl("log", "info", corrupt, check=False)
    assert done.returncode == 0 and "Traceback" not in done.stderr and "warning" in done.stderr
