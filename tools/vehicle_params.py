"""A plant airframe → the autopilot's parameters (PX4's names and scale), written as a QGroundControl .params file.

The autopilot knows its vehicle only by these (autopilot/vehicle.py reads the file), as a PX4 knows its airframe:
- CA_ROTOR_COUNT, CA_ROTORn_PX/PY/KM: the rotor positions and moment ratios (drag torque ÷ thrust, d/b);
- MPC_THR_HOVER: the collective that holds m·g, m·g ÷ (n·T_max);
- THR_MDL_FAC: f in thrust fraction t = (1−f)·u + f·u², fitted to the plant's steady-state motor model;
- the rate gains on PX4's normalized scale: the closed loop is designed in angular acceleration (RATE_LOOP below, the
  same for every vehicle) and divided by the vehicle's authority, the angular acceleration one unit of normalized
  torque gives through the autopilot's own mixer (mixer.py) on this airframe's inertia and full thrust;
- BAT1_N_CELLS; and last whatever the airframe's [control.params] table sets.

`quadsitl params derive AIRFRAME` prints the file; `tools/launch.py` writes one per instance for every run.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

from quadsitl.atmosphere import STANDARD_GRAVITY

G = STANDARD_GRAVITY
# The rate loops in angular acceleration (rad/s² per rad/s of error, per rad of integral, per rad/s² of rate change;
# integral limit rad/s²): the tuning that flew every shipped airframe when gains were angular accelerations.
RATE_LOOP = {"ROLL": (18.0, 8.0, 0.4, 6.0), "PITCH": (18.0, 8.0, 0.4, 6.0), "YAW": (8.0, 2.0, 0.0, 6.0)}
INTEGRATOR_LIMIT_NAMES = {"ROLL": "MC_RR_INT_LIM", "PITCH": "MC_PR_INT_LIM", "YAW": "MC_YR_INT_LIM"}
SIGNIFICANT = 6  # digits written
ROOT = Path(__file__).resolve().parents[1]
DERIVED_BY = ("tools/vehicle_params.py", "sitl/*.py", "quadsitl/*.py", "autopilot/params.py", "autopilot/vehicle.py",
              "autopilot/control/*.py")  # the code a derived file depends on (derivation_key)
KEY_PREFIX = "# quadsitl derivation key "


def fit_thrust_model_factor(airframe) -> float:
    """f in t = (1−f)·u + f·u², fitted to the airframe's steady-state thrust versus command."""
    import numpy as np

    prop = airframe.propulsion
    if prop.input_mode == "thrust":
        return 0.0
    if prop.input_mode == "speed":
        return 1.0
    from sitl import electrics

    battery = airframe.battery
    volts = battery.open_circuit_voltage(battery.initial_soc) if battery else 12.0
    u = np.linspace(0.1, 1.0, 19)
    omega = np.array([electrics.steady_state_speed(v, airframe.motor, prop.torque_factor) for v in u * volts])
    t = (omega / omega[-1]) ** 2
    basis = u * u - u
    return float(np.clip(np.dot(t - u, basis) / np.dot(basis, basis), 0.0, 1.0))


def rotor_geometry(airframe) -> list[tuple[float, float, float]]:
    """(x, y, KM) per rotor: KM = d/b, signed + for counter-clockwise spin (PX4's CA_ROTORn_KM)."""
    km = airframe.propulsion.torque_factor / airframe.propulsion.thrust_factor
    return [(r.position_m[0], r.position_m[1], r.spin * km) for r in airframe.rotors]


def rate_authority(airframe):
    """Angular acceleration (rad/s², roll/pitch/yaw) from one unit of normalized torque on each axis alone."""
    import numpy as np

    from autopilot.control.mixer import effectiveness, normalized_allocation

    rotors = rotor_geometry(airframe)
    torque_per_unit = effectiveness(rotors)[:3] @ normalized_allocation(rotors)[:, :3] * airframe.propulsion.max_thrust_N
    alpha = np.linalg.solve(np.array(airframe.body.inertia_kg_m2), torque_per_unit)
    return np.abs(np.diag(alpha))


def derive(airframe) -> dict[str, float]:
    """The autopilot's parameters for this airframe (only those that depend on it)."""
    from autopilot.params import MAX_ROTORS

    if airframe.rotor_count > MAX_ROTORS:
        from quadsitl.errors import UserError

        raise UserError(f"{airframe.path}: {airframe.rotor_count} rotors; the autopilot allocates at most {MAX_ROTORS}")
    out: dict[str, float] = {"CA_ROTOR_COUNT": airframe.rotor_count}
    for i, (x, y, km) in enumerate(rotor_geometry(airframe)):
        out[f"CA_ROTOR{i}_PX"], out[f"CA_ROTOR{i}_PY"], out[f"CA_ROTOR{i}_KM"] = x, y, km
    hover = airframe.body.mass_kg * G / (airframe.rotor_count * airframe.propulsion.max_thrust_N)
    out["MPC_THR_HOVER"] = min(0.95, max(0.05, hover))
    out["THR_MDL_FAC"] = fit_thrust_model_factor(airframe)
    for axis, authority in zip(("ROLL", "PITCH", "YAW"), rate_authority(airframe)):
        p, i, d, limit = RATE_LOOP[axis]
        out[f"MC_{axis}RATE_P"], out[f"MC_{axis}RATE_I"] = p / authority, i / authority
        out[f"MC_{axis}RATE_D"] = d / authority
        out[INTEGRATOR_LIMIT_NAMES[axis]] = min(1.0, limit / authority)
    if airframe.battery is not None:
        out["BAT1_N_CELLS"] = airframe.battery.cells
    out = {name: float(f"{value:.{SIGNIFICANT}g}") for name, value in out.items()}
    out.update(airframe.control.get("params", {}))
    return out


