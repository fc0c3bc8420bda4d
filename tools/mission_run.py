"""`quadsitl mission run FILE`: fly a mission test headless and judge it (docs/mission-tests.md).

FILE is a QGroundControl `.plan`, a `QGC WPL 110` `.waypoints` file, or a scenario `.toml` that names its mission
(docs/scenarios.md). The runner starts the plant and the autopilot in lockstep (or paced, `--speed X`), uploads the
fence, the rally points and the mission over the MAVLink mission protocol as a ground station does, switches to
MISSION mode, and lets the autopilot arm itself at `--arm-at` seconds of simulation time (its flight script), so the
flight starts at the same simulated instant whatever the wall clock did meanwhile: with the same seed, two runs are
the same flight and give the same report. It then waits for the landing (or the crash, or the time limit), measures
the checks (tools/mission_checks.py) and writes, in one run folder:

    report.json     verdict, every check with its measured value and limit, crash record, flight events
    track.png       the flown track (truth) over the plan, fence and rally points
    series.png      height, speed, tilt, battery and modes over time
    *.mcap          the plant's and the autopilot's flight logs
    processes.log   what the two processes printed
    mission + scenario copies, to fly the same test again

Exit code 0: the flight met the scenario's expectation; 1: it did not; 2: bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from quadsitl.errors import UserError

ARM_AT_S = 10.0  # default sim time of arming: the estimator converges in ~3 s, the upload takes well under 1 s
ARM_GRACE_S = 30.0  # not armed this long after --arm-at: the vehicle refused (the reason is in its STATUSTEXT)
AFTER_END_S = 5.0  # keep recording this long after the flight ended (the disarm comes ~3 s after touchdown)
HOVER_END_S = 5.0  # a mission that ends without landing: stop this long after its last item
STALL_WALL_S = 60.0  # no sim time passing for this long (wall): the simulation is stuck
GCS_LOSS_MARGIN_S = 2.0  # wall seconds beyond COM_DL_LOSS_T a simulated link loss must last to be noticed


FLAVOUR_LABELS = {"px4": "PX4 (--flavour px4)", "ardupilot": "ArduCopter (--flavour ardupilot)"}


class RunError(Exception):
    """The flight could not be carried out (the vehicle refused the mission, would not arm, a process died)."""


@dataclass(frozen=True)
class RunOptions:
    speed: float | None = None  # None: lockstep (as fast as it goes); else paced at this real-time factor
    arm_at_s: float = ARM_AT_S
    log: bool = True  # MCAP logs of both processes into the run folder
    plots: bool = True
    quiet: bool = False  # no progress line
    mass_scale: float = 1.0  # plant mass and inertia offsets (campaigns)
    inertia_scale: float = 1.0
    extra: dict | None = None  # recorded in the report as "parameters" (campaign draws)
    signing_key: str | None = None  # MAVLink 2 signing on the ground links (--signing-key)
    flavour: str = "px4"  # what the vehicle is on the wire: px4 or ardupilot (--flavour)


# --- loading ---------------------------------------------------------------------------------------------------------
def load_test(path: str | Path, mission_path: str | Path | None = None):
    """(scenario, mission) from a .plan/.waypoints file or a scenario .toml; UserError on any defect."""
    from tools.mission_files import load_mission
    from tools.scenario import default_scenario, load_scenario

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: file not found")
    if path.suffix == ".toml":
        scenario = load_scenario(path)
        if mission_path is not None:
            scenario = replace(scenario, mission_path=Path(mission_path))
        if scenario.mission_path is None:
            raise UserError(f"{path}: scenario.mission: missing (name the .plan or .waypoints file, or give --mission)")
        mission = load_mission(scenario.mission_path)
    else:
        if mission_path is not None:
            raise UserError(f"--mission {mission_path}: only goes with a scenario .toml, not with {path.name}")
        scenario = default_scenario(path)
        mission = load_mission(path)
    mission.validate()
    if not mission.items:
        raise UserError(f"{scenario.mission_path}: the mission has no items")
    return scenario, mission


def vehicle_home(scenario, mission, flavour: str = "px4"):
    from quadsitl.geodesy import DEFAULT_HOME, GeoPoint

    if flavour == "ardupilot":  # ArduPilot SITL's home when neither the scenario nor the file gives one
        from autopilot.gcs.ardupilot import CMAC_HOME

        return scenario.home or mission.home or GeoPoint.parse(CMAC_HOME)
    return scenario.home or mission.home or DEFAULT_HOME


def effective_params(scenario) -> dict[str, float]:
    """Parameter values the autopilot flies with: defaults ← those derived from the airframe (with its
    control.params) ← the scenario's."""
    from autopilot.params import Params
    from sitl.airframe import load_airframe
    from tools.vehicle_params import derive

    params = Params(derive(load_airframe(scenario.airframe)))
    for name, value in scenario.params:
        params.set(name, value)
    return params.values


