"""The two processes together: lockstep throughput and CPU per sim second, logging overhead, and 1× pacing.

Runs the default vehicle (HIL 250 Hz, physics 1 kHz, sensor noise on) flying a script (takeoff, a goto, hold) in
lockstep for 60 s of sim time, without and with logging (eight pairs), then for 60 s at 1× (`--quick`: 20 s and
10 s). Figures come from the processes' own statistics (`--stats`), counted from the first answered frame, so
start-up does not count.

Then, each on its own: lockstep with two CPU hogs at normal priority beside it (a laptop with QGroundControl, a browser
and an IDE), paced ×1 with the same hogs (the factor it achieves, link losses, each process's CPU share of a core),
and lockstep through a relay that loses 10 % of the datagrams against the same relay losing none. Last, two bare
processes that only pass HIL-sized datagrams back and forth: the round trip no code of ours runs in, and the factor
it alone would allow (the ceiling of any lockstep pair on this machine); and the loggers' CPU per simulated second
(what logging costs is where that CPU comes from).

The two stacks of a pair run at the same time, taking turns of SLICE_S of wall time: the one whose turn it is not is
stopped (SIGSTOP), so the two never compete for the CPU, and each one's throughput is its sim time over its own
turns. A shared machine's speed drifts by ±20 % over seconds to minutes; runs one after the other each saw another
machine, turns a quarter of a second long see the same one. Lockstep does not mind the pauses (the peer's answer
waits in its socket); a turn is well under the processes' link-loss times. A stack's loggers stop and go with it.
The cost of logging is the median over the pairs; the throughputs are the best stack of each kind.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager

SLICE_S = 0.25  # wall seconds a stack of a pair runs before the other's turn


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="20 s lockstep runs and a 10 s 1× run")
    p.add_argument("--seconds", type=float, default=None, help="sim seconds of each lockstep run (default 60)")
    p.add_argument("--repeats", type=int, default=8, help="pairs of lockstep runs, without and with logging "
                                                          "(default 8)")


SCRIPT = "arm; takeoff 10; goto 30 0 -10; goto 30 30 -15; hold 1000"


def _stats_files(workdir: str, tag: str) -> dict[str, str]:
    """Where each process of a run writes its --stats."""
    return {process: os.path.join(workdir, f"{tag}-{process}.json") for process in ("plant", "autopilot")}


def _spec(duration: float, lockstep: bool, log_dir: str | None, workdir: str, tag: str, plant_port: int | None = None,
          relay_port: int | None = None):
    """One bench vehicle; relay_port: the autopilot talks to the plant (on plant_port) through it."""
    from tools.launch import VehicleSpec, free_udp_port

    files = _stats_files(workdir, tag)
    relay = ["--plant", f"127.0.0.1:{relay_port}"] if relay_port else []
    return VehicleSpec(instance=30, lockstep=lockstep, speed=1.0, seed=1, duration=duration, script=SCRIPT,
                       simulator_port=plant_port or free_udp_port(), gcs_port=free_udp_port(),
                       api_port=free_udp_port(), log_dir=log_dir, no_log=log_dir is None, quiet=True,
                       stats_file=files["plant"], autopilot_args=["--stats", files["autopilot"], "--no-param-file",
                                                                  *relay])


def _progress(text: str) -> None:
    """What the benchmark is doing, on a terminal (it takes minutes); nothing in a pipe."""
    if sys.stderr.isatty():
        print(f"bench stack: {text}", file=sys.stderr, flush=True)


@contextmanager
def _cpu_hogs(count: int = 2):
    """Processes that want a whole core each, at normal priority, for as long as the block runs."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def _lossy(seconds: float, loss: float, work: str, tag: str) -> dict:
    from tools.launch import free_udp_port
    from tools.lossy_link import LossyLink

    plant_port = free_udp_port()
    with LossyLink(plant_port, loss) as relay:
        result = _run(_spec(seconds, True, None, work, tag, plant_port, relay.port), work, tag)
    return result


def _stats(workdir: str, tag: str) -> dict:
    return {process: json.load(open(path)) for process, path in _stats_files(workdir, tag).items()}


def _run(spec, workdir: str, tag: str) -> dict:
    """One stack alone, to its end."""
    from tools.launch import VehicleProcesses

    with open(os.path.join(workdir, f"{tag}.out"), "w") as out:
        procs = VehicleProcesses(spec, stdout=out, stderr=out).start()
        try:
            while procs.plant.poll() is None:
                time.sleep(0.05)
        finally:
            procs.stop()
    return _stats(workdir, tag)


def _signal_all(procs, sig) -> None:
    """sig to each process of the stack and to the processes they started (their loggers)."""
    from tools.launch import child_pids

    for _, proc in procs.processes:
        if proc.poll() is None:
            for pid in (proc.pid, *child_pids(proc.pid)):
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass


