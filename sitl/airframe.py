"""Airframes: TOML files → validated, frozen dataclasses.

Every number in an airframe file carries its unit in the key name (``mass_kg``, ``resistance_ohm``) and a comment saying
where it came from. Body axes are FRD (x forward, y right, z down). Rotor azimuths are measured from the nose towards the
right side (clockwise seen from above), so a front-right rotor of an X frame sits at 45°.

Errors name the file, the key and the problem, in one line.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsitl.atmosphere import STANDARD_GRAVITY
from quadsitl.errors import UserError
from quadsitl.toml_table import Table as _Table

AIRFRAME_DIR = Path(__file__).parent / "airframes"
INPUT_MODES = ("electric", "speed", "thrust")
TWO_PI = 2 * math.pi


@dataclass(frozen=True)
class Rotor:
    """One rotor: where it sits (FRD, m) and which way it spins (+1 = CCW seen from above, −1 = CW)."""

    position_m: tuple[float, float, float]
    spin: int

    @property
    def spin_axis(self) -> tuple[float, float, float]:
        """Unit vector of the rotor's angular velocity in FRD: CCW from above points up, i.e. along −z."""
        return (0.0, 0.0, -float(self.spin))


@dataclass(frozen=True)
class Body:
    mass_kg: float
    inertia_kg_m2: tuple[tuple[float, float, float], ...]  # full 3×3 tensor about the CG, FRD
    drag_coefficient_N_s2_m2: tuple[float, float, float]  # F = −C_D·v|v| per body axis, air-relative


@dataclass(frozen=True)
class Propulsion:
    """Rotor aerodynamics T = b·Ω², Q = d·Ω², and how rotors are commanded."""

    input_mode: str  # "electric": ESC duty → DC motor; "speed": Ω commanded; "thrust": T commanded
    thrust_factor: float  # b, N/(rad/s)²
    torque_factor: float  # d, N·m/(rad/s)²
    rotor_inertia_kg_m2: float  # J, motor rotor + propeller, about the spin axis
    max_speed_rad_s: float  # command 1.0 in "speed" mode; also the thrust-mode ceiling
    time_constant_s: float  # first-order lag of speed/thrust modes (0 = instantaneous)

    @property
    def max_thrust_N(self) -> float:
        return self.thrust_factor * self.max_speed_rad_s**2


@dataclass(frozen=True)
class Motor:
    """A DC motor per rotor (seed 002 §7–8): J·Ω̇ = Kq·i − d·Ω² − c·Ω, i = (V − Ke·Ω)/R."""

    resistance_ohm: float
    back_emf_V_s_rad: float  # Ke
    torque_constant_N_m_A: float  # Kq
    viscous_friction_N_m_s_rad: float  # c


@dataclass(frozen=True)
class Battery:
    """A LiPo pack: terminal voltage = cells·OCV(SoC) − I·R, charge integrated."""

    cells: int
    capacity_Ah: float
    internal_resistance_ohm: float
    soc_points: tuple[float, ...]  # state of charge 0..1, increasing
    ocv_per_cell_V: tuple[float, ...]  # open-circuit voltage per cell at those points
    initial_soc: float
    avionics_current_A: float  # flight controller, radio, GPS: drawn whenever powered

    def open_circuit_voltage(self, soc: float) -> float:
        """Pack open-circuit voltage (V) at a state of charge (sitl.battery)."""
        from sitl import battery

        return battery.open_circuit_voltage(self.cells, soc, self.soc_points, self.ocv_per_cell_V)


@dataclass(frozen=True)
class Ground:
    """Landing-gear contact points (FRD, m) with a spring-damper normal force and Coulomb friction."""

    contact_points_m: tuple[tuple[float, float, float], ...]
    stiffness_N_m: float  # per contact point
    damping_N_s_m: float  # per contact point
    friction_coefficient: float


@dataclass(frozen=True)
class Airframe:
    name: str
    path: Path
    text: str  # the file's full text, for the log's metadata
    description: str
    body: Body
    rotors: tuple[Rotor, ...]
    propulsion: Propulsion
    motor: Motor | None
    battery: Battery | None
    ground: Ground
    sensors: dict[str, dict[str, float]] = field(default_factory=dict)
    control: dict[str, Any] = field(default_factory=dict)

    @property
    def rotor_count(self) -> int:
        return len(self.rotors)

    @property
    def hover_thrust_fraction(self) -> float:
        """Fraction of the rotors' full thrust that holds m·g (a first guess; the autopilot estimates it in flight)."""
        return self.body.mass_kg * STANDARD_GRAVITY / (self.rotor_count * self.propulsion.max_thrust_N)


