"""`quadsitl campaign run SPEC.toml`: one mission test flown N times with varied conditions (docs/campaigns.md).

Each run draws its parameters (wind speed and direction, turbulence, mass and inertia offsets, sensor noise scale,
battery state, and its flight seed) from the spec's distributions with a generator seeded by (campaign seed, run
index), so run i is the same flight whatever the order or the machine it runs on, and `--run I` flies it again
exactly. Runs go to a local process pool (default: one flight per core, the fastest on a 2-core machine as measured
by `quadsitl bench campaign`) or, with `--ray ADDRESS`, to a Ray cluster, one flight per task; both
call the same `fly_task` and gather its run folder back. The campaign folder gets runs.csv (one row per run),
summary.json, and runs/NNN/ (report.json, and the logs and plots the spec keeps).

The autopilot of every run flies the parameters derived from the NOMINAL airframe (tools/vehicle_params.py), as a
real vehicle's autopilot keeps its tuning when its payload or motors change; only the plant gets the drawn mass,
inertia and the rest. So the campaign also flies the nominal case (the test as written, nothing drawn: nominal/), and
the summary sets each check's worst value against it: how far the controller degrades off its design point.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from quadsitl.errors import UserError

VARIABLES = {  # name → (meaning, unit, lowest, highest)
    "wind_speed_m_s": ("mean horizontal wind speed", "m/s", 0.0, 50.0),
    "wind_direction_deg": ("direction the mean wind blows towards, from north", "°", -360.0, 720.0),
    "turbulence_w20_m_s": ("Dryden turbulence W20", "m/s", 0.0, 50.0),
    "mass_scale": ("plant mass ÷ the airframe's (the autopilot flies the nominal airframe's parameters)", "", 0.2,
                   5.0),
    "inertia_scale": ("plant inertia ÷ the airframe's (likewise)", "", 0.2, 5.0),
    "noise_scale": ("sensor noise ÷ the airframe's", "", 0.0, 100.0),
    "battery_soc": ("battery state of charge at start", "", 0.0, 1.0),
}
DISTRIBUTIONS = ("uniform", "normal", "choice")
LOG_POLICIES = ("all", "failed", "none")  # failed: passing runs fly without logs, failed ones again with
WORST_SHOWN = 5
NOMINAL = -1  # the index of the nominal run: the test as written, nothing drawn
TRACKING_CHECKS = ("cross_track", "altitude")  # the tracking errors the summary sets against the nominal run
# Cores to count per flight. A lockstep flight's plant and autopilot hand frames to each other and yield the CPU
# while they wait, so two flights on two cores beat one (`quadsitl bench campaign`, 2-core machine: 6.2 vs 5.0
# flights/min of a 2-minute square).
FLIGHT_CPUS = 1


@dataclass(frozen=True)
class Distribution:
    kind: str  # "constant", "uniform", "normal", "choice"
    args: tuple[float, ...]
    low: float | None = None  # normal draws are clipped to [low, high]
    high: float | None = None

    def draw(self, rng) -> float:
        if self.kind == "constant":
            return self.args[0]
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "choice":
            return float(self.args[int(rng.integers(len(self.args)))])
        value = float(rng.normal(self.args[0], self.args[1]))
        return min(max(value, self.low if self.low is not None else -math.inf),
                   self.high if self.high is not None else math.inf)

    def describe(self) -> str:
        if self.kind == "constant":
            return f"{self.args[0]:g}"
        if self.kind == "choice":
            return "one of " + ", ".join(f"{a:g}" for a in self.args)
        if self.kind == "uniform":
            return f"uniform {self.args[0]:g} … {self.args[1]:g}"
        return f"normal μ {self.args[0]:g} σ {self.args[1]:g}"


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    path: Path
    test_path: Path  # the scenario .toml or mission file flown
    runs: int
    seed: int
    workers: int | None  # None: automatic
    logs: str  # all, failed, none
    plots: bool
    vary: dict[str, Distribution] = field(default_factory=dict)
    text: str = ""


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign spec; UserError naming the file and key."""
    from quadsitl.toml_table import Table, read_toml

    path = Path(path)
    data, text = read_toml(path)
    root = Table(data, "", str(path))
    meta = root.table("campaign")
    name = meta.string("name", path.stem)
    scenario = meta.raw("scenario", None)
    mission = meta.raw("mission", None)
    if (scenario is None) == (mission is None):
        raise meta.fail("scenario", "give one of scenario (a scenario .toml) or mission (a .plan/.waypoints)")
    key = "scenario" if scenario is not None else "mission"
    value = scenario if scenario is not None else mission
    if not isinstance(value, str) or not value:
        raise meta.fail(key, f"expected a path, got {value!r}")
    test_path = (path.parent / value).resolve()
    if not test_path.is_file():
        raise meta.fail(key, f"file {value!r} not found (looked for {test_path})")
    if key == "scenario" and test_path.suffix != ".toml":
        raise meta.fail(key, f"expected a scenario .toml, got {value!r} (use mission = ... for a mission file)")
    runs = meta.integer("runs", min=1, max=1_000_000)
    seed = meta.integer("seed", 0, min=0, max=2**63 - 1)
    workers = meta.integer("workers", 0, min=0, max=1024) or None
    logs = meta.string("logs", "failed", choices=LOG_POLICIES)
    plots = meta.boolean("plots", False)
    meta.done()
    vary = {}
    t = root.table("vary", required=False)
    if t is not None:
        for var in t.data:
            if var not in VARIABLES:
                raise t.fail(var, f"unknown variable (known: {', '.join(VARIABLES)})")
            vary[var] = _distribution(t, var)
        t.used.update(t.data)
        t.done()
    root.done()
    return CampaignSpec(name, path, test_path, runs, seed, workers, logs, plots, vary, text)


