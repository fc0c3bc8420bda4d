"""`quadsitl plant`: the plant process alone, serving PX4's simulator API on UDP 4560 + instance.

Pair it with our autopilot (`quadsitl autopilot`), or with any autopilot that speaks the simulator API over UDP.
"""

from __future__ import annotations

import argparse
import json
import sys

from quadsitl import options
from quadsitl.ports import HOST, InstancePorts


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_vehicle_arguments(p)
    options.add_timing_arguments(p)
    options.add_world_arguments(p)
    p.add_argument("--date", type=options.date_value, default=None, metavar="YYYY-MM-DD",
                   help="the simulation date, for the earth's magnetic field (World Magnetic Model; default today UTC)")
    p.add_argument("--port", type=options.port_value, default=None, help="UDP port to serve on (default 4560 + instance)")
    p.add_argument("--bind", default=HOST, help="address to bind (default 127.0.0.1)")
    p.add_argument("--autopilot", metavar="HOST:PORT", default=None,
                   help="accept actuators only from this address (default: the first peer that writes)")
    p.add_argument("--duration", type=options.positive, default=None, metavar="S", help="stop after S s of sim time")
    p.add_argument("--physics-rate", type=options.positive, default=1000.0, metavar="HZ",
                   help="physics integration rate (default 1000 Hz; a multiple of the IMU rate)")
    p.add_argument("--free-run", action="store_true",
                   help="serve frames on the wall clock whether the autopilot answers each or not, flying the newest "
                        "command (for an autopilot that does not run in lockstep); never the default")
    p.add_argument("--link-timeout", type=options.positive, default=None, metavar="S",
                   help="--free-run: declare the autopilot lost after S s of sim time without an answer (default 1)")
    p.add_argument("--truth-out", metavar="HOST:PORT", action="append", default=[],
                   help="also send ground truth (HIL_STATE_QUATERNION, LOCAL_POSITION_NED) here every frame")
    p.add_argument("--fault", metavar="SPEC", action="append", default=[],
                   help="inject a fault: motor:MOTOR:AT[:EFFICIENCY], gps:AT:DURATION, battery:AT:EXTRA_OHM[:LOSS]")
    p.add_argument("--noise-scale", type=options.non_negative, default=1.0, metavar="X",
                   help="multiply every sensor noise and bias figure by X (default 1)")
    p.add_argument("--battery-soc", type=options.non_negative, default=None, metavar="F",
                   help="battery state of charge at start, 0..1 (default: the airframe's)")
    p.add_argument("--gust", metavar="START:DURATION:N,E,D[:RAMP]", action="append", default=[], type=_gust,
                   help="a wind gust (NED m/s) from START for DURATION s of sim time, 1-cosine ramps of RAMP s "
                        "(default 0.5); repeatable")
    p.add_argument("--mass-scale", type=options.positive, default=1.0, metavar="X",
                   help="multiply the airframe's mass by X (default 1; campaigns vary it)")
    p.add_argument("--inertia-scale", type=options.positive, default=1.0, metavar="X",
                   help="multiply the airframe's inertia tensor by X (default 1)")
    p.add_argument("--stats", metavar="FILE", help="write timing statistics as JSON on exit")
    options.add_log_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no status lines")
    from quadsitl.log import live

    live.add_arguments(p)