def plant_faults(scenario) -> tuple[list[str], tuple[float, float] | None]:
    """The scenario's faults as plant --fault specs, and the GCS link loss window (autopilot --gcs-loss)."""
    faults, gcs_loss = [], None
    for f in scenario.faults:
        if f.kind == "motor_failure":
            faults.append(f"motor:{f.motor}:{f.at_s!r}:{f.efficiency!r}")
        elif f.kind == "gps_loss":
            faults.append(f"gps:{f.at_s!r}:{f.duration_s!r}")
        elif f.kind == "battery_sag":
            faults.append(f"battery:{f.at_s!r}:{f.extra_resistance_ohm!r}:{f.capacity_loss!r}")
        else:
            if gcs_loss is not None:
                where = scenario.path or scenario.name
                raise UserError(f"{where}: faults: one gcs_link_loss per scenario (the autopilot has one window)")
            gcs_loss = (f.at_s, f.duration_s)
    return faults, gcs_loss


def pace_for(scenario, options: RunOptions, params: dict) -> tuple[float | None, str | None]:
    """Lockstep, unless a GCS link loss must outlast the autopilot's wall-clock heartbeat timeout: then a pace at which
    it does (returns the speed and a note saying why)."""
    _, gcs_loss = plant_faults(scenario)
    if gcs_loss is None:
        return options.speed, None
    needed = params["COM_DL_LOSS_T"] + GCS_LOSS_MARGIN_S
    speed = min(options.speed or math.inf, max(0.5, gcs_loss[1] / needed))
    return speed, (f"the GCS link loss of {gcs_loss[1]:g} s must outlast COM_DL_LOSS_T = {params['COM_DL_LOSS_T']:g} s "
                   f"of wall time: flying paced at {speed:.2f}× real time instead of lockstep")


# --- flying ----------------------------------------------------------------------------------------------------------
def build_simulation(scenario, mission, run_dir: Path, options: RunOptions, speed: float | None):
    from tools.simulation import Simulation

    faults, gcs_loss = plant_faults(scenario)
    w = scenario.wind
    return Simulation(
        airframe=scenario.airframe, lockstep=speed is None, speed=speed or 1.0, seed=scenario.seed,
        noise=scenario.sensors.noise, noise_scale=scenario.sensors.noise_scale if scenario.sensors.noise else 1.0,
        wind=tuple(w.mean_ned_m_s), turbulence=w.turbulence_w20_m_s, gusts=list(w.gusts),
        home=str(vehicle_home(scenario, mission, options.flavour)), battery_soc=scenario.initial_soc, faults=faults,
        gcs_loss=gcs_loss, mass_scale=options.mass_scale, inertia_scale=options.inertia_scale,
        params=dict(scenario.params), script=f"wait {options.arm_at_s!r}; arm",
        log_dir=str(run_dir) if options.log or gcs_loss else None, output=str(run_dir / "processes.log"),
        gcs_heartbeat=True, autopilot_args=["--no-param-file"], quiet=False, signing_key=options.signing_key,
        flavour=options.flavour)