def _distribution(t, var: str) -> Distribution:
    _, unit, lo, hi = VARIABLES[var]
    value = t.raw(var)
    where = f"{var}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return Distribution("constant", (t.check_number(where, value, min=lo, max=hi),))
    if not isinstance(value, dict):
        raise t.fail(var, "expected a number or a table {uniform = [a, b]}, {normal = [mean, sd]} or "
                          "{choice = [v1, v2, ...]}")
    kinds = [k for k in value if k in DISTRIBUTIONS]
    extra = [k for k in value if k not in DISTRIBUTIONS + ("min", "max")]
    if len(kinds) != 1 or extra:
        raise t.fail(var, f"expected exactly one of {', '.join(DISTRIBUTIONS)} (and min/max for normal), got "
                          f"{', '.join(value) or 'nothing'}")
    kind = kinds[0]
    args = value[kind]
    if not isinstance(args, list) or not args:
        raise t.fail(f"{var}.{kind}", f"expected a list of numbers, got {args!r}")
    nums = tuple(t.check_number(f"{var}.{kind}", a) for a in args)
    if kind in ("uniform", "normal") and len(nums) != 2:
        raise t.fail(f"{var}.{kind}", f"expected two numbers, got {len(nums)}")
    if kind == "uniform":
        if nums[0] > nums[1]:
            raise t.fail(f"{var}.uniform", f"low {nums[0]:g} is above high {nums[1]:g}")
        for n in nums:
            t.check_number(f"{var}.uniform", n, min=lo, max=hi)
    if kind == "choice":
        for n in nums:
            t.check_number(f"{var}.choice", n, min=lo, max=hi)
    low = high = None
    if kind == "normal":
        if nums[1] < 0:
            raise t.fail(f"{var}.normal", f"standard deviation must be ≥ 0, got {nums[1]:g}")
        low = t.check_number(f"{var}.min", value.get("min", lo), min=lo, max=hi)
        high = t.check_number(f"{var}.max", value.get("max", hi), min=lo, max=hi)
        if low > high:
            raise t.fail(f"{var}.min", f"{low:g} is above max {high:g}")
    elif "min" in value or "max" in value:
        raise t.fail(var, "min/max only go with a normal distribution")
    return Distribution(kind, nums, low, high)