def resolve_airframe_path(name_or_path: str) -> Path:
    """A shipped airframe name (``default``) or a path to a TOML file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise UserError(f"airframe file {name_or_path!r} not found")
        return candidate
    shipped = AIRFRAME_DIR / f"{name_or_path}.toml"
    if not shipped.is_file():
        names = ", ".join(available_airframes())
        raise UserError(f"unknown airframe {name_or_path!r} (shipped: {names}; or give a path to a .toml file)")
    return shipped


def available_airframes() -> list[str]:
    return sorted(p.stem for p in AIRFRAME_DIR.glob("*.toml"))


def load_airframe(name_or_path: str | Path) -> Airframe:
    """Load and validate an airframe; raise UserError with file, key and problem on any defect."""
    path = resolve_airframe_path(str(name_or_path))
    text = path.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    return parse_airframe(data, path, text)


def parse_airframe(data: dict, path: Path, text: str = "") -> Airframe:
    file = str(path)
    root = _Table(data, "", file)
    meta = root.table("airframe")
    name = meta.string("name")
    description = meta.string("description", "")
    meta.done()

    body = _parse_body(root.table("body"))
    rotors = _parse_rotors(root)
    propulsion = _parse_propulsion(root.table("propulsion"))
    motor_table = root.table("motor", required=propulsion.input_mode == "electric")
    motor = _parse_motor(motor_table) if motor_table else None
    battery_table = root.table("battery", required=propulsion.input_mode == "electric")
    battery = _parse_battery(battery_table) if battery_table else None
    ground = _parse_ground(root.table("ground"))
    sensors = _parse_free_numbers(root.table("sensors", required=False))
    control = _parse_free_numbers(root.table("control", required=False))
    root.done()
    return Airframe(name, path, text, description, body, rotors, propulsion, motor, battery, ground, sensors, control)


def _parse_body(t: _Table) -> Body:
    mass = t.number("mass_kg", positive=True, max=1000, unit="kg")
    rows = t.raw("inertia_kg_m2", kind="a 3×3 list of lists (kg·m²)")
    if not (isinstance(rows, list) and len(rows) == 3 and all(isinstance(r, list) and len(r) == 3 for r in rows)):
        raise t.fail("inertia_kg_m2", "expected a 3×3 list of lists [[Ixx,Ixy,Ixz],[Iyx,Iyy,Iyz],[Izx,Izy,Izz]]")
    inertia = np.array([t.as_vector("inertia_kg_m2", r, 3) for r in rows])
    if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-12):
        raise t.fail("inertia_kg_m2", "must be symmetric")
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0:
        raise t.fail("inertia_kg_m2", f"must be positive definite (principal moments {eig.round(6).tolist()})")
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise t.fail("inertia_kg_m2", "principal moments violate the triangle inequality I1 + I2 ≥ I3")
    drag = t.vector("drag_coefficient_N_s2_m2", 3)
    if min(drag) < 0:
        raise t.fail("drag_coefficient_N_s2_m2", f"must be ≥ 0, got {list(drag)}")
    t.done()
    return Body(mass, tuple(tuple(float(v) for v in r) for r in inertia), drag)


def _parse_rotors(root: _Table) -> tuple[Rotor, ...]:
    rotors = []
    for t in root.tables("rotors"):
        arm = t.number("arm_length_m", positive=True, max=10, unit="m")
        azimuth = math.radians(t.number("azimuth_deg", min=-360, max=360, unit="degrees"))
        height = t.number("height_m", 0.0, min=-1, max=1, unit="m")
        spin = t.string("spin", choices=("ccw", "cw"))
        t.done()
        position = (arm * math.cos(azimuth), arm * math.sin(azimuth), height)
        rotors.append(Rotor(tuple(round(v, 12) + 0.0 for v in position), 1 if spin == "ccw" else -1))
    if len(rotors) < 4:
        raise root.fail("rotors", f"need at least 4 rotors, got {len(rotors)}")
    positions = np.array([r.position_m for r in rotors])
    for i in range(len(rotors)):
        for j in range(i):
            if np.linalg.norm(positions[i, :2] - positions[j, :2]) < 1e-3:
                raise root.fail(f"rotors[{i}]", f"sits on top of rotors[{j}]")
    if abs(sum(r.spin for r in rotors)) > 0:
        raise root.fail("rotors", "as many rotors must spin CCW as CW, or the vehicle cannot hold yaw")
    return tuple(rotors)


def _parse_propulsion(t: _Table) -> Propulsion:
    mode = t.string("input_mode", choices=INPUT_MODES)
    # The seeds print the factors per (rev/s)²; accept either unit and store SI (rad/s).
    b = _one_of(t, "thrust_factor_N_s2_rad2", "thrust_factor_N_per_rev_s2", 1 / TWO_PI**2)
    d = _one_of(t, "torque_factor_N_m_s2_rad2", "torque_factor_N_m_per_rev_s2", 1 / TWO_PI**2)
    inertia = t.number("rotor_inertia_kg_m2", min=0, max=1, unit="kg·m²")
    max_speed = t.number("max_speed_rad_s", positive=True, max=1e5, unit="rad/s")
    tau = t.number("time_constant_s", 0.0, min=0, max=5, unit="s")
    t.done()
    return Propulsion(mode, b, d, inertia, max_speed, tau)


def _one_of(t: _Table, si_key: str, alt_key: str, alt_to_si: float) -> float:
    if t.has(si_key) == t.has(alt_key):
        raise t.fail(si_key, f"give exactly one of {si_key} or {alt_key}")
    if t.has(si_key):
        return t.number(si_key, positive=True)
    return t.number(alt_key, positive=True) * alt_to_si


def _parse_motor(t: _Table) -> Motor:
    motor = Motor(
        t.number("resistance_ohm", positive=True, max=100, unit="Ω"),
        t.number("back_emf_V_s_rad", positive=True, max=10, unit="V·s/rad"),
        t.number("torque_constant_N_m_A", positive=True, max=10, unit="N·m/A"),
        t.number("viscous_friction_N_m_s_rad", 0.0, min=0, max=1, unit="N·m·s/rad"),
    )
    t.done()
    return motor


def _parse_battery(t: _Table) -> Battery:
    cells = t.integer("cells", min=1)
    soc = t.numbers("soc_points")
    ocv = t.numbers("ocv_per_cell_V")
    if len(soc) != len(ocv):
        raise t.fail("ocv_per_cell_V", f"needs one voltage per soc_points entry ({len(soc)}), got {len(ocv)}")
    if soc[0] != 0.0 or soc[-1] != 1.0 or any(b <= a for a, b in zip(soc, soc[1:])):
        raise t.fail("soc_points", "must increase strictly from 0 to 1")
    if any(b < a for a, b in zip(ocv, ocv[1:])) or min(ocv) <= 0:
        raise t.fail("ocv_per_cell_V", "must be positive and non-decreasing with state of charge")
    battery = Battery(
        cells,
        t.number("capacity_Ah", positive=True, max=1000, unit="Ah"),
        t.number("internal_resistance_ohm", min=0, max=10, unit="Ω"),
        soc,
        ocv,
        t.number("initial_soc", 1.0, min=0, max=1),
        t.number("avionics_current_A", 0.0, min=0, max=100, unit="A"),
    )
    t.done()
    return battery


def _parse_ground(t: _Table) -> Ground:
    points = t.raw("contact_points_m", kind="a list of [x, y, z] points (m, FRD)")
    if not isinstance(points, list) or len(points) < 3:
        raise t.fail("contact_points_m", "expected at least 3 [x, y, z] points (m, FRD)")
    contact = tuple(t.as_vector("contact_points_m", p, 3) for p in points)
    ground = Ground(
        contact,
        t.number("stiffness_N_m", positive=True, unit="N/m"),
        t.number("damping_N_s_m", min=0, unit="N·s/m"),
        t.number("friction_coefficient", min=0, max=5),
    )
    t.done()
    return ground


def _parse_free_numbers(t: _Table | None) -> dict[str, Any]:
    """Sections read by other components (sensors, control): nested tables of numbers, checked for type here."""
    if t is None:
        return {}

    def walk(value: Any, key: str) -> Any:
        if isinstance(value, dict):
            return {k: walk(v, f"{key}.{k}") for k, v in value.items()}
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise UserError(f"{t.file}: {key}: expected a finite number, got {value!r}")
        return float(value)

    return {k: walk(v, f"{t.where}.{k}") for k, v in t.data.items()}
