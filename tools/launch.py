"""Start and stop a vehicle's two processes (plant + autopilot): used by `quadsitl up`, the Python API and campaigns.

Children get PR_SET_PDEATHSIG on Linux, so they go away even if their parent is killed with SIGKILL.
"""

from __future__ import annotations

import ctypes
import os
import random
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field

from quadsitl.errors import UserError
from quadsitl.ports import HOST, InstancePorts, local_port_or_any  # noqa: F401 (re-exported)

PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


# Ports handed out for tests and campaigns come from below every OS's ephemeral range (Linux 32768+, BSD/Windows
# 49152+): a port the OS picked for us (bind to 0) is free now but can be handed to any other socket's bind-to-0 the
# moment we close it, before the child process that should own it binds it. Random so parallel runners rarely meet.
FREE_PORT_RANGE = range(20000, 32768)
_handed_out: set[int] = set()
_port_choice = random.SystemRandom()  # not the global generator, which a caller may have seeded


def free_udp_port(host: str = HOST) -> int:
    """A UDP port that is free on host now, outside the ephemeral range, and not handed out before by this process."""
    for _ in range(1000):
        port = _port_choice.choice(FREE_PORT_RANGE)
        if port in _handed_out:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
        _handed_out.add(port)
        if len(_handed_out) > len(FREE_PORT_RANGE) // 2:
            _handed_out.clear()  # a long-lived runner: the earliest ones are long closed
        return port
    raise OSError(f"no free UDP port on {host} in {FREE_PORT_RANGE.start}..{FREE_PORT_RANGE.stop - 1}")


def check_port_free(port: int, what: str, protocol: str = "UDP", host: str = HOST) -> None:
    """UserError naming `what` if `port` (UDP or TCP) on host cannot be bound now."""
    kind = socket.SOCK_DGRAM if protocol == "UDP" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
        except OSError:
            raise UserError(f"{what}: {protocol} port {port} on {host} is in use (is another quadsitl running? "
                            "try --instance N)") from None


@dataclass
class VehicleSpec:
    """What one simulated vehicle is: the arguments its two processes get."""

    instance: int = 0
    airframe: str = "default"
    lockstep: bool = False
    speed: float = 1.0
    seed: int = 0
    home: str | None = None
    wind: tuple[float, float, float] | None = None
    turbulence: float = 0.0
    noise: bool = True
    duration: float | None = None
    estimator: str = "sensors"
    script: str | None = None
    params: dict[str, float] = field(default_factory=dict)
    simulator_port: int | None = None  # default 4560 + instance
    gcs_port: int | None = None  # where the autopilot sends GCS telemetry (default 14550)
    api_port: int | None = None  # where the autopilot sends API telemetry (default 14540 + instance)
    extra_links: list[str] = field(default_factory=list)
    truth_out: list[str] = field(default_factory=list)
    log_dir: str | None = None
    no_log: bool = False
    log_rate: float | None = None  # None: each process's default (options.DEFAULT_LOG_RATE_HZ, AUTOPILOT_...)
    plant_args: list[str] = field(default_factory=list)
    autopilot_args: list[str] = field(default_factory=list)
    quiet: bool = False
    stats_file: str | None = None
    signing_key: str | None = None  # --signing-key of the autopilot: PASSPHRASE, 64 hex digits or @FILE
    run_dir: str | None = None  # where the autopilot's .params file goes (default: the log folder, else logs/)
    flavour: str = "px4"  # what the vehicle is on the wire: px4 or ardupilot (autopilot/gcs/ardupilot.py)
    tcp_port: int | None = None  # ardupilot: the MAVLink TCP server (default 5760 + 10 × instance)

    @property
    def plant_home(self) -> str | None:
        """--home of the plant: the one given, else ArduPilot SITL's (CMAC) for the ardupilot flavour."""
        if self.home or self.flavour != "ardupilot":
            return self.home
        from autopilot.gcs.ardupilot import CMAC_HOME

        return CMAC_HOME

    @property
    def ports(self) -> InstancePorts:
        return InstancePorts(self.instance)

    @property
    def sim_port(self) -> int:
        return self.simulator_port or self.ports.simulator

    def plant_command(self) -> list[str]:
        cmd = [sys.executable, "-m", "sitl", "--airframe", self.airframe, "--instance",
               str(self.instance), "--port", str(self.sim_port), "--seed", str(self.seed)]
        cmd += ["--lockstep"] if self.lockstep else ["--speed", repr(self.speed)]
        if self.plant_home:
            cmd.append("--home=" + self.plant_home)  # "=": a latitude may start with "-"
        if self.wind:
            cmd.append("--wind=" + ",".join(repr(float(v)) for v in self.wind))  # "=": a value may start with "-"
        if self.turbulence:
            cmd += ["--turbulence", repr(self.turbulence)]
        if not self.noise:
            cmd.append("--no-noise")
        if self.duration:
            cmd += ["--duration", repr(self.duration)]
        for target in self.truth_out:
            cmd += ["--truth-out", target]
        if self.stats_file:
            cmd += ["--stats", self.stats_file]
        cmd += self._log_args()
        if self.quiet:
            cmd.append("--quiet")
        return cmd + self.plant_args

    def autopilot_command(self) -> list[str]:
        from tools.vehicle_params import autopilot_params_argv

        cmd = [sys.executable, "-m", "autopilot", *autopilot_params_argv(self), "--instance",
               str(self.instance), "--plant", f"{HOST}:{self.sim_port}", "--estimator", self.estimator]
        if self.gcs_port is not None:
            cmd += ["--gcs-port", str(self.gcs_port)]
        if self.api_port is not None:
            cmd += ["--api-port", str(self.api_port)]
        for url in self.extra_links:
            cmd += ["--mavlink", url]
        if self.script:
            cmd += ["--script", self.script]
        for name, value in self.params.items():
            cmd += ["--param", f"{name}={value!r}"]
        cmd += self._log_args()
        if not self.no_log:
            cmd.append("--no-log-hil")  # the plant logs the link between them: once per vehicle, where it has time
        if self.quiet:
            cmd.append("--quiet")
        if self.signing_key:
            cmd += ["--signing-key", self.signing_key]
        if self.flavour != "px4":
            cmd += ["--flavour", self.flavour]
        if self.tcp_port is not None:
            cmd += ["--tcp-port", str(self.tcp_port)]
        return cmd + self.autopilot_args

    def _log_args(self) -> list[str]:
        if self.no_log:
            return ["--no-log"]
        rate = ["--log-rate", repr(self.log_rate)] if self.log_rate is not None else []
        return (["--log-dir", self.log_dir] if self.log_dir else []) + rate


