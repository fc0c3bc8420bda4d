"""Quaternion and rotation helpers, scalar-first unit quaternions (w, x, y, z).

Convention: q rotates body (FRD) vectors into the world (NED) frame, v_ned = R(q) v_frd, as in PX4 and MAVLink
(HIL_STATE_QUATERNION, ATTITUDE_QUATERNION). Euler angles are ZYX (yaw, pitch, roll) and are used only for display and
for MAVLink ATTITUDE.
"""

from __future__ import annotations

import math

import numpy as np

from quadsitl.compiled import stage


@stage
def rotation_matrix(w: float, x: float, y: float, z: float):
    """R(q), body (FRD) → NED, for the unit quaternion q = (w, x, y, z), as a tuple of rows (a stage: the plant's,
    the estimator's and the cascade's kernels compile it in; the one place the formula is written)."""
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body→world of the unit quaternion q = (w, x, y, z)."""
    return np.array(rotation_matrix(*(float(v) for v in q)))


@stage
def quat_product(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float):
    """Hamilton product a ⊗ b of two quaternions given by their components, as a tuple (w, x, y, z) (a stage)."""
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b."""
    return np.array(quat_product(*(float(v) for v in a), *(float(v) for v in b)))


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion of ZYX Euler angles in radians."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


@stage
def heading(w: float, x: float, y: float, z: float) -> float:
    """The ZYX yaw (rad, −π..π) of the unit quaternion q = (w, x, y, z): the heading (a stage)."""
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in radians of the unit quaternion q."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch, heading(w, x, y, z)


def quat_to_euler_deg(q) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in degrees, for display."""
    return tuple(math.degrees(a) for a in quat_to_euler(q))


def quat_from_rotation_vector(rv: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation vector (axis × angle, rad)."""
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * rv[0], 0.5 * rv[1], 0.5 * rv[2]]) / math.sqrt(1 + 0.25 * angle * angle)
    s = math.sin(angle / 2) / angle
    return np.array([math.cos(angle / 2), rv[0] * s, rv[1] * s, rv[2] * s])


@stage
def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-π, π)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi
