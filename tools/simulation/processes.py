"""The two processes of a simulated vehicle for the Python API: the plant's and the autopilot's options from the
Simulation's, a state folder of its own (parameters, the plant's --stats summary), their output, and their end."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from tools.launch import VehicleProcesses, VehicleSpec


def plant_args(sim) -> list[str]:
    """The plant options for the Simulation's world and faults."""
    args = []
    if sim.noise_scale != 1.0:
        args += ["--noise-scale", repr(float(sim.noise_scale))]
    if sim.battery_soc is not None:
        args += ["--battery-soc", repr(float(sim.battery_soc))]
    for fault in sim.faults:
        args += ["--fault", fault]
    for g in sim.gusts:
        velocity = ",".join(repr(float(v)) for v in g.velocity_ned)
        args += ["--gust", f"{g.start_s!r}:{g.duration_s!r}:{velocity}:{g.ramp_s!r}"]
    if sim.mass_scale != 1.0:
        args += ["--mass-scale", repr(float(sim.mass_scale))]
    if sim.inertia_scale != 1.0:
        args += ["--inertia-scale", repr(float(sim.inertia_scale))]
    return args + list(sim.plant_args)


def autopilot_args(sim, state_dir: str) -> list[str]:
    """The autopilot options: the Simulation's, a parameter file of its own, the GCS link loss."""
    args = list(sim.autopilot_args)
    if "--param-file" not in args and "--no-param-file" not in args:
        args += ["--param-file", os.path.join(state_dir, "params.json")]  # each simulation its own
    if sim.gcs_loss is not None:
        args += ["--gcs-loss", f"{sim.gcs_loss[0]!r}:{sim.gcs_loss[1]!r}"]
    return args


class VehicleRun:
    """The plant and autopilot of one Simulation, from start to stop; what they printed and the plant's summary."""

    def __init__(self, sim, ports: tuple[int, int, int], truth_port: int):
        self.state_dir = tempfile.mkdtemp(prefix="quadsitl-state-")
        self.stats_path = os.path.join(self.state_dir, "plant-stats.json")
        if sim.log_dir is not None:
            os.makedirs(sim.log_dir, exist_ok=True)
        simulator_port, gcs_port, api_port = ports
        self.spec = VehicleSpec(
            instance=sim.instance, airframe=sim.airframe, lockstep=sim.lockstep, speed=sim.speed, seed=sim.seed,
            home=sim.home, wind=sim.wind, turbulence=sim.turbulence, noise=sim.noise, duration=sim.duration,
            estimator=sim.estimator, script=sim.script, params=dict(sim.params), simulator_port=simulator_port,
            gcs_port=gcs_port, api_port=api_port, truth_out=[f"127.0.0.1:{truth_port}"], log_dir=sim.log_dir,
            no_log=sim.log_dir is None, plant_args=plant_args(sim), autopilot_args=autopilot_args(sim, self.state_dir),
            stats_file=self.stats_path, quiet=sim.quiet, signing_key=sim.signing_key, run_dir=self.state_dir,
            flavour=sim.flavour, tcp_port=sim.tcp_port)
        self.out = open(sim.output, "w") if sim.output else tempfile.TemporaryFile("w+")
        self.processes: VehicleProcesses | None = None

    def start(self) -> None:
        self.processes = VehicleProcesses(self.spec, stdout=self.out, stderr=self.out).start()

    def exited(self) -> tuple[str, int] | None:
        """(which, exit code) of a process that has ended, or None while both run."""
        return self.processes.poll() if self.processes else None

    def stop(self) -> dict:
        """Stop both processes; the plant's --stats summary ({} if it wrote none)."""
        if self.processes is None:
            return {}
        self.processes.stop()
        self.processes = None
        try:
            return json.loads(Path(self.stats_path).read_text())
        except (OSError, ValueError):
            return {}

    def output_text(self) -> str:
        """The last of what the plant and autopilot printed (for failure messages)."""
        self.out.flush()
        try:
            self.out.seek(0)
            return self.out.read()[-6000:]
        except OSError:  # a named output file opened for writing only
            return ""
