"""A flying process killed with SIGKILL leaves a whole log: its logger outlives it, reads what was handed over and
finishes the file, within a few frames of the kill (at most WRITE_FRAMES, 0.1 s); a real run's log with garbage over
one chunk reads every other chunk (issue 16); a tlog holds one link's traffic (issue 15). Ctrl-C and SIGTERM:
tests/test_core_loop.py."""

import io
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from pymavlink import mavutil

from quadsitl.log.pipe import WRITE_FRAMES
from quadsitl.log.reader import FlightLogs
from quadsitl.mavlink import UdpLink
from tools.launch import VehicleProcesses, VehicleSpec, child_pids, free_udp_port
from tools.simulation import Simulation

pytestmark = pytest.mark.stack
SCRIPT = "arm; takeoff 3; goto 5 0 -3; hold 1000"


def _wait_gone(pids, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    for pid in pids:
        while os.path.exists(f"/proc/{pid}") and open(f"/proc/{pid}/stat").read().split()[2] != "Z":
            assert time.monotonic() < deadline, f"process {pid} did not finish"
            time.sleep(0.05)


def _last_us(logs: FlightLogs, topic: str) -> int:
    last = None
    for rec in logs.records({topic}):
        last = rec.t_us
    assert last is not None, topic
    return last


def _fly_until(procs: VehicleProcesses, log_dir: Path, sim_s: float) -> None:
    """Until the autopilot's log holds sim_s of flight (read as the logger flushes it: every 0.5 s of sim time)."""
    deadline = time.monotonic() + 120
    while True:
        assert procs.poll() is None, "the vehicle did not run"
        assert time.monotonic() < deadline, "no flight in the log"
        files = list(log_dir.glob("*_autopilot.mcap"))
        if files and files[0].stat().st_size > 0:
            try:
                if _last_us(FlightLogs(files), "/autopilot/estimate") >= sim_s * 1e6:
                    return
            except AssertionError:
                pass
        time.sleep(0.2)


@pytest.mark.parametrize("killed", ["plant", "autopilot"])
def test_a_sigkill_in_lockstep_loses_at_most_a_few_frames_of_the_log(tmp_path, killed):
    spec = VehicleSpec(lockstep=True, seed=2, script=SCRIPT, simulator_port=free_udp_port(),
                       gcs_port=free_udp_port(), api_port=free_udp_port(), log_dir=str(tmp_path), quiet=True,
                       autopilot_args=["--no-param-file"])
    procs = VehicleProcesses(spec, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).start()
    try:
        _fly_until(procs, tmp_path, 6.0)
        victim = procs.plant if killed == "plant" else procs.autopilot
        loggers = child_pids(victim.pid)
        assert len(loggers) == 1
        victim.send_signal(signal.SIGKILL)
        assert victim.wait(10) == -signal.SIGKILL
        _wait_gone(loggers)  # the killed process's logger finishes its file
        time.sleep(0.5)
    finally:
        procs.stop(timeout=30)
    files = {p.name.rsplit("_", 1)[1][:-5]: p for p in tmp_path.glob("*.mcap")}
    logs = {name: FlightLogs([path]) for name, path in files.items()}
    sensors = _last_us(logs["plant"], "/plant/sensors")
    answered = _last_us(logs["plant"], "/mavlink/hil/in/HIL_ACTUATOR_CONTROLS")
    estimate = _last_us(logs["autopilot"], "/autopilot/estimate")  # 50 Hz
    for name, log in logs.items():
        assert log.files[0].complete and not log.problems(), (name, log.problems())  # summary and index there
    # what the process had not yet handed over: at most WRITE_FRAMES frames (and the witness's 50 Hz granularity)
    unsent_us = WRITE_FRAMES * 4000 + 20_000 + 4000
    if killed == "plant":
        # the plant was at most a frame ahead of the last frame the autopilot answered when it died
        lost_us = estimate - sensors
        assert sensors >= answered - unsent_us and lost_us <= unsent_us, (sensors, answered, estimate)
    else:
        # the autopilot's last frame: the last answer the plant received (then it ran on alone, link lost)
        lost_us = answered - estimate
        assert sensors >= answered and lost_us <= unsent_us, (answered, estimate)
    print(f"{killed} killed at t≈{max(estimate, answered) / 1e6:.3f} s; its log lost {max(lost_us, 0) / 1e3:.0f} ms "
          "(the other's 50 Hz records are the witness)")
    assert lost_us <= 1_000_000


def quadsitl(*args):
    return subprocess.run([sys.executable, "-m", "tools", *map(str, args)], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """The logs of a short lockstep flight: take off to 3 m, hover."""
    logs = tmp_path_factory.mktemp("logs")
    with Simulation(lockstep=True, seed=4, script="arm; takeoff 3", log_dir=str(logs)) as sim:
        sim.wait_statustext("script: takeoff 3 done", timeout=60)
        sim.sleep(8.0)
    plant, autopilot = sorted(logs.glob("*_plant.mcap")), sorted(logs.glob("*_autopilot.mcap"))
    assert len(plant) == 1 and len(autopilot) == 1
    return {"plant": plant[0], "autopilot": autopilot[0]}


def _chunk_messages(data: bytes, index) -> int:
    """Messages in one chunk of the intact file, by mcap's own chunk reader."""
    chunk = Chunk.read(ReadDataStream(io.BytesIO(data[index.chunk_start_offset + 9:
                                                      index.chunk_start_offset + index.chunk_length])))
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))


