"""Plant speed: µs per 1 kHz physics step and real-time factor, with and without sensors.

Measures the default airframe at 1 kHz, held in a hover at 20 m: the full model as the HIL server runs it
(`us_per_step`: four physics steps per 250 Hz frame and the sensor frame that ends them, the IMU, magnetometer and
barometer compiled into the same call, the GPS in Python), the compiled physics alone (electrics, battery, drag,
ground; `us_per_step_physics`), and a batch of vehicles stepped one after another in one process (physics only).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

HOVER_DUTY = 0.4598  # the duty that holds the default airframe's weight on a full pack


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per measurement (default 60)")
    p.add_argument("--batch", type=int, default=16, help="vehicles in the batch measurement (default 16)")


class AltitudeHold:
    """Holds the benchmark vehicle at 20 m as its pack drains (a PI on height, PD-damped), called every 0.1 s of
    simulated time: without it the fixed hover duty sinks it to the ground within 40 s, and the measurement would
    be of a vehicle resting on the ground."""

    HEIGHT_M, EVERY_STEPS = 20.0, 100

    def __init__(self, plant):
        self.plant, self.trim = plant, HOVER_DUTY

    def __call__(self) -> None:
        x = self.plant.x
        error = float(x[2]) + self.HEIGHT_M  # m below the held height (NED: z is down)
        self.trim += 0.0005 * error
        self.plant.set_command(np.full(self.plant.layout.rotors, self.trim + 0.02 * float(x[5]) + 0.01 * error))


def run(args: argparse.Namespace) -> dict:
    from quadsitl.process import settle_heap
    from quadsitl.errors import UserError
    from quadsitl.geodesy import DEFAULT_HOME
    from sitl.airframe import load_airframe
    from sitl.sensors import SensorSuite
    from sitl.vehicle import Plant

    if not args.seconds > 0:
        raise UserError(f"--seconds {args.seconds}: expected a positive number of simulated seconds")
    if args.batch < 1:
        raise UserError(f"--batch {args.batch}: expected at least 1 vehicle")
    airframe = load_airframe("default")
    still = np.zeros(3)

    def hovering_plant() -> tuple[Plant, AltitudeHold]:
        plant = Plant(airframe)
        plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -AltitudeHold.HEIGHT_M),
                                              rotor_speeds=np.full(4, 508.0)))
        plant.set_command(np.full(4, HOVER_DUTY))
        plant.step(1)  # compile / warm up
        return plant, AltitudeHold(plant)

    def airborne(plant: Plant) -> None:
        if plant.on_ground:
            raise RuntimeError("bench plant: the vehicle came down; the figures would not be of a flying vehicle")

    def one_second(hold: AltitudeHold, run_steps) -> float:
        """µs per step over one second of simulated time (1000 steps)."""
        t0 = time.perf_counter()
        for _ in range(1000 // AltitudeHold.EVERY_STEPS):
            hold()
            run_steps()
        return (time.perf_counter() - t0) * 1e3

    # the compiled physics alone, its loop inside
    physics_plant, physics_hold = hovering_plant()

    def physics() -> None:
        physics_plant.step(AltitudeHold.EVERY_STEPS, still)

    # the full model frame by frame, as the HIL server runs it: four physics steps and the sensor frame that ends
    # them, in one compiled call
    plant, hold = hovering_plant()
    sensors = SensorSuite(airframe.sensors, DEFAULT_HOME, np.random.default_rng(0))
    step_frame = sensors.frame_stepper(plant, 4)
    clock = [0]
    step_frame(still, clock[0])  # compile / warm up

    def frames() -> None:
        for _ in range(AltitudeHold.EVERY_STEPS // 4):
            clock[0] += 4000
            step_frame(still, clock[0])

    # One second of each in turn, so that both see the same machine; the median of the seconds, because this
    # machine's neighbours steal whole milliseconds now and then. A second holds all of the periodic work (GPS,
    # noise refills), so the median leaves none of it out.
    settle_heap()  # as the plant process does before its frame loop
    physics_s, frame_s = [], []
    for _ in range(max(int(args.seconds), 1)):
        physics_s.append(one_second(physics_hold, physics))
        frame_s.append(one_second(hold, frames))
    airborne(physics_plant)
    airborne(plant)
    kernel_us, kernel_mean_us = statistics.median(physics_s), statistics.fmean(physics_s)
    frame_us, frame_mean_us = statistics.median(frame_s), statistics.fmean(frame_s)

    # a batch of vehicles in one process
    fleet = [hovering_plant() for _ in range(args.batch)]
    batch_seconds = max(int(args.seconds) // args.batch, 2)
    t0 = time.perf_counter()
    for _ in range(batch_seconds * 1000 // AltitudeHold.EVERY_STEPS):
        for plant, hold in fleet:
            hold()
            plant.step(AltitudeHold.EVERY_STEPS, still)
    batch_us = (time.perf_counter() - t0) / (args.batch * batch_seconds * 1000) * 1e6
    for plant, _ in fleet:
        airborne(plant)

    return {
        # the full model, as the HIL server runs it: physics and the sensor suite
        "us_per_step": frame_us,
        "realtime_factor": 1000.0 / frame_us,
        "us_per_step_mean": frame_mean_us,
        # its part: the compiled physics alone (electrics, battery, drag, ground)
        "us_per_step_physics": kernel_us,
        "realtime_factor_physics": 1000.0 / kernel_us,
        "us_per_step_physics_mean": kernel_mean_us,
        "batch_vehicles": args.batch,
        "batch_us_per_vehicle_step": batch_us,
        "batch_vehicle_steps_per_s": 1e6 / batch_us,
    }