def _transport_round_trip_us(round_trips: int = 20_000) -> float:
    """The median round trip of a HIL_SENSOR-sized datagram and a HIL_ACTUATOR_CONTROLS-sized answer between two
    Python processes over loopback UDP, each waiting as the pair does (quadsitl.mavlink.Spin, then the kernel) and
    doing nothing else: the part of a lockstep frame that no code of ours runs in. 4 ms (a 250 Hz frame) over it is
    the factor a pair of processes that took no time at all would reach here."""
    import select
    import socket

    from quadsitl.mavlink import Spin

    plant, autopilot = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for sock in (plant, autopilot):
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
    autopilot.connect(plant.getsockname())  # as the autopilot's simulator link is

    def wait(sock, spin) -> None:
        poller = select.poll()
        poller.register(sock, select.POLLIN)
        if not spin.wait(poller.poll, 1.0):
            poller.poll(1000)

    child = os.fork()
    if child == 0:  # the autopilot: answer every frame
        try:
            spin = Spin()
            for _ in range(round_trips):
                wait(autopilot, spin)
                autopilot.recv(65535)
                autopilot.send(bytes(81))
        finally:
            os._exit(0)
    spin, times, peer = Spin(), [], autopilot.getsockname()
    try:
        for _ in range(round_trips):
            start = time.perf_counter()
            plant.sendto(bytes(77), peer)
            wait(plant, spin)
            plant.recvfrom(65535)
            times.append(time.perf_counter() - start)
    finally:
        os.waitpid(child, 0)
        plant.close()
        autopilot.close()
    return statistics.median(times) * 1e6


def _logger_cpu_per_sim_s(log_dir: str, sim_s: float) -> float:
    """The CPU seconds both loggers of a run spent (their logs' quadsitl_log metadata, start-up included) per second
    of simulated time."""
    from mcap.reader import make_reader

    total = 0.0
    for name in os.listdir(log_dir):
        if name.endswith(".mcap"):
            with open(os.path.join(log_dir, name), "rb") as f:
                for record in make_reader(f).iter_metadata():
                    if record.name == "quadsitl_log":
                        total += float(record.metadata.get("logger_cpu_s", 0.0))
    return total / max(sim_s, 1e-9)


def _run_in_turns(specs, workdir: str, tags) -> list[dict]:
    """Stacks started together, each running in turn for SLICE_S while the others are stopped, to their ends; each
    one's stats with "turn_realtime_factor": its paired sim time over the wall time of its turns in that span."""
    from tools.launch import VehicleProcesses

    outs = [open(os.path.join(workdir, f"{tag}.out"), "w") for tag in tags]
    stacks = []
    turns: list[list[tuple[float, float]]] = [[] for _ in specs]
    try:
        for spec, out in zip(specs, outs):
            stacks.append(VehicleProcesses(spec, stdout=out, stderr=out).start())
            _signal_all(stacks[-1], signal.SIGSTOP)
        while any(s.plant.poll() is None for s in stacks):
            for k, procs in enumerate(stacks):
                if procs.plant.poll() is not None:
                    continue
                start = time.monotonic()
                _signal_all(procs, signal.SIGCONT)
                time.sleep(SLICE_S)
                _signal_all(procs, signal.SIGSTOP)
                turns[k].append((start, time.monotonic()))
    finally:
        for procs in stacks:
            _signal_all(procs, signal.SIGCONT)  # a stopped process would not see the SIGTERM
            procs.stop()
        for out in outs:
            out.close()
    results = []
    for tag, spans in zip(tags, turns):
        r = _stats(workdir, tag)
        p = r["plant"]
        active = sum(max(0.0, min(end, p["end_monotonic_s"]) - max(start, p["paired_monotonic_s"]))
                     for start, end in spans)
        r["turn_realtime_factor"] = p["paired_sim_s"] / active if active > 0 else 0.0
        results.append(r)
    return results