def build_server(args: argparse.Namespace):
    """Everything the plant process runs, from its arguments (also used by the benchmarks)."""
    import numpy as np

    from quadsitl.errors import UserError
    from quadsitl.mavlink import parse_endpoint
    from sitl.airframe import load_airframe
    from sitl.environment import Environment
    from sitl.hil import HilConfig, HilServer
    from sitl.sensors import SensorSuite
    from sitl.vehicle import Plant
    from sitl.wind import DrydenWind

    from dataclasses import replace

    from sitl.faults import Fault, FaultSchedule

    airframe = load_airframe(args.airframe)
    if args.battery_soc is not None:
        if airframe.battery is None or args.battery_soc > 1:
            raise UserError(f"--battery-soc {args.battery_soc:g}: expected 0..1 for an airframe with a battery")
        airframe = replace(airframe, battery=replace(airframe.battery, initial_soc=args.battery_soc))
    if args.mass_scale != 1.0 or args.inertia_scale != 1.0:
        inertia = tuple(tuple(v * args.inertia_scale for v in row) for row in airframe.body.inertia_kg_m2)
        airframe = replace(airframe, body=replace(airframe.body, mass_kg=airframe.body.mass_kg * args.mass_scale,
                                                  inertia_kg_m2=inertia))
    faults = [Fault.parse(text, airframe.rotor_count) for text in args.fault]
    ports = InstancePorts(args.instance)
    rng = np.random.default_rng(args.seed)
    sensor_rng, wind_rng = rng.spawn(2)
    try:
        plant = Plant(airframe, Environment(), rate_hz=args.physics_rate)
        sensors = SensorSuite(airframe.sensors, args.home, sensor_rng,
                                  noise=not args.no_noise and args.noise_scale > 0, where=f"{airframe.path}: sensors",
                                  noise_scale=args.noise_scale, date=args.date)
        config = HilConfig(
            host=args.bind, port=args.port or ports.simulator, sysid=ports.sysid,
            hil_rate_hz=sensors.imu_config.rate_Hz, speed=options.pace(args), free_run=args.free_run,
            peer=parse_endpoint(args.autopilot) if args.autopilot else None,
            link_timeout_s=args.link_timeout or 1.0,
            duration_s=args.duration, observers=[parse_endpoint(a) for a in args.truth_out], quiet=args.quiet)
        wind = DrydenWind(mean_ned=tuple(args.wind), w20_m_s=args.turbulence, rng=wind_rng,
                          gusts=tuple(args.gust))
        server = HilServer(plant, sensors, wind, args.home, config)
        if faults:
            server.frame_hooks.append(FaultSchedule(faults))
        return server
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _gust(text: str):
    """--gust START:DURATION:N,E,D[:RAMP] → sitl.wind.Gust."""
    from sitl.wind import Gust

    parts = text.split(":")
    try:
        if len(parts) not in (3, 4):
            raise ValueError
        start, duration = float(parts[0]), float(parts[1])
        velocity = options.vector3(parts[2])
        ramp = float(parts[3]) if len(parts) == 4 else 0.5
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(f"expected START:DURATION:N,E,D[:RAMP] (seconds, m/s), got {text!r}") from None
    if not (start >= 0 and duration > 0 and 0 <= ramp <= duration / 2):
        raise argparse.ArgumentTypeError(f"expected START ≥ 0, DURATION > 0, 0 ≤ RAMP ≤ DURATION/2, got {text!r}")
    return Gust(start, duration, velocity, ramp)



def run(args: argparse.Namespace) -> int:
    from quadsitl.log.recording import prestart_logger
    from quadsitl.process import preparing, settle_heap, stop_on_signals
    from sitl.recorder import attach_plant_log

    def say(text: str) -> None:
        if not args.quiet:
            print(f"plant: {text}", file=sys.stderr, flush=True)

    stop_on_signals()
    prestart_logger(args)  # its start-up overlaps ours
    try:
        with preparing(say, "compiling the physics kernels"):
            server = build_server(args)
            server.prepare()
    except KeyboardInterrupt:
        return 0
    close_log = attach_plant_log(server, args)
    c = server.c
    server.say(f"airframe {server.plant.model.airframe.name}, serving the simulator API on udp {c.host}:{c.port}, "
               f"{c.mode}, HIL {c.hil_rate_hz:g} Hz, physics {1 / server.plant.dt:g} Hz")
    settle_heap()
    try:
        server.run()
    except KeyboardInterrupt:
        pass  # Ctrl-C or SIGTERM: a clean stop
    finally:
        close_log()
        summary = server.stats.summary()
        summary.update(server.vehicle_summary())
        server.close()
        server.say("stopped: " + stop_line(summary, server.stats))
        if args.stats:
            with open(args.stats, "w") as f:
                json.dump(summary, f, indent=2)
    return 0


def stop_line(summary: dict, stats) -> str:
    """The figures a user reads at the end; the timing ones only for a run that was answered (others mean nothing)."""
    timing = ("realtime_factor", "paired_wall_s", "paired_sim_s", "cpu_s", "waiting_for_autopilot_s")
    shown = {k: v for k, v in summary.items() if not k.endswith("_monotonic_s")
             and not k.startswith(("answer_wait_", "lateness_")) and (stats.paired_wall is not None or k not in timing)}
    if stats.achieved_below is not None:
        shown["fell_behind_at_factor"] = stats.achieved_below
    return ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items())