# --- one run ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs to fly run `index` (picklable: crosses process and machine boundaries)."""

    index: int  # NOMINAL: the nominal case
    test_path: str
    seed: int | None  # None: the test's own
    parameters: dict
    logs: str
    plots: bool
    flavour: str = "px4"  # what the vehicle is on the wire (--flavour)


def draw(spec: CampaignSpec, index: int) -> tuple[int, dict]:
    """Run `index`'s flight seed and parameter draws: a pure function of (campaign seed, index)."""
    import numpy as np

    rng = np.random.default_rng([spec.seed, index])
    seed = int(rng.integers(0, 2**31 - 1))
    params = {var: round(dist.draw(rng), 6) for var, dist in spec.vary.items()}
    return seed, params


def tasks(spec: CampaignSpec, only: list[int] | None = None) -> list[RunTask]:
    indices = only if only is not None else list(range(spec.runs))
    out = []
    for i in indices:
        seed, params = draw(spec, i)
        out.append(RunTask(i, str(spec.test_path), seed, params, spec.logs, spec.plots))
    return out


def nominal_task(spec: CampaignSpec) -> RunTask:
    """The test as written: no variable drawn, its own seed, the same logs and plots policy."""
    return RunTask(NOMINAL, str(spec.test_path), None, {}, spec.logs, spec.plots)


def scenario_for(task: RunTask):
    """The scenario and mission of one run: the campaign's test with the run's seed and draws applied."""
    from tools.mission_run import load_test
    from tools.scenario import Sensors

    scenario, mission = load_test(task.test_path)
    p = task.parameters
    wind = scenario.wind
    if "wind_speed_m_s" in p or "wind_direction_deg" in p:
        n0, e0, d0 = wind.mean_ned_m_s
        speed = p.get("wind_speed_m_s", math.hypot(n0, e0))
        heading = math.radians(p.get("wind_direction_deg", math.degrees(math.atan2(e0, n0))))
        wind = replace(wind, mean_ned_m_s=(speed * math.cos(heading), speed * math.sin(heading), d0))
    if "turbulence_w20_m_s" in p:
        wind = replace(wind, turbulence_w20_m_s=p["turbulence_w20_m_s"])
    scenario = replace(scenario, seed=scenario.seed if task.seed is None else task.seed, wind=wind)
    if "noise_scale" in p:
        scenario = replace(scenario, sensors=Sensors(p["noise_scale"]))
    if "battery_soc" in p:
        scenario = replace(scenario, initial_soc=p["battery_soc"])
    return scenario, mission


def fly_task(task: RunTask) -> dict:
    """Fly one run in a scratch folder and return its report and the files to keep (name → bytes).

    The local pool and Ray both call this; the files travel back with the result, so a cluster's logs end up in the
    campaign folder on the machine that started it.
    """
    from tools.mission_run import RunOptions, fly

    scenario, mission = scenario_for(task)
    p = task.parameters
    scratch = Path(tempfile.mkdtemp(prefix=f"quadsitl-run{task.index:04d}-"))
    try:
        options = RunOptions(log=task.logs == "all", plots=task.plots, quiet=True,
                             mass_scale=p.get("mass_scale", 1.0), inertia_scale=p.get("inertia_scale", 1.0),
                             extra=dict(p, run=task.index), flavour=task.flavour)
        report = _fly_safely(fly, scenario, mission, scratch, options, task)
        if task.logs == "failed" and not report["passed"]:
            # Logging costs ~20 % of a flight's speed, so a passing run flies without; a failed one is flown again
            # with logs: in lockstep that is the same flight, bit for bit, and the report says so.
            first = report
            for f in scratch.iterdir():
                f.unlink()
            report = _fly_safely(fly, scenario, mission, scratch, replace(options, log=True), task)
            if report.get("run") is not None:
                report["run"]["reflown_for_logs"] = True
                report["run"]["same_as_first_flight"] = _same_result(first, report)
        if report.get("run") is not None:
            report["run"]["niceness"] = os.nice(0)  # a worker's priority, its flights' (Ray's default is 15)
        files = {}
        for f in sorted(scratch.iterdir()):
            if f.name == "report.json" or f.is_dir():
                continue
            files[f.name] = f.read_bytes()
        return {"index": task.index, "report": report, "files": files}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _fly_safely(fly, scenario, mission, folder, options, task) -> dict:
    try:
        return fly(scenario, mission, folder, options)
    except Exception as exc:  # a broken run must not take the campaign down: it is reported as an error
        return {"verdict": "error", "passed": False, "reasons": [f"{type(exc).__name__}: {exc}"], "checks": [],
                "seed": task.seed, "parameters": dict(task.parameters, run=task.index), "run": {}}