def run(args: argparse.Namespace) -> dict:
    from quadsitl.errors import UserError

    seconds = args.seconds or (20.0 if args.quick else 60.0)
    if not seconds > 0:
        raise UserError(f"--seconds {seconds}: expected a positive number")
    if args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: expected at least 1")
    realtime_seconds = 10.0 if args.quick else 60.0
    with tempfile.TemporaryDirectory(prefix="quadsitl-bench-") as work:
        bare_runs, logged_runs = [], []
        for k in range(args.repeats):
            _progress(f"lockstep pair {k + 1}/{args.repeats} without and with logging ({seconds:g} s of sim each)")
            bare, logged = _run_in_turns(
                [_spec(seconds, True, None, work, f"lockstep-{k}"),
                 _spec(seconds, True, os.path.join(work, f"logs-{k}"), work, f"lockstep-logged-{k}")],
                work, [f"lockstep-{k}", f"lockstep-logged-{k}"])
            logged["logger_cpu_s_per_sim_s"] = _logger_cpu_per_sim_s(os.path.join(work, f"logs-{k}"),
                                                                   logged["plant"]["sim_s"])
            bare_runs.append(bare)
            logged_runs.append(logged)
        _progress(f"paced ×1, {realtime_seconds:g} s")
        paced = _run(_spec(realtime_seconds, False, None, work, "realtime"), work, "realtime")
        with _cpu_hogs():
            _progress(f"lockstep beside two CPU hogs, {seconds:g} s of sim")
            loaded = _run(_spec(seconds, True, None, work, "lockstep-loaded"), work, "lockstep-loaded")
            _progress(f"paced ×1 beside two CPU hogs, {realtime_seconds:g} s")
            paced_loaded = _run(_spec(realtime_seconds, False, None, work, "realtime-loaded"), work,
                                "realtime-loaded")
        _progress(f"lockstep through a relay losing 0 % and 10 % of the datagrams, {seconds / 2:g} s of sim each")
        relayed = _lossy(seconds / 2, 0.0, work, "relay-0")
        lossy = _lossy(seconds / 2, 0.10, work, "relay-10")
        _progress("the bare round trip between two processes")
        round_trip_us = _transport_round_trip_us()

    def rtf(r) -> float:
        return r["turn_realtime_factor"]

    def cpu_per_sim_s(r):
        return (r["plant"]["cpu_s"] + r["autopilot"]["cpu_s"]) / max(r["plant"]["paired_sim_s"], 1e-9)

    bare, logged = max(bare_runs, key=rtf), max(logged_runs, key=rtf)
    pair_costs = [1.0 - rtf(g) / rtf(b) for b, g in zip(bare_runs, logged_runs) if rtf(b) > 0]
    def wall_rtf(r) -> float:
        return r["plant"]["realtime_factor"]

    def cpu_share(r, process: str) -> float:
        return r[process]["cpu_s"] / max(r["plant"]["paired_wall_s"], 1e-9)

    p, pl = paced["plant"], paced_loaded["plant"]
    return {
        "sim_seconds_lockstep": seconds,
        "lockstep_runs_each": args.repeats,
        "realtime_factor_lockstep": rtf(bare),
        "cpu_s_per_sim_s_lockstep": cpu_per_sim_s(bare),
        "answer_wait_p50_us": bare["plant"]["answer_wait_p50_us"],
        "realtime_factor_lockstep_logging": rtf(logged),
        "logging_throughput_cost": statistics.median(pair_costs) if pair_costs else 0.0,
        "logging_throughput_cost_pairs": pair_costs,
        "logging_throughput_cost_best_runs": 1.0 - rtf(logged) / rtf(bare) if rtf(bare) > 0 else 0.0,
        "logger_cpu_ms_per_sim_s": 1e3 * statistics.median(r["logger_cpu_s_per_sim_s"] for r in logged_runs),
        "transport_round_trip_us": round_trip_us,
        "realtime_factor_transport_only": 4000.0 / round_trip_us,  # a 250 Hz frame over the bare round trip
        # every run, to see the spread a shared machine gives (the throughputs above are the best of each)
        "realtime_factor_lockstep_runs": [rtf(r) for r in bare_runs],
        "realtime_factor_lockstep_logging_runs": [rtf(r) for r in logged_runs],
        "sim_seconds_1x": realtime_seconds,
        "realtime_factor_1x": p["realtime_factor"],
        "lateness_p99_ms": p["lateness_p99_ms"],
        "lateness_max_ms": p["lateness_max_ms"],
        "cpu_fraction_1x": (p["cpu_s"] + paced["autopilot"]["cpu_s"]) / max(p["paired_wall_s"], 1e-9),
        "cpu_fraction_1x_plant": cpu_share(paced, "plant"),
        "cpu_fraction_1x_autopilot": cpu_share(paced, "autopilot"),
        "realtime_factor_lockstep_two_hogs": wall_rtf(loaded),
        "realtime_factor_1x_two_hogs": pl["realtime_factor"],
        "link_losses_1x_two_hogs": pl["link_losses"],
        "resent_frames_1x_two_hogs": pl["resent_frames"],
        "realtime_factor_lockstep_relay_0pct": wall_rtf(relayed),
        "realtime_factor_lockstep_relay_10pct_loss": wall_rtf(lossy),
        "relay_10pct_loss_speed_ratio": wall_rtf(lossy) / wall_rtf(relayed) if wall_rtf(relayed) > 0 else 0.0,
        "resent_frames_relay_10pct_loss": lossy["plant"]["resent_frames"],
    }