class VehicleProcesses:
    """The running pair. stop() is idempotent and always reaps both."""

    def __init__(self, spec: VehicleSpec, stdout=None, stderr=None):
        self.spec = spec
        self.stdout, self.stderr = stdout, stderr
        self.plant: subprocess.Popen | None = None
        self.autopilot: subprocess.Popen | None = None

    def start(self) -> "VehicleProcesses":
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        kwargs = dict(stdout=self.stdout, stderr=self.stderr, env=env, preexec_fn=_die_with_parent)
        from sitl.airframe import load_airframe

        load_airframe(self.spec.airframe)  # a bad airframe: one line, before either starts
        self.plant = subprocess.Popen(self.spec.plant_command(), **kwargs)
        try:  # the autopilot's parameters are derived while the plant starts (numba's import alone is ~0.4 s)
            autopilot = self.spec.autopilot_command()
        except BaseException:
            self.stop()
            raise
        self.autopilot = subprocess.Popen(autopilot, **kwargs)
        return self

    @property
    def processes(self) -> list[tuple[str, subprocess.Popen]]:
        return [(n, p) for n, p in (("plant", self.plant), ("autopilot", self.autopilot)) if p is not None]

    def poll(self) -> tuple[str, int] | None:
        """(name, return code) of a process that has exited, if any."""
        for name, proc in self.processes:
            code = proc.poll()
            if code is not None:
                return name, code
        return None

    def stop(self, timeout: float = 15.0) -> None:
        """SIGTERM to each (a process that is stopping already ignores it), then wait: a process finishes its log
        before it exits. One that has not within `timeout` is killed, and said to be."""
        for _, proc in self.processes:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for name, proc in self.processes:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"quadsitl: vehicle instance {self.spec.instance}: the {name} did not stop within {timeout:g} s;"
                      " killing it", file=sys.stderr, flush=True)
                proc.kill()
                proc.wait()


def child_pids(pid: int) -> list[int]:
    """The processes pid has started and not yet reaped (a plant's or an autopilot's logger); [] if it is gone."""
    try:
        return [int(c) for task in os.listdir(f"/proc/{pid}/task")
                for c in open(f"/proc/{pid}/task/{task}/children").read().split()]
    except OSError:  # gone, or not Linux
        return []


def describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"
