"""`quadsitl bench plant` runs and writes the keys issue 2 names (its figures are printed, never asserted: the
machines are shared); bad arguments are one line and exit 2."""

import json
import subprocess
import sys


def test_bench_plant_writes_its_figures(tmp_path):
    out = tmp_path / "plant.json"
    proc = subprocess.run([sys.executable, "-m", "tools", "bench", "plant", "--seconds", "0.5", "--batch", "2",
                           "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    figures = json.loads(out.read_text())
    for key in ("us_per_step", "realtime_factor", "us_per_step_physics", "realtime_factor_physics",
                "batch_us_per_vehicle_step"):
        assert figures[key] > 0, key
        assert key in proc.stdout, key
    assert abs(figures["realtime_factor"] * figures["us_per_step"] - 1000.0) < 1e-6


def test_bench_bad_argument_is_one_line_exit_2():
    proc = subprocess.run([sys.executable, "-m", "tools", "bench", "plant", "--seconds", "-3"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--seconds" in lines[0], proc.stderr


def test_bench_stack_round_trip_is_a_real_exchange():
    """The transport floor `bench stack` prints: a real exchange between two processes (a microsecond or more each
    way on any machine; a figure of 0 or a hang would mean the child never answered)."""
    from tools.bench_stack import _transport_round_trip_us

    assert 1.0 < _transport_round_trip_us(round_trips=200) < 100_000


def test_bench_stack_logger_cpu_reads_both_logs(tmp_path):
    """The loggers' CPU per simulated second: the sum over the run's logs of their quadsitl_log metadata."""
    from mcap.writer import Writer

    from tools.bench_stack import _logger_cpu_per_sim_s

    for process, cpu in (("plant", "0.600"), ("autopilot", "0.300")):
        with open(tmp_path / f"run_{process}.mcap", "wb") as f:
            writer = Writer(f)
            writer.start()
            writer.add_metadata("quadsitl_log", {"records": "1", "logger_cpu_s": cpu})
            writer.finish()
    (tmp_path / "run.params").write_text("not a log")
    assert abs(_logger_cpu_per_sim_s(str(tmp_path), 30.0) - 0.03) < 1e-12
