"""Seed 000's controller (Hossain et al., §4, Fig. 6): four PID loops — roll, pitch, yaw, height — that act on the four
rotor thrusts directly, with the gains of its appendix (airframe hossain2010, [control.seed000]).

Signs are the seed's (z up; Table 1): more thrust on the right rotor rolls it positive, on the back rotor pitches it
positive, on the clockwise right/left pair yaws it positive (counter-clockwise seen from above). Each loop's output is a
thrust change in newtons added on top of the hover thrust m·g/4 per rotor: lift to all four, roll to right (+) and
left (−), pitch to back (+) and front (−), yaw to right and left (+) and front and back (−).

Why yaw and height run as PD here: with the appendix's integral gain Ki = 0.30 N/(rad·s) both loops are unstable. Their
closed-loop characteristic polynomial is I·s³ + 4·Kd·s² + 4·Kp·s + 4·Ki (I = Izz for yaw, m for height), and
Routh–Hurwitz needs 4·Kd·4·Kp > I·4·Ki: for yaw 0.0192 < 0.0272, for height 0.0192 < 0.6. We keep the printed Kp and
Kd and report the criterion (`routh_margin`) rather than fly a loop that diverges. Roll and pitch fly with all three
printed gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.pid import Pid
from quadsitl.atmosphere import STANDARD_GRAVITY

G = STANDARD_GRAVITY


@dataclass(frozen=True)
class Seed000Gains:
    roll_pitch: tuple[float, float, float]
    yaw_height: tuple[float, float, float]

    @classmethod
    def from_airframe(cls, airframe) -> "Seed000Gains":
        g = airframe.control["seed000"]
        return cls((g["roll_pitch_kp"], g["roll_pitch_ki"], g["roll_pitch_kd"]),
                   (g["yaw_height_kp"], g["yaw_height_ki"], g["yaw_height_kd"]))


def routh_margin(inertia: float, kp: float, ki: float, kd: float, rotors: int = 4) -> float:
    """a2·a1 − a3·a0 of I·s³ + n·Kd·s² + n·Kp·s + n·Ki: positive when the loop is stable."""
    return (rotors * kd) * (rotors * kp) - inertia * (rotors * ki)


class Seed000Controller:
    """Thrusts (front, right, back, left) in N from the seed-convention attitude and height."""

    def __init__(self, gains: Seed000Gains, mass_kg: float, use_unstable_integrals: bool = False):
        kp, ki, kd = gains.roll_pitch
        self.roll, self.pitch = Pid(kp, ki, kd), Pid(kp, ki, kd)
        kp, ki, kd = gains.yaw_height
        ki = ki if use_unstable_integrals else 0.0
        self.yaw, self.height = Pid(kp, ki, kd), Pid(kp, ki, kd)
        self.hover = mass_kg * G / 4

    def update(self, roll: float, pitch: float, yaw: float, height: float, target_height: float,
               dt: float) -> np.ndarray:
        u_roll = self.roll.update(0.0, roll, dt)
        u_pitch = self.pitch.update(0.0, pitch, dt)
        u_yaw = self.yaw.update(0.0, yaw, dt)
        u_lift = self.height.update(target_height, height, dt)
        base = self.hover + u_lift
        return np.maximum(np.array([base - u_pitch - u_yaw, base + u_roll + u_yaw, base + u_pitch - u_yaw,
                                    base - u_roll + u_yaw]), 0.0)
