"""The seeds' published cases: every row of `quadsitl validate` passes, and the CLI reports them as documented."""

import json
import subprocess
import sys

import pytest

from tools.validation.scenarios import SCENARIOS


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.__name__)
def test_scenario_rows_pass(scenario):
    rows, _ = scenario()
    failed = [f"{r.quantity}: seed {r.seed:.6g}, sim {r.sim:.6g}, tol {r.tolerance:.3g}" for r in rows if not r.passed]
    assert rows and not failed, failed


def test_validate_cli_writes_json_and_plots(tmp_path):
    out = tmp_path / "rows.json"
    proc = subprocess.run([sys.executable, "-m", "tools", "validate", "--json", str(out), "--log-dir",
                           str(tmp_path / "logs")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(out.read_text())
    assert len(rows) >= 40
    assert all(set(r) == {"scenario", "quantity", "seed", "sim", "tolerance", "pass"} for r in rows)
    assert all(r["pass"] for r in rows)
    assert {"seed000_free_fall", "seed000_roll", "seed001_lift", "seed002_motor", "conservation_spin"} <= {
        r["scenario"] for r in rows}
    logs = list((tmp_path / "logs").glob("*_validate.mcap"))
    assert len(logs) == 1
    from mcap.reader import make_reader

    with open(logs[0], "rb") as f:
        reader = make_reader(f)
        logged = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/validate/rows"])]
        traces = {c.topic for _, c, _ in reader.iter_messages() if c.topic != "/validate/rows"}
    assert logged == rows and "/validate/seed000_roll" in traces
    pngs = list((tmp_path / "logs").glob("validate-*/*.png"))
    assert len(pngs) >= 9
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "rows pass" in proc.stdout


def test_validate_cli_bad_argument_is_one_line_exit_2():
    proc = subprocess.run([sys.executable, "-m", "tools", "validate", "--only", "no-such-scenario"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "no scenario matches" in proc.stderr


def test_the_readable_reference_passes_seed_cases(tmp_path):
    """NUMBA_DISABLE_JIT=1: the same model source run as plain Python passes the seed cases it has time for."""
    import os

    out = tmp_path / "rows.json"
    proc = subprocess.run([sys.executable, "-m", "tools", "validate", "--only", "seed000_free_fall", "--only",
                           "seed000_roll", "--only", "seed002_motor", "--no-plots", "--no-log", "--json", str(out)],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(out.read_text())
    assert len(rows) >= 10 and all(r["pass"] for r in rows)
    assert {r["scenario"] for r in rows} == {"seed000_free_fall", "seed000_roll", "seed002_motor"}
