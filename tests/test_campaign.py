"""`quadsitl campaign run` (issue 6): the spec, the draws, a small campaign on the local pool (re-run of one run gives
the same report) and the same on a local Ray instance (logs gathered back)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from quadsitl.errors import UserError
from quadsitl.geodesy import DEFAULT_HOME
from tools import campaign
from tools.mission_files import save_plan, square_mission
from tools.mission_run import result_part

ROOT = Path(__file__).resolve().parent.parent

SPEC = """
[campaign]
name = "small"
mission = "small.plan"
runs = {runs}
seed = 3
logs = "{logs}"

[vary]
wind_speed_m_s = {{ uniform = [0.0, 2.0] }}
wind_direction_deg = {{ uniform = [0.0, 360.0] }}
mass_scale = {{ normal = [1.0, 0.05], min = 0.9, max = 1.1 }}
inertia_scale = {{ normal = [1.0, 0.1], min = 0.8, max = 1.2 }}
noise_scale = {{ choice = [0.5, 1.0, 2.0] }}
battery_soc = {{ uniform = [0.7, 1.0] }}
"""


def _spec(tmp_path: Path, runs: int = 3, logs: str = "failed") -> Path:
    save_plan(square_mission(DEFAULT_HOME, side_m=15.0, alt_m=6.0, speed_m_s=5.0), tmp_path / "small.plan")
    path = tmp_path / "small.toml"
    path.write_text(SPEC.format(runs=runs, logs=logs))
    return path


def _campaign(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "tools", "campaign", "run", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("vary, fragment", [
    ("wind_speed = 3", "vary.wind_speed: unknown variable"),
    ("mass_scale = { uniform = [1.2, 0.8] }", "vary.mass_scale.uniform: low 1.2 is above high 0.8"),
    ("mass_scale = { normal = [1.0] }", "vary.mass_scale.normal: expected two numbers"),
    ("battery_soc = { uniform = [0.5, 1.5] }", "vary.battery_soc.uniform: must be ≤ 1"),
    ("noise_scale = { gauss = [1, 2] }", "vary.noise_scale: expected exactly one of uniform, normal, choice"),
    ("noise_scale = { uniform = [0, 1], min = 0 }", "min/max only go with a normal distribution"),
])
def test_spec_errors_name_the_key(tmp_path, vary, fragment):
    path = _spec(tmp_path)
    path.write_text(path.read_text().split("[vary]")[0] + "[vary]\n" + vary + "\n")
    with pytest.raises(UserError, match="small.toml: ") as info:
        campaign.load_spec(path)
    assert fragment in str(info.value)


def test_bad_spec_on_the_command_line_is_one_line_exit_2(tmp_path):
    path = _spec(tmp_path)
    path.write_text(path.read_text().replace('mission = "small.plan"', 'mission = "nope.plan"'))
    proc = _campaign(path, "--out", tmp_path / "out", timeout=60)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "campaign.mission: file 'nope.plan' not found" in proc.stderr


def test_draws_depend_only_on_the_campaign_seed_and_the_run_index(tmp_path):
    spec = campaign.load_spec(_spec(tmp_path, runs=50))
    a, b = campaign.tasks(spec), campaign.tasks(spec, only=[7, 3])
    assert b[0] == a[7] and b[1] == a[3]
    seeds = {t.seed for t in a}
    assert len(seeds) == 50
    mass = [t.parameters["mass_scale"] for t in a]
    assert all(0.9 <= m <= 1.1 for m in mass) and len(set(mass)) > 40  # a few clipped to the bounds
    assert {t.parameters["noise_scale"] for t in a} == {0.5, 1.0, 2.0}
    other = campaign.load_spec(_spec(tmp_path, runs=50))
    assert campaign.tasks(other) == a  # the same spec gives the same flights
    scenario, _ = campaign.scenario_for(a[0])
    speed = (scenario.wind.mean_ned_m_s[0] ** 2 + scenario.wind.mean_ned_m_s[1] ** 2) ** 0.5
    assert speed == pytest.approx(a[0].parameters["wind_speed_m_s"], abs=1e-9)
    assert scenario.seed == a[0].seed and scenario.initial_soc == a[0].parameters["battery_soc"]


@pytest.mark.stack
def test_small_campaign_on_the_local_pool_and_an_exact_rerun(tmp_path):
    spec = _spec(tmp_path, runs=3)
    out = tmp_path / "out"
    proc = _campaign(spec, "--out", out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 3 and summary["pass_rate"] == 1.0 and summary["backend"] == "local pool"
    assert set(summary["checks"]) >= {"waypoints", "cross_track", "landing", "battery", "tilt", "crash"}
    assert summary["checks"]["cross_track"]["max"] < 5.0
    assert len(summary["worst"]) == 3 and "--run" in summary["worst"][0]["rerun"]
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert [r["run"] for r in rows] == ["0", "1", "2"] and all(r["verdict"] == "pass" for r in rows)
    assert {"mass_scale", "wind_speed_m_s", "cross_track_value", "crash_pass"} <= set(rows[0])
    # progress: not a terminal, so one plain line per finished run, no carriage returns
    progress = [line for line in proc.stderr.splitlines() if line.startswith("[")]
    assert len(progress) == 3 and progress[-1].startswith("[" + "#" * 30 + "] 3/3") and "\r" not in proc.stderr
    assert "pass rate 100.0%" in proc.stdout
    # the nominal case flown too (nothing drawn), and every check's worst set against it
    nominal = summary["nominal"]
    assert nominal["passed"] and (out / "nominal" / "report.json").is_file()
    track = nominal["checks"]["cross_track"]
    assert track["worst"] == summary["checks"]["cross_track"]["max"] and 0 < track["nominal"] < 5.0
    assert track["worst_minus_nominal"] == pytest.approx(track["worst"] - track["nominal"], abs=1e-3)
    assert "worst cross_track error" in proc.stdout and "nominal" in proc.stdout
    assert not list(out.glob("runs/*/*.mcap"))  # logs = "failed": nothing failed, nothing kept
    # run 1 again, alone: the same flight, the same report
    again = tmp_path / "again"
    proc = _campaign(spec, "--out", again, "--run", "1")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    first = json.loads((out / "runs" / "001" / "report.json").read_text())
    second = json.loads((again / "runs" / "001" / "report.json").read_text())
    assert result_part(first) == result_part(second)
    assert "verdict: PASS" in proc.stdout  # a single re-run prints its check table


@pytest.mark.stack
def test_campaign_on_a_local_ray_instance_gathers_the_logs(tmp_path):
    pytest.importorskip("ray")
    spec = _spec(tmp_path, runs=2, logs="all")
    out = tmp_path / "out"
    proc = _campaign(spec, "--out", out, "--ray", "local")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "ray local" and summary["runs"] == 2 and summary["pass_rate"] == 1.0
    for run in ("000", "001"):
        logs = sorted(p.name.rsplit("_", 1)[-1] for p in (out / "runs" / run).glob("*.mcap"))
        assert logs == ["autopilot.mcap", "plant.mcap"], logs
        assert (out / "runs" / run / "processes.log").stat().st_size > 0
    # the same runs as the local pool would fly: the same draws, the same reports
    local = campaign.tasks(campaign.load_spec(spec))
    for task in local:
        report = json.loads((out / "runs" / f"{task.index:03d}" / "report.json").read_text())
        assert report["seed"] == task.seed and report["parameters"]["mass_scale"] == task.parameters["mass_scale"]
        assert report["run"]["niceness"] == 0  # Ray's workers run at nice 15 unless told: flights crawl under load