def checked_params(airframe) -> dict[str, float]:
    """derive(), every value checked against the autopilot's registry (UserError naming the airframe)."""
    from autopilot.params import ParamError, Params
    from quadsitl.errors import UserError

    values = derive(airframe)
    params = Params()
    for name, value in values.items():
        try:
            params.set(name, value)
        except ParamError as exc:
            where = "control.params" if name in airframe.control.get("params", {}) else "derived"
            raise UserError(f"{airframe.path}: {where}: {exc}") from None
    return values


def params_text(airframe, sysid: int = 1) -> str:
    """The .params file of this airframe (QGroundControl's format: sysid, compid, name, value, MAV_PARAM_TYPE)."""
    from autopilot.params import BY_NAME, INT
    from autopilot.vehicle import NAME_PREFIX, PARAM_TYPE_INT32, PARAM_TYPE_REAL32

    lines = [f"# Onboard parameters for Vehicle {sysid}", f"{NAME_PREFIX} {airframe.name}",
             f"# Derived from {airframe.path} by quadsitl (tools/vehicle_params.py)", "#",
             "# Vehicle-Id\tComponent-Id\tName\tValue\tType"]
    for name, value in sorted(checked_params(airframe).items()):
        kind = PARAM_TYPE_INT32 if BY_NAME[name].kind == INT else PARAM_TYPE_REAL32
        text = str(int(value)) if kind == PARAM_TYPE_INT32 else repr(float(value))
        lines.append(f"{sysid}\t1\t{name}\t{text}\t{kind}")
    return "\n".join(lines) + "\n"


def derivation_key(airframe, sysid: int) -> str:
    """What a derived file depends on: the airframe's text, the system id and the code that derives it (this file,
    the plant's models, the autopilot's mixer and registry), as one SHA-256."""
    digest = hashlib.sha256(f"{sysid}\n{airframe.text}".encode())
    for path in sorted(p for pattern in DERIVED_BY for p in ROOT.glob(pattern)):
        digest.update(path.read_bytes())
    return digest.hexdigest()


def write_params_file(airframe_name: str, folder: str | Path, instance: int = 0) -> Path:
    """Derive the parameters of `airframe_name` (name or TOML path) into folder/<airframe>_i<instance>.params. A file
    there from the same airframe by the same code (its key line) is kept as it is: deriving imports numba (~0.4 s),
    which every start would otherwise wait for."""
    from sitl.airframe import load_airframe

    airframe = load_airframe(airframe_name)
    path = Path(folder) / f"{airframe.name}_i{instance}.params"
    key_line = f"{KEY_PREFIX}{derivation_key(airframe, instance + 1)}\n"
    try:
        with open(path, encoding="utf-8") as old:
            if key_line in old.read(4096).splitlines(keepends=True):
                return path
    except (OSError, UnicodeDecodeError):
        pass  # none yet, or not ours: derive it
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        first, rest = params_text(airframe, instance + 1).split("\n", 1)  # QGC's title line stays the first
        path.write_text(f"{first}\n{key_line}{rest}")
    except OSError as exc:
        from quadsitl.errors import UserError

        raise UserError(f"vehicle parameters {path}: cannot write ({exc.strerror})") from None
    return path


def autopilot_params_argv(spec) -> list[str]:
    """`--params FILE` for a vehicle's autopilot: the file derived from its NOMINAL airframe, written to the run's
    folder (spec.run_dir, else its log folder, else logs/). Plant-side offsets (--mass-scale, ...) never reach it."""
    from quadsitl.runs import log_dir

    folder = spec.run_dir or log_dir(spec.log_dir)
    return ["--params", str(write_params_file(spec.airframe, folder, spec.instance))]


# --- command line: quadsitl params derive AIRFRAME --------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="params_command", required=True, parser_class=type(p))
    q = sub.add_parser("derive", help="print (or write) the autopilot's .params file for a plant airframe")
    q.add_argument("airframe", help="shipped airframe name or a TOML file")
    q.add_argument("-o", "--output", metavar="FILE", help="write it here instead of standard output")
    q.add_argument("--instance", type=int, default=0, metavar="I", help="system id I+1 in the file (default 0)")


def run(args: argparse.Namespace) -> int:
    from sitl.airframe import load_airframe

    text = params_text(load_airframe(args.airframe), args.instance + 1)
    if args.output:
        from quadsitl.errors import UserError

        try:
            Path(args.output).write_text(text)
        except OSError as exc:
            raise UserError(f"--output {args.output}: cannot write ({exc.strerror})") from None
    else:
        sys.stdout.write(text)
    return 0