@pytest.mark.parametrize("summary", [True, False], ids=["finished", "killed"])
def test_garbage_over_one_chunk_of_a_real_log_loses_that_chunk_only(short_run, tmp_path, summary):
    data = short_run["plant"].read_bytes()
    chunks = sorted(make_reader(io.BytesIO(data)).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    total = sum(1 for _ in FlightLogs([short_run["plant"]]).records())
    # the median chunk (not the first: it holds the start-up records), 2 KiB of garbage in its middle
    victim = sorted(chunks[1:], key=lambda c: c.chunk_length)[len(chunks) // 2]
    at = victim.chunk_start_offset + victim.chunk_length // 2
    damaged = data[:at] + random.Random(9).randbytes(2048) + data[at + 2048:]
    if not summary:  # as a kill leaves it: the data section only
        last = chunks[-1]
        damaged = damaged[:last.chunk_start_offset + last.chunk_length + last.message_index_length]
    path = tmp_path / "damaged_plant.mcap"
    path.write_bytes(damaged)
    logs = FlightLogs([path])
    read = sum(1 for _ in logs.records())
    print(f"{len(chunks)} chunks, {read} of {total} messages read ({read / total:.1%})")
    assert read == total - _chunk_messages(data, victim)
    assert read >= 0.9 * total if len(chunks) >= 10 else read > 0.5 * total
    done = quadsitl("log", "info", "--json", path)
    assert done.returncode == 0, done.stderr
    assert sum(json.loads(done.stdout)["channels"].values()) == read
    warning = done.stderr.strip().splitlines()
    assert len(warning) == 1 and "in 1 damaged chunk" in warning[0] and "skipped" in warning[0], warning


def _tlog_counts(path) -> Counter:
    log = mavutil.mavlink_connection(str(path), dialect="common")
    counts = Counter()
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] += 1
    return counts


def test_tlog_export_writes_one_link_by_default_and_names_the_links_it_has(short_run, tmp_path):
    per_link: dict[str, Counter] = {}
    for rec in FlightLogs([short_run["autopilot"]]).records():
        parts = rec.topic.split("/")
        if parts[1] == "mavlink":
            per_link.setdefault(parts[2], Counter())[parts[4]] += 1
    assert {"gcs", "api"} <= set(per_link) and per_link["gcs"]["HEARTBEAT"] > 0

    default, api = tmp_path / "default.tlog", tmp_path / "api.tlog"
    assert quadsitl("log", "export", short_run["autopilot"], "--tlog", default).returncode == 0
    assert _tlog_counts(default) == per_link["gcs"]  # each message once, as the ground station saw it
    assert quadsitl("log", "export", short_run["autopilot"], "--tlog", api, "--link", "api").returncode == 0
    assert _tlog_counts(api) == per_link["api"]

    done = quadsitl("log", "export", short_run["autopilot"], "--tlog", tmp_path / "x.tlog", "--link", "radio")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    line, = done.stderr.strip().splitlines()
    assert "--link radio" in line and ", ".join(sorted(per_link)) in line
    assert not (tmp_path / "x.tlog").exists()
