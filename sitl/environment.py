"""Environment forces: gravity, body drag against the air-relative velocity, and ground contact.

Ground contact: each contact point (landing gear, rotor hubs) below the ground plane pushes back with a spring-damper
normal force and slides with Coulomb friction, regularised near zero slip speed so the integrator stays smooth. A contact
point never goes deeper than MAX_PENETRATION_M: the integrator step is followed by a projection (sitl/step.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.atmosphere import STANDARD_GRAVITY
from quadsitl.compiled import stage
from sitl.body import cross, rotate, rotate_back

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


@stage
def body_drag(c_drag: float, v_air: float) -> float:
    """Drag force (N) along a body axis, F = −C_D·v|v| (seed 000 eq. 3), v the velocity relative to the air (m/s)."""
    return -c_drag * v_air * abs(v_air)


@stage
def contact_force(penetration: float, v_point, stiffness: float, damping: float, friction: float):
    """Force (N, NED) of the ground on a point `penetration` m below it moving at v_point (m/s, NED): spring-damper
    normal force (it pushes, never pulls) and regularised Coulomb friction against the slip."""
    normal = stiffness * penetration + damping * v_point[2]
    if normal <= 0.0:
        return 0.0, 0.0, 0.0
    scale = -friction * normal / math.sqrt(v_point[0] * v_point[0] + v_point[1] * v_point[1]
                                           + FRICTION_SLIP_SPEED_M_S * FRICTION_SLIP_SPEED_M_S)
    return scale * v_point[0], scale * v_point[1], -normal


@stage
def ground_wrench(position_down: float, velocity, dcm, omega_body, contacts, stiffness: float, damping: float,
                  friction: float, ground_down: float):
    """Contact force (N, NED) and moment about the CG (N·m, FRD) of the ground on the contact points (flat, FRD m:
    x, y, z of each point in turn), as two 3-tuples."""
    fx = fy = fz = mx = my = mz = 0.0
    for i in range(0, len(contacts), 3):
        c = (contacts[i], contacts[i + 1], contacts[i + 2])
        penetration = position_down + dcm[2][0] * c[0] + dcm[2][1] * c[1] + dcm[2][2] * c[2] - ground_down
        if penetration <= 0.0:
            continue
        spin = rotate(dcm, cross(omega_body, c))
        f = contact_force(penetration, (velocity[0] + spin[0], velocity[1] + spin[1], velocity[2] + spin[2]),
                          stiffness, damping, friction)
        m = cross(c, rotate_back(dcm, f))
        fx += f[0]
        fy += f[1]
        fz += f[2]
        mx += m[0]
        my += m[1]
        mz += m[2]
    return (fx, fy, fz), (mx, my, mz)


@stage
def ground_depth(position_down: float, dcm, contacts, ground_down: float) -> float:
    """How far the lowest contact point is below the ground plane (m; negative when clear of it)."""
    deepest = -math.inf
    for i in range(0, len(contacts), 3):
        deepest = max(deepest, dcm[2][0] * contacts[i] + dcm[2][1] * contacts[i + 1] + dcm[2][2] * contacts[i + 2])
    return deepest + position_down - ground_down
