"""Environment forces: gravity, body drag against the air-relative velocity, and ground contact.

Ground contact: each contact point (landing gear, rotor hubs) below the ground plane pushes back with a spring-damper
normal force and slides with Coulomb friction, regularised near zero slip speed so the integrator stays smooth. A contact
point never goes deeper than MAX_PENETRATION_M: the integrator step is followed by a projection (see vehicle.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsitl.atmosphere import STANDARD_GRAVITY

FRICTION_SLIP_SPEED_M_S = 0.01  # friction regularisation: full Coulomb force above ~this slip speed
MAX_PENETRATION_M = 0.02  # deepest a contact point may go below the ground plane (m)
LIFTOFF_CLEARANCE_M = 0.005  # a touchdown ends when the lowest point clears the ground by this much (bounces don't count)


@dataclass(frozen=True)
class Environment:
    """Where the vehicle flies: gravity, whether drag and the ground are modelled, and the ground plane's NED depth."""

    gravity_m_s2: float = STANDARD_GRAVITY
    drag: bool = True
    ground: bool = True
    ground_down_m: float = 0.0  # NED z of the ground plane (0 = home altitude)


def body_drag(v_air_body: np.ndarray, drag_coefficient: np.ndarray) -> np.ndarray:
    """Drag force (N, FRD) per axis, F = −C_D·v|v| (seed 000 eq. 3), v the velocity relative to the air."""
    return -drag_coefficient * v_air_body * np.abs(v_air_body)


def ground_wrench(position: np.ndarray, velocity: np.ndarray, dcm: np.ndarray, omega_body: np.ndarray,
                  contacts: np.ndarray, stiffness: float, damping: float, friction: float,
                  ground_down: float) -> tuple[np.ndarray, np.ndarray]:
    """Contact force (N, NED) and moment about the CG (N·m, FRD) of the ground on the contact points."""
    force_world = np.zeros(3)
    moment_body = np.zeros(3)
    for c in contacts:
        r_world = dcm @ c
        penetration = position[2] + r_world[2] - ground_down
        if penetration <= 0.0:
            continue
        v_point = velocity + dcm @ np.cross(omega_body, c)
        normal = stiffness * penetration + damping * v_point[2]
        if normal <= 0.0:
            continue  # the ground pushes, never pulls
        slip = v_point[:2]
        scale = -friction * normal / np.sqrt(slip @ slip + FRICTION_SLIP_SPEED_M_S**2)
        f = np.array([scale * slip[0], scale * slip[1], -normal])
        force_world += f
        moment_body += np.cross(c, dcm.T @ f)
    return force_world, moment_body
