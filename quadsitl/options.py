"""Command-line options shared by `up`, `plant`, `autopilot` and `mission`, parsed once into checked values."""

from __future__ import annotations

import argparse
import math

from quadsitl.errors import UserError
from quadsitl.geodesy import DEFAULT_HOME, GeoPoint


def speed_value(text: str) -> float | None:
    """--speed X: a positive real-time factor, or 'max' (= lockstep, as fast as possible) → None."""
    if text == "max":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number or 'max', got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive number or 'max', got {text!r}")
    return value


def vector3(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers N,E,D, got {text!r}") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected three finite numbers N,E,D, got {text!r}")
    return values


def non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number ≥ 0, got {text!r}") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number ≥ 0, got {text!r}")
    return value


def positive(text: str) -> float:
    try:
        value = non_negative(text)
    except argparse.ArgumentTypeError:
        value = 0.0
    if value == 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def port_value(text: str) -> int:
    """A UDP/TCP port number, 1..65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 1..65535, got {text!r}") from None
    if not 0 < value < 65536:
        raise argparse.ArgumentTypeError(f"expected a port number 1..65535, got {value}")
    return value


def writable_dir(text: str) -> str:
    """A directory the logs can go to: made if missing, and checked writable now, before anything starts."""
    import os
    import tempfile

    try:
        os.makedirs(text, exist_ok=True)
        with tempfile.TemporaryFile(dir=text):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a directory we can write logs to "
                                         f"({exc.strerror or exc})") from None
    return text


def home_value(text: str) -> GeoPoint:
    try:
        return GeoPoint.parse(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def date_value(text: str):
    """--date YYYY-MM-DD: a day the World Magnetic Model covers → datetime.date."""
    import datetime as dt

    from quadsitl.magfield import check_date

    try:
        day = dt.date.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a date YYYY-MM-DD, got {text!r}") from None
    try:
        return check_date(day)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def instance_value(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an instance number 0..99, got {text!r}") from None
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"expected an instance number 0..99, got {text!r}")
    return value


def add_vehicle_arguments(p: argparse.ArgumentParser) -> None:
    """What both processes must agree on."""
    p.add_argument("--airframe", default="default", metavar="NAME|PATH",
                   help="shipped airframe name (default, hossain2010, idrissi2020) or a TOML file")
    add_instance_argument(p)


def add_instance_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--instance", type=instance_value, default=0, metavar="I",
                   help="vehicle instance: ports +I, system id I+1 (default 0)")


FLAVOURS = ("px4", "ardupilot")


def add_flavour_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--flavour", choices=FLAVOURS, default="px4",
                   help="what the vehicle is on the wire: px4 (default; QGroundControl, MAVSDK) or ardupilot "
                        "(ArduCopter 4.x: DroneKit, MAVProxy, Mission Planner; a TCP server on 5760 + 10·instance; "
                        "up, mission run and the Python API put home at CMAC unless --home)")


def add_timing_arguments(p: argparse.ArgumentParser) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument("--speed", type=speed_value, default=1.0, metavar="X",
                       help="lockstep paced to the wall clock times X (default 1); if the machine cannot keep up, "
                            "simulation time falls behind and the flight stays the same; 'max' = --lockstep")
    group.add_argument("--lockstep", action="store_true",
                       help="lockstep as fast as the pair can go (each sensor frame waits for the autopilot's answer)")


def add_world_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="random seed for sensor noise and turbulence (default 0)")
    p.add_argument("--home", type=home_value, default=DEFAULT_HOME, metavar="LAT,LON,ALT",
                   help=f"home position in degrees and metres MSL (default {DEFAULT_HOME})")
    p.add_argument("--wind", type=vector3, default=(0.0, 0.0, 0.0), metavar="N,E,D",
                   help="mean wind, m/s NED (the direction it blows towards)")
    p.add_argument("--turbulence", type=non_negative, default=0.0, metavar="W20",
                   help="Dryden turbulence: wind speed at 20 ft that sets its intensity, m/s (default 0 = off)")
    p.add_argument("--no-noise", action="store_true", help="noise-free sensors (the truth, at the sensor rates)")


# Rates of the per-frame state records. The plant's truth and motors: every second 250 Hz frame. The autopilot's
# estimate, setpoints and PID terms: 50 Hz, the rate PX4's logger gives rate setpoints by default (its high-rate
# profile is our --log-rate 250); the autopilot has the least time to spare in a lockstep frame.
DEFAULT_LOG_RATE_HZ = 125.0
AUTOPILOT_LOG_RATE_HZ = 50.0


def add_log_arguments(p: argparse.ArgumentParser, where: str = "the MCAP log goes",
                      rate: float | None = DEFAULT_LOG_RATE_HZ) -> None:
    """--log-dir, --no-log and --log-rate; rate None: each process's own default."""
    p.add_argument("--log-dir", metavar="DIR", type=writable_dir, help=f"where {where} (default logs/)")
    p.add_argument("--no-log", action="store_true", help="write no log")
    default = (f"{rate:g}" if rate is not None else
               f"{DEFAULT_LOG_RATE_HZ:g} for the plant, {AUTOPILOT_LOG_RATE_HZ:g} for the autopilot")
    p.add_argument("--log-rate", type=positive, default=rate, metavar="HZ",
                   help="rate of the per-frame state records: plant truth and motors, autopilot estimate, control "
                        f"and PID terms (default {default}; the HIL rate or more: every frame); sensor samples and "
                        "MAVLink messages are always logged whole")


def add_signing_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--signing-key", metavar="PASSPHRASE|HEXKEY|@FILE", default=None,
                   help="MAVLink 2 signing on the ground links: the key is SHA-256 of PASSPHRASE (as MAVProxy's "
                        "'signing setup' makes it), or 64 hex digits, or read from FILE; kept per instance next to "
                        "the parameters")


def is_lockstep(args: argparse.Namespace) -> bool:
    """As fast as possible (--lockstep or --speed max); paced runs are lockstep too, only slower."""
    return bool(getattr(args, "lockstep", False) or getattr(args, "speed", 1.0) is None)


def pace(args: argparse.Namespace) -> float | None:
    """The wall-clock pace asked for: the speed factor, None for as fast as possible."""
    return None if is_lockstep(args) else args.speed
