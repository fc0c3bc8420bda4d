"""Rotors: thrust T = b·Ω² along −z (FRD), drag torque Q = d·Ω² against the spin, angular momentum J·Ω (seed 001 eqs 8–13).

Forces and moments are summed over the airframe's geometry, whatever the number of rotors (sitl/step.py). The motor's
own torque is internal to the body+rotor system and does not appear: the rotors' angular momentum does (body.py).
"""

from __future__ import annotations

from quadsitl.compiled import stage


@stage
def thrust(b: float, omega: float) -> float:
    """Thrust of a rotor (N) spinning at Ω rad/s."""
    return b * omega * omega


@stage
def drag_torque(d: float, omega: float) -> float:
    """Aerodynamic drag torque of a rotor (N·m), opposing its spin."""
    return d * omega * omega


@stage
def thrust_moment(x: float, y: float, thrust_N: float) -> tuple[float, float]:
    """Roll and pitch moment (N·m, FRD) of a thrust along −z at (x, y): r × (0, 0, −T); no yaw."""
    return -y * thrust_N, x * thrust_N


@stage
def angular_momentum(j_rotor: float, omega: float) -> float:
    """A rotor's angular momentum about its spin axis (kg·m²/s); its cross product with the body rate is the
    gyroscopic torque."""
    return j_rotor * omega
