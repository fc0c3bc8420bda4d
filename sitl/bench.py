"""Plant speed: µs per 1 kHz physics step and real-time factor, fast vs reference, with and without sensors.

Measures the default airframe at 1 kHz: the full model as the HIL server runs it (`us_per_step`: the compiled physics,
four steps per 250 Hz frame, and the sensor suite sampled each frame, its 250 Hz part compiled too), the compiled
physics alone (electrics, battery, drag, ground; `us_per_step_physics`), its readable reference implementation, and a
batch of vehicles stepped one after another in one process (physics only).
"""

from __future__ import annotations

import argparse
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per measurement (default 60)")
    p.add_argument("--batch", type=int, default=16, help="vehicles in the batch measurement (default 16)")


def run(args: argparse.Namespace) -> dict:
    import numpy as np

    from quadsitl.errors import UserError
    from quadsitl.geodesy import DEFAULT_HOME
    from sitl.airframe import load_airframe
    from sitl.sensors.fast import FastSensorSuite
    from sitl.vehicle import Plant

    if not args.seconds > 0:
        raise UserError(f"--seconds {args.seconds}: expected a positive number of simulated seconds")
    if args.batch < 1:
        raise UserError(f"--batch {args.batch}: expected at least 1 vehicle")
    airframe = load_airframe("default")
    steps = int(args.seconds * 1000)
    hover = np.full(4, 0.4598)  # the duty that holds this airframe's weight on a full pack

    def hovering_plant(backend: str) -> Plant:
        plant = Plant(airframe, backend=backend)
        plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -20.0), rotor_speeds=np.full(4, 508.0)))
        plant.set_command(hover)
        plant.step(1)  # compile / warm up
        return plant

    # compiled kernel, loop inside
    plant = hovering_plant("fast")
    t0 = time.perf_counter()
    plant.step(steps)
    kernel_us = (time.perf_counter() - t0) / steps * 1e6

    # kernel + sensors, frame by frame as the HIL server runs it (4 physics steps per 250 Hz frame)
    plant = hovering_plant("fast")
    sensors = FastSensorSuite(airframe.sensors, DEFAULT_HOME, np.random.default_rng(0))
    frames = steps // 4
    t0 = time.perf_counter()
    for k in range(frames):
        plant.step(4)
        sensors.sample_plant(k * 4000, plant)
    frame_us = (time.perf_counter() - t0) / (frames * 4) * 1e6

    # reference implementation, for the ratio
    plant = hovering_plant("reference")
    ref_steps = min(steps, 2000)
    t0 = time.perf_counter()
    plant.step(ref_steps)
    reference_us = (time.perf_counter() - t0) / ref_steps * 1e6

    # a batch of vehicles in one process
    fleet = [hovering_plant("fast") for _ in range(args.batch)]
    batch_steps = max(steps // args.batch, 1000)
    t0 = time.perf_counter()
    for _ in range(batch_steps // 1000):
        for p in fleet:
            p.step(1000)
    batch_us = (time.perf_counter() - t0) / (args.batch * (batch_steps // 1000) * 1000) * 1e6

    return {
        # the full model, as the HIL server runs it: physics and the sensor suite
        "us_per_step": frame_us,
        "realtime_factor": 1000.0 / frame_us,
        # its parts: the compiled physics alone (electrics, battery, drag, ground), and its readable reference
        "us_per_step_physics": kernel_us,
        "realtime_factor_physics": 1000.0 / kernel_us,
        "us_per_step_physics_reference": reference_us,
        "fast_vs_reference_speedup": reference_us / kernel_us,
        "batch_vehicles": args.batch,
        "batch_us_per_vehicle_step": batch_us,
        "batch_vehicle_steps_per_s": 1e6 / batch_us,
    }
