"""The two processes together: lockstep throughput and CPU per sim second, logging overhead, and 1× pacing.

Runs the default vehicle (HIL 250 Hz, physics 1 kHz, sensor noise on) flying a script (takeoff, a goto, hold) in
lockstep for 60 s of sim time, without and with logging (eight times each, in pairs), then for 60 s at 1× (`--quick`:
20 s and 10 s). Figures come from the processes' own statistics (`--stats`), counted from the first answered frame,
so start-up does not count.

The throughputs are the best run of each. The cost of logging is the median over the pairs of runs taken one after
the other (without then with, and with then without, in turn, so that a drift does not always favour one side): a
shared machine's speed drifts by ±20 % over minutes, and a pair sees about the same machine; the cost between the
two best runs is printed too.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="20 s lockstep runs and a 10 s 1× run")
    p.add_argument("--seconds", type=float, default=None, help="sim seconds of each lockstep run (default 60)")
    p.add_argument("--repeats", type=int, default=8, help="pairs of lockstep runs, without and with logging "
                                                          "(default 8)")


SCRIPT = "arm; takeoff 10; goto 30 0 -10; goto 30 30 -15; hold 1000"


def _run(duration: float, lockstep: bool, log_dir: str | None, workdir: str, tag: str) -> dict:
    from quadsitl.launch import VehicleProcesses, VehicleSpec, free_udp_port

    plant_stats = os.path.join(workdir, f"{tag}-plant.json")
    ap_stats = os.path.join(workdir, f"{tag}-autopilot.json")
    spec = VehicleSpec(instance=30, lockstep=lockstep, speed=1.0, seed=1, duration=duration, script=SCRIPT,
                       simulator_port=free_udp_port(), gcs_port=free_udp_port(), api_port=free_udp_port(),
                       log_dir=log_dir, no_log=log_dir is None, quiet=True, stats_file=plant_stats,
                       autopilot_args=["--stats", ap_stats, "--no-param-file"])
    with open(os.path.join(workdir, f"{tag}.out"), "w") as out:
        procs = VehicleProcesses(spec, stdout=out, stderr=out).start()
        try:
            while procs.plant.poll() is None:
                time.sleep(0.05)
        finally:
            procs.stop()
    plant = json.load(open(plant_stats))
    autopilot = json.load(open(ap_stats))
    return {"plant": plant, "autopilot": autopilot}


def run(args: argparse.Namespace) -> dict:
    from quadsitl.errors import UserError

    seconds = args.seconds or (20.0 if args.quick else 60.0)
    if not seconds > 0:
        raise UserError(f"--seconds {seconds}: expected a positive number")
    if args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: expected at least 1")
    realtime_seconds = 10.0 if args.quick else 60.0
    with tempfile.TemporaryDirectory(prefix="quadsitl-bench-") as work:
        # without and with logging in turn: the machines are shared, and a neighbour's burst in one run would
        # otherwise pass for the cost of logging
        bare_runs, logged_runs = [], []
        for k in range(args.repeats):
            pair = [(bare_runs, None, f"lockstep-{k}"),
                    (logged_runs, os.path.join(work, f"logs-{k}"), f"lockstep-logged-{k}")]
            for runs, log_dir, tag in pair if k % 2 == 0 else pair[::-1]:
                runs.append(_run(seconds, True, log_dir, work, tag))
        paced = _run(realtime_seconds, False, None, work, "realtime")
    bare, logged = (max(runs, key=lambda r: r["plant"]["realtime_factor"]) for runs in (bare_runs, logged_runs))

    def cpu_per_sim_s(r):
        return (r["plant"]["cpu_s"] + r["autopilot"]["cpu_s"]) / max(r["plant"]["paired_sim_s"], 1e-9)

    rtf, rtf_logged = bare["plant"]["realtime_factor"], logged["plant"]["realtime_factor"]
    pair_costs = [1.0 - g["plant"]["realtime_factor"] / b["plant"]["realtime_factor"]
                  for b, g in zip(bare_runs, logged_runs) if b["plant"]["realtime_factor"] > 0]
    p = paced["plant"]
    return {
        "sim_seconds_lockstep": seconds,
        "lockstep_runs_each": args.repeats,
        "realtime_factor_lockstep": rtf,
        "cpu_s_per_sim_s_lockstep": cpu_per_sim_s(bare),
        "answer_wait_p50_us": bare["plant"]["answer_wait_p50_us"],
        "realtime_factor_lockstep_logging": rtf_logged,
        "logging_throughput_cost": statistics.median(pair_costs) if pair_costs else 0.0,
        "logging_throughput_cost_pairs": pair_costs,
        "logging_throughput_cost_best_runs": 1.0 - rtf_logged / rtf if rtf > 0 else 0.0,
        # every run, to see the spread a shared machine gives (the throughputs above are the best of each)
        "realtime_factor_lockstep_runs": [r["plant"]["realtime_factor"] for r in bare_runs],
        "realtime_factor_lockstep_logging_runs": [r["plant"]["realtime_factor"] for r in logged_runs],
        "sim_seconds_1x": realtime_seconds,
        "realtime_factor_1x": p["realtime_factor"],
        "lateness_p99_ms": p["lateness_p99_ms"],
        "lateness_max_ms": p["lateness_max_ms"],
        "cpu_fraction_1x": (p["cpu_s"] + paced["autopilot"]["cpu_s"]) / max(p["paired_wall_s"], 1e-9),
    }