def _same_result(a: dict, b: dict) -> bool:
    from tools.mission_run import result_part

    return result_part(a) == result_part(b)


# --- execution: a local pool or Ray, one code path -------------------------------------------------------------------
def default_workers() -> int:
    """One flight per FLIGHT_CPUS cores, at least one."""
    return max(1, (os.cpu_count() or 1) // FLIGHT_CPUS)


class LocalPool:
    """Runs fly_task in worker processes on this machine."""

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers
        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, task: RunTask):
        return self.pool.submit(fly_task, task)

    def completed(self, futures):
        from concurrent.futures import as_completed

        for f in as_completed(futures):
            yield f.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class RayPool:
    """Runs fly_task as Ray tasks (one flight each, FLIGHT_CPUS CPUs reserved) on a cluster or a local instance."""

    def __init__(self, address: str):
        try:
            import ray
        except ImportError:
            raise UserError("--ray: Ray is not installed (pip install 'quadsitl[ray]')") from None
        self.ray = ray
        kwargs = {"include_dashboard": False, "log_to_driver": False, "ignore_reinit_error": True}
        if address == "local":
            # Ray runs its workers at nice 15 (RAY_worker_niceness): beside anything at normal priority a flight, a
            # child of its worker, then crawls (×0.18 in lockstep beside two CPU hogs, against ×10 at nice 0)
            ray.init(_system_config={"worker_niceness": 0}, **kwargs)
        else:
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise UserError(f"--ray {address}: cannot connect to the Ray cluster ({exc})") from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.cpus = min(FLIGHT_CPUS, cpus)
        self.workers = max(1, cpus // self.cpus)
        self.remote = ray.remote(num_cpus=self.cpus, max_retries=0)(fly_task)

    def submit(self, task: RunTask):
        return self.remote.remote(task)

    def completed(self, futures):
        pending = list(futures)
        while pending:
            done, pending = self.ray.wait(pending, num_returns=1)
            for ref in done:
                yield self.ray.get(ref)

    def close(self) -> None:
        self.ray.shutdown()


class ProgressBar:
    """[####......] 37/100  pass 36  fail 1  eta 3m12s — redrawn on a terminal; on a pipe one line per run."""

    def __init__(self, total: int, enabled: bool = True, stream=None):
        self.total, self.done, self.passed = total, 0, 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self.t0 = time.monotonic()

    def update(self, result: dict) -> None:
        self.done += 1
        self.passed += bool(result["report"]["passed"])
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        width = 30
        filled = int(width * self.done / self.total)
        bar = f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}  pass {self.passed}  " \
              f"fail {self.done - self.passed}  {elapsed:.0f} s, eta {_duration(eta)}"
        if self.tty:
            self.stream.write("\r\x1b[2K" + bar + ("\n" if self.done == self.total else ""))
        else:
            r = result["report"]
            self.stream.write(f"{bar}  (run {result['index']}: {r['verdict']})\n")
        self.stream.flush()


def _duration(s: float) -> str:
    return f"{int(s // 60)}m{int(s % 60):02d}s" if s >= 60 else f"{s:.0f}s"


