"""Rigid-body dynamics: Newton–Euler in the body frame with a unit quaternion (seed 000 eq. 1, seed 001 eqs 5–8).

Translation is integrated in NED: m·v̇ = R(q)·F_body + F_world + m·g. Rotation is the angular-momentum balance of
body plus rotors about the CG, in FRD:

    I·ω̇ = M − ḣ_r − ω × (I·ω + h_r)

with h_r the rotors' net angular momentum. The ω × h_r part is the gyroscopic torque of seed 001 eqs 19–20 (J_r·Ω_r
terms); the ω × I·ω part is the full-tensor coupling (Iy−Iz)·q·r etc. of seed 000 eq. 6 and seed 001 eqs 5–7.

Vectors are 3-tuples, matrices tuples of rows: values the compiler keeps in registers.
"""

from __future__ import annotations

from quadsitl.compiled import stage


@stage
def rotate(m, v):
    """m·v for a 3×3 matrix (tuple of rows) and a 3-vector."""
    return (m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2])


@stage
def rotate_back(m, v):
    """mᵀ·v: with m = R(q), a NED vector in body axes."""
    return (m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
            m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
            m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2])


@stage
def cross(a, b):
    """a × b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@stage
def quaternion_derivative(w: float, x: float, y: float, z: float, p: float, q: float, r: float):
    """q̇ = ½ q ⊗ (0, ω) for q rotating FRD into NED, ω = (p, q, r) the body rates (rad/s)."""
    return (0.5 * (-x * p - y * q - z * r),
            0.5 * (w * p + y * r - z * q),
            0.5 * (w * q - x * r + z * p),
            0.5 * (w * r + x * q - y * p))


@stage
def angular_acceleration(inertia, inertia_inv, omega, moment, rotor_momentum, rotor_momentum_rate):
    """ω̇ (rad/s², FRD) from the moment about the CG (N·m) and the rotors' angular momentum and its rate."""
    i_omega = rotate(inertia, omega)
    total = (i_omega[0] + rotor_momentum[0], i_omega[1] + rotor_momentum[1], i_omega[2] + rotor_momentum[2])
    gyro = cross(omega, total)
    return rotate(inertia_inv, (moment[0] - rotor_momentum_rate[0] - gyro[0],
                                moment[1] - rotor_momentum_rate[1] - gyro[1],
                                moment[2] - rotor_momentum_rate[2] - gyro[2]))


@stage
def translational_acceleration(dcm, force_body, force_world, mass: float, gravity: float):
    """v̇ (m/s², NED) = (R·F_body + F_world)/m + g·ẑ."""
    f = rotate(dcm, force_body)
    return ((f[0] + force_world[0]) / mass, (f[1] + force_world[1]) / mass, (f[2] + force_world[2]) / mass + gravity)
