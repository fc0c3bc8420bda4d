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