def execute(spec: CampaignSpec, out: Path, task_list: list[RunTask], pool, progress: bool = True) -> list[dict]:
    """Submit every task to the pool, write each run's folder as it comes back, return the results by index."""
    bar = ProgressBar(sum(t.index != NOMINAL for t in task_list), progress)
    results = []
    futures = [pool.submit(t) for t in task_list]
    for result in pool.completed(futures):
        nominal = result["index"] == NOMINAL
        run_dir = out / "nominal" if nominal else out / "runs" / f"{result['index']:03d}"
        run_dir.mkdir(parents=True, exist_ok=True)
        report = result["report"]
        if report.get("run"):
            report["run"]["folder"] = str(run_dir)
        for name, data in result["files"].items():
            (run_dir / name).write_bytes(data)
        (run_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        results.append({"index": result["index"], "report": report})
        if not nominal:
            bar.update(result)
    return sorted(results, key=lambda r: r["index"])


# --- summary ---------------------------------------------------------------------------------------------------------
def severity(report: dict) -> float:
    """How badly a run did: errors and crashes first, then the worst check as measured ÷ limit."""
    if report["verdict"] == "error":
        return math.inf
    worst = 0.0
    for ch in report["checks"]:
        limit = _limit_value(report, ch)
        if ch["value"] is not None and limit:
            worst = max(worst, ch["value"] / limit)
        if ch["enabled"] and ch["passed"] is False:
            worst = max(worst, 1.0 + (10.0 if ch["name"] == "crash" else 0.0))
    return worst


def _limit_value(report: dict, ch: dict) -> float | None:
    text = ch["limit"]
    if not text.startswith("≤"):
        return None
    try:
        return float(text[1:].strip().split()[0].rstrip("°"))
    except ValueError:
        return None


def against_nominal(checks: dict, nominal: dict | None) -> dict:
    """Each check's nominal value, and its worst over the runs against it (difference and ratio)."""
    if nominal is None:
        return {}
    values = {ch["name"]: ch["value"] for ch in nominal["checks"]}
    out = {"verdict": nominal["verdict"], "passed": bool(nominal["passed"]), "checks": {}}
    for name, c in checks.items():
        value = values.get(name)
        if value is None or "max" not in c:
            continue
        entry = {"nominal": round(value, 4), "worst": c["max"], "worst_minus_nominal": round(c["max"] - value, 4)}
        if value > 0:
            entry["worst_ratio"] = round(c["max"] / value, 3)
        out["checks"][name] = entry
    return out


def summarize(spec: CampaignSpec, results: list[dict], wall_s: float, workers: int, backend: str,
              nominal: dict | None = None) -> dict:
    """The summary of the runs (`nominal`: the nominal run's report, to set the worst values against)."""
    import numpy as np

    reports = [r["report"] for r in results]
    n = len(reports)
    passed = sum(bool(r["passed"]) for r in reports)
    errors = sum(r["verdict"] == "error" for r in reports)
    checks = {}
    names = []
    for r in reports:
        for ch in r["checks"]:
            if ch["name"] not in names:
                names.append(ch["name"])
    for name in names:
        values = [ch["value"] for r in reports for ch in r["checks"] if ch["name"] == name and ch["value"] is not None]
        outcomes = [ch["passed"] for r in reports for ch in r["checks"] if ch["name"] == name and ch["enabled"]]
        entry = {"failed": sum(1 for o in outcomes if o is False), "judged": len(outcomes)}
        if values:
            v = np.array(values, dtype=float)
            entry.update({"min": float(v.min()), "p5": float(np.percentile(v, 5)), "p50": float(np.median(v)),
                          "p95": float(np.percentile(v, 95)), "max": float(v.max()), "mean": float(v.mean())})
        checks[name] = {k: (round(x, 4) if isinstance(x, float) else x) for k, x in entry.items()}
    order = sorted(range(n), key=lambda i: (-severity(reports[i]), results[i]["index"]))
    worst = []
    for i in order[:WORST_SHOWN]:
        r = reports[i]
        worst.append({"run": results[i]["index"], "seed": r["seed"], "verdict": r["verdict"],
                      "severity": None if math.isinf(severity(r)) else round(severity(r), 3),
                      "failed": [c["name"] for c in r["checks"] if c["enabled"] and c["passed"] is False],
                      "reasons": r["reasons"], "parameters": r.get("parameters", {}),
                      "rerun": f"quadsitl campaign run {spec.path} --run {results[i]['index']}"
                               + ("" if r.get("flavour", "px4") == "px4" else f" --flavour {r['flavour']}")})
    flights_per_min = n / wall_s * 60 if wall_s > 0 else 0.0
    return {"campaign": spec.name, "spec": str(spec.path), "test": str(spec.test_path), "seed": spec.seed,
            "runs": n, "passed": passed, "failed": n - passed - errors, "errors": errors,
            "pass_rate": round(passed / n, 4) if n else 0.0, "checks": checks, "worst": worst,
            "nominal": against_nominal(checks, nominal),
            "vary": {k: d.describe() for k, d in spec.vary.items()}, "wall_s": round(wall_s, 1),
            "flights_per_minute": round(flights_per_min, 2), "workers": workers, "backend": backend}


def write_csv(results: list[dict], path: Path) -> None:
    names, params = [], []
    for r in results:
        for ch in r["report"]["checks"]:
            if ch["name"] not in names:
                names.append(ch["name"])
        for k in r["report"].get("parameters", {}):
            if k not in params and k != "run":
                params.append(k)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        columns = [f"{n}_{x}" for n in names for x in ("value", "pass")]
        w.writerow(["run", "seed", "verdict", "passed", *params, *columns, "impact_speed_m_s", "failsafes", "wall_s",
                    "realtime_factor", "reasons"])
        for r in results:
            rep = r["report"]
            by = {ch["name"]: ch for ch in rep["checks"]}
            row = [r["index"], rep["seed"], rep["verdict"], int(bool(rep["passed"]))]
            row += [rep.get("parameters", {}).get(k, "") for k in params]
            for n in names:
                ch = by.get(n)
                row += ["" if ch is None or ch["value"] is None else ch["value"],
                        "" if ch is None or ch["passed"] is None else int(ch["passed"])]
            crash = rep.get("crash") or {}
            flight = rep.get("flight") or {}
            run = rep.get("run") or {}
            row += [crash.get("impact_speed_m_s", ""), " ".join(flight.get("failsafes", [])),
                    run.get("wall_s", ""), run.get("realtime_factor", ""), "; ".join(rep["reasons"])]
            w.writerow(row)


def format_summary(s: dict) -> str:
    lines = [f"campaign {s['campaign']}: {s['runs']} runs, {s['passed']} passed, {s['failed']} failed, "
             f"{s['errors']} errors — pass rate {s['pass_rate']:.1%}",
             f"{s['wall_s']:.0f} s wall, {s['flights_per_minute']:.1f} flights/min, {s['workers']} at a time "
             f"({s['backend']})"]
    if s["vary"]:
        lines.append("varied: " + "; ".join(f"{k} {v}" for k, v in s["vary"].items()))
    nominal = s.get("nominal") or {}
    if nominal:
        lines.append(f"nominal case (nothing drawn): {nominal['verdict']}; the autopilot flies the nominal airframe's "
                     "parameters in every run")
    rows = [("check", "failed", "min", "p50", "p95", "max", "nominal", "worst ÷ nominal")]
    for name, c in s["checks"].items():
        fmt = (lambda k: f"{c[k]:.3g}" if k in c else "-")
        n = nominal.get("checks", {}).get(name, {})
        rows.append((name, f"{c['failed']}/{c['judged']}", fmt("min"), fmt("p50"), fmt("p95"), fmt("max"),
                     f"{n['nominal']:.3g}" if n else "-", f"×{n['worst_ratio']:.2f}" if "worst_ratio" in n else "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines += ["  ".join(v.ljust(widths[i]) for i, v in enumerate(r)) for r in rows]
    for name in TRACKING_CHECKS:
        n = nominal.get("checks", {}).get(name)
        if n:
            lines.append(f"worst {name} error {n['worst']:.3g} m against {n['nominal']:.3g} m nominal "
                         f"(+{n['worst_minus_nominal']:.3g} m)")
    lines.append("worst runs:")
    for w in s["worst"]:
        why = ", ".join(w["failed"]) or ("; ".join(w["reasons"]) if w["reasons"] else "passed")
        params = ", ".join(f"{k}={v:g}" for k, v in w["parameters"].items() if k != "run")
        lines.append(f"  run {w['run']} seed {w['seed']}: {w['verdict']} ({why}) {params}")
        lines.append(f"    again: {w['rerun']}")
    return "\n".join(lines)


# --- command line ----------------------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="campaign_command", required=True, parser_class=type(p))
    q = sub.add_parser("run", help="fly one scenario N times with varied conditions and summarize",
                       description=__doc__.split("\n\n")[1])
    q.add_argument("spec", help="the campaign spec (TOML, docs/campaigns.md)")
    q.add_argument("--out", metavar="DIR", help="campaign folder (default logs/campaign-<UTC>-<name>/)")
    q.add_argument("--runs", type=int, default=None, metavar="N", help="override the spec's number of runs")
    q.add_argument("--workers", type=int, default=None, metavar="N",
                   help="flights at a time on this machine (default: one per core)")
    q.add_argument("--ray", metavar="ADDRESS", help="run on a Ray cluster at ADDRESS ('local': a local Ray instance)")
    q.add_argument("--run", type=int, action="append", metavar="I", help="fly only run I again (repeatable)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    from quadsitl import options

    options.add_flavour_argument(q)


def run(args: argparse.Namespace) -> int:
    from quadsitl.runs import log_dir, utc_stamp

    spec = load_spec(args.spec)
    if args.runs is not None:
        if args.runs < 1:
            raise UserError(f"--runs {args.runs}: expected at least 1")
        spec = replace(spec, runs=args.runs)
    only = None
    if args.run:
        bad = [i for i in args.run if not 0 <= i < spec.runs]
        if bad:
            raise UserError(f"--run {bad[0]}: expected a run index 0..{spec.runs - 1}")
        only = sorted(set(args.run))
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: expected at least 1")
    from tools.mission_run import load_test

    load_test(spec.test_path)  # a bad scenario or mission: one line now, not N errors later
    out = Path(args.out) if args.out else log_dir(None) / f"campaign-{utc_stamp()}-{spec.name}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create it ({exc.strerror})") from None
    (out / "campaign.toml").write_text(spec.text)
    task_list = tasks(spec, only)
    if only is None:
        task_list.insert(0, nominal_task(spec))
    task_list = [replace(t, flavour=args.flavour) for t in task_list]
    if args.ray:
        pool, backend = RayPool(args.ray), f"ray {args.ray}"
    else:
        workers = args.workers or spec.workers or default_workers()
        pool, backend = LocalPool(min(workers, len(task_list))), "local pool"
    t0 = time.monotonic()
    try:
        results = execute(spec, out, task_list, pool, progress=not args.quiet)
    finally:
        pool.close()
    wall = time.monotonic() - t0
    nominal = next((r["report"] for r in results if r["index"] == NOMINAL), None)
    results = [r for r in results if r["index"] != NOMINAL]
    summary = summarize(spec, results, wall, pool.workers, backend, nominal)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_csv(results, out / "runs.csv")
    if only is not None and len(results) == 1:
        from tools.mission_run import format_report

        print(format_report(results[0]["report"]))
    print(format_summary(summary))
    print(f"campaign folder: {out}")
    return 0 if summary["passed"] == summary["runs"] else 1
