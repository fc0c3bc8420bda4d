"""`quadsitl up`: start the plant and the autopilot (for one or several vehicles), print the ports, stop them cleanly.

Every argument is checked before anything starts (one line, exit 2). Ctrl-C (the terminal's SIGINT to the whole
process group), SIGINT or SIGTERM to `up` alone, and a second Ctrl-C while stopping all end the same way: every process
stops, both logs of every vehicle are finished, exit 0. If a process dies, the others are stopped and `up` exits 1,
naming which died and how. With --duration the run ends after that much simulated time, with --script when the script
has finished and the vehicle is disarmed (exit 0 both).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from quadsitl import options


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_vehicle_arguments(p)
    options.add_timing_arguments(p)
    options.add_world_arguments(p)
    p.add_argument("--duration", type=options.positive, default=None, metavar="S",
                   help="stop after S seconds of simulated time")
    p.add_argument("--instances", type=int, default=1, metavar="N", help="run N vehicles (instances 0..N-1)")
    p.add_argument("--estimator", choices=("sensors", "truth"), default="sensors",
                   help="autopilot estimate from the sensors (default) or the simulator's ground truth")
    p.add_argument("--script", metavar="STEPS", help="flight script for the autopilot, e.g. 'arm; takeoff 10; land'")
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[], help="autopilot parameter at start")
    p.add_argument("--gcs-port", type=options.port_value, default=None, metavar="PORT",
                   help="where every vehicle sends GCS telemetry (default 14550, QGroundControl's)")
    p.add_argument("--mavlink", metavar="URL", action="append", default=[],
                   help="extra autopilot link (udpout:HOST:PORT, udpin:HOST:PORT)")
    options.add_signing_argument(p)
    options.add_flavour_argument(p)
    p.set_defaults(home=None)  # none given: the flavour's (PX4's Zürich, ArduPilot's CMAC)
    options.add_log_arguments(p, "the MCAP logs go", rate=None)
    from quadsitl.log import live

    live.add_arguments(p, save_help="write the live view of every vehicle to one rerun recording")


def _specs(args: argparse.Namespace):
    from autopilot.params import parse_overrides
    from autopilot.script import parse as parse_script
    from quadsitl.errors import UserError
    from tools.launch import VehicleSpec, check_port_free
    from quadsitl.mavlink import LinkUrl
    from sitl.airframe import load_airframe

    # everything a child would refuse, refused here with one line, before anything starts
    if not 1 <= args.instances <= 20:
        raise UserError(f"--instances {args.instances}: expected 1..20")
    if args.instance + args.instances > 100:
        raise UserError(f"--instance {args.instance} --instances {args.instances}: instances go up to 99")
    load_airframe(args.airframe)
    params = parse_overrides(args.param)
    if args.script:
        parse_script(args.script)
    for url in args.mavlink:
        LinkUrl.parse(url)
    specs = []
    for i in range(args.instance, args.instance + args.instances):
        spec = VehicleSpec(instance=i, airframe=args.airframe, lockstep=options.is_lockstep(args),
                           speed=args.speed or 1.0, seed=args.seed + i, home=str(args.home) if args.home else None,
                           flavour=args.flavour, wind=args.wind,
                           turbulence=args.turbulence, noise=not args.no_noise, duration=args.duration,
                           estimator=args.estimator, script=args.script, params=params,
                           extra_links=list(args.mavlink), log_dir=args.log_dir, no_log=args.no_log,
                           log_rate=args.log_rate, gcs_port=args.gcs_port, signing_key=args.signing_key,
                           autopilot_args=["--exit-when-done"] if args.script else [])
        check_port_free(spec.sim_port, f"vehicle instance {i} simulator")
        if spec.flavour == "ardupilot":
            from autopilot.gcs.ardupilot import default_tcp_port

            check_port_free(default_tcp_port(i), f"vehicle instance {i} MAVLink TCP server", "TCP")
        specs.append(spec)
    return specs



def run(args: argparse.Namespace) -> int:
    from quadsitl.process import ignore_stop_signals, stop_on_signals
    from tools.launch import VehicleProcesses, describe_exit
    from quadsitl.log.live import RERUN_ENV
    from quadsitl.ports import HOST

    specs = _specs(args)
    mode = ("lockstep, as fast as possible" if specs[0].lockstep else f"lockstep, paced ×{specs[0].speed:g}")
    print(f"quadsitl up: {len(specs)} vehicle(s), airframe {args.airframe}, {mode}", flush=True)
    for spec in specs:
        ports = spec.ports
        print(f"  vehicle instance {spec.instance} (sysid {ports.sysid}): simulator udp {HOST}:{spec.sim_port}; GCS "
              f"telemetry to udp {HOST}:{spec.gcs_port or 14550} (QGroundControl, MAVProxy); API to udp "
              f"{HOST}:{spec.api_port or ports.api} (MAVSDK: udpin://0.0.0.0:{spec.api_port or ports.api})",
              flush=True)
        if spec.flavour == "ardupilot":
            from autopilot.gcs.ardupilot import default_tcp_port

            print(f"    ArduCopter on the wire: MAVLink TCP server {HOST}:{default_tcp_port(spec.instance)} (DroneKit: "
                  f"connect('tcp:{HOST}:{default_tcp_port(spec.instance)}'), Mission Planner), home "
                  f"{spec.plant_home}", flush=True)
    stop_on_signals()
    vehicles = [VehicleProcesses(spec) for spec in specs]
    view = _run_view(args)
    try:
        for v in vehicles:
            if view:
                os.environ[RERUN_ENV] = view.options_for(v.spec.instance).to_env()
            v.start()
        running = list(vehicles)
        while running:
            for v in list(running):
                exited = v.poll()
                if exited is None:
                    continue
                name, code = exited
                finished = code == 0 and (name == "plant" and v.spec.duration or name == "autopilot" and v.spec.script)
                if not finished:
                    print(f"quadsitl up: vehicle instance {v.spec.instance}: the {name} died ({describe_exit(code)}); "
                          "stopping the rest", file=sys.stderr, flush=True)
                    return 1
                v.stop()
                running.remove(v)
                why = "duration reached" if name == "plant" else "script finished"
                print(f"quadsitl up: vehicle instance {v.spec.instance}: {why}, stopped", flush=True)
            time.sleep(0.02)  # a child that ends is noticed within 20 ms
        return 0
    except KeyboardInterrupt:
        print("quadsitl up: stopping", flush=True)
        return 0
    finally:
        ignore_stop_signals()
        for v in vehicles:
            v.stop()
        if view:
            view.finish()


def _run_view(args: argparse.Namespace):
    """Name both processes' logs alike, and start the rerun viewer they share if asked to (see quadsitl.log.live)."""
    from quadsitl.log import live
    from quadsitl.runs import RUN_STAMP_ENV
    from quadsitl.runs import utc_stamp

    os.environ[RUN_STAMP_ENV] = utc_stamp()
    return live.RunView(args) if live.wants_view(args) else None
