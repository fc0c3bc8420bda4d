"""Control allocation from the rotor geometry parameters, as PX4's control allocator does it for multirotors.

Rotor i (CA_ROTORi_PX/PY, moment ratio KM, thrust along −z) has the effectiveness (PX4 ActuatorEffectivenessRotors,
thrust coefficient 1): roll −y_i, pitch x_i, yaw KM_i, thrust 1. Its pseudo-inverse is normalized as PX4's
ControlAllocationPseudoInverse normalizes it: roll and pitch columns by √(max(|roll|², |pitch|²) ÷ (n/2)), yaw by its
largest entry, thrust by the mean entry. So a normalized torque of 1 asks for about full differential thrust, whatever
the vehicle's size, and the rate gains (MC_*RATE_*) are on PX4's scale.

Saturation keeps roll/pitch authority first: roll/pitch are scaled to fit, the collective moves to make room, and yaw
gets what headroom is left. Rotor thrust fractions become motor commands through the thrust curve
t = (1−f)·u + f·u² (PX4's THR_MDL_FAC). `mix` and `motor_command` are stage functions (quadsitl.compiled), compiled
into the cascade's kernel; the set-up (`normalized_allocation`) is plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.params import Params
from quadsitl.compiled import stage


def rotor_geometry(params: Params, count: int | None = None) -> list[tuple[float, float, float]]:
    """(x, y, KM) of each rotor from CA_ROTORn_PX/PY/KM (the first CA_ROTOR_COUNT, or `count`)."""
    n = int(params["CA_ROTOR_COUNT"]) if count is None else count
    return [(params[f"CA_ROTOR{i}_PX"], params[f"CA_ROTOR{i}_PY"], params[f"CA_ROTOR{i}_KM"]) for i in range(n)]


def effectiveness(rotors: list[tuple[float, float, float]]) -> np.ndarray:
    """Roll, pitch, yaw torque and collective thrust per unit thrust of each rotor (4 × n), PX4's matrix with CT = 1."""
    return np.array([[-y for _, y, _ in rotors], [x for x, _, _ in rotors], [km for _, _, km in rotors],
                     [1.0] * len(rotors)])


def normalized_allocation(rotors: list[tuple[float, float, float]]) -> np.ndarray:
    """The pseudo-inverse of the effectiveness (n × 4: roll, pitch, yaw, thrust), normalized as PX4 normalizes it
    (set-up, in Python: `mix` uses its transpose every frame)."""
    mix = np.linalg.pinv(effectiveness(rotors))
    n = len(rotors)
    roll_pitch = math.sqrt(max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1])) / (n / 2.0))
    if roll_pitch > 1e-9:
        mix[:, 0:2] /= roll_pitch
    yaw = float(mix[:, 2].max())
    if yaw > 1e-9:
        mix[:, 2] /= yaw
    thrust = float(np.abs(mix[:, 3])[np.abs(mix[:, 3]) > 1e-12].mean())
    mix[:, 3] /= thrust
    mix[np.abs(mix) < 1e-3] = 0.0  # as PX4: no tiny entries
    return mix


@stage
def mix(allocation, roll, pitch, yaw, collective, fractions):
    """Thrust fractions (0..1 of full thrust) per rotor into `fractions` for normalized torques (FRD) and a
    collective 0..1, with `allocation` the 4 × n normalized pseudo-inverse (rows roll, pitch, yaw, thrust);
    returns True if the demand was not delivered (the rate integrators then hold)."""
    n = allocation.shape[1]
    saturated = False
    high, low = -math.inf, math.inf
    for i in range(n):  # roll and pitch
        fractions[i] = roll * allocation[0, i] + pitch * allocation[1, i]
        high, low = max(high, fractions[i]), min(low, fractions[i])
    spread = high - low
    if spread > 1.0:  # roll/pitch alone exceed the actuators: scale them, keep the direction
        for i in range(n):
            fractions[i] /= spread
        saturated = True
    high, low = -math.inf, math.inf
    for i in range(n):  # plus the collective
        fractions[i] += collective * allocation[3, i]
        high, low = max(high, fractions[i]), min(low, fractions[i])
    shift = 0.0  # move the collective to make room
    if high > 1.0:
        shift = 1.0 - high
    elif low < 0.0:
        shift = -low
    if shift != 0.0:
        saturated = True
    scale = 1.0  # then yaw, with what headroom is left
    for i in range(n):
        fractions[i] += shift
        v, y = fractions[i], yaw * allocation[2, i]
        if y > 0.0 and v + y > 1.0:
            scale = min(scale, max(0.0, (1.0 - v) / y))
        elif y < 0.0 and v + y < 0.0:
            scale = min(scale, max(0.0, -v / y))
    if scale < 1.0:
        saturated = True
    for i in range(n):
        fractions[i] = min(1.0, max(0.0, fractions[i] + scale * yaw * allocation[2, i]))
    return saturated


@stage
def motor_command(thrust_fraction, thrust_model_factor, idle):
    """The command u (0..1, never below idle) whose thrust (1−f)·u + f·u² is the fraction (PX4's THR_MDL_FAC)."""
    f = thrust_model_factor
    if f <= 1e-6:
        u = thrust_fraction
    else:
        u = (-(1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * thrust_fraction)) / (2.0 * f)
    return min(1.0, max(idle, u))
