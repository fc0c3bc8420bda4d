"""A run killed with SIGKILL leaves logs our reader recovers up to about a second before the kill (issue 5); a real
run's log with garbage over one chunk reads every other chunk (issue 16); a tlog holds one link's traffic (issue 15)."""

import io
import json
import random
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from pymavlink import mavutil

from tools.launch import VehicleProcesses, VehicleSpec, free_udp_port
from tools.simulation import Simulation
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