class Progress:
    """One status line: sim time, real-time factor, mission item, mode. Redrawn in place on a terminal; on a pipe
    (CI logs) a plain line when the item or mode changes and every 10 s otherwise."""

    def __init__(self, enabled: bool, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self.wall0 = time.monotonic()
        self._last_line = 0.0
        self._last_key = None
        self._drawn = False

    def update(self, sim_t: float, item: str, mode: str, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        wall = now - self.wall0
        line = f"t = {sim_t:7.1f} s  ×{sim_t / wall if wall > 0 else 0:5.1f}  item {item:>7}  {mode}"
        if self.tty:
            if force or now - self._last_line > 0.2:
                self.stream.write("\r\x1b[2K" + line)
                self.stream.flush()
                self._last_line, self._drawn = now, True
        elif force or (item, mode) != self._last_key or now - self._last_line > 10.0:
            self.stream.write(line + "\n")
            self.stream.flush()
            self._last_line, self._last_key = now, (item, mode)

    def done(self) -> None:
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()


def fly(scenario, mission, run_dir: str | Path, options: RunOptions = RunOptions()) -> dict:
    """Fly the test once and write its run folder; returns the report (also in run_dir/report.json)."""
    from pymavlink.dialects.v20 import common as M

    from quadsitl.mission_items import FENCE, MISSION, RALLY
    from tools import mission_checks as mc
    from tools.simulation import SimulationTimeout

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    params = effective_params(scenario)
    speed, note = pace_for(scenario, options, params)
    home = vehicle_home(scenario, mission, options.flavour)
    time_limit = scenario.time_limit_s
    progress = Progress(not options.quiet)
    if note and not options.quiet:
        print(f"note: {note}", file=sys.stderr)
    sim = build_simulation(scenario, mission, run_dir, options, speed)
    wall0 = time.monotonic()
    error = None
    stop_reason = "time limit"
    armed_at = None
    cut = time_limit
    total = len(mission.items)

    try:
        with sim:
            sim.wait_ready(timeout=options.arm_at_s)
            if options.flavour == "ardupilot" and mission.fence_items():
                sim.set_param("FENCE_TYPE", 4)  # ArduCopter flies an uploaded fence only when enabled: this one,
                sim.set_param("FENCE_ENABLE", 1)  # not its default circle and ceiling, so both flavours judge alike
            for kind, items in ((FENCE, mission.fence_items()), (RALLY, mission.rally_items()),
                                (MISSION, mission.mission_items())):
                if items or kind == MISSION:
                    result = sim.upload(items, kind)
                    if result != M.MAV_MISSION_ACCEPTED:
                        name = M.enums["MAV_MISSION_RESULT"][result].name
                        text = sim.statustexts[-1] if sim.statustexts else ""
                        raise RunError(f"the vehicle refused the {['mission', 'fence', 'rally points'][kind]} "
                                       f"upload: {name} {text}".rstrip())
            result = sim.start_mission()
            if result != M.MAV_RESULT_ACCEPTED:
                raise RunError(f"MISSION_START refused ({result}): " + (sim.statustexts[-1] if sim.statustexts else ""))
            if sim.sim_time >= options.arm_at_s:
                raise RunError(f"the upload took until t = {sim.sim_time:.1f} s, past the arming time "
                               f"{options.arm_at_s:g} s: the flight would not start where it should (raise --arm-at)")
            tracker = mc.PhaseTracker()
            last_sim, last_progress_wall = -1.0, time.monotonic()
            hover_end = None
            while True:
                sim.pump(0.05)
                tracker.update(sim.truth)
                now = sim.sim_time
                if armed_at is None:
                    armed = [e.t for e in sim.events if e.kind == "armed" and e.value]
                    if armed:
                        armed_at = armed[0]
                    elif now > options.arm_at_s + ARM_GRACE_S:
                        why = [t for t in sim.statustexts if "denied" in t or "cannot arm" in t]
                        raise RunError("the vehicle did not arm" + (f": {why[-1]}" if why else ""))
                current = sim.messages.get("MISSION_CURRENT")
                mode = sim.mode.name if sim.mode else "?"
                seq = current.seq - sim.ground.seq_offset if current else 0  # (ArduPilot counts home as 0)
                progress.update(now, f"{seq + 1}/{total}", mode)
                exited = sim.processes_exited()
                if exited:
                    raise RunError(f"the {exited[0]} exited ({exited[1]}) at t = {now:.1f} s")
                if now > last_sim:
                    last_sim, last_progress_wall = now, time.monotonic()
                elif time.monotonic() - last_progress_wall > STALL_WALL_S:
                    raise RunError(f"the simulation stalled at t = {now:.1f} s")
                if now >= time_limit:
                    cut, stop_reason = time_limit, "time limit"
                    break
                if tracker.end_s is not None and sim.link_time >= tracker.end_s + AFTER_END_S:
                    cut, stop_reason = tracker.end_s + AFTER_END_S, "at rest on the ground"
                    break
                last_item = mission.items[-1]
                if (hover_end is None and last_item.command not in (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                                                                     M.MAV_CMD_NAV_LOITER_UNLIM)
                        and total - 1 in sim.reached and tracker.end_s is None):
                    reached_t = next(e.t for e in sim.events if e.kind == "reached" and e.value == total - 1)
                    hover_end = reached_t + HOVER_END_S
                if hover_end is not None and sim.link_time >= hover_end + 0.5 and tracker.end_s is None:
                    cut, stop_reason = hover_end, "mission complete (no landing)"
                    break
            cut = min(cut, time_limit)
    except SimulationTimeout as exc:
        error = f"{exc}".splitlines()[0]
    except RunError as exc:
        error = str(exc)
    finally:
        progress.done()
    wall = time.monotonic() - wall0
    unheard = _unheard_failsafes(sim) if error is None else []
    if unheard:
        sim.events = sorted(sim.events + unheard, key=lambda e: e.t)
    record = mc.FlightRecord.from_simulation(sim, armed_at, cut) if error is None else None

    nav_acc, alt_rad = params["NAV_ACC_RAD"], params["NAV_MC_ALT_RAD"]
    report = {"scenario": scenario.name, "description": scenario.description,
              "mission": str(scenario.mission_path) if scenario.mission_path else None, "seed": scenario.seed,
              "expect": {"outcome": scenario.expect.outcome, "failsafe": scenario.expect.failsafe,
                         "failed_checks": list(scenario.expect.failed_checks)},
              "parameters": options.extra or {}, "lockstep": speed is None, "flavour": options.flavour}
    if error is not None:
        report.update({"verdict": "error", "passed": False, "reasons": [error], "checks": [], "crash": None,
                       "flight": None})
    else:
        ev = mc.evaluate(scenario, mission.mission_items(), home, record, nav_acc, alt_rad)
        checks = ev.checks + [mc.crash_check(ev.crash)]
        passed, reasons = mc.verdict(scenario, checks, ev.crash)
        report.update({"verdict": "pass" if passed else "fail", "passed": passed, "reasons": reasons,
                       "checks": [ch.as_dict() for ch in checks], "crash": ev.crash,
                       "flight": dict(ev.flight, stop_reason=stop_reason)})
    stats = sim.plant_stats
    report["run"] = {  # what differs between two runs of the same flight: not part of the result
        "folder": str(run_dir), "wall_s": round(wall, 3),
        "realtime_factor": round(stats.get("realtime_factor", 0.0), 2), "sim_s": stats.get("sim_s"),
        "truth_samples_lost": sim.truth_gaps, "note": note, "plant_stats": stats,
        "logs": [p.name for p in sim.log_files()], "started_utc": _utc(wall0)}
    _copy_inputs(scenario, run_dir)
    (run_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    if options.plots and error is None:
        from tools import mission_plots

        mission_plots.track(record, mission, home, report, run_dir / "track.png")
        mission_plots.series(record, report, run_dir / "series.png")
    return report


def _unheard_failsafes(sim) -> list:
    """Failsafes the autopilot logged that the ground never heard (announced while the ground link was down), from
    the autopilot's own log: a GCS that lost the link learns what happened from the vehicle's log afterwards."""
    from collections import Counter

    from tools.simulation import Event, failsafe_name

    logs = [p for p in sim.log_files() if p.name.endswith("_autopilot.mcap")]
    if not logs or not any(e.kind == "link_lost" for e in sim.events):
        return []
    from quadsitl.log.reader import FlightLogs

    heard = Counter(sim.failsafes)
    out = []
    for rec in FlightLogs(logs).records({"/autopilot/events"}):
        text = rec.decode().text
        name = failsafe_name(text)
        if name is None:
            continue
        if heard[name] > 0:
            heard[name] -= 1
            continue
        t = rec.t_us / 1e6
        out += [Event(t, "statustext", f"{text} [from the vehicle log: not heard, the link was down]"),
                Event(t, "failsafe", name)]
    return out


def result_part(report: dict) -> dict:
    """The report without its "run" section: what two runs with the same seed must agree on."""
    return {k: v for k, v in report.items() if k != "run"}


def _utc(monotonic_start: float) -> str:
    import datetime as dt

    start = time.time() - (time.monotonic() - monotonic_start)
    return dt.datetime.fromtimestamp(start, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _copy_inputs(scenario, run_dir: Path) -> None:
    if scenario.mission_path is not None and scenario.mission_path.is_file():
        target = run_dir / scenario.mission_path.name
        if target.resolve() != scenario.mission_path.resolve():
            shutil.copyfile(scenario.mission_path, target)
    if scenario.text:
        (run_dir / "scenario.toml").write_text(scenario.text)


# --- printing --------------------------------------------------------------------------------------------------------
def format_report(report: dict) -> str:
    lines = [f"{report['scenario']}: seed {report['seed']}, expected {report['expect']['outcome']}"
             + (f" ({report['expect']['failsafe']})" if report['expect']['failsafe'] else "")
             + f", flown as {FLAVOUR_LABELS.get(report.get('flavour', 'px4'), report.get('flavour'))}"]
    if report["checks"]:
        rows = [("check", "result", "measured", "limit")]
        for ch in report["checks"]:
            result = "off" if not ch["enabled"] else {True: "pass", False: "FAIL", None: "n/a"}[ch["passed"]]
            rows.append((ch["name"], result, ch["measured"], ch["limit"]))
        widths = [max(len(r[i]) for r in rows) for i in range(3)]
        for r in rows:
            lines.append("  ".join(r[i].ljust(widths[i]) for i in range(3)) + "  " + r[3])
    flight = report.get("flight") or {}
    if flight:
        down = "crashed" if (report.get("crash") or {}).get("crashed") else "landed"
        landed = f"{down} at {flight['landed_s']} s" if flight["landed_s"] is not None else "did not land"
        lines.append(f"armed at {flight['armed_at_s']} s, {landed}, stopped: {flight['stop_reason']}; "
                     f"failsafes: {', '.join(flight['failsafes']) or 'none'}")
    verdict = report["verdict"].upper()
    lines.append(f"verdict: {verdict}" + (" — " + "; ".join(report["reasons"]) if report["reasons"] else ""))
    run = report["run"]
    lines.append(f"run folder: {run['folder']}  ({run['wall_s']:.1f} s wall, ×{run['realtime_factor']:.1f})")
    return "\n".join(lines)


# --- command line ----------------------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="mission_command", required=True, parser_class=type(p))
    q = sub.add_parser("run", help="fly a mission or scenario headless and judge it",
                       description=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(q)


def add_run_arguments(q: argparse.ArgumentParser) -> None:
    from quadsitl import options

    q.add_argument("file", help="a .plan, .waypoints or scenario .toml file")
    q.add_argument("--mission", metavar="FILE", help="the mission for a scenario that names none")
    q.add_argument("--out", metavar="DIR", help="run folder (default logs/mission-<UTC>-<name>/)")
    q.add_argument("--speed", type=options.speed_value, default=None, metavar="X",
                   help="pace at X× real time instead of lockstep ('max' = lockstep, the default)")
    q.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    q.add_argument("--time-limit", type=options.positive, default=None, metavar="S",
                   help="override the scenario's sim-time limit (s)")
    q.add_argument("--arm-at", type=options.positive, default=ARM_AT_S, metavar="S",
                   help=f"sim time the vehicle arms and starts the mission (default {ARM_AT_S:g} s)")
    q.add_argument("--no-log", action="store_true", help="no MCAP logs")
    q.add_argument("--no-plots", action="store_true", help="no PNG plots")
    q.add_argument("--json", action="store_true", help="print the report as JSON instead of the table")
    q.add_argument("--quiet", action="store_true", help="no progress line")
    options.add_signing_argument(q)
    options.add_flavour_argument(q)
    from quadsitl.log import live

    live.add_arguments(q)


def run(args: argparse.Namespace) -> int:
    from quadsitl.runs import log_dir, utc_stamp

    scenario, mission = load_test(args.file, args.mission)
    if args.seed is not None:
        if args.seed < 0:
            raise UserError(f"--seed {args.seed}: expected an integer ≥ 0")
        scenario = replace(scenario, seed=args.seed)
    if args.time_limit is not None:
        scenario = replace(scenario, time_limit_s=args.time_limit)
    if args.arm_at >= scenario.time_limit_s:
        raise UserError(f"--arm-at {args.arm_at:g}: must be before the time limit {scenario.time_limit_s:g} s")
    out = Path(args.out) if args.out else log_dir(None) / f"mission-{utc_stamp()}-{_safe(scenario.name)}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create it ({exc.strerror})") from None
    from quadsitl.log import live
    from quadsitl.log.live import RERUN_ENV

    view = live.RunView(args, label="quadsitl mission") if live.wants_view(args) else None
    if view:  # both processes of the flight stream to the viewer (or their parts of --rerun-save) through the env
        os.environ[RERUN_ENV] = view.options_for(0).to_env()
    try:
        report = fly(scenario, mission, out, RunOptions(speed=args.speed, arm_at_s=args.arm_at,
                                                        log=not args.no_log, plots=not args.no_plots,
                                                        quiet=args.quiet, signing_key=args.signing_key,
                                                        flavour=args.flavour))
    finally:
        if view:
            os.environ.pop(RERUN_ENV, None)
            view.finish()
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0 if report["passed"] else 1


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)[:60]
